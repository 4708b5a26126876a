"""Training pieces: heatmap targets, losses, and a tiny end-to-end run with checkpoint resume."""
import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from transfusion_pose import checkpoints, engine, train_data
from transfusion_pose import train as train_mod
from transfusion_pose.camera_model import CameraModel
from transfusion_pose.crop import Crop
from transfusion_pose.epipolar_field import epipolar_field
from transfusion_pose.losses import (epipolar_field_loss, gpe_cosine, joints_mse,
                                     symmetric_epipolar_target, transfusion_loss)
from transfusion_pose.skeleton import UNION_JOINTS, UNION_TO_H36M
from transfusion_pose.targets import gaussian_window, heatmap_targets, supervised_channels


# ----------------------------------------------------------------------------------- targets

def test_gaussian_window_is_13x13_sigma2():
    g = gaussian_window(2.0)
    assert g.shape == (13, 13)
    assert g[6, 6] == pytest.approx(1.0)
    assert g[6, 8] == pytest.approx(np.exp(-4 / 8), rel=1e-6)   # 2 px away, sigma 2
    assert g[0, 0] == pytest.approx(np.exp(-72 / 8), rel=1e-5)


@pytest.mark.parametrize("x,y", [(50.0, 70.0), (49.9, 70.1), (51.9, 65.99), (2.0, 125.9)])
def test_target_peak_at_official_rounding(x, y):
    joints = np.zeros((20, 2)) + 64.0
    joints[3] = (x, y)
    target, weight = heatmap_targets(joints, 128)
    assert target.shape == (20, 32, 32)
    peak = np.unravel_index(np.argmax(target[3]), target[3].shape)
    assert peak == (int(y / 4 + 0.5), int(x / 4 + 0.5))
    assert target[3].max() == pytest.approx(1.0)
    assert weight[3] == 1.0


def test_target_window_is_13x13_and_sigma_2():
    joints = np.full((20, 2), 64.0)
    target, _ = heatmap_targets(joints, 128)
    m = target[0]  # centre (16, 16)
    assert np.count_nonzero(m) == 13 * 13
    ys, xs = np.nonzero(m)
    assert (ys.min(), ys.max(), xs.min(), xs.max()) == (10, 22, 10, 22)
    assert m[16, 18] == pytest.approx(np.exp(-4 / 8), rel=1e-6)


def test_target_clipped_at_the_border():
    joints = np.full((20, 2), 64.0)
    joints[5] = (0.0, 0.0)  # heatmap pixel (0,0): only the lower-right 7x7 quarter survives
    target, weight = heatmap_targets(joints, 128)
    assert weight[5] == 1.0
    assert np.count_nonzero(target[5]) == 7 * 7
    assert target[5][0, 0] == pytest.approx(1.0)


def test_weights_zero_outside_crop_and_unsupervised():
    joints = np.full((20, 2), 64.0)
    joints[1] = (-0.5, 60.0)
    joints[2] = (60.0, 128.0)
    joints[4] = (np.nan, 10.0)
    sup = supervised_channels()
    target, weight = heatmap_targets(joints, 128, supervised=sup)
    assert weight[1] == 0 and weight[2] == 0 and weight[4] == 0
    assert not target[1].any() and not target[2].any()
    assert list(np.nonzero(weight == 0)[0]) == [1, 2, 4, 8, 10, 13]
    assert sup.sum() == 17 and list(np.nonzero(sup)[0]) == UNION_TO_H36M
    assert supervised_channels(20, include_unsupervised_union=True).all()


@pytest.mark.parametrize("x,y", [(50.0, 70.0), (49.9, 70.1), (51.9, 65.99), (2.0, 125.9)])
def test_unbiased_target_is_centred_at_the_joint(x, y):
    """--unbiased-targets: the Gaussian sits at (x, y) / stride itself, in the official window,
    so the package's sub-cell decoder (a log-parabola per axis) reads the joint back exactly."""
    from transfusion_pose.heatmap_decoding import _refine, heatmap_argmax
    joints = np.full((20, 2), 64.0)
    joints[3] = (x, y)
    official, w0 = heatmap_targets(joints, 128)
    target, weight = heatmap_targets(joints, 128, unbiased=True)
    assert np.array_equal(weight, w0)
    assert np.array_equal(target != 0, official != 0)  # the same 13x13 window, clipped alike
    cx, cy = int(x / 4 + 0.5), int(y / 4 + 0.5)
    assert target[3, cy, cx] == pytest.approx(
        np.exp(-((cx - x / 4) ** 2 + (cy - y / 4) ** 2) / 8), rel=1e-5)
    xy, _ = heatmap_argmax(target[3])  # the nearest cell (on a tie the first)
    assert np.all(np.abs(xy - (x / 4, y / 4)) <= 0.5)
    px, py = int(xy[0]), int(xy[1])
    if 0 < px < 31 and 0 < py < 31:  # the decoder refines only between two neighbours
        dx, dy = _refine(target[3], px, py)
        assert 4 * (px + dx) == pytest.approx(x, abs=1e-3)
        assert 4 * (py + dy) == pytest.approx(y, abs=1e-3)
    # on a cell centre the two encodings agree
    assert np.allclose(target[0], official[0])


def test_targets_bad_input():
    with pytest.raises(ValueError, match="joints_crop"):
        heatmap_targets(np.zeros((20, 3)), 128)
    with pytest.raises(ValueError, match="image_size"):
        heatmap_targets(np.zeros((20, 2)), 130)


# ------------------------------------------------------------------------------------ losses

def test_joints_mse_hand_made():
    pred = torch.zeros(1, 2, 4, 4)
    target = torch.zeros(1, 2, 4, 4)
    target[0, 0, 1, 1] = 1.0    # joint 0: one wrong pixel -> 1/16
    pred[0, 1] = 0.5            # joint 1: 16 pixels off by 0.5 -> 0.25
    w = torch.ones(1, 2)
    assert float(joints_mse(pred, target, w)) == pytest.approx(1 / 16 + 0.25)
    w[0, 1] = 0.0
    assert float(joints_mse(pred, target, w)) == pytest.approx(1 / 16)


def test_joints_mse_sums_views():
    pred = torch.zeros(2, 2, 3, 4, 4)
    target = torch.zeros(2, 2, 3, 4, 4)
    target[0, 0, 0] = 1.0  # batch 0, view 0, joint 0 all ones: MSE over (batch 2 x 16 px) = 0.5
    target[1, 1, 2, 0, 0] = 4.0  # batch 1, view 1, joint 2: 16 / 32 = 0.5
    w = torch.ones(2, 2, 3)
    assert float(joints_mse(pred, target, w)) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="weight"):
        joints_mse(pred, target, torch.ones(2, 3))


def test_joints_mse_ohkm_keeps_the_hardest_joints_of_each_view():
    pred = torch.zeros(2, 2, 3, 4, 4)
    target = torch.zeros(2, 2, 3, 4, 4)
    target[:, :, 0, 0, 0] = 1.0   # every view: joint 0 term 1/16
    target[:, :, 1, :2, :] = 1.0  # every view: joint 1 term 8/16 (the hardest)
    target[0, 1, 2, 0, :] = 1.0   # batch 0 view 1: joint 2 term 4/16
    w = torch.ones(2, 2, 3)
    plain = float(joints_mse(pred, target, w))
    assert float(joints_mse(pred, target, w, ohkm_topk=3)) == pytest.approx(plain)
    # k = 1: each (sample, view) keeps joint 1 (1/2), times C/k = 3; mean over batch, sum of views
    assert float(joints_mse(pred, target, w, ohkm_topk=1)) == pytest.approx(2 * 3 * 0.5)
    # k = 2: joint 1 and the next: (1/2 + 1/16) in three views, (1/2 + 1/4) in one
    expected = (3 / 2) * ((0.5 + 1 / 16) * 3 + (0.5 + 0.25)) / 2
    assert float(joints_mse(pred, target, w, ohkm_topk=2)) == pytest.approx(expected)
    # a joint without weight is no hard joint
    w[:, :, 1] = 0.0
    assert float(joints_mse(pred, target, w, ohkm_topk=1)) == pytest.approx(
        3 * ((1 / 16) * 3 + 0.25) / 2)
    with pytest.raises(ValueError, match="ohkm_topk"):
        joints_mse(pred, target, w, ohkm_topk=4)


def _cams():
    cam_a = CameraModel.from_pose(640, 480, [[500, 0, 320], [0, 500, 240], [0, 0, 1]], np.zeros(5),
                                  "plumb_bob", [0.0, 0.0, 0.0], [0, 0, 0, 1], "a")
    # camera b 2 m to the right, turned 30 degrees about y toward the common point
    s = np.sin(np.radians(-15))
    c = np.cos(np.radians(-15))
    cam_b = CameraModel.from_pose(640, 480, [[500, 0, 320], [0, 500, 240], [0, 0, 1]], np.zeros(5),
                                  "plumb_bob", [2.0, 0.0, 0.0], [0, s, 0, c], "b")
    return cam_a, cam_b


def test_symmetric_field_transposes_ef_ba():
    cam_a, cam_b = _cams()
    ra = torch.from_numpy(cam_a.pixel_to_ray(np.random.default_rng(0).uniform(0, 480, (7, 2)))).float()
    rb = torch.from_numpy(cam_b.pixel_to_ray(np.random.default_rng(1).uniform(0, 480, (5, 2)))).float()
    ca = torch.tensor(cam_a.C, dtype=torch.float32)
    cb = torch.tensor(cam_b.C, dtype=torch.float32)
    sym = symmetric_epipolar_target(ra, ca, rb, cb, 10)
    assert sym.shape == (7, 5)
    ef_ab = epipolar_field(ra, ca, rb, cb, 10)
    ef_ba = epipolar_field(rb, cb, ra, ca, 10)
    assert torch.allclose(sym, 0.5 * (ef_ab + ef_ba.T))
    # swapping the views gives the transposed target
    assert torch.allclose(symmetric_epipolar_target(rb, cb, ra, ca, 10), sym.T)


def test_epipolar_field_loss_minimal_at_the_field():
    torch.manual_seed(0)
    gpe_a = torch.randn(1, 6, 16)
    gpe_b = torch.randn(1, 5, 16)
    cos = gpe_cosine(gpe_a, gpe_b)
    assert float(epipolar_field_loss(gpe_a, gpe_b, cos)) == pytest.approx(0.0, abs=1e-12)
    assert float(epipolar_field_loss(gpe_a, gpe_b, cos + 0.1)) == pytest.approx(0.01, rel=1e-5)
    # gradient descent on the GPE features drives the loss toward 0 for a realisable field
    field = gpe_cosine(torch.randn(1, 6, 16), torch.randn(1, 5, 16)).detach()
    a = gpe_a.clone().requires_grad_(True)
    b = gpe_b.clone().requires_grad_(True)
    opt = torch.optim.Adam([a, b], lr=0.05)
    first = float(epipolar_field_loss(a, b, field))
    for _ in range(200):
        opt.zero_grad()
        loss = epipolar_field_loss(a, b, field)
        loss.backward()
        opt.step()
    assert float(loss) < 0.05 * first


def test_transfusion_loss_parts():
    hm = torch.zeros(1, 2, 3, 4, 4)
    tgt = torch.ones(1, 2, 3, 4, 4)
    w = torch.ones(1, 2, 3)
    gpe_out = torch.randn(1, 2, 6, 8)
    field = gpe_cosine(gpe_out[:, 0], gpe_out[:, 1]) - 0.2
    total, hml, gpl = transfusion_loss(hm, tgt, w, gpe_out, field, gpe_weight=2.0)
    assert float(hml) == pytest.approx(6.0)
    assert float(gpl) == pytest.approx(0.04, rel=1e-4)
    assert float(total) == pytest.approx(6.08, rel=1e-5)
    total, _, gpl = transfusion_loss(hm, tgt, w, None, None)
    assert float(gpl) == 0.0 and float(total) == pytest.approx(6.0)


# -------------------------------------------------------------------------- tiny training run

class StubSampler:
    """Random two-view pairs: a 'person' of bright pixels at projected 3-D joints."""

    def __init__(self, seed, image_size=32, **_):
        self.seed = seed
        self.size = image_size

    def sample(self, index):
        rng = np.random.default_rng([self.seed, index])
        K = [[300, 0, 160], [0, 300, 120], [0, 0, 1]]
        root = np.array([0.0, 0.0, 4.0]) + rng.normal(0, 0.1, 3)
        joints = root + rng.normal(0, 0.4, (len(UNION_JOINTS), 3))
        views = []
        for i in range(2):
            ang = np.radians(rng.uniform(-30, 30) + (i * 40 - 20))
            C = np.array([4 * np.sin(ang), 0.0, 4.0 - 4 * np.cos(ang)])
            q = [0.0, np.sin(-ang / 2), 0.0, np.cos(-ang / 2)]
            cam = CameraModel.from_pose(320, 240, K, np.zeros(5), "plumb_bob", C, q, f"c{i}")
            crop = Crop.from_root(cam, root, self.size)
            uv = cam.project(joints)
            img = np.zeros((self.size, self.size, 3), np.uint8)
            for x, y in crop.to_crop(uv):
                if 0 <= x < self.size and 0 <= y < self.size:
                    img[int(y), int(x)] = 255
            views.append(dict(image=img, camera=cam, center=crop.center, side=crop.side,
                              joints_2d=uv, visible=rng.random(len(UNION_JOINTS)) > 0.2))
        return {"views": views, "joints_3d": joints}


TINY = ["--image-size", "32", "--d-model", "32", "--heads", "2", "--layers", "1", "--ffn", "64",
        "--batch-size", "2", "--workers", "0", "--threads", "1", "--val-pairs", "4",
        "--export-every", "0", "--no-progress", "--warmup-steps", "0", "--log-every", "1"]


def test_tiny_training_runs_and_resumes(tmp_path, monkeypatch):
    monkeypatch.setattr(train_data, "make_sampler", lambda seed, size, **kw: StubSampler(seed, size))
    out = str(tmp_path / "run")
    args = TINY + ["--out", out, "--steps", "2", "--ckpt-every", "1", "--val-every", "2",
                   "--cache-dir", str(tmp_path)]
    cache = tmp_path / "samples_seed0_32_j0.1_0.05"
    assert train_mod.main(args) == 0
    ckpts = checkpoints.checkpoint_paths(os.path.join(out, "checkpoints"))
    assert [os.path.basename(p) for p in ckpts] == ["step_0000001.pt", "step_0000002.pt"]
    rows = list(csv.DictReader(open(os.path.join(out, "train.csv"))))
    assert [int(r["step"]) for r in rows] == [1, 2]
    assert all(np.isfinite(float(r["loss"])) and float(r["gpe_loss"]) > 0 for r in rows)
    val = list(csv.DictReader(open(os.path.join(out, "val.csv"))))
    assert len(val) == 1 and 0.0 <= float(val[0]["val_pck"]) <= 1.0
    assert os.path.isfile(os.path.join(out, "best.pt"))
    assert os.path.isfile(os.path.join(out, "model_best.pt"))
    from transfusion_pose.export import load_exported
    provenance = load_exported(os.path.join(out, "model_latest.pt"))[1]["provenance"]
    assert provenance["step"] == 2  # the final export carries the final validation
    assert provenance["val_pck"] == pytest.approx(float(val[0]["val_pck"]), abs=1e-5)
    assert len(list(cache.glob("*/*.npz"))) == 4  # 2 steps x 2 pairs rendered once, cached

    ck = checkpoints.load_checkpoint(ckpts[-1])
    assert ck["step"] == 2
    # resume to a larger budget: continues at step 2 with the saved weights, ends at 3
    assert train_mod.main(TINY + ["--out", out, "--steps", "3", "--ckpt-every", "1",
                                  "--val-every", "0", "--resume", "--cache-dir", str(tmp_path)]) == 0
    assert len(list(cache.glob("*/*.npz"))) == 6
    ck3 = checkpoints.load_checkpoint(checkpoints.checkpoint_paths(os.path.join(out, "checkpoints"))[-1])
    assert ck3["step"] == 3
    key = next(iter(ck["optimizer"]["state"]))  # Adam step count of a trained parameter
    assert ck3["optimizer"]["state"][key]["step"] == ck["optimizer"]["state"][key]["step"] + 1
    assert ck3["scheduler"]["last_epoch"] == 3
    rows = list(csv.DictReader(open(os.path.join(out, "train.csv"))))
    assert [int(r["step"]) for r in rows] == [1, 2, 3]
    # no --lr: the checkpoint's base LR 1e-3, decayed twice (default decays at steps 1 and 2)
    assert float(rows[-1]["lr"]) == pytest.approx(1e-5)

    # a warm restart: --lr replaces the checkpoint's base LR, the decays then scale it
    assert train_mod.main(TINY + ["--out", out, "--steps", "5", "--ckpt-every", "1", "--lr", "3e-4",
                                  "--decay-at", "1.0", "--val-every", "0", "--resume",
                                  "--export-every", "2", "--cache-dir", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(os.path.join(out, "train.csv"))))
    assert [float(r["lr"]) for r in rows[3:]] == pytest.approx([3e-4, 3e-5])
    # every --export-every step's export is kept beside model_latest.pt (the stop's is not)
    assert sorted(os.listdir(os.path.join(out, "exports"))) == ["step_0000004.pt"]
    assert load_exported(checkpoints.step_export_path(out, 4))[1]["provenance"]["step"] == 4
    assert load_exported(os.path.join(out, "model_latest.pt"))[1]["provenance"]["step"] == 5
    ck5 = checkpoints.load_checkpoint(checkpoints.checkpoint_paths(os.path.join(out, "checkpoints"))[-1])
    assert ck5["scheduler"]["base_lrs"] == pytest.approx([3e-4])


def test_training_decreases_loss_on_a_fixed_batch():
    torch.manual_seed(0)
    from transfusion_pose.model import TransFusion, TransFusionConfig
    cfg = TransFusionConfig(image_size=32, d_model=32, heads=2, layers=1, ffn=64)
    model = TransFusion(cfg)
    sampler = StubSampler(3, 32)
    sup = supervised_channels()
    batch = train_data.collate([train_data.make_example(train_data.sample_views(sampler.sample(i)), 32,
                                                      "pair", sup) for i in range(2)])
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    field = symmetric_epipolar_target(batch["rays_world"][:, 0], batch["centres"][:, 0],
                                      batch["rays_world"][:, 1], batch["centres"][:, 1])
    losses = []
    for _ in range(3):
        hm, g = model(batch["images"], batch["rays"])
        loss, _, _ = transfusion_loss(hm, batch["target"], batch["weight"], g, field)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
    assert losses[2] < losses[0]


def test_make_example_geometry():
    sampler = StubSampler(5, 32)
    views = train_data.sample_views(sampler.sample(0))
    ex = train_data.make_example(views, 32, "pair", supervised_channels())
    assert ex.images.shape == (2, 3, 32, 32) and ex.rays.shape == (2, 16, 3)
    assert np.allclose(np.linalg.norm(ex.rays, axis=-1), 1, atol=1e-5)
    # pair-frame rays are a rotation of the world rays: same pairwise angles
    assert np.allclose(ex.rays[0] @ ex.rays[1].T, ex.rays_world[0] @ ex.rays_world[1].T, atol=1e-5)
    assert ex.target.shape == (2, 20, 8, 8) and ex.weight.shape == (2, 20)
    assert not np.allclose(ex.rays, ex.rays_world)
    assert np.array_equal(ex.occluded[0], ~views[0]["visible"])


def test_sample_cache_round_trip(tmp_path):
    sampler = StubSampler(7, 32)
    cache = train_data.SampleCache(str(tmp_path), sampler)
    fresh = cache.get(3)
    again = train_data.SampleCache.load(str(tmp_path / "00000" / "00000003.npz"))
    for a, b in zip(fresh["views"], again["views"]):
        assert np.array_equal(a["image"], b["image"])
        assert np.allclose(a["camera"].K, b["camera"].K) and np.allclose(a["camera"].R, b["camera"].R)
        assert a["camera"].name == b["camera"].name
        assert np.allclose(a["joints_2d"], b["joints_2d"]) and a["side"] == b["side"]


# ------------------------------------------------------------------------------- evaluation

def test_evaluate_poses_hand_made():
    from transfusion_pose.evaluate import (JDR_RADIUS_PX, evaluate_poses, jdr_threshold,
                                           markdown_table, world_means)
    J = 17
    gt3 = np.zeros((J, 3))
    gt = {"joint_names": None, "frames": [
        {"id": 0, "joints_3d": gt3.tolist(),
         "views": {"c": {"joints_2d": [[10, 10]] * J, "visible": [True] * J}}},
        {"id": 1, "joints_3d": gt3.tolist(),
         "views": {"c": {"joints_2d": [[10, 10]] * J, "visible": [False] + [True] * (J - 1)}}}]}
    p0 = gt3.copy()
    p0[:, 0] = 0.010          # 10 mm everywhere
    p1 = gt3.copy()
    p1[:, 1] = 0.030          # 30 mm, one joint missing
    p1 = p1.tolist()
    p1[5] = None
    pred = {"frames": [
        {"id": 0, "joints_3d": p0.tolist(), "views": {"c": {"joints_2d": [[10, 16]] * J}}},
        {"id": 1, "joints_3d": p1, "views": {"c": {"joints_2d": [[10, 17]] * J}}},
        {"id": 7, "joints_3d": p0.tolist()}]}
    m = evaluate_poses(pred, gt, jdr_threshold(128))
    assert jdr_threshold(256) == pytest.approx(12.8)
    # the tables' radius: the official rule at 128 px, kept for models of every input size
    assert JDR_RADIUS_PX == pytest.approx(jdr_threshold(128))
    assert m["frames"] == 2 and m["unmatched_frames"] == 1 and m["missing_joints"] == 1
    assert m["mpjpe_mm"] == pytest.approx(20.0)
    assert m["mpjpe_occluded_mm"] == pytest.approx(30.0) and m["occluded_frames"] == 1
    assert m["mpjpe_per_joint_mm"][5] == pytest.approx(10.0)
    assert m["mpjpe_per_joint_mm"][0] == pytest.approx(20.0)
    assert m["jdr"] == pytest.approx(0.5)          # 6 px hits (<= 6.4), 7 px misses
    # pooled over the 33 visible (joint, view) cases, as the C++ summary: 17 hits in frame 0
    assert m["jdr_visible"] == pytest.approx(17 / 33)
    # joint 0 is hidden in 1 view only: below HIDDEN_MIN_VIEWS = 2, so no hidden joints
    assert m["hidden_joints"] == 0
    assert m["gross_joints"] == 0.0 and m["median_per_joint_mm"][0] == pytest.approx(20.0)
    table = markdown_table({"bench": {"m": m}})
    assert "| m | 20.0 | 30.0 | n/a | 50.0 |" in table and table.endswith(" | 0.0 |")
    gt["frames"][1]["views"]["d"] = {"joints_2d": [[10, 10]] * J, "visible": [False] * 3 + [True] * (J - 3)}
    m = evaluate_poses(pred, gt, jdr_threshold(128))
    assert m["hidden_joints"] == 1 and m["mpjpe_hidden_joints_mm"] == pytest.approx(30.0)
    # what pooling worlds needs: each mean with the number of values it averages
    assert m["scored_frames"] == 2 and m["scored_occluded_frames"] == 1
    assert world_means(pred, gt, 6.4) == {
        "mpjpe_mm": pytest.approx(20.0), "scored_frames": 2, "mpjpe_occluded_mm": pytest.approx(30.0),
        "scored_occluded_frames": 1, "mpjpe_hidden_joints_mm": pytest.approx(30.0),
        "hidden_joints": 1}


def test_evaluate_poses_counts_left_right_collapse():
    from transfusion_pose.evaluate import evaluate_poses, markdown_table
    from transfusion_pose.skeleton import FLIP_PAIRS
    gt3 = np.zeros((17, 3))
    for r, l in FLIP_PAIRS:  # right joints at y = -0.1, left at +0.1: 20 cm apart
        gt3[r, 1], gt3[l, 1] = -0.1, 0.1
    collapsed = gt3.copy()
    r, l = FLIP_PAIRS[1]  # the knees: both on the right knee (2 of 6 pairs over two frames)
    collapsed[l] = collapsed[r] + [0.0, 0.04, 0.0]  # 4 cm apart: < 25 % of 20 cm
    swapped = gt3.copy()
    swapped[[r, l]] = swapped[[l, r]]  # a swap is an error, but not a collapse
    # the image: x = 100 * y (px), knees 20 px apart; in the view the left knee collapses
    # too, the ankles overlap (1 px apart: not counted)
    gt2, pred2 = gt3[:, :2] * 100.0, collapsed[:, :2] * 100.0
    r_ank, l_ank = FLIP_PAIRS[2]
    gt2[l_ank] = gt2[r_ank] + [0.0, 1.0]
    view_gt = {"c": {"joints_2d": gt2[:, ::-1].tolist()}}
    view_pred = {"c": {"joints_2d": pred2[:, ::-1].tolist()}}
    gt = {"frames": [{"id": 0, "joints_3d": gt3.tolist(), "views": view_gt},
                     {"id": 1, "joints_3d": gt3.tolist()}]}
    pred = {"frames": [{"id": 0, "joints_3d": collapsed.tolist(), "views": view_pred},
                       {"id": 1, "joints_3d": swapped.tolist()}]}
    m = evaluate_poses(pred, gt, 6.4)
    assert m["lr_collapse"] == pytest.approx(1 / 12)
    assert m["lr_pairs_2d"] == 5 and m["lr_collapse_2d"] == pytest.approx(1 / 5)
    # the collapsed left knee is 160 mm off, the swapped knees 200 mm: 3 of 34 joints gross
    assert m["gross_joints"] == pytest.approx(3 / 34)
    assert m["gross_per_joint"][l] == pytest.approx(1.0) and m["gross_per_joint"][r] == 0.5
    assert m["gross_per_joint"][0] == 0.0
    assert markdown_table({"b": {"m": m}}).endswith(" | 8.3 | 8.8 |")


def test_robust_sample_substitutes_failing_indices():
    class Flaky(StubSampler):
        def sample(self, index):
            if index % 2 == 1 and index < train_data.SUBSTITUTE_OFFSET:
                raise ValueError("root behind camera")
            return super().sample(index)
    cache = train_data.SampleCache(None, Flaky(0, 32))
    good = train_data.robust_sample(cache, 2)
    sub = train_data.robust_sample(cache, 3)
    expect = StubSampler(0, 32).sample(3 + train_data.SUBSTITUTE_OFFSET)
    assert np.array_equal(sub["views"][0]["image"], expect["views"][0]["image"])
    assert np.array_equal(good["views"][1]["image"], StubSampler(0, 32).sample(2)["views"][1]["image"])


def test_evaluate_reuses_only_a_matching_run(tmp_path):
    from transfusion_pose.evaluate import reused_run
    out = tmp_path / "bench__m__part0.json"
    key = {"model": "/m.pt", "model_bytes": 10, "model_mtime": 1.0, "part": "/p", "crop": "gt"}
    assert reused_run(str(out), key) is None  # nothing there
    (tmp_path / "bench__m__part0.json.run").write_text(
        json.dumps({"key": key, "summary": {"mpjpe_mm": 5.0}, "wall_s": 2.0}))
    assert reused_run(str(out), key) is None  # the record without its pose file
    out.write_text("{}")
    assert reused_run(str(out), key)["summary"] == {"mpjpe_mm": 5.0}
    assert reused_run(str(out), dict(key, model_mtime=2.0)) is None  # the model was rewritten
    assert reused_run(str(out), dict(key, crop="feedback")) is None


def test_resume_warns_when_the_lr_would_rise():
    from types import SimpleNamespace
    args = SimpleNamespace(out="runs/x", steps=10000, decay_at=[0.8, 0.92])
    lam = engine.lr_lambda_factory(args.steps, args.decay_at, warmup_steps=200)
    # a run decayed twice (1e-5) resumed at step 2500 with 10000 steps: back to 1e-3
    warning = engine.lr_jump_warning(1e-5, 1e-3 * lam(2500), 2500, args)
    assert warning and "1e-05 to 0.001" in warning and "[8000, 9200]" in warning
    assert engine.lr_jump_warning(1e-3, 1e-3 * lam(2500), 2500, args) is None
    assert engine.lr_jump_warning(1e-3, 1e-4, 2500, args) is None  # lowering is fine


# ------------------------------------------------------------ data reuse, warm start, EMA, bf16
def test_reuse_schedule_shows_each_sample_reuse_times_never_twice_in_a_pass():
    assert [train_data.reuse_schedule(i, 1, 8) for i in range(5)] == [(i, 0) for i in range(5)]
    block, reuse = 8, 3
    slots = [train_data.reuse_schedule(i, reuse, block) for i in range(2 * block * reuse)]
    for window in range(2):
        chunk = slots[window * block * reuse:(window + 1) * block * reuse]
        for p in range(reuse):
            one_pass = chunk[p * block:(p + 1) * block]
            assert sorted(i for i, _ in one_pass) == list(range(window * block, (window + 1) * block))
            assert {q for _, q in one_pass} == {p}
    # pure function of the slot (a resumed run gets the same stream)
    assert train_data.reuse_schedule(37, reuse, block) == slots[37]


def test_photometric_jitter_changes_a_reused_view_only():
    sampler = StubSampler(2, 32)
    cache = train_data.SampleCache(None, sampler)
    first = train_data.reused_sample(cache, 4, 0)
    again = train_data.reused_sample(cache, 4, 1)
    assert np.array_equal(first["views"][0]["image"], sampler.sample(4)["views"][0]["image"])
    a, b = first["views"][1]["image"], again["views"][1]["image"]
    assert a.shape == b.shape and a.dtype == b.dtype == np.uint8 and not np.array_equal(a, b)
    assert np.array_equal(first["views"][1]["joints_2d"], again["views"][1]["joints_2d"])


def test_ema_moves_towards_the_weights():
    from transfusion_pose.model import TransFusion, TransFusionConfig
    model = TransFusion(TransFusionConfig(image_size=32, d_model=32, heads=2, layers=1, ffn=64))
    ema = engine.Ema(model, 0.75)
    before = ema.model.final_layer.bias.clone()
    with torch.no_grad():
        model.final_layer.bias.add_(4.0)
    ema.update(model)
    assert torch.allclose(ema.model.final_layer.bias, before + 1.0)  # 0.25 of the way
    with pytest.raises(ValueError, match="ema"):
        engine.Ema(model, 1.0)


def test_init_from_an_export_and_a_checkpoint(tmp_path):
    from transfusion_pose.export import export_torchscript
    from transfusion_pose.model import TransFusion, TransFusionConfig, randomize_weights
    cfg = TransFusionConfig(image_size=32, d_model=32, heads=2, layers=1, ffn=64)
    model = randomize_weights(TransFusion(cfg), 3).eval()
    path = str(tmp_path / "m.pt")
    export_torchscript(model, cfg, path, gpe_frame="pair")
    state = checkpoints.init_state(path, TransFusionConfig(**{**cfg.to_dict(), "dropout": 0.0}))
    assert all(torch.equal(state[k], v) for k, v in model.state_dict().items())
    torch.save({"model": model.state_dict(), "config": cfg.to_dict()}, str(tmp_path / "c.pt"))
    assert torch.equal(checkpoints.init_state(str(tmp_path / "c.pt"), cfg)["conv1.weight"],
                       model.conv1.weight)
    with pytest.raises(ValueError, match="another architecture.*d_model"):
        checkpoints.init_state(path, TransFusionConfig(image_size=32, d_model=64, heads=2,
                                                     layers=1, ffn=64))
    with pytest.raises(ValueError, match="does not exist"):
        checkpoints.init_state(str(tmp_path / "nope.pt"), cfg)
    assert checkpoints.saved_image_size(path) == 32
    assert checkpoints.saved_image_size(str(tmp_path / "c.pt")) == 32
    assert checkpoints.saved_image_size(str(tmp_path / "nope.pt")) is None
    # a larger crop: the same weights, and the model runs at the new size
    bigger = TransFusionConfig(**{**cfg.to_dict(), "image_size": 2 * cfg.image_size})
    state = checkpoints.init_state(path, bigger)
    assert all(torch.equal(state[k], v) for k, v in model.state_dict().items()
               if k != "pos_embedding")
    TransFusion(bigger).load_state_dict(state)
    assert state["pos_embedding"].shape[0] == 4 * model.pos_embedding.shape[0]


def test_init_from_another_variant(tmp_path):
    """The single-view baseline starts from the fusion model: every weight but the GPE
    projection carries over; the reverse leaves the projection at its initialisation."""
    from transfusion_pose.export import export_torchscript
    from transfusion_pose.model import TransFusion, TransFusionConfig, randomize_weights
    cfg = TransFusionConfig(image_size=32, d_model=32, heads=2, layers=1, ffn=64)
    fusion = randomize_weights(TransFusion(cfg), 3).eval()
    path = str(tmp_path / "m.pt")
    export_torchscript(fusion, cfg, path, gpe_frame="pair")
    single = TransFusion(TransFusionConfig(**{**cfg.to_dict(), "fusion": False, "gpe": "none"}))
    args = argparse.Namespace(init_from=path, init_backbone=None)
    checkpoints.initialise(single, args)
    for k, v in single.state_dict().items():
        assert torch.equal(v, fusion.state_dict()[k]), k
    state, dropped, fresh = checkpoints.carry_over(fusion.state_dict(), single)
    assert sorted(dropped) == ["pos_3d_linear.bias", "pos_3d_linear.weight"] and not fresh
    back = TransFusion(cfg)
    before = back.pos_3d_linear.weight.clone()
    torch.save({"model": single.state_dict(), "config": single.config.to_dict()},
               str(tmp_path / "s.pt"))
    checkpoints.initialise(back, argparse.Namespace(init_from=str(tmp_path / "s.pt"),
                                                    init_backbone=None))
    assert torch.equal(back.pos_3d_linear.weight, before)
    assert torch.equal(back.conv1.weight, fusion.conv1.weight)


def test_tiny_bf16_run_with_ema_reuse_and_init(tmp_path, monkeypatch):
    monkeypatch.setattr(train_data, "make_sampler", lambda seed, size, **kw: StubSampler(seed, size))
    first = str(tmp_path / "first")
    assert train_mod.main(TINY + ["--out", first, "--steps", "1", "--val-every", "0",
                                  "--cache-dir", str(tmp_path)]) == 0
    out = str(tmp_path / "run")
    assert TINY[:2] == ["--image-size", "32"]  # left out: the --init-from model's size is taken
    assert train_mod.main(TINY[2:] + ["--out", out, "--steps", "2", "--val-every", "2",
                                  "--precision", "bf16", "--ema", "0.5", "--reuse", "2",
                                  "--init-from", os.path.join(first, "model_latest.pt"),
                                  "--cache-dir", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(os.path.join(out, "train.csv"))))
    assert [int(r["step"]) for r in rows] == [1, 2] and all(np.isfinite(float(r["loss"])) for r in rows)
    ck = checkpoints.load_checkpoint(checkpoints.checkpoint_paths(os.path.join(out, "checkpoints"))[-1])
    assert "ema" in ck and ck["args"]["precision"] == "bf16" and ck["args"]["image_size"] == 32
    assert all(v.dtype != torch.bfloat16 for v in ck["model"].values())  # fp32 master weights
    from transfusion_pose.export import load_exported
    assert load_exported(os.path.join(out, "model_latest.pt"))[1]["provenance"]["step"] == 2


def test_benchmark_prints_one_json_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(train_data, "make_sampler", lambda seed, size, **kw: StubSampler(seed, size))
    assert train_mod.main(TINY + ["--out", str(tmp_path / "b"), "--benchmark", "2",
                                  "--precision", "fp32"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("fp32_pairs_per_s", "fast_pairs_per_s", "ratio", "data_wait_pct"):
        assert result[key] >= 0, key
    assert result["ratio"] == pytest.approx(result["fast_pairs_per_s"] / result["fp32_pairs_per_s"],
                                            rel=0.01)


def test_a_stopped_run_with_a_data_worker_exits(tmp_path):
    """SIGTERM (a stop of the long run): the run checkpoints and exits, its data worker with it.
    The worker ignores SIGTERM, which only the main process acts on, so multiprocessing's exit
    handler (terminate, then join) used to wait for it forever."""
    repo = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
    out = tmp_path / "run"
    cmd = [sys.executable, os.path.join(repo, "scripts", "train.py")] + TINY + [
        "--workers", "1", "--out", str(out), "--steps", "100000", "--ckpt-every", "100000",
        "--val-every", "1", "--ema", "0.9", "--cache-dir", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        log = out / "train.csv"
        for _ in range(600):  # the first logged step (a hang guard, not a speed bound)
            if log.is_file() and len(log.read_text().splitlines()) > 2:
                break
            assert proc.poll() is None, proc.communicate()[0]
            time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        try:
            text = proc.communicate(timeout=120)[0]
        except subprocess.TimeoutExpired:
            pytest.fail("train.py did not exit after SIGTERM: its data worker was left waiting")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, text
    assert "stopped by signal 15" in text
    ckpts = checkpoints.checkpoint_paths(str(out / "checkpoints"))
    assert ckpts and checkpoints.load_checkpoint(ckpts[-1])["step"] >= 2
    assert (out / "model_latest.pt").is_file()


def test_the_stream_draws_gesture_poses_when_asked():
    from types import SimpleNamespace
    args = SimpleNamespace(seed=3, image_size=32, scale_jitter=0.0, shift_jitter=0.0,
                           sample_cache="", channels=20, supervise_all_channels=False, reuse=1,
                           batch_size=1, mirror=False, gpe_frame="pair", gestures=0.0)
    plain = next(iter(train_data.PairStream(args, 0)))
    again = next(iter(train_data.PairStream(args, 0)))
    args.gestures = 1.0
    gestures = next(iter(train_data.PairStream(args, 0)))
    assert torch.equal(plain["joints_crop"], again["joints_crop"])  # a function of the step
    assert not torch.allclose(plain["joints_crop"], gestures["joints_crop"])


def test_the_stream_makes_unbiased_targets_when_asked():
    from types import SimpleNamespace
    args = SimpleNamespace(seed=3, image_size=32, scale_jitter=0.0, shift_jitter=0.0,
                           sample_cache="", channels=20, supervise_all_channels=False, reuse=1,
                           batch_size=1, mirror=False, gpe_frame="pair", gestures=0.0)
    plain = next(iter(train_data.PairStream(args, 0)))
    args.unbiased_targets = True
    unbiased = next(iter(train_data.PairStream(args, 0)))
    assert torch.equal(plain["joints_crop"], unbiased["joints_crop"])  # the same pairs
    sup = supervised_channels()
    for v in range(2):
        joints = unbiased["joints_crop"][0, v].numpy()
        for flag, batch in ((False, plain), (True, unbiased)):
            target, _ = heatmap_targets(joints, 32, supervised=sup, unbiased=flag)
            assert np.allclose(batch["target"][0, v].numpy(), target)
    assert not torch.allclose(plain["target"], unbiased["target"])
