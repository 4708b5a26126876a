#!/usr/bin/python3
"""Convert one Human3.6M subject's calibration into a transfusion_pose rig file.

Input: the H36M camera JSON (config/h36m/h36m_cameras.json, see its README): per camera R (world -> camera),
T (camera centre in world, mm), f, c, k (3 radial), p (2 tangential), image size, serial.
Output: a rig YAML (world_frame, cameras with topics/frames, pose = optical frame in world in
metres, pairs) plus one camera_calibration_parsers YAML per camera in <rig stem>/<cam>.yaml.

H36M's distortion (k0, k1, k2, p0, p1) equals OpenCV plumb_bob with
(k1, k2, p1, p2, k3) = (k0, k1, p0, p1, k2) (H36M-Toolbox camera_data.pkl / project_point_radial), so no refit is needed.
"""
import argparse
import json
import os
import sys

import numpy as np
from tqdm import tqdm

from transfusion_pose.camera_model import matrix_to_quaternion  # noqa: E402

# The official fusion pairs (official lib/core/function.py cam_pair [[0,2],[1,3]]): cam1 with cam3, cam2 with cam4.
OFFICIAL_PAIRS = [["cam1", "cam3"], ["cam2", "cam4"]]
CAMERA_KEYS = ["cam1", "cam2", "cam3", "cam4"]


def _num(value):
    # repr keeps all 17 significant digits, so the YAML round-trips the calibration exactly.
    return repr(float(value))


def _list(values):
    return "[" + ", ".join(_num(v) for v in values) + "]"


def _check_camera(subject, key, cam):
    where = f"{subject}/{key}"
    for field in ("R_world_to_camera", "T_camera_center_mm", "f", "c", "k", "p", "image_size_wh",
                  "name"):
        if field not in cam:
            raise ValueError(f"--cameras: {where} lacks '{field}'")
    R = np.asarray(cam["R_world_to_camera"], dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"--cameras: {where} R_world_to_camera must be 3x3 finite")
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-9 or np.linalg.det(R) <= 0:
        raise ValueError(f"--cameras: {where} R_world_to_camera is not a rotation")
    for field, n in (("T_camera_center_mm", 3), ("f", 2), ("c", 2), ("k", 3), ("p", 2),
                     ("image_size_wh", 2)):
        v = np.asarray(cam[field], dtype=np.float64).reshape(-1)
        if v.size != n or not np.all(np.isfinite(v)):
            raise ValueError(f"--cameras: {where} {field} must be {n} finite numbers")
    return R


def calibration_yaml(cam):
    """camera_calibration_parsers YAML text of one H36M camera (plumb_bob, pixels)."""
    fx, fy = cam["f"]
    cx, cy = cam["c"]
    k, p = cam["k"], cam["p"]
    width, height = (int(v) for v in cam["image_size_wh"])
    D = [k[0], k[1], p[0], p[1], k[2]]
    return "\n".join([
        f"image_width: {width}",
        f"image_height: {height}",
        f"camera_name: '{cam['name']}'",
        "camera_matrix:",
        "  rows: 3",
        "  cols: 3",
        f"  data: {_list([fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0])}",
        "distortion_model: plumb_bob",
        "distortion_coefficients:",
        "  rows: 1",
        "  cols: 5",
        f"  data: {_list(D)}",
        "rectification_matrix:",
        "  rows: 3",
        "  cols: 3",
        f"  data: {_list([1, 0, 0, 0, 1, 0, 0, 0, 1])}",
        "projection_matrix:",
        "  rows: 3",
        "  cols: 4",
        f"  data: {_list([fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0])}",
        "",
    ])


def rig_camera_yaml(key, cam, R, intrinsics_path):
    """Rig entry of one camera: pose of the optical frame in the world, in metres."""
    translation = np.asarray(cam["T_camera_center_mm"], dtype=np.float64) / 1000.0
    # world_T_cam rotates camera axes into the world: R^T of H36M's world -> camera R.
    quat = matrix_to_quaternion(R.T)
    return "\n".join([
        f"  - name: {key}",
        f"    image_topic: /{key}/image_raw",
        f"    camera_info_topic: /{key}/camera_info",
        f"    frame_id: {key}_optical_frame",
        f"    intrinsics: {intrinsics_path}",
        "    pose:",
        f"      translation: {_list(translation)}",
        f"      rotation: {_list(quat)}",
    ])


def convert(cameras_path, subject, out_path):
    """Write the rig and its calibration files; returns the list of written paths."""
    try:
        with open(cameras_path) as f:
            data = json.load(f)
    except OSError as e:
        raise ValueError(f"--cameras: cannot read {cameras_path}: {e}") from e
    except json.JSONDecodeError as e:
        raise ValueError(f"--cameras: {cameras_path} is not JSON: {e}") from e
    if subject not in data:
        raise ValueError(f"--subject: {subject!r} not in {cameras_path} "
                         f"(has {', '.join(sorted(data))})")
    cams = data[subject]
    missing = [k for k in CAMERA_KEYS if k not in cams]
    if missing:
        raise ValueError(f"--cameras: {subject} lacks {', '.join(missing)}")

    out_path = os.path.abspath(out_path)
    stem = os.path.splitext(os.path.basename(out_path))[0]
    calib_dir = os.path.join(os.path.dirname(out_path), stem)
    os.makedirs(calib_dir, exist_ok=True)

    written, entries = [], []
    for key in tqdm(CAMERA_KEYS, desc=f"{subject} cameras", unit="cam", disable=None):
        cam = cams[key]
        R = _check_camera(subject, key, cam)
        calib_path = os.path.join(calib_dir, f"{key}.yaml")
        with open(calib_path, "w") as f:
            f.write(calibration_yaml(cam))
        written.append(calib_path)
        entries.append(rig_camera_yaml(key, cam, R, f"{stem}/{key}.yaml"))

    pairs = ", ".join(f"[{a}, {b}]" for a, b in OFFICIAL_PAIRS)
    text = "\n".join([
        f"# Human3.6M {subject} rig, converted by scripts/convert_h36m_rig.py from "
        f"{os.path.basename(cameras_path)}.",
        "# Poses: optical frame in the world (world_T_cam), metres; the H36M world has z up.",
        "world_frame: world",
        "cameras:",
        *entries,
        f"pairs: [{pairs}]",
        "",
    ])
    with open(out_path, "w") as f:
        f.write(text)
    written.append(out_path)
    return written


def main(argv=None):
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cameras", default=os.path.join(repo, "config", "h36m", "h36m_cameras.json"),
                        help="H36M camera JSON (default: config/h36m/h36m_cameras.json)")
    parser.add_argument("--subject", default="S9", help="subject key, e.g. S9 (default S9)")
    parser.add_argument("--out", default=None,
                        help="rig YAML to write (default config/rigs/h36m_<subject>.yaml); "
                             "calibrations go to <dir>/<stem>/<cam>.yaml")
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = os.path.join(repo, "config", "rigs", f"h36m_{args.subject.lower()}.yaml")
    try:
        written = convert(args.cameras, args.subject, args.out)
    except ValueError as e:
        parser.exit(2, f"convert_h36m_rig.py: error: {e}\n")
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
