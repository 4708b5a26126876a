"""offline_pipeline on a small rendered dataset: one unreadable image is a skipped view (the run
goes on and writes its output), --out is checked before the first frame, a rig without pairs is
an error, and the person localiser runs from a cold start."""
import json
import math
import os
import shutil
import subprocess
import sys

import pytest
import yaml

from transfusion_pose.evaluate import REPO

MODEL = os.path.join(REPO, "models", "transfusion_pose.pt")
LOCALISER = os.path.join(REPO, "models", "localiser.pt")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, offline_pipeline):
    binary = offline_pipeline
    out = str(tmp_path_factory.mktemp("pipeline") / "data")
    subprocess.run([sys.executable, os.path.join(REPO, "scripts", "make_dataset.py"), "--rig",
                    os.path.join(REPO, "config", "rigs", "h36m_s9.yaml"), "--frames", "3",
                    "--seed", "5", "--out", out], check=True, capture_output=True)
    return binary, out


def run(binary, data, out, *extra, rig=None):
    return subprocess.run([binary, "--rig", rig or os.path.join(data, "rig.yaml"), "--frames", data,
                           "--model", MODEL, "--out", out, "--gt", os.path.join(data, "gt.json"),
                           *extra], capture_output=True, text=True)


def test_unreadable_image_is_a_skipped_view(dataset, tmp_path):
    binary, data = dataset
    broken = str(tmp_path / "data")
    shutil.copytree(data, broken)
    with open(os.path.join(broken, "cam2", "000001.png"), "wb") as f:
        f.write(b"not a png")
    out = str(tmp_path / "out.json")
    res = run(binary, broken, out, "--crop", "gt")
    assert res.returncode == 0, res.stderr
    assert "000001.png: cannot read image" in res.stderr
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["unreadable_images"] == 1 and summary["processed_frames"] == 3
    frames = json.load(open(out))["frames"]
    assert len(frames) == 3 and "cam2" not in frames[1]["views"] and "cam2" in frames[0]["views"]


def test_bad_out_and_rig_without_pairs_fail_before_any_frame(dataset, tmp_path):
    binary, data = dataset
    res = run(binary, data, "/nonexistent_dir/out.json")
    assert res.returncode != 0 and "--out is not a writable file path" in res.stderr
    assert "frame 1/" not in res.stderr
    rig = yaml.safe_load(open(os.path.join(data, "rig.yaml")))
    rig["pairs"] = []
    path = str(tmp_path / "rig.yaml")
    for cam in rig["cameras"]:  # intrinsics files stay where they are
        if isinstance(cam.get("intrinsics"), str):
            cam["intrinsics"] = os.path.join(data, cam["intrinsics"])
    yaml.safe_dump(rig, open(path, "w"))
    res = run(binary, data, str(tmp_path / "o.json"), rig=path)
    assert res.returncode != 0 and "pairs" in res.stderr


@pytest.mark.skipif(not os.path.isfile(LOCALISER), reason="no shipped localiser")
def test_localiser_finds_the_person_from_a_cold_start(dataset, tmp_path):
    binary, data = dataset
    # Independent random poses (not a sequence): the person jumps between frames, so the
    # localiser confirms every frame.
    res = run(binary, data, str(tmp_path / "o.json"), "--crop", "feedback", "--localiser",
              LOCALISER, "--localiser-every", "1")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["localiser_runs"] == 3 and summary["localiser_locks"] >= 1
    assert math.isfinite(summary["localiser_ms_per_view"]) and summary["localiser_ms_per_view"] > 0
    assert summary["mpjpe_mm"] < 1000  # found: a full-frame guess is metres off


def test_bone_check_is_counted_and_can_be_turned_off(dataset, tmp_path):
    binary, data = dataset
    out = str(tmp_path / "out.json")
    runs = {}
    for name, extra in (("on", ()), ("off", ("--max-bone-ratio", "0"))):
        res = run(binary, data, out, "--crop", "gt", *extra)
        assert res.returncode == 0, res.stderr
        runs[name] = json.loads(res.stdout.strip().splitlines()[-1])
    for key in ("left_right_exchanges", "bone_corrections", "implausible_bones"):
        assert isinstance(runs["on"][key], int) and runs["on"][key] >= 0
    assert runs["off"]["bone_corrections"] == 0 and runs["off"]["implausible_bones"] == 0
    bad = run(binary, data, out, "--max-bone-ratio", "nan")
    assert bad.returncode != 0 and "--max-bone-ratio" in bad.stderr


def test_triangulation_flags_are_checked_by_name(dataset, tmp_path):
    binary, data = dataset
    out = str(tmp_path / "out.json")
    for flag in ("--max-reprojection-fraction", "--min-confidence"):
        bad = run(binary, data, out, flag, "nan")
        assert bad.returncode != 0 and flag in bad.stderr
    # min_confidence above every peak: no view votes, so no joint is triangulated
    res = run(binary, data, out, "--crop", "gt", "--min-confidence", "100")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["missing_joints"] == 3 * 17
