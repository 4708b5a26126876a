"""error_budget: the midpoint triangulation, the rows' meaning on hand-made views, and the reading
of an evaluate.py folder."""
import json

import numpy as np
import pytest

from transfusion_pose import error_budget as eb
from transfusion_pose import evaluate
from transfusion_pose.camera_model import CameraModel
from transfusion_pose.rig import rig_from_models, save_rig

SIZE, SIDE = 128, 256.0  # the model's input, the crops' side in image px: 2 image px per crop px


def look_at(centre, target=(0.0, 0.0, 1.0)):
    z = np.asarray(target, float) - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])  # rows: camera axes in the world (world -> camera)


def ring(n=4, radius=3.0):
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n
        c = np.array([radius * np.cos(a), radius * np.sin(a), 1.5])
        cams.append(CameraModel(640, 480, [[500, 0, 320], [0, 500, 240], [0, 0, 1]], [0.0] * 5,
                                "plumb_bob", look_at(c), c, name=f"cam{i + 1}"))
    return rig_from_models(cams)


def frames(rig, n=30, noise=0.5, gross=(), seed=1):
    """(pose frame, gt frame) pairs: 17 joints near (0, 0, 1); predicted = true + `noise` crop px
    per axis; (frame, camera, joint) in `gross` 40 crop px off."""
    rng = np.random.default_rng(seed)
    out = []
    for f in range(n):
        x = rng.uniform(-0.4, 0.4, (17, 3)) + [0.0, 0.0, 1.0]
        gt, pose = {"id": str(f), "joints_3d": x.tolist(), "views": {}}, {"id": str(f), "views": {}}
        for c, cam in enumerate(rig.models()):
            uv = cam.project(x)
            pred = uv + rng.normal(0, noise, uv.shape) * SIDE / SIZE
            for (gf, gc, gj) in gross:
                if (gf, gc) == (f, c):
                    pred[gj] += 40.0 * SIDE / SIZE
            gt["views"][cam.name] = {"joints_2d": uv.tolist()}
            pose["views"][cam.name] = {"joints_2d": pred.tolist(), "confidence": [0.9] * 17,
                                       "crop": [0.0, 0.0, SIDE, SIDE]}
        pose["joints_3d"] = (x + 0.01).tolist()  # "the package's": 10 mm off per axis
        out.append((pose, gt))
    return out


def test_the_midpoint_of_exact_rays_is_the_point_and_needs_two_views():
    rig = ring()
    x = np.array([0.1, -0.2, 1.3])
    uv = np.array([cam.project(x[None])[0] for cam in rig.models()])
    assert np.allclose(eb.triangulate(rig.models(), uv, np.ones(4)), x, atol=1e-9)
    assert eb.triangulate(rig.models(), uv, [1, 0, 0, 0]) is None
    uv[0] = np.nan  # an invalid view is left out
    assert np.allclose(eb.triangulate(rig.models(), uv, np.ones(4)), x, atol=1e-9)


def test_the_rows_separate_gross_errors_from_precision():
    rig = ring()
    gross = [(f, f % 4, j) for f in range(30) for j in (3, 13)]  # one view of two joints
    r = eb.budget([(p, g, rig, SIZE) for p, g in frames(rig, gross=gross)], gross_px=8.0)
    e, m = r["error_2d_crop_px"], r["mpjpe_mm"]
    assert e["gross_fraction"] == pytest.approx(60 / (30 * 4 * 17))
    assert e["sigma_fine"] == pytest.approx(0.5, rel=0.1)  # per axis, as made
    assert m["pipeline"] == pytest.approx(10 * np.sqrt(3), rel=1e-6)
    assert m["predicted"] > 1.5 * m["oracle_drop"]  # the gross views cost
    # without them only the independent noise is left: the three agree
    assert m["oracle_drop"] == pytest.approx(m["precision"], rel=0.2)
    assert m["shuffled"] == pytest.approx(m["precision"], rel=0.2)
    assert m["precision/2"] == pytest.approx(m["precision"] / 2, rel=0.05)  # linear in the noise


def test_errors_the_views_share_are_not_averaged_out():
    rig = ring()
    made = frames(rig, noise=0.0)
    rng = np.random.default_rng(3)
    for pose, gt in made:  # the same 3D mistake in every view: a joint 30 mm off, seen as such
        x = np.array(gt["joints_3d"]) + rng.normal(0, 0.03, (17, 3))
        for cam in rig.models():
            pose["views"][cam.name]["joints_2d"] = cam.project(x).tolist()
    m = eb.budget([(p, g, rig, SIZE) for p, g in made])["mpjpe_mm"]
    assert m["oracle_drop"] > 1.4 * m["shuffled"]  # 47 against 29 mm with 4 views


def test_an_evaluation_folder_is_read_by_its_results(tmp_path, monkeypatch):
    rig = ring()
    part = tmp_path / "bench" / "part0"
    part.mkdir(parents=True)
    save_rig(rig, str(part / "rig.yaml"))
    made = frames(rig, n=3)
    names = list(evaluate.JOINTS)
    (part / "gt.json").write_text(json.dumps({"joint_names": names,
                                              "frames": [g for _, g in made]}))
    out = tmp_path / "eval"
    out.mkdir()
    (out / "m__part0.json").write_text("{}")  # another benchmark's file: not read
    (out / "toy__m__part0.json").write_text(json.dumps({"joint_names": names,
                                                        "frames": [p for p, _ in made]}))
    (out / "results.json").write_text(json.dumps({
        "results": {"toy": {"m": {"model": "m.pt"}}}, "benchmarks": {"toy": [str(part)]}}))
    monkeypatch.setattr(evaluate, "model_image_size", lambda path: (SIZE, {}))
    got = eb.frames_of_evaluation(str(out))
    assert list(got) == ["toy"] and len(got["toy"]) == 3
    with pytest.raises(ValueError, match="--label"):
        eb.frames_of_evaluation(str(out), "other")
    assert eb.main(["--evaluation", str(out), "--out", str(tmp_path / "b.json"),
                    "--plot", str(tmp_path / "b.png")]) == 0
    assert json.loads((tmp_path / "b.json").read_text())["toy"]["joints"]["predicted"] == 51
    assert (tmp_path / "b.png").stat().st_size > 0
