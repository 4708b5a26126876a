"""The shipped Human3.6M S9 rig reproduces H36M's own projection.

Reference side: H36M convention X_cam = R (X_w - T) in mm and H36M's distortion formula
(H36M-Toolbox camera_data.pkl / project_point_radial). Rig side: the converted YAML files read back with plain yaml, pose/intrinsics
in metres, projected with cv2.projectPoints. Both must agree to < 1e-6 px.
"""
import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest
import yaml

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CAMERAS_JSON = os.path.join(REPO, "config", "h36m", "h36m_cameras.json")
SHIPPED_RIG = os.path.join(REPO, "config", "rigs", "h36m_s9.yaml")
SCRIPT = os.path.join(REPO, "scripts", "convert_h36m_rig.py")
CAMS = ["cam1", "cam2", "cam3", "cam4"]

def needs_json(fn):  # the vendored file is part of the repository: no skip
    return fn


def h36m_project(cam, X_mm):
    """H36M-Toolbox project_point_radial: (N,3) world mm -> (N,2) distorted pixels."""
    R = np.asarray(cam["R_world_to_camera"], dtype=np.float64)
    T = np.asarray(cam["T_camera_center_mm"], dtype=np.float64)
    f = np.asarray(cam["f"], dtype=np.float64)
    c = np.asarray(cam["c"], dtype=np.float64)
    k = np.asarray(cam["k"], dtype=np.float64)
    p = np.asarray(cam["p"], dtype=np.float64)
    Xc = (X_mm - T) @ R.T
    xy = Xc[:, :2] / Xc[:, 2:3]
    r2 = np.sum(xy ** 2, axis=1)
    radial = 1 + k[0] * r2 + k[1] * r2 ** 2 + k[2] * r2 ** 3
    tan = 2 * p[0] * xy[:, 1] + 2 * p[1] * xy[:, 0]
    xd = xy[:, 0] * (radial + tan) + p[1] * r2
    yd = xy[:, 1] * (radial + tan) + p[0] * r2
    return np.stack([f[0] * xd + c[0], f[1] * yd + c[1]], axis=1)


def quat_to_matrix(q):
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def load_rig_plain(path):
    """Rig cameras as dicts of numpy arrays, read with plain yaml (independent of our loaders)."""
    with open(path) as f:
        rig = yaml.safe_load(f)
    cams = {}
    for entry in rig["cameras"]:
        calib_path = os.path.join(os.path.dirname(path), entry["intrinsics"])
        with open(calib_path) as f:
            calib = yaml.safe_load(f)
        cm = calib["camera_matrix"]
        dc = calib["distortion_coefficients"]
        cams[entry["name"]] = {
            "entry": entry,
            "calib": calib,
            "K": np.asarray(cm["data"], dtype=np.float64).reshape(cm["rows"], cm["cols"]),
            "D": np.asarray(dc["data"], dtype=np.float64).reshape(-1),
            "t": np.asarray(entry["pose"]["translation"], dtype=np.float64),
            "q": np.asarray(entry["pose"]["rotation"], dtype=np.float64),
        }
    return rig, cams


def rig_project(cam, X_m):
    """cv2.projectPoints with the rig's world_T_cam pose (metres) and plumb_bob intrinsics."""
    world_R_cam = quat_to_matrix(cam["q"])
    R = world_R_cam.T  # world -> camera
    rvec, _ = cv2.Rodrigues(R)
    tvec = -R @ cam["t"]
    uv, _ = cv2.projectPoints(X_m.reshape(-1, 1, 3), rvec, tvec, cam["K"], cam["D"])
    return uv.reshape(-1, 2)


def sample_points_mm(cam, n=200, seed=0):
    """World points (mm) in front of an H36M camera, spread over the image (and a bit beyond)."""
    rng = np.random.default_rng(seed)
    R = np.asarray(cam["R_world_to_camera"], dtype=np.float64)
    T = np.asarray(cam["T_camera_center_mm"], dtype=np.float64)
    f = np.asarray(cam["f"], dtype=np.float64)
    c = np.asarray(cam["c"], dtype=np.float64)
    w, h = cam["image_size_wh"]
    uv = rng.uniform([-50, -50], [w + 50, h + 50], size=(n, 2))
    depth = rng.uniform(2000.0, 8000.0, size=n)
    xc = np.stack([(uv[:, 0] - c[0]) / f[0] * depth, (uv[:, 1] - c[1]) / f[1] * depth, depth], 1)
    return xc @ R + T  # X_w = R^T X_cam + T


def converted_rig(tmp_path):
    out = tmp_path / "rigs" / "h36m_s9.yaml"
    subprocess.run([sys.executable, SCRIPT, "--cameras", CAMERAS_JSON, "--subject", "S9",
                    "--out", str(out)], check=True, capture_output=True)
    return str(out)


@pytest.fixture(scope="module")
def h36m():
    with open(CAMERAS_JSON) as f:
        return json.load(f)["S9"]


@needs_json
@pytest.mark.parametrize("rig_source", ["shipped", "fresh"])
def test_projection_matches_h36m_formula(h36m, rig_source, tmp_path):
    path = SHIPPED_RIG if rig_source == "shipped" else converted_rig(tmp_path)
    _, cams = load_rig_plain(path)
    worst = 0.0
    for name in CAMS:
        X_mm = sample_points_mm(h36m[name], seed=CAMS.index(name))
        ref = h36m_project(h36m[name], X_mm)
        got = rig_project(cams[name], X_mm / 1000.0)
        worst = max(worst, np.abs(got - ref).max())
        # The projections really land in (and around) the image, so the check is not vacuous.
        w, h = h36m[name]["image_size_wh"]
        assert np.median(ref[:, 0]) == pytest.approx(w / 2, abs=150)
        assert np.median(ref[:, 1]) == pytest.approx(h / 2, abs=150)
    assert worst < 1e-6


@needs_json
def _same_yaml(a, b, where):
    """Equal structure and strings, numbers within 1e-12 (the last digit of a float written by
    another libm may differ: 0.15540587532369704 vs ...707 on a user's machine)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), where
        for k in a:
            _same_yaml(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _same_yaml(x, y, f"{where}[{i}]")
    elif isinstance(a, (int, float)) and not isinstance(a, bool):
        assert b == pytest.approx(a, rel=1e-12, abs=1e-12), where
    else:
        assert a == b, where


def test_shipped_rig_is_up_to_date(tmp_path):
    # The committed files are what the script produces now (numbers to 1e-12).
    fresh = converted_rig(tmp_path)
    with open(SHIPPED_RIG) as a, open(fresh) as b:
        _same_yaml(yaml.safe_load(a), yaml.safe_load(b), "h36m_s9.yaml")
    for name in CAMS:
        with open(os.path.join(REPO, "config", "rigs", "h36m_s9", f"{name}.yaml")) as a, \
                open(os.path.join(os.path.dirname(fresh), "h36m_s9", f"{name}.yaml")) as b:
            _same_yaml(yaml.safe_load(a), yaml.safe_load(b), f"{name}.yaml")


@needs_json
def test_rig_fields(h36m):
    rig, cams = load_rig_plain(SHIPPED_RIG)
    assert rig["world_frame"] == "world"
    assert [c["name"] for c in rig["cameras"]] == CAMS
    assert rig["pairs"] == [["cam1", "cam3"], ["cam2", "cam4"]]
    for name in CAMS:
        cam, ref = cams[name], h36m[name]
        entry, calib = cam["entry"], cam["calib"]
        assert entry["image_topic"] == f"/{name}/image_raw"
        assert entry["camera_info_topic"] == f"/{name}/camera_info"
        assert entry["frame_id"] == f"{name}_optical_frame"
        assert calib["camera_name"] == ref["name"]
        assert [calib["image_width"], calib["image_height"]] == ref["image_size_wh"]
        assert calib["distortion_model"] == "plumb_bob"
        k, p = ref["k"], ref["p"]
        np.testing.assert_array_equal(cam["D"], [k[0], k[1], p[0], p[1], k[2]])
        np.testing.assert_array_equal(cam["K"], [[ref["f"][0], 0, ref["c"][0]],
                                                 [0, ref["f"][1], ref["c"][1]], [0, 0, 1]])
        # Pose: centre in metres, rotation R^T (optical frame in world), unit quaternion w >= 0.
        np.testing.assert_allclose(cam["t"], np.asarray(ref["T_camera_center_mm"]) / 1000.0,
                                   rtol=0, atol=1e-15)
        assert np.linalg.norm(cam["q"]) == pytest.approx(1.0, abs=1e-15)
        assert cam["q"][3] >= 0
        np.testing.assert_allclose(quat_to_matrix(cam["q"]),
                                   np.asarray(ref["R_world_to_camera"]).T, rtol=0, atol=1e-14)
    # cam1 and cam4 are the two 1000x1002 cameras.
    assert cams["cam1"]["calib"]["image_height"] == 1002
    assert cams["cam4"]["calib"]["image_height"] == 1002


def test_converter_rejects_bad_subject(tmp_path):
    result = subprocess.run([sys.executable, SCRIPT, "--cameras", CAMERAS_JSON, "--subject",
                             "S2", "--out", str(tmp_path / "x.yaml")], capture_output=True,
                            text=True)
    assert result.returncode == 2
    assert "--subject" in result.stderr and "S2" in result.stderr
    assert not (tmp_path / "x.yaml").exists()


def test_converter_rejects_bad_camera_file(tmp_path):
    bad = tmp_path / "cams.json"
    cam = {"R_world_to_camera": [[1, 0, 0], [0, 1, 0], [0, 0, 2]], "T_camera_center_mm": [0, 0, 0],
           "f": [1, 1], "c": [0, 0], "k": [0, 0, 0], "p": [0, 0], "image_size_wh": [10, 10],
           "name": "x"}
    bad.write_text(json.dumps({"S9": {c: cam for c in CAMS}}))
    result = subprocess.run([sys.executable, SCRIPT, "--cameras", str(bad), "--subject", "S9",
                             "--out", str(tmp_path / "x.yaml")], capture_output=True, text=True)
    assert result.returncode == 2
    assert "R_world_to_camera is not a rotation" in result.stderr


def test_shipped_rig_loads_with_package_loader():
    # The synth engineer's loader, when present, reads the same cameras and poses.
    rig_module = pytest.importorskip("transfusion_pose.rig")
    rig = rig_module.load_rig(SHIPPED_RIG)
    _, cams = load_rig_plain(SHIPPED_RIG)
    assert [c.name for c in rig.cameras] == CAMS
    assert [tuple(p) for p in rig.pairs] == [("cam1", "cam3"), ("cam2", "cam4")]
    X = np.array([[0.1, 0.2, 1.0], [-0.5, 0.3, 0.2]])
    for rc in rig.cameras:
        np.testing.assert_allclose(rc.model.project(X), rig_project(cams[rc.name], X),
                                   rtol=0, atol=1e-6)
