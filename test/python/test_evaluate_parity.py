"""evaluate.py scores pooled pose files in Python (evaluate_poses); the C++ offline_pipeline
prints its own summary of the same files (src/core/evaluation.cpp). The two must be one
definition: on the pipeline's output for a small occluded data set (shipped model, GT and
full-frame crops) every shared metric agrees."""
import json
import os
import subprocess

import numpy as np
import pytest

from transfusion_pose.evaluate import JDR_RADIUS_PX, REPO, evaluate_poses, load_pose_file
from transfusion_pose.rig import load_rig, rig_from_models
from transfusion_pose.skeleton import JOINTS
from transfusion_pose.synth.dataset import DatasetWriter
from transfusion_pose.synth.sample import FrameRenderer, capture_area, random_poses, sample_world

MODEL = os.path.join(REPO, "models", "transfusion_pose.pt")
COUNTS = ("frames", "unmatched_frames", "missing_joints", "occluded_frames")
MEANS = ("mpjpe_mm", "mpjpe_occluded_mm", "jdr", "jdr_visible", "jdr_threshold_px")


@pytest.fixture(scope="module")
def data(tmp_path_factory, offline_pipeline):
    binary = offline_pipeline
    if not os.path.isfile(MODEL):
        pytest.skip(f"{MODEL} missing")
    full = load_rig(os.path.join(REPO, "config", "rigs", "h36m_s9.yaml"))
    rig = rig_from_models([m.scaled(0.32) for m in full.models()], full.pairs)
    rng = np.random.default_rng(11)
    centre, radius = capture_area(rig)
    world = sample_world(rng, rig, occluders=(2, 3), person_xy=centre, keep_radius=0.5)
    renderer = FrameRenderer(world)
    root = str(tmp_path_factory.mktemp("parity") / "data")
    with DatasetWriter(root, rig) as writer:
        for i, pose in enumerate(random_poses(rng, world, 4)):
            writer.add(i, float(i), renderer.render(pose, rng))
    return binary, root


@pytest.mark.parametrize("crop", ["gt", "full"])
def test_python_metrics_equal_the_cpp_summary(data, tmp_path, crop):
    binary, root = data
    out = str(tmp_path / "poses.json")
    gt = os.path.join(root, "gt.json")
    res = subprocess.run([binary, "--rig", os.path.join(root, "rig.yaml"), "--frames", root,
                          "--model", MODEL, "--out", out, "--gt", gt, "--crop", crop,
                          "--threads", "1"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    # one JDR radius for every model in both (kJdrRadiusPx): jdr_threshold_px is compared below
    mine = evaluate_poses(load_pose_file(out), load_pose_file(gt), JDR_RADIUS_PX)
    assert mine["occluded_frames"] > 0  # the occluders hide joints: jdr_visible differs from jdr
    for key in COUNTS:
        assert mine[key] == summary[key], key
    for key in MEANS:
        # the pose file keeps the joints to ~1e-6 m
        assert mine[key] == pytest.approx(summary[key], abs=1e-3 if key.startswith("mpjpe") else 1e-9), key
    for j, name in enumerate(JOINTS):
        assert mine["mpjpe_per_joint_mm"][j] == pytest.approx(summary["mpjpe_per_joint_mm"][name], abs=1e-3)
        assert mine["jdr_per_joint"][j] == pytest.approx(summary["jdr_per_joint"][name], abs=1e-9)
