"""Calibration importers (Kalibr, ROS camera_calibration, OpenCV FileStorage, Pose2Sim/anipose
TOML): round trips through each format, the formats' documented examples projected by hand with
each tool's convention, pair choice, and user errors (file, camera, key; exit 2, no traceback)."""
import os
import subprocess
import sys
import tomllib

import cv2
import numpy as np
import pytest
import yaml

from transfusion_pose import rig_import as ri
from transfusion_pose.camera_model import CameraModel, matrix_to_quaternion
from transfusion_pose.rig import load_rig, rig_from_models

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
H36M_RIG = os.path.join(REPO, "config", "rigs", "h36m_s9.yaml")
SCRIPT = os.path.join(REPO, "scripts", "import_rig.py")


def look_at(C, target=(0, 0, 1.0)):
    """World -> optical rotation of a camera at C looking at target (world z up)."""
    z = np.asarray(target, float) - C
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def random_rig(seed, n=5, model="plumb_bob", k3=True):
    rng = np.random.default_rng(seed)
    models = []
    for i in range(n):
        a = 2 * np.pi * i / n + rng.uniform(-0.2, 0.2)
        C = np.array([rng.uniform(3, 5) * np.cos(a), rng.uniform(3, 5) * np.sin(a),
                      rng.uniform(1, 2.5)])
        w, h = int(rng.integers(600, 2000)), int(rng.integers(400, 1500))
        f = rng.uniform(500, 1500)
        K = [[f, 0, w / 2 + rng.uniform(-20, 20)], [0, f * rng.uniform(0.98, 1.02),
                                                   h / 2 + rng.uniform(-20, 20)], [0, 0, 1]]
        D = np.r_[rng.uniform(-0.3, 0.1), rng.uniform(-0.1, 0.2), rng.uniform(-1e-3, 1e-3, 2),
                  rng.uniform(-0.02, 0.02) if k3 else 0.0]
        if model == "rational_polynomial":
            D = np.r_[D, rng.uniform(-0.05, 0.05, 3)]
        models.append(CameraModel(w, h, K, D, model, look_at(C), C, f"cam{i + 1}"))
    return rig_from_models(models, pairs=[("cam1", "cam2")])


def points(seed=1, n=50):
    """World points around the person volume (in front of every test camera)."""
    return np.random.default_rng(seed).uniform([-1, -1, 0], [1, 1, 2], (n, 3))


def assert_same_cameras(expected, cameras, tol=1e-9, px_tol=1e-6):
    assert [c.name for c in cameras] == expected.names()
    X = points()
    for a, b in zip(expected.cameras, cameras):
        ma, mb = a.model, b.model
        assert (ma.width, ma.height, ma.distortion_model) == (mb.width, mb.height,
                                                               mb.distortion_model)
        for key in ("K", "D", "R", "C"):
            assert np.allclose(getattr(ma, key), getattr(mb, key), atol=tol, rtol=0), key
        assert np.abs(ma.project(X) - mb.project(X)).max() < px_tol


def cv2_project(X, R, t, K, D):
    """cv2.projectPoints with X_cam = R X + t."""
    return cv2.projectPoints(np.asarray(X, float), cv2.Rodrigues(np.asarray(R, float))[0],
                             np.asarray(t, float).reshape(3, 1), np.asarray(K, float),
                             np.asarray(D, float))[0].reshape(-1, 2)


RIGS = [("h36m", lambda: load_rig(H36M_RIG)), ("random", lambda: random_rig(3)),
        ("random_rational", lambda: random_rig(4, n=4, model="rational_polynomial"))]


# --- round trips ------------------------------------------------------------------------------
@pytest.mark.parametrize("name, make", RIGS)
def test_toml_round_trip_and_cv2_convention(tmp_path, name, make):
    rig = make()
    path = tmp_path / "Calib.toml"
    ri.export_toml(rig, path)
    cams = ri.import_toml(path)
    assert_same_cameras(rig, cams)
    # the file's own numbers through cv2.projectPoints (Pose2Sim: rvec/tvec world -> camera)
    with open(path, "rb") as f:
        data = tomllib.load(f)
    X = points()
    for cam in cams:
        d = data[cam.name]
        ref = cv2.projectPoints(X, np.array(d["rotation"]), np.array(d["translation"]),
                                np.array(d["matrix"]), np.array(d["distortions"]))[0][:, 0]
        assert np.abs(cam.model.project(X) - ref).max() < 1e-6
    # anipose-style millimetres
    ri.export_toml(rig, tmp_path / "mm.toml", translation_scale=0.001)
    assert_same_cameras(rig, ri.import_toml(tmp_path / "mm.toml", translation_scale=0.001))


@pytest.mark.parametrize("ext", ["yml", "xml"])
@pytest.mark.parametrize("name, make", RIGS)
def test_opencv_multi_camera_round_trip(tmp_path, name, make, ext):
    rig = make()
    path = str(tmp_path / f"calib.{ext}")
    ri.export_opencv(rig, path)
    cams = ri.import_opencv([path])
    assert_same_cameras(rig, cams)
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    X = points()
    for cam in cams:
        n = cam.name
        ref = cv2.projectPoints(X, fs.getNode(f"R_{n}").mat(), fs.getNode(f"T_{n}").mat(),
                                fs.getNode(f"K_{n}").mat(), fs.getNode(f"D_{n}").mat())[0][:, 0]
        assert np.abs(cam.model.project(X) - ref).max() < 1e-6


@pytest.mark.parametrize("rodrigues", [False, True])
def test_opencv_single_camera_files(tmp_path, rodrigues):
    rig = random_rig(5, n=3)
    paths = []
    for cam in rig.cameras:
        paths.append(str(tmp_path / f"{cam.name}.yaml"))
        ri.export_opencv_camera(cam, paths[-1], rodrigues=rodrigues)
    assert_same_cameras(rig, ri.import_opencv(paths))


def test_opencv_split_intri_extri_files_and_units(tmp_path):
    """names + K_/dist_ in one file, R_/T_ (mm) in another, size from --image-size."""
    rig = random_rig(6, n=2)
    for cam in rig.cameras:  # all cameras the same size: --image-size applies to all
        cam.model.width, cam.model.height = 1280, 720
    intri = cv2.FileStorage(str(tmp_path / "intri.yml"), cv2.FILE_STORAGE_WRITE)
    extri = cv2.FileStorage(str(tmp_path / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    for fs in (intri, extri):
        fs.write("names", rig.names())
    for cam in rig.cameras:
        m = cam.model
        intri.write(f"K_{cam.name}", m.K)
        intri.write(f"dist_{cam.name}", m.D.reshape(1, 5))
        extri.write(f"R_{cam.name}", cv2.Rodrigues(m.R)[0])
        extri.write(f"T_{cam.name}", (-m.R @ m.C * 1000).reshape(3, 1))
    intri.release()
    extri.release()
    cams = ri.import_opencv([tmp_path / "intri.yml", tmp_path / "extri.yml"],
                            translation_scale=0.001, image_size=(1280, 720))
    assert_same_cameras(rig, cams)


@pytest.mark.parametrize("name, make", RIGS)
def test_ros_round_trip(tmp_path, name, make):
    rig = make()
    cams, frame = ri.import_ros(ri.export_ros(rig, tmp_path / "ros"))
    assert frame == "world"
    assert_same_cameras(rig, cams)
    assert [c.image_topic for c in cams] == [c.image_topic for c in rig.cameras]


def test_ros_world_to_camera_and_urls(tmp_path, monkeypatch):
    """world_to_camera (Rodrigues / 3x3) and camera_info_manager file:// / package:// URLs."""
    rig = random_rig(7, n=3)
    ri.export_ros(rig, tmp_path / "pkgs" / "my_calib" / "calib")
    (tmp_path / "pkgs" / "my_calib" / "package.xml").write_text(
        '<?xml version="1.0"?>\n<package format="2"><name>my_calib</name><version>0.0.1'
        '</version><description>d</description><maintainer email="a@b.c">a</maintainer>'
        '<license>BSD</license></package>\n')
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "pkgs"))
    calib_dir = tmp_path / "pkgs" / "my_calib" / "calib"
    m1, m2, m3 = rig.models()
    doc = {"world_frame": "lab", "cameras": [
        {"name": "cam1", "calibration": "package://my_calib/calib/${NAME}.yaml",
         "world_to_camera": {"rotation": cv2.Rodrigues(m1.R)[0].ravel().tolist(),
                             "translation": (-m1.R @ m1.C).tolist()}},
        {"name": "cam2", "calibration": f"file://{calib_dir}/cam2.yaml",
         "world_to_camera": {"rotation": m2.R.tolist(), "translation": (-m2.R @ m2.C).tolist()}},
        {"name": "cam3", "calibration": os.path.relpath(calib_dir / "cam3.yaml", tmp_path),
         "image_topic": "/top/cam/image_color", "camera_pose": {
             "translation": m3.C.tolist(), "rotation": matrix_to_quaternion(m3.R.T).tolist()}}]}
    (tmp_path / "extrinsics.yaml").write_text(yaml.safe_dump(doc))
    cams, frame = ri.import_ros(tmp_path / "extrinsics.yaml")
    assert frame == "lab"
    assert_same_cameras(rig, cams)
    assert cams[2].image_topic == "/top/cam/image_color"
    assert cams[2].camera_info_topic == "/top/cam/camera_info"
    # ${ROS_HOME}, camera_info_manager's default location
    monkeypatch.setenv("ROS_HOME", "/var/ros")
    assert ri.resolve_url("file://${ROS_HOME}/camera_info/${NAME}.yaml", "/x", "c1") == \
        "/var/ros/camera_info/c1.yaml"


@pytest.mark.parametrize("name, make", [RIGS[0], RIGS[1]])
def test_kalibr_round_trip_with_world_from_ref(tmp_path, name, make):
    """Kalibr keeps only relative poses: importing with world_T_ref = the first camera's pose
    gives the original rig back."""
    rig = make()
    if name == "random":
        rig = random_rig(8, k3=False)
    else:  # Kalibr radtan has no k3: drop it
        for cam in rig.cameras:
            cam.model.D[4] = 0.0
    ri.export_kalibr(rig, tmp_path / "camchain.yaml")
    cams = ri.import_kalibr(tmp_path / "camchain.yaml")
    assert np.allclose(cams[0].model.R, np.eye(3)) and np.allclose(cams[0].model.C, 0)
    t, q = rig.cameras[0].model.pose()
    moved = ri.make_rig(cams, pairs=[], world_T_ref=ri.pose_matrix(t, q))
    expected = rig_from_models(rig.models())
    for cam, exp in zip(moved.cameras, expected.cameras):
        cam.name = cam.model.name = exp.name  # Kalibr names cameras cam0..camN
    assert_same_cameras(expected, moved.cameras, tol=1e-8)
    assert [c.image_topic for c in cams] == [c.image_topic for c in rig.cameras]


# --- the tools' documented examples -----------------------------------------------------------
# Pose2Sim's demo calibration, typed in from Pose2Sim/Demo_SinglePerson/calibration/
# Calib_scene.toml (github.com/perfanalytics/pose2sim, as of commit ded06f2^, 2025): portrait
# 1088x1920 cameras, 4 distortions (k1 k2 p1 p2), rotation Rodrigues and translation in metres
# from cv2.solvePnP (Pose2Sim calibration.py), i.e. world -> camera.
POSE2SIM_DEMO = """\
[int_cam01_img]
name = "int_cam01_img"
size = [ 1088.0, 1920.0]
matrix = [ [ 1671.5012042021037, 0.0, 564.6403499852015], [ 0.0, 1671.3866928599075, 933.0074897877159], [ 0.0, 0.0, 1.0]]
distortions = [ -0.05310342256182765, 0.1510044676505964, -0.00011989435671705446, 0.0006503403122568441]
rotation = [ 1.678784562972848, 1.031972654261743, -0.3910235872501538]
translation = [ 0.2609476905995074, 0.9641586618892432, 2.932963441842366]
fisheye = false

[int_cam02_img]
name = "int_cam02_img"
size = [ 1088.0, 1920.0]
matrix = [ [ 1675.7080607483433, 0.0, 555.7798754387691], [ 0.0, 1675.4079150009259, 937.7259328417255], [ 0.0, 0.0, 1.0]]
distortions = [ -0.05205993968544501, 0.14917865330192143, 1.6726989091268645e-05, -0.0006545682909903758]
rotation = [ 1.3578601662680128, 1.5796573692170839, -1.1822007045082419]
translation = [ -0.16526980322189794, 0.8084087327474073, 3.2044946004620805]
fisheye = false

[int_cam03_img]
name = "int_cam03_img"
size = [ 1088.0, 1920.0]
matrix = [ [ 1678.7524092974595, 0.0, 556.0712835099544], [ 0.0, 1678.1875775424717, 928.197809795709], [ 0.0, 0.0, 1.0]]
distortions = [ -0.031226100230109667, 0.009201607173964147, -0.0008794344390757962, -2.031259635506541e-05]
rotation = [ 0.7860494371239335, -2.186387571217796, 1.4336044493611793]
translation = [ -0.8504307571967306, 0.41363741965310824, 4.297890768705867]
fisheye = false

[int_cam04_img]
name = "int_cam04_img"
size = [ 1088.0, 1920.0]
matrix = [ [ 1690.8621773209618, 0.0, 535.7642414457736], [ 0.0, 1689.2410845215763, 933.0004533663628], [ 0.0, 0.0, 1.0]]
distortions = [ -0.04718570631606589, 0.10068388229636667, 0.002421622328944551, -0.0010513343762849723]
rotation = [ 1.4051886526650297, -1.3909627084708258, 0.4436653908561921]
translation = [ 0.5111616284766533, 0.11254959801153527, 4.410359951259428]
fisheye = false

[metadata]
adjusted = false
error = 0.0
"""


def rodrigues_by_hand(r):
    """Rotation of a Rodrigues vector: exp of the skew matrix (Rodrigues' formula)."""
    r = np.asarray(r, float)
    theta = np.linalg.norm(r)
    k = r / theta
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * Kx + (1 - np.cos(theta)) * Kx @ Kx


def radtan_by_hand(xn, k1, k2, p1, p2):
    """Brown-Conrady radial-tangential distortion of normalised (N,2) points (OpenCV / Kalibr
    radtan order k1 k2 p1 p2)."""
    x, y = xn[:, 0], xn[:, 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2
    return np.stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                     y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y], axis=1)


def test_pose2sim_demo_calib_projects_like_pose2sim(tmp_path):
    path = tmp_path / "Calib_scene.toml"
    path.write_text(POSE2SIM_DEMO)
    cams = ri.import_toml(path)
    assert [c.name for c in cams] == [f"int_cam0{i}_img" for i in range(1, 5)]
    assert (cams[0].model.width, cams[0].model.height) == (1088, 1920)  # size = [w, h]
    data = tomllib.loads(POSE2SIM_DEMO)
    X = points(2)
    for cam in cams:
        d = data[cam.name]
        R = rodrigues_by_hand(d["rotation"])
        Xc = X @ R.T + d["translation"]  # X_cam = R X_world + t
        uv = radtan_by_hand(Xc[:, :2] / Xc[:, 2:], *d["distortions"])
        K = np.array(d["matrix"])
        uv = uv @ K[:2, :2].T + K[:2, 2]
        assert np.abs(cam.model.project(X) - uv).max() < 1e-6
        # metres: the cameras stand 3-4.5 m from the world origin, as in the demo scene
        assert 2.5 < np.linalg.norm(cam.model.C) < 5.0
        assert np.allclose(cam.model.C, -R.T @ d["translation"])
    # and the whole tool: a rig that the project's loader reads, every camera paired
    out = tmp_path / "rig.yaml"
    r = subprocess.run([sys.executable, SCRIPT, "toml", str(path), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rig = load_rig(out)
    assert sorted(n for p in rig.pairs for n in p) == sorted(rig.names())


# The Kalibr wiki's camchain example (github.com/ethz-asl/kalibr/wiki/yaml-formats, "Example
# chain.yaml"), cam0 as printed there: pinhole, radtan [k1, k2, r1, r2], T_cam_imu maps IMU
# into camera coordinates.
KALIBR_WIKI_CAM0 = """\
cam0:
  camera_model: pinhole
  intrinsics: [461.629, 460.152, 362.680, 246.049]
  distortion_model: radtan
  distortion_coeffs: [-0.27695497, 0.06712482, 0.00087538, 0.00011556]
  T_cam_imu:
  - [0.01779318, 0.99967549,-0.01822936, 0.07008565]
  - [-0.9998017, 0.01795239, 0.00860714,-0.01771023]
  - [0.00893160, 0.01807260, 0.99979678, 0.00399246]
  - [0.0, 0.0, 0.0, 1.0]
  timeshift_cam_imu: -8.121e-05
  rostopic: /cam0/image_raw
  resolution: [752, 480]
"""
# The wiki's cam1 is an omni (Mei) camera, which the rig cannot represent (its T_cn_cnm1 is
# left out: the import stops at camera_model).
KALIBR_WIKI_CAM1_OMNI = """\
cam1:
  camera_model: omni
  intrinsics: [0.80065662, 833.006, 830.345, 373.850, 253.749]
  distortion_model: radtan
  distortion_coeffs: [-0.33518750, 0.13211436, 0.00055967, 0.00057686]
  rostopic: /cam1/image_raw
  resolution: [752, 480]
"""
# T_cn_cnm1 of cam1 in the camchain.yaml reference of ethz-asl/kalibr's documentation
# (mintlify.wiki/ethz-asl/kalibr/reference/camchain-yaml, "Complete example"); the cameras there
# are equidistant, so this cam1 reuses the wiki cam0's pinhole-radtan lens.
KALIBR_DOC_T_C1_C0 = [[0.99998, 0.00226, 0.00520, -0.11016],
                      [-0.00225, 0.99999, -0.00373, 0.00007],
                      [-0.00521, 0.00372, 0.99998, 0.00025],
                      [0.0, 0.0, 0.0, 1.0]]


def kalibr_stereo_text():
    cam1 = KALIBR_WIKI_CAM0.replace("cam0", "cam1").split("  T_cam_imu:")[0]
    cam1 += "  T_cn_cnm1:\n" + "".join(f"  - {row}\n" for row in KALIBR_DOC_T_C1_C0)
    cam1 += "  rostopic: /cam1/image_raw\n  resolution: [752, 480]\n"
    return KALIBR_WIKI_CAM0 + cam1


def test_kalibr_documented_example_projects_like_kalibr(tmp_path):
    path = tmp_path / "camchain.yaml"
    path.write_text(kalibr_stereo_text())
    c0, c1 = ri.import_kalibr(path)
    assert (c0.image_topic, c0.camera_info_topic) == ("/cam0/image_raw", "/cam0/camera_info")
    assert (c0.model.width, c0.model.height) == (752, 480)  # resolution = [w, h]
    fu, fv, pu, pv = 461.629, 460.152, 362.680, 246.049
    k = [-0.27695497, 0.06712482, 0.00087538, 0.00011556]
    # points in cam0 coordinates (the rig's world), 1-4 m in front of the stereo pair
    X0 = np.random.default_rng(3).uniform([-0.8, -0.5, 1], [0.8, 0.5, 4], (40, 3))
    T = np.array(KALIBR_DOC_T_C1_C0)
    X1 = X0 @ T[:3, :3].T + T[:3, 3]  # T_c1_c0 takes cam0 coordinates to cam1 coordinates
    for cam, Xc in ((c0, X0), (c1, X1)):
        xd = radtan_by_hand(Xc[:, :2] / Xc[:, 2:], *k)
        uv = np.stack([fu * xd[:, 0] + pu, fv * xd[:, 1] + pv], axis=1)
        # the doc's 5-digit rotation is orthonormalised on import: <= ~1e-5 rad, ~0.01 px
        assert np.abs(cam.model.project(X0) - uv).max() < 0.02
    # cam1 sits 0.11 m along cam0's -x... seen from cam0: C1 = -R^T t
    assert np.allclose(c1.model.C, -T[:3, :3].T @ T[:3, 3], atol=1e-4)
    assert c1.model.C[0] == pytest.approx(0.110, abs=1e-3)
    # reference imu: the world is the IMU frame, X_cam0 = T_cam_imu X_imu
    T_ci = np.array(yaml.safe_load(KALIBR_WIKI_CAM0)["cam0"]["T_cam_imu"])
    imu0, _ = ri.import_kalibr(path, reference="imu")
    Xi = (X0 - T_ci[:3, 3]) @ T_ci[:3, :3]  # X_imu = R^T (X_cam0 - t)
    xd = radtan_by_hand(X0[:, :2] / X0[:, 2:], *k)
    uv = np.stack([fu * xd[:, 0] + pu, fv * xd[:, 1] + pv], axis=1)
    assert np.abs(imu0.model.project(Xi) - uv).max() < 1e-3
    # and against cv2.projectPoints with cam1's extrinsics (X_c1 = R X_c0 + t)
    R = ri._rotation(T[:3, :3], None, "T")
    ref = cv2_project(X0, R, T[:3, 3], c1.model.K, c1.model.D)
    assert np.abs(c1.model.project(X0) - ref).max() < 1e-6


def test_kalibr_documented_omni_and_equidistant_are_rejected(tmp_path):
    path = tmp_path / "wiki.yaml"
    path.write_text(KALIBR_WIKI_CAM0 + KALIBR_WIKI_CAM1_OMNI)
    with pytest.raises(ValueError, match=r"wiki\.yaml, camera 'cam1', key 'camera_model'.*omni"):
        ri.import_kalibr(path)
    path.write_text(KALIBR_WIKI_CAM0.replace("radtan", "equidistant"))
    with pytest.raises(ValueError, match=r"camera 'cam0', key 'distortion_model'.*fisheye"):
        ri.import_kalibr(path)


# --- pairs ------------------------------------------------------------------------------------
def test_auto_pairs_h36m_are_the_official_pairs():
    rig = load_rig(H36M_RIG)
    # the official TransFusion pairs (cam1, cam3), (cam2, cam4): neighbours on each side
    assert ri.choose_pairs(rig.models()) == [("cam1", "cam3"), ("cam2", "cam4")]


@pytest.mark.parametrize("n", [2, 3, 5, 6, 7])
def test_auto_pairs_cover_every_camera_once(n):
    rig = random_rig(10 + n, n=n)
    pairs = ri.choose_pairs(rig.models())
    used = [c for p in pairs for c in p]
    assert set(used) == set(rig.names())
    assert len({frozenset(p) for p in pairs}) == len(pairs) == (n + 1) // 2
    # cameras on a ring: every pair is of ring neighbours (index difference 1 or n-1)
    for a, b in pairs:
        assert abs(int(a[3:]) - int(b[3:])) in (1, n - 1)


def test_parse_pairs_errors():
    names = ["a", "b", "c"]
    assert ri.parse_pairs("a:b, b:c", names) == [("a", "b"), ("b", "c")]
    for text, word in (("a:z", "unknown"), ("a:a", "itself"), ("a:b,b:a", "duplicate"),
                       ("a-b", "form")):
        with pytest.raises(ValueError, match=word):
            ri.parse_pairs(text, names)


# --- the tool and its errors ------------------------------------------------------------------
def run_tool(*args):
    return subprocess.run([sys.executable, SCRIPT, *map(str, args)], capture_output=True,
                          text=True)


def test_tool_every_source_writes_a_loadable_rig(tmp_path):
    rig = load_rig(H36M_RIG)
    ri.export_toml(rig, tmp_path / "c.toml")
    ri.export_opencv(rig, tmp_path / "c.xml")
    ext = ri.export_ros(rig, tmp_path / "ros")
    for c in rig.cameras:
        c.model.D[4] = 0.0
    ri.export_kalibr(rig, tmp_path / "camchain.yaml")
    t, q = rig.cameras[0].model.pose()
    cases = [("toml", tmp_path / "c.toml"), ("opencv", tmp_path / "c.xml"), ("ros", ext),
             ("kalibr", tmp_path / "camchain.yaml", "--world-from-ref", *t, *q)]
    for i, (source, path, *extra) in enumerate(cases):
        out = tmp_path / f"out{i}" / "rig.yaml"
        r = run_tool(source, path, "--out", out, *extra, *(["--inline"] if i % 2 else []))
        assert r.returncode == 0, r.stderr
        loaded = load_rig(out)
        assert os.path.isdir(out.parent / "rig") == (i % 2 == 0)
        if source == "kalibr":
            assert loaded.pairs == [("cam0", "cam2"), ("cam1", "cam3")]
            expected = [c.model for c in load_rig(H36M_RIG).cameras]
            for m, e in zip(loaded.models(), expected):
                assert np.allclose(m.C, e.C, atol=1e-9) and np.allclose(m.R, e.R, atol=1e-9)
        else:
            assert loaded.pairs == [("cam1", "cam3"), ("cam2", "cam4")]
            assert_same_cameras(load_rig(H36M_RIG), loaded.cameras)
    r = run_tool("toml", tmp_path / "c.toml", "--out", tmp_path / "p.yaml", "--pairs",
                 "cam1:cam2,cam3:cam4", "--world-frame", "lab")
    assert r.returncode == 0, r.stderr
    loaded = load_rig(tmp_path / "p.yaml")
    assert loaded.pairs == [("cam1", "cam2"), ("cam3", "cam4")] and loaded.world_frame == "lab"


def _write(path, text):
    path.write_text(text)
    return path


def _toml_with(tmp_path, old, new):
    path = tmp_path / "bad.toml"
    path.write_text(POSE2SIM_DEMO.replace(old, new, 1))
    return path


def _kalibr_with(tmp_path, old, new):
    path = tmp_path / "bad_camchain.yaml"
    path.write_text(kalibr_stereo_text().replace(old, new))
    return path


def _ros_with(tmp_path, mutate):
    ext = ri.export_ros(random_rig(20, n=2), tmp_path / "ros")
    doc = yaml.safe_load(open(ext))
    mutate(doc)
    with open(ext, "w") as f:
        yaml.safe_dump(doc, f)
    return ext


def _opencv_without(tmp_path, key):
    path = str(tmp_path / "cam.yml")
    ri.export_opencv_camera(random_rig(21, n=2).cameras[0], path)
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    keep = {k: fs.getNode(k) for k in fs.root().keys() if k != key}
    out = cv2.FileStorage(str(tmp_path / "bad.yml"), cv2.FILE_STORAGE_WRITE)
    for k, node in keep.items():
        out.write(k, node.string() if node.isString() else
                  (node.real() if node.isReal() or node.isInt() else node.mat()))
    out.release()
    return tmp_path / "bad.yml"


def _opencv_four_coefficients(tmp_path):
    """A cv2.fisheye-style file: D has 4 values (k1..k4)."""
    m = random_rig(22, n=2).models()[0]
    fs = cv2.FileStorage(str(tmp_path / "four.yml"), cv2.FILE_STORAGE_WRITE)
    for key, value in (("camera_name", "cam1"), ("K", m.K), ("D", m.D[:4].reshape(1, 4)),
                       ("R", m.R), ("T", (-m.R @ m.C).reshape(3, 1)),
                       ("image_size", np.array([[m.width, m.height]], float))):
        fs.write(key, value)
    fs.release()
    return tmp_path / "four.yml"


BAD_INPUTS = [
    ("toml", lambda p: _toml_with(p, "fisheye = false", "fisheye = true"),
     ["bad.toml", "int_cam01_img", "fisheye"]),
    ("toml", lambda p: _toml_with(p, "matrix = [ [ 1671", "matrixx = [ [ 1671"),
     ["bad.toml", "int_cam01_img", "'matrix'", "missing"]),
    ("toml", lambda p: _toml_with(p, "size = [ 1088.0, 1920.0]", "size = [ 1088.5, 1920.0]"),
     ["int_cam01_img", "'size'"]),
    ("toml", lambda p: _toml_with(p, "[int_cam01_img]", "[int_cam01_img"), ["bad.toml", "TOML"]),
    ("toml", lambda p: _toml_with(p, "distortions = [ -0.05310342256182765,",
                                  "distortions = [ 1, 2, 3, -0.05310342256182765,"),
     ["int_cam01_img", "'distortions'", "7"]),
    ("kalibr", lambda p: _kalibr_with(p, "  T_cn_cnm1:", "  T_cn_cnm1_:"),
     ["bad_camchain.yaml", "cam1", "T_cn_cnm1", "missing"]),
    ("kalibr", lambda p: _kalibr_with(p, "[0.99998, 0.00226", "[1.5, 0.00226"),
     ["cam1", "T_cn_cnm1", "rotation"]),
    ("kalibr", lambda p: _kalibr_with(p, "intrinsics: [461.629, 460.152, 362.680, 246.049]\n"
                                         "  distortion_model: radtan\n  distortion_coeffs: "
                                         "[-0.27695497, 0.06712482, 0.00087538, 0.00011556]\n"
                                         "  T_cn", "intrinsics: [461.629, 460.152]\n  "
                                                   "distortion_model: radtan\n  distortion_coeffs:"
                                                   " [0, 0, 0, 0]\n  T_cn"),
     ["cam1", "intrinsics", "4"]),
    ("kalibr", lambda p: _kalibr_with(p, "cam1:", "cam2:"), ["cam0..camN"]),
    ("ros", lambda p: _ros_with(p, lambda d: d["cameras"][1].update(
        world_to_camera={"rotation": [0, 0, 0], "translation": [0, 0, 0]})),
     ["extrinsics.yaml", "cam2", "exactly one"]),
    ("ros", lambda p: _ros_with(p, lambda d: d["cameras"][0].update(
        calibration="package://no_such_pkg_xyz/c.yaml")),
     ["extrinsics.yaml", "cam1", "calibration", "no_such_pkg_xyz"]),
    ("ros", lambda p: _ros_with(p, lambda d: d["cameras"][1].update(calibration="gone.yaml")),
     ["gone.yaml", "cannot read"]),
    ("ros", lambda p: _ros_with(p, lambda d: d["cameras"][1]["camera_pose"].update(
        rotation=[0, 0, 0, 2])), ["cam2", "camera_pose.rotation", "unit"]),
    ("opencv", lambda p: _opencv_without(p, "K"), ["bad.yml", "cam1", "'K'", "missing"]),
    ("opencv", lambda p: _opencv_without(p, "image_width"), ["bad.yml", "cam1", "image_size"]),
    ("opencv", lambda p: _opencv_four_coefficients(p), ["four.yml", "cam1", "'D'", "fisheye"]),
    ("toml", lambda p: _toml_with(p, "[ 0.0, 1671.3866928599075", "[ 0.5, 1671.3866928599075"),
     ["int_cam01_img", "'matrix'"]),
    ("toml", lambda p: _toml_with(p, "[ 1671.5012042021037, 0.0,", "[ 1671.5012042021037, 0.3,"),
     ["int_cam01_img", "'matrix'", "skew"]),
    ("opencv", lambda p: _write(p / "x.yml", "%YAML:1.0\n---\nK: [closed\n"),
     ["x.yml", "FileStorage"]),
]


@pytest.mark.parametrize("source, make, words", BAD_INPUTS)
def test_bad_inputs_name_file_camera_key_without_traceback(tmp_path, source, make, words):
    path = make(tmp_path)
    r = run_tool(source, path, "--out", tmp_path / "out" / "rig.yaml")
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and r.stderr.startswith("import_rig.py: error: ")
    for w in words:
        assert w in r.stderr, (w, r.stderr)
    assert not (tmp_path / "out" / "rig.yaml").exists()


def test_bad_options(tmp_path):
    ri.export_toml(load_rig(H36M_RIG), tmp_path / "c.toml")
    for extra, word in ((["--pairs", "cam1:cam9"], "cam9"),
                        (["--world-from-ref", "0", "0", "0", "0", "0", "0", "2"], "unit")):
        r = run_tool("toml", tmp_path / "c.toml", "--out", tmp_path / "r.yaml", *extra)
        assert r.returncode == 2 and word in r.stderr and "Traceback" not in r.stderr
    r = run_tool("--help")
    assert r.returncode == 0 and "kalibr" in r.stdout and "toml" in r.stdout
    r = run_tool("ros", "--help")
    assert r.returncode == 0 and "world_to_camera" in r.stdout
