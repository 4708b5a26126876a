"""Import multi-camera calibrations from other tools into a rig file (and export them back).

Sources and their conventions (each camera ends up as a CameraModel: X_cam = R (X_world - C)):

* Kalibr ``camchain.yaml`` (Kalibr wiki "YAML formats", github.com/ethz-asl/kalibr/wiki/yaml-formats):
  ``camN: {camera_model: pinhole, intrinsics: [fu, fv, pu, pv], distortion_model: radtan|none,
  distortion_coeffs: [k1, k2, r1, r2], resolution: [w, h], rostopic, T_cn_cnm1, T_cam_imu}``.
  ``T_cn_cnm1`` (n >= 1) maps cam n-1 coordinates into cam n coordinates (cam1: T_c1_c0);
  ``T_cam_imu`` maps IMU coordinates into camera coordinates. radtan is OpenCV plumb_bob with
  k3 = 0. The world is cam0's optical frame (or the IMU frame with reference="imu").
* ROS ``camera_calibration`` YAMLs (camera_calibration_parsers format, raw-image K and D; R and
  P are rectification data and ignored, as the nodelets do) plus an extrinsics YAML defined here
  (EXTRINSICS_FORMAT below).
* OpenCV FileStorage YAML/XML (cv2.FileStorage): K, D, R (3x3 or Rodrigues 3x1), T with
  X_cam = R X_world + T, the convention of cv2.calibrateCamera / solvePnP / stereoCalibrate.
* Pose2Sim / anipose ``Calib.toml``: per camera table ``name, size = [w, h], matrix (3x3),
  distortions ([k1, k2, p1, p2] or 5/8 OpenCV values), rotation (Rodrigues), translation,
  fisheye`` with X_cam = R X_world + t (Pose2Sim calibration.py: solvePnP rvec/tvec, metres; see
  Demo_SinglePerson/calibration/Calib_scene.toml). anipose writes translations in the board's
  units (usually mm): pass translation_scale=0.001.

Every user error is a ValueError naming the file, the camera and the key.
"""
import os
import re
import tomllib
from itertools import combinations

import cv2
import numpy as np
import yaml

from .camera_model import CameraModel, quaternion_to_matrix
from .rig import (Rig, RigCamera, _Dumper, _flowify, _load_yaml, _Where, intrinsics_dict,
                  load_rig, parse_intrinsics, resolve_url)

# Rotations read from files are re-orthonormalised when they are this close to a rotation:
# calibration files print 5-8 digits (the Kalibr wiki's own example has 5), so R R^T - I is
# ~1e-5, more than CameraModel's 1e-6 check allows; anything further off is a wrong matrix.
ROTATION_TOLERANCE = 1e-3

EXTRINSICS_FORMAT = """\
# Extrinsics for `import_rig.py ros` (one entry per camera, metres):
world_frame: world                 # optional, default "world"
cameras:
  - name: left                     # rig camera name
    calibration: left.yaml         # camera_calibration YAML: path relative to this file,
                                   # file:///abs/path or package://pkg/path (camera_info_manager
                                   # URLs; ${NAME} and ${ROS_HOME} are substituted)
    image_topic: /left/image_raw   # optional, default /<name>/image_raw
    camera_info_topic: /left/camera_info   # optional, default next to image_topic
    frame_id: left_optical_frame   # optional, default <name>_optical_frame
    # exactly one of:
    camera_pose: {translation: [x, y, z], rotation: [qx, qy, qz, qw]}
                                   # optical frame in the world (world_T_cam, as in the rig file)
    world_to_camera: {rotation: [rx, ry, rz], translation: [tx, ty, tz]}
                                   # X_cam = R X_world + t (OpenCV); rotation is a Rodrigues
                                   # vector or a 3x3 matrix (list of rows)
"""


# --- small helpers ----------------------------------------------------------------------------
def _numbers(value, shape, where, key):
    """A float array of ``shape`` from nested lists; the error names file, camera and key."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise where.error(key, f"expected numbers of shape {shape}, got {value!r}") from None
    if arr.size != int(np.prod(shape)):
        raise where.error(key, f"expected {int(np.prod(shape))} numbers (shape {shape}), "
                               f"got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise where.error(key, f"non-finite value in {arr.reshape(-1).tolist()}")
    return arr.reshape(shape)


def _rotation(R, where, key):
    """A proper rotation close to R (SVD projection); error when R is not nearly one."""
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    if np.abs(R @ R.T - np.eye(3)).max() > ROTATION_TOLERANCE or np.linalg.det(R) <= 0:
        raise where.error(key, f"not a rotation matrix (R R^T - I up to "
                               f"{np.abs(R @ R.T - np.eye(3)).max():.2g}, det {np.linalg.det(R):.4g})")
    u, _, vt = np.linalg.svd(R)
    return u @ vt


def _rotation_any(value, where, key):
    """Rotation from a Rodrigues vector (3) or a 3x3 matrix."""
    arr = np.array(value, dtype=np.float64) if _is_numeric(value) else None
    if arr is not None and arr.size == 3:
        return cv2.Rodrigues(_numbers(value, (3, 1), where, key))[0]
    if arr is not None and arr.size == 9:
        return _rotation(_numbers(value, (3, 3), where, key), where, key)
    raise where.error(key, f"expected a Rodrigues vector (3 numbers) or a 3x3 matrix, got {value!r}")


def _is_numeric(value):
    try:
        np.array(value, dtype=np.float64)
        return True
    except (TypeError, ValueError):
        return False


def _image_size(value, where, key):
    """(width, height) from [w, h]; floats are fine when integral (Pose2Sim writes 1088.0)."""
    wh = _numbers(value, (2,), where, key)
    if np.any(wh != np.round(wh)) or np.any(wh <= 0):
        raise where.error(key, f"image size must be two positive integers [width, height], "
                               f"got {wh.tolist()}")
    return int(wh[0]), int(wh[1])


def _camera_matrix(value, where, key):
    K = _numbers(value, (3, 3), where, key)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise where.error(key, f"focal lengths must be positive, got fx={K[0, 0]} fy={K[1, 1]}")
    if not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0:
        raise where.error(key, f"expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    if abs(K[0, 1]) > 1e-9:  # the rig's camera model (like cv2.projectPoints) has no skew
        raise where.error(key, f"skew K[0][1] = {K[0, 1]} is not supported (must be 0)")
    return K


def opencv_distortion(coeffs, where, key, four_is_radtan=True):
    """(distortion_model, D) of OpenCV-ordered coefficients: 0/4/5 -> plumb_bob (missing k3 = 0:
    Kalibr radtan and Pose2Sim write k1 k2 p1 p2 only), 8 -> rational_polynomial. Longer
    vectors (thin prism, tilt) are accepted when their extra terms are zero. With
    four_is_radtan=False 4 values are refused: in a bare OpenCV file they are cv2.fisheye's
    k1..k4 (cv2.calibrateCamera writes 5 or more)."""
    D = np.array(coeffs, dtype=np.float64).reshape(-1) if _is_numeric(coeffs) else None
    if D is None:
        raise where.error(key, f"expected a list of numbers, got {coeffs!r}")
    if not np.all(np.isfinite(D)):
        raise where.error(key, f"non-finite value in {D.tolist()}")
    if D.size == 4 and not four_is_radtan:
        raise where.error(key, "4 coefficients are cv2.fisheye's k1..k4 (cv2.calibrateCamera "
                               "writes 5 or more), which the rig cannot represent; write "
                               "k1 k2 p1 p2 k3 with k3 = 0 if they are plumb_bob")
    if D.size in (12, 14) and not np.any(D[8:]):
        D = D[:8]
    if D.size in (0, 4, 5):
        return "plumb_bob", np.concatenate([D, np.zeros(5 - D.size)])
    if D.size == 8:
        return "rational_polynomial", D
    raise where.error(key, f"{D.size} distortion coefficients: the rig supports OpenCV's 4/5 "
                           f"(plumb_bob) or 8 (rational_polynomial)")


def _fisheye_error(where, key, value):
    return where.error(key, f"{value}: fisheye (equidistant / Kannala-Brandt) lenses are not "
                            f"supported by the rig's camera model (plumb_bob, "
                            f"rational_polynomial); calibrate with a pinhole + radtan or "
                            f"rational model")


def _model_from_extrinsics(width, height, K, model, D, R_cw, t_cw, name):
    """CameraModel from X_cam = R_cw X_world + t_cw."""
    return CameraModel(width, height, K, D, model, R_cw, -R_cw.T @ t_cw, name)


def _topic_name(name):
    """A ROS graph name made from a camera name (other characters become '_')."""
    clean = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return clean if re.match(r"[A-Za-z]", clean) else "cam_" + clean


def _rig_camera(model, image_topic=None, camera_info_topic=None, frame_id=None):
    base = _topic_name(model.name)
    image_topic = image_topic or f"/{base}/image_raw"
    if camera_info_topic is None:
        camera_info_topic = image_topic.rsplit("/", 1)[0] + "/camera_info" \
            if image_topic.count("/") > 1 else f"/{base}/camera_info"
    return RigCamera(model.name, image_topic, camera_info_topic,
                     frame_id or f"{base}_optical_frame", model)


def transform_world(cameras, world_T_ref):
    """The cameras with the world moved: ``world_T_ref`` (4x4) is the source frame's pose in
    the new world (C' = R_wr C + t_wr, R' = R R_wr^T)."""
    T = np.asarray(world_T_ref, dtype=np.float64)
    out = []
    for cam in cameras:
        m = cam.model
        model = CameraModel(m.width, m.height, m.K, m.D, m.distortion_model, m.R @ T[:3, :3].T,
                            T[:3, :3] @ m.C + T[:3, 3], m.name)
        out.append(RigCamera(cam.name, cam.image_topic, cam.camera_info_topic, cam.frame_id,
                             model))
    return out


def pose_matrix(translation, quat_xyzw):
    """4x4 transform from a translation and a unit quaternion (x, y, z, w)."""
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix(quat_xyzw)
    T[:3, 3] = translation
    return T


# --- Kalibr -----------------------------------------------------------------------------------
def _transform4(value, where, key):
    T = _numbers(value, (4, 4), where, key)
    if not np.allclose(T[3], [0, 0, 0, 1]):
        raise where.error(key, f"last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    T[:3, :3] = _rotation(T[:3, :3], where, key)
    return T


def import_kalibr(path, reference="cam0"):
    """RigCameras of a Kalibr camchain.yaml. World = cam0's optical frame, or the IMU frame
    (reference="imu", needs cam0's T_cam_imu)."""
    path = str(path)
    data = _load_yaml(path)
    top = _Where(path)
    if not isinstance(data, dict) or "cam0" not in data:
        raise top.error("cam0", "a Kalibr camchain needs entries cam0, cam1, ...")
    keys = sorted((k for k in data if re.fullmatch(r"cam\d+", str(k))), key=lambda k: int(k[3:]))
    if keys != [f"cam{i}" for i in range(len(keys))]:
        raise top.error(keys[-1], f"cameras must be numbered cam0..camN without gaps, got {keys}")
    cameras = []
    c0_T_cn = np.eye(4)  # cam_n -> cam0, chained from T_cn_cnm1
    for n, key in enumerate(keys):
        cd, where = data[key], _Where(path, key)
        if not isinstance(cd, dict):
            raise where.error(key, "expected a mapping")
        cam_model = cd.get("camera_model")
        if cam_model != "pinhole":
            raise where.error("camera_model", f"{cam_model!r}: only pinhole cameras fit the "
                                              f"rig's camera model (omni, ds, eucm do not)")
        for k in ("intrinsics", "distortion_model", "distortion_coeffs", "resolution"):
            if k not in cd:
                raise where.error(k, "missing")
        fu, fv, pu, pv = _numbers(cd["intrinsics"], (4,), where, "intrinsics")
        K = _camera_matrix([[fu, 0, pu], [0, fv, pv], [0, 0, 1]], where, "intrinsics")
        dist = cd["distortion_model"]
        if dist == "equidistant":
            raise _fisheye_error(where, "distortion_model", dist)
        if dist not in ("radtan", "none"):
            raise where.error("distortion_model", f"{dist!r}: expected radtan or none")
        coeffs = _numbers(cd["distortion_coeffs"] or [], (4 if dist == "radtan" else 0,), where,
                          "distortion_coeffs")
        model, D = opencv_distortion(coeffs, where, "distortion_coeffs")
        width, height = _image_size(cd["resolution"], where, "resolution")
        if n > 0:
            if "T_cn_cnm1" not in cd:
                raise where.error("T_cn_cnm1", "missing (needed for every camera after cam0)")
            T = _transform4(cd["T_cn_cnm1"], where, "T_cn_cnm1")
            c0_T_cn = c0_T_cn @ np.linalg.inv(T)  # c0_T_cn = c0_T_cnm1 * cnm1_T_cn
        cn_T_c0 = np.linalg.inv(c0_T_cn)
        model_ = _model_from_extrinsics(width, height, K, model, D, cn_T_c0[:3, :3],
                                        cn_T_c0[:3, 3], key)
        topic = cd.get("rostopic")
        if topic is not None and (not isinstance(topic, str) or not topic):
            raise where.error("rostopic", f"expected a topic name, got {topic!r}")
        cameras.append(_rig_camera(model_, topic))
    if reference == "imu":
        where = _Where(path, "cam0")
        if "T_cam_imu" not in data["cam0"]:
            raise where.error("T_cam_imu", "missing (needed for --reference imu)")
        cameras = transform_world(cameras, np.linalg.inv(
            _transform4(data["cam0"]["T_cam_imu"], where, "T_cam_imu")))
    elif reference != "cam0":
        raise ValueError(f"reference must be 'cam0' or 'imu', got {reference!r}")
    return cameras


def export_kalibr(rig, path):
    """Write ``rig`` as a Kalibr camchain (cameras in rig order; Kalibr keeps no world, so the
    first camera's pose is lost: import with world_T_ref = its pose to get the rig back)."""
    doc, prev = {}, None
    for n, cam in enumerate(rig.cameras):
        m = cam.model
        if m.distortion_model != "plumb_bob" or m.D[4] != 0:
            raise ValueError(f"export_kalibr: camera {cam.name!r}: Kalibr radtan has no k3 or "
                             f"rational terms")
        entry = {"camera_model": "pinhole", "intrinsics": [float(v) for v in (m.fx, m.fy, m.cx, m.cy)],
                 "distortion_model": "radtan", "distortion_coeffs": m.D[:4].tolist(),
                 "resolution": [m.width, m.height], "rostopic": cam.image_topic}
        cn_T_w = np.eye(4)
        cn_T_w[:3, :3], cn_T_w[:3, 3] = m.R, -m.R @ m.C
        if prev is not None:
            entry["T_cn_cnm1"] = (cn_T_w @ np.linalg.inv(prev)).tolist()
        prev = cn_T_w
        doc[f"cam{n}"] = entry
    with open(path, "w") as f:
        yaml.dump(_flowify(doc), f, Dumper=_Dumper, sort_keys=False)


# --- ROS camera_calibration + extrinsics ------------------------------------------------------
def _pose_entry(entry, where):
    """(R_cw, t_cw) from camera_pose or world_to_camera (exactly one)."""
    has_pose, has_ext = "camera_pose" in entry, "world_to_camera" in entry
    if has_pose == has_ext:
        raise where.error("camera_pose", "give exactly one of camera_pose (world_T_cam) and "
                                         "world_to_camera (X_cam = R X_world + t)")
    key = "camera_pose" if has_pose else "world_to_camera"
    p = entry[key]
    if not isinstance(p, dict) or "rotation" not in p or "translation" not in p:
        raise where.error(key, "needs rotation and translation")
    t = _numbers(p["translation"], (3,), where, key + ".translation")
    if has_pose:
        q = _numbers(p["rotation"], (4,), where, key + ".rotation")
        if abs(np.linalg.norm(q) - 1) > ROTATION_TOLERANCE:
            raise where.error(key + ".rotation", f"quaternion [qx, qy, qz, qw] must be unit, "
                                                 f"norm {np.linalg.norm(q):g}")
        R_wc = quaternion_to_matrix(q)
        return R_wc.T, -R_wc.T @ t
    return _rotation_any(p["rotation"], where, key + ".rotation"), t


def import_ros(extrinsics_path):
    """RigCameras and world frame from an extrinsics YAML (EXTRINSICS_FORMAT) whose cameras
    name their camera_calibration YAML files."""
    path = str(extrinsics_path)
    data = _load_yaml(path)
    top = _Where(path)
    if not isinstance(data, dict) or not isinstance(data.get("cameras"), list) or \
            not data["cameras"]:
        raise top.error("cameras", "expected a non-empty list of cameras (format: import_rig.py "
                                   "ros --help)")
    world_frame = data.get("world_frame", "world")
    if not isinstance(world_frame, str) or not world_frame:
        raise top.error("world_frame", f"expected a frame name, got {world_frame!r}")
    base = os.path.dirname(os.path.abspath(path))
    cameras = []
    for i, entry in enumerate(data["cameras"]):
        where = _Where(path, f"#{i}")
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str) or \
                not entry["name"]:
            raise where.error("name", "each camera needs a name")
        name = entry["name"]
        where = _Where(path, name)
        if not isinstance(entry.get("calibration"), str):
            raise where.error("calibration", "missing: path or URL of its camera_calibration YAML")
        try:
            cpath = resolve_url(entry["calibration"], base, name)
        except ValueError as e:
            raise where.error("calibration", str(e)) from None
        cdata = _load_yaml(cpath)
        cwhere = _Where(f"{cpath} (calibration of {path})", name)
        if isinstance(cdata, dict) and cdata.get("distortion_model") == "equidistant":
            raise _fisheye_error(cwhere, "distortion_model", "equidistant")
        width, height, K, D, model = parse_intrinsics(cdata, cwhere, name)
        R_cw, t_cw = _pose_entry(entry, where)
        strings = {}
        for key in ("image_topic", "camera_info_topic", "frame_id"):
            v = entry.get(key)
            if v is not None and (not isinstance(v, str) or not v):
                raise where.error(key, f"expected a non-empty string, got {v!r}")
            strings[key] = v
        cameras.append(_rig_camera(_model_from_extrinsics(width, height, K, model, D, R_cw, t_cw,
                                                          name), **strings))
    return cameras, world_frame


def export_ros(rig, directory):
    """camera_calibration YAMLs (<name>.yaml) and extrinsics.yaml for ``rig``; returns the
    extrinsics path."""
    os.makedirs(directory, exist_ok=True)
    cams = []
    for cam in rig.cameras:
        fname = f"{_topic_name(cam.name)}.yaml"
        with open(os.path.join(directory, fname), "w") as f:
            yaml.dump(_flowify(intrinsics_dict(cam.model)), f, Dumper=_Dumper, sort_keys=False)
        t, q = cam.model.pose()
        cams.append({"name": cam.name, "calibration": fname, "image_topic": cam.image_topic,
                     "camera_info_topic": cam.camera_info_topic, "frame_id": cam.frame_id,
                     "camera_pose": {"translation": t.tolist(), "rotation": q.tolist()}})
    out = os.path.join(directory, "extrinsics.yaml")
    with open(out, "w") as f:
        yaml.dump(_flowify({"world_frame": rig.world_frame, "cameras": cams}), f, Dumper=_Dumper,
                  sort_keys=False)
    return out


# --- OpenCV FileStorage -----------------------------------------------------------------------
OPENCV_KEYS = {"K": ("K", "camera_matrix", "cameraMatrix"),
               "D": ("D", "dist", "distortion_coefficients", "dist_coeffs", "distCoeffs"),
               "R": ("R", "Rot"), "T": ("T", "t", "tvec")}


def _fs_value(node):
    """Python value of a cv2.FileNode: ndarray for matrices, float/str, list for sequences."""
    if node.isMap() and not node.getNode("data").empty() and node.mat() is not None:
        return node.mat()
    if node.isMap():
        return {k: _fs_value(node.getNode(k)) for k in node.keys()}
    if node.isSeq():
        return [_fs_value(node.at(i)) for i in range(node.size())]
    if node.isString():
        return node.string()
    if node.isInt() or node.isReal():
        return node.real()
    mat = node.mat()
    return mat if mat is not None else None


def _read_filestorage(path):
    if not os.path.isfile(path):
        raise ValueError(f"{path}: cannot read (no such file)")
    try:
        fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:
        # a parse error comes as cv2.error, or as SystemError wrapping it (OpenCV 4.6)
        err = e if isinstance(e, cv2.error) else (e.__cause__ or e.__context__ or e)
        raise ValueError(f"{path}: not an OpenCV FileStorage file "
                         f"({getattr(err, 'err', None) or str(err).strip()})") from None
    if not fs.isOpened():
        raise ValueError(f"{path}: not an OpenCV FileStorage file")
    root = fs.root()
    values = {k: _fs_value(root.getNode(k)) for k in root.keys()}
    fs.release()
    return values


def _fs_get(values, names, suffix, where, required=True):
    for n in names:
        if n + suffix in values and values[n + suffix] is not None:
            return n + suffix, values[n + suffix]
    if required:
        raise where.error(names[0] + suffix, "missing" + (
            f" (also looked for {', '.join(n + suffix for n in names[1:])})" if names[1:] else ""))
    return None, None


def _opencv_camera(values, suffix, name, where, translation_scale, image_size):
    kK, K = _fs_get(values, OPENCV_KEYS["K"], suffix, where)
    kD, D = _fs_get(values, OPENCV_KEYS["D"], suffix, where)
    kR, R = _fs_get(values, OPENCV_KEYS["R"], suffix, where)
    kT, T = _fs_get(values, OPENCV_KEYS["T"], suffix, where)
    K = _camera_matrix(K, where, kK)
    model, D = opencv_distortion(D, where, kD, four_is_radtan=False)
    R = _rotation_any(R, where, kR)
    T = _numbers(T, (3,), where, kT) * translation_scale
    ks, size = _fs_get(values, ("image_size",), suffix, where, required=False)
    if size is not None:
        width, height = _image_size(np.asarray(size).reshape(-1), where, ks)
    elif "image_width" + suffix in values and "image_height" + suffix in values:
        width, height = _image_size([values["image_width" + suffix],
                                     values["image_height" + suffix]], where, "image_width" + suffix)
    elif image_size is not None:
        width, height = image_size
    else:
        raise where.error("image_size" + suffix, "missing (or image_width/image_height; "
                                                 "or pass --image-size WxH)")
    return _rig_camera(_model_from_extrinsics(width, height, K, model, D, R, T, name))


def import_opencv(paths, translation_scale=1.0, image_size=None):
    """RigCameras from OpenCV FileStorage files (YAML or XML). A file holds one camera (keys K,
    D, R, T, image_size [w, h] or image_width/image_height, optional camera_name; name
    defaults to the file stem) or several (a ``names`` list and the same keys suffixed
    _<name>, e.g. K_left; such files may be split, e.g. intri.yml + extri.yml, and are merged)."""
    singles, multi, multi_files = [], {}, []
    for path in paths:
        path = str(path)
        values = _read_filestorage(path)
        if "names" in values:
            multi.update(values)
            multi_files.append(path)
        else:
            singles.append((path, values))
    cameras = []
    for path, values in singles:
        name = values.get("camera_name")
        name = name if isinstance(name, str) and name else \
            os.path.splitext(os.path.basename(path))[0]
        cameras.append(_opencv_camera(values, "", name, _Where(path, name), translation_scale,
                                      image_size))
    if multi:
        src = " + ".join(multi_files)
        names = multi["names"]
        if not isinstance(names, list) or not names or \
                not all(isinstance(n, str) and n for n in names):
            raise _Where(src).error("names", f"expected a list of camera names, got {names!r}")
        for name in names:
            cameras.append(_opencv_camera(multi, "_" + name, name, _Where(src, name),
                                          translation_scale, image_size))
    return cameras


def export_opencv(rig, path, translation_scale=1.0):
    """One multi-camera FileStorage file (``names`` + K_/D_/R_/T_/image_size_<name>; .yml/.yaml
    or .xml by extension). R is written as a Rodrigues vector, T divided by translation_scale."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("names", [cam.name for cam in rig.cameras])
    for cam in rig.cameras:
        m = cam.model
        fs.write(f"K_{cam.name}", m.K)
        fs.write(f"D_{cam.name}", m.D.reshape(1, -1))
        fs.write(f"R_{cam.name}", cv2.Rodrigues(m.R)[0])
        fs.write(f"T_{cam.name}", (-m.R @ m.C / translation_scale).reshape(3, 1))
        fs.write(f"image_size_{cam.name}", np.array([[m.width, m.height]], dtype=np.float64))
    fs.release()


def export_opencv_camera(cam, path, rodrigues=False):
    """One single-camera FileStorage file (K, D, R 3x3 or Rodrigues, T, image_size, camera_name)."""
    m = cam.model
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_name", cam.name)
    fs.write("image_width", m.width)
    fs.write("image_height", m.height)
    fs.write("K", m.K)
    fs.write("D", m.D.reshape(1, -1))
    fs.write("R", cv2.Rodrigues(m.R)[0] if rodrigues else m.R)
    fs.write("T", (-m.R @ m.C).reshape(3, 1))
    fs.release()


# --- Pose2Sim / anipose TOML -------------------------------------------------------------------
# Non-camera tables in Pose2Sim calibration files (Pose2Sim common.py skips the same ones).
TOML_NON_CAMERA_TABLES = ("metadata", "capture_volume", "charuco", "checkerboard")


def import_toml(path, translation_scale=1.0):
    """RigCameras of a Pose2Sim / anipose calibration TOML (every table but metadata & co.)."""
    path = str(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: invalid TOML ({e})") from None
    cameras = []
    for table, cd in data.items():
        if table in TOML_NON_CAMERA_TABLES or not isinstance(cd, dict):
            continue
        where = _Where(path, table)
        for key in ("size", "matrix", "distortions", "rotation", "translation"):
            if key not in cd:
                raise where.error(key, "missing")
        name = cd.get("name", table)
        if not isinstance(name, str) or not name:
            raise where.error("name", f"expected a camera name, got {name!r}")
        where = _Where(path, name)
        if cd.get("fisheye", False):
            raise _fisheye_error(where, "fisheye", "true")
        width, height = _image_size(cd["size"], where, "size")
        K = _camera_matrix(cd["matrix"], where, "matrix")
        model, D = opencv_distortion(cd["distortions"], where, "distortions")
        R = _rotation_any(cd["rotation"], where, "rotation")
        t = _numbers(cd["translation"], (3,), where, "translation") * translation_scale
        cameras.append(_rig_camera(_model_from_extrinsics(width, height, K, model, D, R, t,
                                                          name)))
    if not cameras:
        raise _Where(path).error("[cam_1]", "no camera tables found")
    return cameras


def _toml_list(values):
    return "[ " + ", ".join(repr(float(v)) for v in values) + "]"


def export_toml(rig, path, translation_scale=1.0):
    """Write ``rig`` as a Pose2Sim-style Calib.toml (5 or 8 distortions, fisheye = false)."""
    lines = []
    for cam in rig.cameras:
        m = cam.model
        rvec = cv2.Rodrigues(m.R)[0].reshape(-1)
        tvec = -m.R @ m.C / translation_scale
        lines += [f'[{_topic_name(cam.name)}]', f'name = "{cam.name}"',
                  f"size = [ {m.width}.0, {m.height}.0]",
                  "matrix = [ " + ", ".join(_toml_list(r) for r in m.K) + "]",
                  f"distortions = {_toml_list(m.D)}", f"rotation = {_toml_list(rvec)}",
                  f"translation = {_toml_list(tvec)}", "fisheye = false", ""]
    lines += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    with open(path, "w") as f:
        f.write("\n".join(lines))


# --- pairs ------------------------------------------------------------------------------------
def parse_pairs(text, names):
    """[(a, b), ...] from "a:b,c:d"; errors for unknown names, self pairs and duplicates."""
    pairs, seen = [], set()
    for item in text.split(","):
        parts = item.strip().split(":")
        if len(parts) != 2 or not all(parts):
            raise ValueError(f"--pairs: {item.strip()!r} is not of the form a:b")
        a, b = parts
        for n in (a, b):
            if n not in names:
                raise ValueError(f"--pairs: unknown camera {n!r} (have {', '.join(names)})")
        if a == b:
            raise ValueError(f"--pairs: {a!r} cannot pair with itself")
        if frozenset((a, b)) in seen:
            raise ValueError(f"--pairs: duplicate pair {a}:{b}")
        seen.add(frozenset((a, b)))
        pairs.append((a, b))
    return pairs


def pair_costs(models):
    """Symmetric neighbour cost: optical-axis angle (radians) + baseline / median baseline.
    Cameras closer than 1 mm cannot triangulate: infinite cost."""
    n = len(models)
    axes = np.array([m.R[2] for m in models])  # optical z in the world
    centres = np.array([m.C for m in models])
    base = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    angle = np.arccos(np.clip(axes @ axes.T, -1, 1))
    scale = np.median(base[np.triu_indices(n, 1)]) if n > 1 else 1.0
    cost = angle + base / max(scale, 1e-9)
    cost[base < 1e-3] = np.inf
    np.fill_diagonal(cost, np.inf)
    return cost


def choose_pairs(models, names=None):
    """Neighbour pairs: a minimum-cost matching (pair_costs) so every camera is in exactly one
    pair; with an odd count the camera left over joins its cheapest partner. Exact for up to 16
    cameras (dynamic programming over subsets), greedy above."""
    names = names or [m.name for m in models]
    n = len(models)
    if n < 2:
        raise ValueError("a rig needs at least two cameras to form a fusion pair")
    cost = pair_costs(models)

    def matching(idx):
        idx = list(idx)
        if len(idx) > 16:  # greedy: cheapest remaining pair first
            left, out = set(idx), []
            for c, a, b in sorted((cost[a, b], a, b) for a, b in combinations(idx, 2)):
                if a in left and b in left and np.isfinite(c):
                    out.append((a, b))
                    left -= {a, b}
            return (np.inf, out) if left else (sum(cost[a, b] for a, b in out), out)
        full = (1 << len(idx)) - 1
        best = {full: (0.0, [])}  # solve(mask) pairs the cameras *not* in mask


        def solve(mask):
            if mask in best:
                return best[mask]
            i = next(k for k in range(len(idx)) if not mask & (1 << k))
            result = (np.inf, [])
            for j in range(i + 1, len(idx)):
                if not mask & (1 << j) and np.isfinite(cost[idx[i], idx[j]]):
                    c, rest = solve(mask | (1 << i) | (1 << j))
                    c += cost[idx[i], idx[j]]
                    if c < result[0]:
                        result = (c, [(idx[i], idx[j])] + rest)
            best[mask] = result
            return result

        return solve(0)

    if n % 2 == 0:
        total, pairs = matching(range(n))
    else:
        total, pairs = np.inf, []
        for odd in range(n):
            c, p = matching([k for k in range(n) if k != odd])
            j = int(np.argmin(cost[odd]))
            c += cost[odd, j]
            if c < total:
                total, pairs = c, p + [(j, odd) if j < odd else (odd, j)]
    if not np.isfinite(total):
        raise ValueError("no valid camera pairing: cameras closer than 1 mm cannot triangulate "
                         "(give --pairs)")
    return [(names[a], names[b]) for a, b in sorted(pairs)]


# --- writing ----------------------------------------------------------------------------------
def write_rig(rig, path, inline_intrinsics=False, header=None):
    """Write ``rig`` (calibrations in <stem>/<camera>.yaml next to it unless inline), then load
    it back with the project's loader and check it holds the same cameras; returns the written
    paths."""
    path = str(path)
    names, seen = rig.names(), set()
    for a, b in rig.pairs:
        if frozenset((a, b)) in seen:  # rig.cpp rejects duplicates, rig.py does not
            raise ValueError(f"{path}, key 'pairs': duplicate pair [{a}, {b}]")
        seen.add(frozenset((a, b)))
    if len(set(names)) != len(names):
        raise ValueError(f"{path}, key 'cameras': duplicate camera names {names}")
    files = [_topic_name(n) for n in names]
    if not inline_intrinsics and len(set(files)) != len(files):
        raise ValueError(f"{path}: camera names {names} give the same calibration file names "
                         f"{files}; use --inline or rename them")
    out_dir = os.path.dirname(os.path.abspath(path))
    os.makedirs(out_dir, exist_ok=True)
    stem = os.path.splitext(os.path.basename(path))[0]
    written, cams = [], []
    for cam in rig.cameras:
        if inline_intrinsics:
            intr = intrinsics_dict(cam.model)
        else:
            os.makedirs(os.path.join(out_dir, stem), exist_ok=True)
            intr = f"{stem}/{_topic_name(cam.name)}.yaml"
            with open(os.path.join(out_dir, intr), "w") as f:
                yaml.dump(_flowify(intrinsics_dict(cam.model)), f, Dumper=_Dumper,
                          sort_keys=False)
            written.append(os.path.join(out_dir, intr))
        t, q = cam.model.pose()
        cams.append({"name": cam.name, "image_topic": cam.image_topic,
                     "camera_info_topic": cam.camera_info_topic, "frame_id": cam.frame_id,
                     "intrinsics": intr,
                     "pose": {"translation": t.tolist(), "rotation": q.tolist()}})
    doc = {"world_frame": rig.world_frame, "cameras": cams,
           "pairs": [[a, b] for a, b in rig.pairs]}
    with open(path, "w") as f:
        if header:
            f.write("".join(f"# {line}\n" for line in header.splitlines()))
        yaml.dump(_flowify(doc), f, Dumper=_Dumper, sort_keys=False)
    written.append(path)
    check_written(rig, path)
    return written


def check_written(rig, path, tol=1e-9):
    """Load ``path`` with rig.load_rig and compare with ``rig``; ValueError when it differs."""
    try:
        again = load_rig(path)
    except ValueError as e:
        raise ValueError(f"{path}: the written rig does not load: {e}") from None
    if again.names() != rig.names() or again.pairs != list(rig.pairs):
        raise ValueError(f"{path}: the written rig has other cameras or pairs")
    for a, b in zip(rig.cameras, again.cameras):
        for key in ("K", "D", "R", "C"):
            if not np.allclose(getattr(a.model, key), getattr(b.model, key), atol=tol, rtol=0):
                raise ValueError(f"{path}, camera {a.name!r}: {key} differs after loading")
    return again


def make_rig(cameras, pairs=None, world_frame="world", world_T_ref=None):
    """Rig from imported cameras: optional world move, then pairs (given "a:b,c:d" text, a
    list, or chosen by choose_pairs)."""
    if world_T_ref is not None:
        cameras = transform_world(cameras, world_T_ref)
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"duplicate camera names {dup} (rename them in the source files)")
    if isinstance(pairs, str):
        pairs = parse_pairs(pairs, names)
    elif pairs is None:
        pairs = choose_pairs([c.model for c in cameras], names)
    return Rig(world_frame, list(cameras), [tuple(p) for p in pairs])


def world_T_ref_from_args(values):
    """4x4 from 7 numbers tx ty tz qx qy qz qw (pose of the source frame in the new world)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size != 7 or not np.all(np.isfinite(v)):
        raise ValueError("--world-from-ref needs 7 finite numbers: tx ty tz qx qy qz qw")
    if abs(np.linalg.norm(v[3:]) - 1) > ROTATION_TOLERANCE:
        raise ValueError(f"--world-from-ref: quaternion must be unit, norm {np.linalg.norm(v[3:]):g}")
    return pose_matrix(v[:3], v[3:] / np.linalg.norm(v[3:]))


__all__ = ["import_kalibr", "import_ros", "import_opencv", "import_toml", "export_kalibr",
           "export_ros", "export_opencv", "export_opencv_camera", "export_toml", "choose_pairs",
           "parse_pairs", "make_rig", "write_rig", "check_written", "resolve_url",
           "transform_world", "opencv_distortion", "EXTRINSICS_FORMAT"]
