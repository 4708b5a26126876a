"""Rig files: loading (inline and file intrinsics), saving round trip, validation errors."""
import copy
import os

import numpy as np
import pytest
import yaml

from transfusion_pose.camera_model import CameraModel
from transfusion_pose.rig import load_rig, rig_from_models, save_rig

INTRINSICS = {
    "image_width": 1000, "image_height": 1002, "camera_name": "cam1",
    "camera_matrix": {"rows": 3, "cols": 3,
                      "data": [1145.05, 0, 512.54, 0, 1143.78, 515.45, 0, 0, 1]},
    "distortion_model": "plumb_bob",
    "distortion_coefficients": {"rows": 1, "cols": 5,
                                "data": [-0.2071, 0.2478, -0.0014, -0.00098, -0.0031]},
    "rectification_matrix": {"rows": 3, "cols": 3, "data": [1, 0, 0, 0, 1, 0, 0, 0, 1]},
    "projection_matrix": {"rows": 3, "cols": 4,
                          "data": [1145.05, 0, 512.54, 0, 0, 1143.78, 515.45, 0, 0, 0, 1, 0]},
}


def rig_doc():
    cams = []
    for i, (t, q) in enumerate([([1.84, 4.96, 1.56], [0.0, 0.7071068, -0.7071068, 0.0]),
                                ([1.76, -5.07, 1.61], [0.7071068, 0.0, 0.0, 0.7071068])]):
        cams.append({"name": f"cam{i + 1}", "image_topic": f"/cam{i + 1}/image_raw",
                     "camera_info_topic": f"/cam{i + 1}/camera_info",
                     "frame_id": f"cam{i + 1}_optical_frame",
                     "intrinsics": "calib/cam1.yaml" if i == 0 else copy.deepcopy(INTRINSICS),
                     "pose": {"translation": t, "rotation": q}})
    return {"world_frame": "world", "cameras": cams, "pairs": [["cam1", "cam2"]]}


def write(tmp_path, doc, intrinsics=INTRINSICS):
    os.makedirs(tmp_path / "calib", exist_ok=True)
    with open(tmp_path / "calib" / "cam1.yaml", "w") as f:
        yaml.safe_dump(intrinsics, f)
    path = tmp_path / "rig.yaml"
    with open(path, "w") as f:
        yaml.safe_dump(doc, f)
    return str(path)


def test_load_rig_inline_and_file_intrinsics(tmp_path):
    rig = load_rig(write(tmp_path, rig_doc()))
    assert rig.world_frame == "world" and rig.names() == ["cam1", "cam2"]
    assert rig.pairs == [("cam1", "cam2")]
    c1, c2 = rig.camera("cam1"), rig.camera("cam2")
    assert c1.image_topic == "/cam1/image_raw" and c2.frame_id == "cam2_optical_frame"
    for c in (c1, c2):
        m = c.model
        assert (m.width, m.height) == (1000, 1002)
        assert m.K[0, 0] == pytest.approx(1145.05) and m.D[0] == pytest.approx(-0.2071)
        assert m.distortion_model == "plumb_bob"
    assert np.allclose(c1.model.C, [1.84, 4.96, 1.56])
    # quaternion (0, .7071, -.7071, 0): optical z (forward) = world -y, optical y (down) = world -z
    assert np.allclose(c1.model.R.T[:, 2], [0, -1, 0], atol=1e-6)
    assert np.allclose(c1.model.R.T[:, 1], [0, 0, -1], atol=1e-6)
    with pytest.raises(ValueError, match="nope"):
        rig.camera("nope")


@pytest.mark.parametrize("inline", [True, False])
def test_save_load_round_trip(tmp_path, inline):
    rig = load_rig(write(tmp_path, rig_doc()))
    out = tmp_path / "out" / "rig.yaml"
    os.makedirs(out.parent)
    save_rig(rig, out, inline_intrinsics=inline)
    assert os.path.exists(out.parent / "calib" / "cam1.yaml") == (not inline)
    again = load_rig(out)
    assert again.pairs == rig.pairs and again.names() == rig.names()
    for a, b in zip(rig.cameras, again.cameras):
        assert (a.image_topic, a.camera_info_topic, a.frame_id) == \
               (b.image_topic, b.camera_info_topic, b.frame_id)
        for key in ("K", "D", "R", "C"):
            assert np.allclose(getattr(a.model, key), getattr(b.model, key), atol=1e-12)
    if not inline:  # the calib file is a full camera_calibration_parsers file
        with open(out.parent / "calib" / "cam1.yaml") as f:
            calib = yaml.safe_load(f)
        assert calib["projection_matrix"]["cols"] == 4 and calib["camera_name"] == "cam1"


def test_rig_from_models():
    m = CameraModel(640, 480, np.diag([500.0, 500, 1]), np.zeros(5), "plumb_bob", np.eye(3),
                    np.zeros(3), "left")
    rig = rig_from_models([m, CameraModel(640, 480, m.K, m.D, "plumb_bob", m.R, [1, 0, 0],
                                          "right")], pairs=[("left", "right")])
    assert rig.camera("right").image_topic == "/right/image_raw"
    with pytest.raises(ValueError, match="unknown camera"):
        rig_from_models([m], pairs=[("left", "right")])


def _broken(mutator):
    doc = rig_doc()
    mutator(doc)
    return doc


@pytest.mark.parametrize("doc, words", [
    (_broken(lambda d: d.pop("world_frame")), ["rig.yaml", "world_frame", "missing"]),
    (_broken(lambda d: d.pop("pairs")), ["pairs", "missing"]),
    (_broken(lambda d: d["cameras"][1].pop("image_topic")), ["cam2", "image_topic", "missing"]),
    (_broken(lambda d: d["cameras"][1]["pose"].pop("rotation")), ["cam2", "rotation"]),
    (_broken(lambda d: d.update(pairs=[["cam1", "cam9"]])), ["cam9", "pairs", "unknown"]),
    (_broken(lambda d: d.update(pairs=[["cam1"]])), ["pairs"]),
    (_broken(lambda d: d["cameras"][1]["intrinsics"]["camera_matrix"].update(rows=2)),
     ["cam2", "camera_matrix", "3x3"]),
    (_broken(lambda d: d["cameras"][1]["intrinsics"]["distortion_coefficients"].update(
        cols=4, data=[0, 0, 0, 0])), ["cam2", "distortion_coefficients"]),
    (_broken(lambda d: d["cameras"][1]["intrinsics"]["camera_matrix"]["data"].__setitem__(
        0, 0.0)), ["cam2", "camera_matrix", "focal"]),
    (_broken(lambda d: d["cameras"][1]["intrinsics"]["camera_matrix"]["data"].__setitem__(
        4, float("nan"))), ["cam2", "camera_matrix", "non-finite"]),
    (_broken(lambda d: d["cameras"][1]["pose"].update(translation=[0, float("inf"), 1])),
     ["cam2", "translation", "non-finite"]),
    (_broken(lambda d: d["cameras"][1]["pose"].update(rotation=[0, 0, 0, 0])),
     ["cam2", "rotation", "unit"]),
    (_broken(lambda d: d["cameras"][1]["intrinsics"].update(distortion_model="fisheye")),
     ["cam2", "distortion_model"]),
    (_broken(lambda d: d["cameras"][1].update(name="cam1")), ["cam1", "duplicate"]),
    (_broken(lambda d: d.update(cameras=[])), ["cameras"]),
])
def test_validation_errors_name_file_camera_key(tmp_path, doc, words):
    path = write(tmp_path, doc)
    with pytest.raises(ValueError) as err:
        load_rig(path)
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_bad_intrinsics_file_is_named(tmp_path):
    bad = copy.deepcopy(INTRINSICS)
    del bad["image_height"]
    path = write(tmp_path, rig_doc(), intrinsics=bad)
    with pytest.raises(ValueError, match=r"cam1\.yaml.*cam1.*image_height.*missing"):
        load_rig(path)
    doc = rig_doc()
    doc["cameras"][0]["intrinsics"] = "calib/missing.yaml"
    with pytest.raises(ValueError, match="missing.yaml.*cannot read"):
        load_rig(write(tmp_path, doc))


# Shared with test/core/test_rig.cpp (CalibrationUrlsResolveLikeCameraInfoManager).
FIXTURES = os.path.join(os.path.dirname(__file__), "..", "data", "rigs")
SOURCE = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def test_calibration_urls_resolve_like_camera_info_manager(monkeypatch):
    monkeypatch.setenv("ROS_HOME", os.path.join(FIXTURES, "ros_home"))
    monkeypatch.setenv("ROS_PACKAGE_PATH", "/nonexistent:" + SOURCE)
    rig = load_rig(os.path.join(FIXTURES, "calibration_urls.yaml"))
    assert rig.camera("left").model.K[0, 0] == pytest.approx(520.0)
    assert rig.camera("right").model.K[0, 0] == pytest.approx(510.0)
    with pytest.raises(ValueError, match=r"left.*intrinsics.*http://.*unsupported URL scheme"):
        load_rig(os.path.join(FIXTURES, "unsupported_url.yaml"))
    monkeypatch.setenv("ROS_PACKAGE_PATH", "/nonexistent")
    with pytest.raises(ValueError, match=r"right.*intrinsics.*package 'transfusion_pose' not found"):
        load_rig(os.path.join(FIXTURES, "calibration_urls.yaml"))


def test_rig_fixtures_as_errors_yaml_says(monkeypatch):
    """Every fixture of test/data/rigs against errors.yaml, which test_rig.cpp reads too."""
    with open(os.path.join(FIXTURES, "errors.yaml")) as f:
        table = yaml.safe_load(f)
    monkeypatch.setenv("ROS_HOME", os.path.join(FIXTURES, "ros_home"))
    monkeypatch.setenv("ROS_PACKAGE_PATH", SOURCE)
    for name in table["valid"]:
        load_rig(os.path.join(FIXTURES, name))
    failures = []
    for name, spec in table["errors"].items():
        try:
            load_rig(os.path.join(FIXTURES, name))
            failures.append(f"{name}: loaded")
            continue
        except ValueError as e:
            message = str(e)
        wanted = [name] + [f"'{spec['camera']}'"] * (spec["camera"] is not None) + \
            [spec["key"]] * (spec["key"] is not None) + list(spec["words"])
        missing = [w for w in wanted if w not in message]
        if missing:
            failures.append(f"{name}: {message!r} lacks {missing}")
    assert not failures, "\n".join(failures)
    listed = set(table["valid"]) | set(table["errors"])
    on_disk = {f for f in os.listdir(FIXTURES) if f.endswith(".yaml") and f != "errors.yaml"}
    assert on_disk == listed
