"""triangulate_poses and sweep_triangulation on offline_pipeline's output: the pipeline's own file
with its own options gives its own joints back (no network needed to tune the triangulation),
other options give other joints, and bad input names the flag or the camera."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from transfusion_pose.evaluate import REPO
from transfusion_pose.triangulation_sweep import parse_setting, pooled

MODEL = os.path.join(REPO, "models", "transfusion_pose.pt")


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory, offline_pipeline):
    """A 3-frame dataset and the pipeline's pose file of it (crop from the ground truth)."""
    root = tmp_path_factory.mktemp("triangulate")
    data, poses = str(root / "data"), str(root / "poses.json")
    subprocess.run([sys.executable, os.path.join(REPO, "scripts", "make_dataset.py"), "--rig",
                    os.path.join(REPO, "config", "rigs", "h36m_s9.yaml"), "--frames", "3",
                    "--seed", "5", "--out", data], check=True, capture_output=True)
    res = subprocess.run([offline_pipeline, "--rig", os.path.join(data, "rig.yaml"), "--frames",
                          data, "--model", MODEL, "--out", poses, "--gt",
                          os.path.join(data, "gt.json"), "--crop", "gt"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return data, poses, json.loads(res.stdout.strip().splitlines()[-1])


def run(binary, data, poses, out, *extra):
    return subprocess.run([binary, "--rig", os.path.join(data, "rig.yaml"), "--in", poses,
                           "--out", out, "--gt", os.path.join(data, "gt.json"), *extra],
                          capture_output=True, text=True)


def joints(path):
    return np.array([[np.nan] * 3 if j is None else j for f in json.load(open(path))["frames"]
                     for j in f["joints_3d"]], float)


def test_the_pipelines_own_options_give_its_joints_back(triangulate_poses, evaluated, tmp_path):
    data, poses, summary = evaluated
    out = str(tmp_path / "again.json")
    res = run(triangulate_poses, data, poses, out)
    assert res.returncode == 0, res.stderr
    line = json.loads(res.stdout.strip().splitlines()[-1])
    assert line["frames"] == 3
    np.testing.assert_allclose(joints(out), joints(poses), atol=1e-6)
    assert line["mpjpe_mm"] == pytest.approx(summary["mpjpe_mm"], abs=1e-3)
    for key in ("left_right_exchanges", "bone_corrections", "implausible_bones"):
        assert line[key] == summary[key]
    again, before = (json.load(open(path))["frames"][0]["views"] for path in (out, poses))
    assert sorted(again) == sorted(before)  # the 2D joints pass through
    for cam, view in before.items():
        for key in ("joints_2d", "confidence", "crop"):
            np.testing.assert_allclose(again[cam][key], view[key], rtol=1e-6)


def test_other_options_give_other_joints(triangulate_poses, evaluated, tmp_path):
    data, poses, _ = evaluated
    out = str(tmp_path / "official.json")
    res = run(triangulate_poses, data, poses, out, "--view-rule", "official",
              "--no-left-right-check", "--max-bone-ratio", "0")
    assert res.returncode == 0, res.stderr
    line = json.loads(res.stdout.strip().splitlines()[-1])
    assert line["left_right_exchanges"] == 0 and line["bone_corrections"] == 0
    diff = np.nanmax(np.linalg.norm(joints(out) - joints(poses), axis=1))
    assert diff > 1e-4
    res = run(triangulate_poses, data, poses, out, "--min-confidence", "100")
    assert json.loads(res.stdout.strip().splitlines()[-1])["missing_joints"] == 3 * 17


def test_bad_input_names_the_flag_or_the_camera(triangulate_poses, evaluated, tmp_path):
    data, poses, _ = evaluated
    out = str(tmp_path / "o.json")
    for flag in ("--max-reprojection-fraction", "--max-bone-ratio", "--min-confidence"):
        bad = run(triangulate_poses, data, poses, out, flag, "nan")
        assert bad.returncode == 2 and flag in bad.stderr
    old = run(triangulate_poses, data, poses, out, "--max-reprojection-error", "20")
    assert old.returncode == 2 and "replaced by --max-reprojection-fraction" in old.stderr
    bad = run(triangulate_poses, data, poses, out, "--view-rule", "best")
    assert bad.returncode == 2 and "--view-rule" in bad.stderr
    stranger = json.load(open(poses))
    stranger["frames"][1]["views"]["cam9"] = stranger["frames"][1]["views"]["cam1"]
    path = str(tmp_path / "stranger.json")
    json.dump(stranger, open(path, "w"))
    bad = run(triangulate_poses, data, path, out)
    assert bad.returncode == 1 and "'cam9'" in bad.stderr and "rig.yaml" in bad.stderr
    assert subprocess.run([triangulate_poses, "--help"], capture_output=True).returncode == 0


def test_sweep_helpers():
    assert parse_setting("loose=--max-reprojection-fraction 0.1") == (
        "loose", ["--max-reprojection-fraction", "0.1"])
    with pytest.raises(ValueError, match="NAME=FLAGS"):
        parse_setting("--max-reprojection-fraction 0.1")
    lines = [{"frames": 10, "mpjpe_mm": 30.0}, {"frames": 30, "mpjpe_mm": 50.0},
             {"frames": 5, "mpjpe_mm": None}]
    assert pooled(lines) == pytest.approx(45.0)


def test_sweep_cli_on_an_evaluation_folder(triangulate_poses, evaluated, tmp_path):
    """An evaluate.py --out layout (results.json + pose files) swept with two settings."""
    data, poses, _ = evaluated
    folder = tmp_path / "eval"
    folder.mkdir()
    os.symlink(poses, folder / "h36m_s9__m__part0.json")
    json.dump({"results": {"h36m_s9": {"m": {}}}, "benchmarks": {"h36m_s9": [data]}},
              open(folder / "results.json", "w"))
    res = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "sweep_triangulation.py"),
                          "--evaluation", str(folder), "--binary", triangulate_poses, "--set",
                          "official=--view-rule official", "--out", str(tmp_path / "s.json")],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    table = json.load(open(tmp_path / "s.json"))
    assert list(table) == ["defaults", "official"]
    line = json.loads(run(triangulate_poses, data, poses, str(tmp_path / "o.json")).stdout)
    assert table["defaults"]["h36m_s9"] == pytest.approx(line["mpjpe_mm"], abs=1e-9)
    assert table["official"]["mean"] == pytest.approx(table["official"]["h36m_s9"])
