"""The temporal-filter benchmark's metrics (acceleration error, bone-length spread, lag, gap
removal) on synthetic tracks, and the filter_poses / offline_pipeline flags of the filter."""
import json
import subprocess

import numpy as np
import pytest

from transfusion_pose import joint_filter_eval as je
from transfusion_pose.evaluate import PIPELINE_CANDIDATES, find_binary
from transfusion_pose.skeleton import JOINTS

RATE = 10.0


def walking(frames=120):
    """(frames, 17, 3): a rigid body at 1.2 m/s with each joint swinging at 1 Hz."""
    t = np.arange(frames) / RATE
    base = np.stack([np.array([0.1 * j, 0.05 * (j % 3), 0.1 * j]) for j in range(len(JOINTS))])
    swing = 0.2 * np.sin(2 * np.pi * t)[:, None, None] * np.array([1.0, 0, 0])
    return base[None] + (1.2 * t)[:, None, None] * np.array([1.0, 0, 0]) + swing


def test_accel_error_and_bone_std_are_zero_for_the_truth():
    G = walking()
    assert je.accel_error(G, G, RATE) == pytest.approx(0.0)
    rng = np.random.default_rng(0)
    noisy = G + rng.normal(0, 0.05, G.shape)
    # white noise of sigma s per axis: second differences of sqrt(6) s per axis, |3D| of
    # 2 sqrt(2 / pi) times that on average, times rate^2
    expected = np.sqrt(6) * 0.05 * 2 * np.sqrt(2 / np.pi) * RATE ** 2
    assert je.accel_error(noisy, G, RATE) == pytest.approx(expected, rel=0.1)
    assert je.bone_std_mm(G) == pytest.approx(0.0, abs=1e-6)  # rigid offsets + common motion
    assert je.bone_std_mm(noisy) > 30


def test_lag_recovers_a_delay():
    G = walking()
    late = np.concatenate([G[:1], G[:-1]])  # one frame late
    assert je.lag_ms(late[5:], G[5:], RATE) == pytest.approx(100.0, abs=5.0)
    assert je.lag_ms(G, G, RATE) == pytest.approx(0.0, abs=1e-6)


def test_gaps_remove_joints_or_whole_frames():
    raw = {"frames": [{"id": f"{i:06d}", "joints_3d": [[0, 0, 0]] * 17, "num_views": [4] * 17}
                      for i in range(60)]}
    frames, removed = je.with_gaps(raw, 3, whole_frame=False, every=17, start=20)
    assert removed == ([(f, 0) for f in (20, 21, 22)] + [(f, 1) for f in (37, 38, 39)] +
                       [(f, 2) for f in (54, 55, 56)])
    assert frames[21]["joints_3d"][0] is None and frames[21]["num_views"][0] == 0
    assert raw["frames"][21]["joints_3d"][0] == [0, 0, 0]  # a copy
    _, removed = je.with_gaps(raw, 2, whole_frame=True, every=17, start=20)
    assert len(removed) == 3 * 2 * 17


@pytest.fixture(scope="module")
def filter_poses():
    try:
        return find_binary(None, je.FILTER_POSES_CANDIDATES, "filter_poses")
    except ValueError as exc:
        pytest.skip(str(exc))


def test_filter_poses_smooths_and_predicts(filter_poses, tmp_path):
    G = walking()
    noisy = G + np.random.default_rng(1).normal(0, 0.04, G.shape)
    frames = [{"id": f"{i:06d}", "joints_3d": noisy[i].tolist(), "num_views": [4] * 17,
               "reprojection_error": [3.0] * 17} for i in range(len(G))]
    src = tmp_path / "raw.json"
    src.write_text(json.dumps({"joint_names": list(JOINTS), "frames": frames}))
    ids = [f["id"] for f in frames]
    # A filter told of noise (0.15 m for 2 views) above the walk's 0.04 m; the default, set for
    # the shipped model's noise, is below this walk's.
    told = ("--filter-measurement-noise", "0.15")
    usual = je.aligned(je.run_filter_poses(filter_poses, str(src), str(tmp_path / "u.json"), RATE,
                                           told), ids)
    for f in (50, 51, 52):  # the left wrist lost for 3 frames
        frames[f]["joints_3d"][13] = None
        frames[f]["num_views"][13] = 0
    src.write_text(json.dumps({"joint_names": list(JOINTS), "frames": frames}))
    out = je.run_filter_poses(filter_poses, str(src), str(tmp_path / "f.json"), RATE, told)
    F = je.aligned(out, ids)
    status = np.array([f["status"] for f in out["frames"]])
    assert (status[50:53, 13] == 2).all() and (status[:50] == 1).all()
    assert np.isfinite(F).all()
    assert je.accel_error(usual, G, RATE) < 0.5 * je.accel_error(noisy, G, RATE)
    assert je.bone_std_mm(usual) < 0.5 * je.bone_std_mm(noisy)
    err_gap = np.linalg.norm(F[50:53, 13] - G[50:53, 13], axis=1).mean()
    err_usual = np.linalg.norm(usual[50:53, 13] - G[50:53, 13], axis=1).mean()
    assert err_gap < 3 * err_usual  # a 0.2 m swing at 1 Hz, seen by nobody for 0.3 s
    assert err_gap < 0.25


def test_bad_filter_options_are_named(filter_poses, tmp_path):
    res = subprocess.run([filter_poses, "--in", "x", "--out", "y", "--filter-process-noise", "-1"],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "--filter-process-noise: must be" in res.stderr
    try:
        pipeline = find_binary(None, PIPELINE_CANDIDATES, "offline_pipeline")
    except ValueError:
        return
    res = subprocess.run([pipeline, "--rig", "r", "--frames", "f", "--model", "m", "--out", "o",
                          "--filter", "--filter-bone-stiffness", "2"], capture_output=True,
                         text=True)
    assert res.returncode == 2 and "--filter-bone-stiffness: must be in [0, 1]" in res.stderr
    res = subprocess.run([pipeline, "--rig", "r", "--frames", "f", "--model", "m", "--out", "o",
                          "--filter-gate", "x"], capture_output=True, text=True)
    assert res.returncode == 2 and "--filter-gate: expected a number" in res.stderr
