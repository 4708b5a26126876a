"""Data sets (datasets.py): a few synthetic 4-view frames written by this test as H36M-Toolbox
records (pickles + images) and in the offline layout give, through the loaders, the crops, GPE
rays and targets of the synthetic sampler's path for the same frames; the official grouping
rules; protocols; and train.py / evaluate.py end to end on the fixtures."""
import json
import os
import pickle

import cv2
import numpy as np
import pytest
import torch

from transfusion_pose import datasets, train_data
from transfusion_pose.crop import Crop
from transfusion_pose.rig import load_rig, rig_from_models
from transfusion_pose.skeleton import UNION_TO_H36M
from transfusion_pose.synth.dataset import DatasetWriter
from transfusion_pose.synth.sample import (FrameRenderer, capture_area, crop_from_root,
                                           random_poses, sample_world)
from transfusion_pose.targets import supervised_channels

REPO = datasets.REPO
SIZE = 32           # network crop of the fixtures
SCALE = 0.16        # H36M's 1000 px cameras at 160 px
FRAMES = 3


@pytest.fixture(scope="module")
def synth():
    """(rig, frames): FRAMES random poses on the shrunk H36M S9 rig, every joint in every image."""
    full = load_rig(os.path.join(REPO, "config", "rigs", "h36m_s9.yaml"))
    rig = rig_from_models([m.scaled(SCALE) for m in full.models()], full.pairs)
    rng = np.random.default_rng(3)
    centre, _ = capture_area(rig)
    world = sample_world(rng, rig, occluders=0, person_xy=centre, area_radius=0.3)
    renderer = FrameRenderer(world)
    frames = [renderer.render(p, rng) for p in random_poses(rng, world, FRAMES)]
    for f in frames:
        for m in rig.models():
            assert m.in_image(f["views"][m.name]["joints_2d"]).all()  # joints_vis = 1 everywhere
    return rig, frames


def h36m_record(model, frame, subject, action, subaction, image_id, camera_id, image_name):
    """One view as H36M-Toolbox writes it (mm, camera centre T, scalar intrinsics in arrays)."""
    view = frame["views"][model.name]
    center, side = crop_from_root(model, frame["body"].root)
    D = model.D
    joints_cam = model.world_to_camera(frame["joints_3d_h36m"]) * 1000.0  # H36M-Toolbox: mm, camera
    return {"image": image_name, "joints_2d": view["joints_2d"][UNION_TO_H36M],
            "joints_3d": joints_cam, "joints_3d_camera": joints_cam, "joints_vis": np.ones((17, 3)),
            "center": center, "scale": np.array([side, side]) / 200.0,
            "camera": {"R": model.R, "T": model.C.reshape(3, 1) * 1000.0,
                       "fx": np.array([model.fx]), "fy": np.array([model.fy]),
                       "cx": np.array([model.cx]), "cy": np.array([model.cy]),
                       "k": np.array([D[0], D[1], D[4]]).reshape(3, 1),
                       "p": np.array([D[2], D[3]]).reshape(2, 1)},
            "subject": subject, "action": action, "subaction": subaction, "image_id": image_id,
            "camera_id": camera_id, "source": "h36m"}


def write_h36m(root, rig, frames, split, subject, action=2, subaction=1, cameras=4):
    """Records (and PNG images) of `frames` for one sequence; returns the records."""
    records = []
    for i, frame in enumerate(frames):
        for c, model in enumerate(rig.models()[:cameras]):
            seq = f"s_{subject:02d}_act_{action:02d}_subact_{subaction:02d}_ca_{c + 1:02d}"
            name = f"{seq}/{seq}_{i + 1:06d}.png"
            path = os.path.join(root, "h36m", "images", name)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            assert cv2.imwrite(path, frame["views"][model.name]["image"])
            records.append(h36m_record(model, frame, subject, action, subaction, i + 1, c, name))
    return records


@pytest.fixture(scope="module")
def h36m_root(synth, tmp_path_factory):
    """S1 in h36m_train.pkl; S9 in h36m_validation.pkl, plus a damaged S9 sequence and an
    incomplete (3-view) S11 sequence, which the loader must drop."""
    rig, frames = synth
    root = str(tmp_path_factory.mktemp("h36m"))
    train = write_h36m(root, rig, frames, "train", 1)
    val = (write_h36m(root, rig, frames, "validation", 9)
           + write_h36m(root, rig, frames[:1], "validation", 9, action=5, subaction=2)
           + write_h36m(root, rig, frames[:1], "validation", 11, cameras=3))
    os.makedirs(os.path.join(root, "h36m", "annot"))
    for split, recs in (("train", train), ("validation", val)):
        with open(os.path.join(root, "h36m", "annot", f"h36m_{split}.pkl"), "wb") as f:
            pickle.dump(recs, f)
    return root


@pytest.fixture(scope="module")
def offline_root(synth, tmp_path_factory):
    rig, frames = synth
    root = str(tmp_path_factory.mktemp("offline") / "part0")
    with DatasetWriter(root, rig) as writer:
        for i, f in enumerate(frames):
            writer.add(i, float(i), f)
    return root


def reference_example(rig, frame, pair, root=None):
    """The synthetic sampler's path: its crop rule around the root, the crop cut from the
    frame, make_example on the renderer's union-20 joints."""
    views = []
    for name in pair:
        model = rig.camera(name).model
        center, side = crop_from_root(model, frame["body"].root if root is None else root)
        v = frame["views"][name]
        views.append({"image": Crop(center, side, SIZE).warp(v["image"]), "camera": model,
                      "crop": (center, side), "joints_image": v["joints_2d"],
                      "visible": v["visible"]})
    return train_data.make_example(views, SIZE, "pair", supervised_channels())


def assert_same_example(got, want):
    assert np.array_equal(got.images, want.images)                 # the same crop pixels
    assert np.allclose(got.rays, want.rays, atol=1e-6, rtol=0)
    assert np.allclose(got.rays_world, want.rays_world, atol=1e-6, rtol=0)
    assert np.allclose(got.centres, want.centres, atol=1e-6, rtol=0)
    assert np.array_equal(got.target, want.target)                 # exact
    assert np.array_equal(got.weight, want.weight)
    h = UNION_TO_H36M
    assert np.allclose(got.joints_crop[:, h], want.joints_crop[:, h], atol=1e-3)


def test_h36m_loader_gives_the_sampler_crops_rays_and_targets(synth, h36m_root):
    rig, frames = synth
    ds = datasets.H36MToolboxPairs(h36m_root, "train", [1], image_size=SIZE, every=1)
    assert len(ds) == FRAMES * 2  # groups x the official pairs (cam1, cam3), (cam2, cam4)
    for i in range(len(ds)):
        views = ds.views(i)
        pair = datasets.OFFICIAL_PAIRS[i % 2]
        f = frames[i // 2]
        for v, name in zip(views, pair):
            center, side = crop_from_root(rig.camera(name).model, f["body"].root)
            assert np.allclose(v["crop"].center, center, atol=1e-9)
            assert v["crop"].side == pytest.approx(side, rel=1e-12)
            assert v["camera"].name == name and v["joint_weight"][UNION_TO_H36M].all()
            assert not v["joint_weight"][[8, 10, 13]].any()  # channels H36M lacks (do_mapping)
        ex = train_data.make_example(views, SIZE, "pair", supervised_channels())
        assert_same_example(ex, reference_example(rig, f, pair))


def test_h36m_joints_vis_is_the_target_weight(h36m_root):
    ds = datasets.H36MToolboxPairs(h36m_root, "train", [1], image_size=SIZE, every=1)
    ds.records[ds.groups[0][0]]["joints_vis"][3] = 0  # cam1, H36M joint 3 (r_ankle)
    ex = train_data.make_example(ds.views(0), SIZE, "pair", supervised_channels())
    assert ex.weight[0, UNION_TO_H36M[3]] == 0 and not ex.target[0, UNION_TO_H36M[3]].any()
    assert ex.weight[1, UNION_TO_H36M[3]] == 1


def test_h36m_grouping_rules(h36m_root):
    records, _ = datasets.h36m_annotation(h36m_root, "validation")
    # complete groups only, the damaged S9 Greeting-2 (action 5, subaction 2) dropped
    assert len(datasets.h36m_groups(records, [9, 11], 1)) == FRAMES
    assert len(datasets.h36m_groups(records, [11], 1)) == 0
    assert datasets.is_damaged(dict(subject=9, action=10, subaction=2))
    assert not datasets.is_damaged(dict(subject=11, action=5, subaction=2))
    assert datasets.h36m_groups(records, [9], 2) == datasets.h36m_groups(records, [9], 1)[::2]
    # the official strides: every 5th group in training, every 64th in test
    assert len(datasets.H36MToolboxPairs(h36m_root, "train", [1]).groups) == 1
    assert len(datasets.H36MToolboxPairs(h36m_root, "validation", [9, 11]).groups) == 1
    with pytest.raises(ValueError, match="no annot/h36m_train.pkl"):
        datasets.h36m_annotation(os.path.dirname(h36m_root), "train")


def test_offline_loader_gives_the_sampler_crops_rays_and_targets(synth, offline_root):
    rig, frames = synth
    ds = datasets.OfflinePairs(offline_root, SIZE)
    assert len(ds) == FRAMES * len(rig.pairs)
    for i in range(len(ds)):
        k, f, a, b = ds.items[i]
        ex = train_data.make_example(ds.views(i), SIZE, "pair", supervised_channels())
        root = np.round(frames[f]["joints_3d_h36m"][0], 6)  # gt.json keeps micrometres
        assert_same_example(ex, reference_example(rig, frames[f], (a, b), root))


def test_h36m_to_offline_round_trip(synth, h36m_root, tmp_path):
    rig, frames = synth
    ds = datasets.H36MToolboxPairs(h36m_root, "validation", [9, 11], image_size=SIZE, every=1)
    folders = datasets.h36m_to_offline(ds, str(tmp_path), progress=False)
    assert [os.path.basename(f) for f in folders] == ["S9"]
    back = datasets.OfflinePairs(folders[0], SIZE)
    assert len(back) == len(ds)
    gt = json.load(open(os.path.join(folders[0], "gt.json")))
    assert [f["id"] for f in gt["frames"]] == [f"02_01_{i + 1:06d}" for i in range(FRAMES)]
    # the world joints, from the records' camera-frame joints_3d_camera (the official evaluation)
    assert np.allclose(gt["frames"][1]["joints_3d"], frames[1]["joints_3d_h36m"], atol=1e-9)
    with pytest.raises(ValueError, match="lacks joints_3d_camera"):
        datasets.h36m_world_joints({"image": "x.jpg", "camera": {}, "joints_3d": np.zeros((17, 3))})
    out_rig = load_rig(os.path.join(folders[0], "rig.yaml"))
    assert out_rig.pairs == [("cam1", "cam3"), ("cam2", "cam4")]
    for m, want in zip(out_rig.models(), rig.models()):
        assert np.allclose(m.K, want.K) and np.allclose(m.C, want.C) and np.allclose(m.D, want.D)
        image = cv2.imread(os.path.join(folders[0], m.name, gt["frames"][0]["id"] + ".png"))
        assert (m.width, m.height) == (image.shape[1], image.shape[0])  # offline_pipeline checks it
    for i in range(len(ds)):  # the same view pairs, through the GT root box of offline_pipeline
        a = train_data.make_example(ds.views(i), SIZE, "world", supervised_channels())
        b = train_data.make_example(back.views(i), SIZE, "world", supervised_channels())
        assert np.array_equal(a.images, b.images) and np.array_equal(a.target, b.target)
        assert np.allclose(a.rays, b.rays, atol=1e-6)


def test_protocol_defaults_overrides_and_refusals(tmp_path):
    from transfusion_pose.train import build_parser
    args, protocol = datasets.parse_with_protocol(build_parser(), ["--dataset", "h36m"])
    assert protocol["train_subjects"] == [1, 5, 6, 7, 8] and protocol["test_subjects"] == [9, 11]
    assert protocol["pairs"] == [["cam1", "cam3"], ["cam2", "cam4"]]
    assert (args.image_size, args.lr, args.epochs, args.lr_decay_epochs) == (256, 1e-3, 20, [10, 15])
    assert args.variant == "fusion_gpe_world"  # world-frame GPE, the official
    args, _ = datasets.parse_with_protocol(build_parser(), ["--dataset", "h36m", "--image-size", "64"])
    assert args.image_size == 64  # explicit flags win
    bad = tmp_path / "rot.yaml"
    bad.write_text("dataset: h36m\naugmentation: {rotation_factor: 30}\n")
    with pytest.raises(ValueError, match="augmentation.rotation_factor = 30 is not implemented"):
        datasets.parse_with_protocol(build_parser(), ["--protocol", str(bad)])
    bad.write_text("dataset: h36m\nmixup: true\n")
    with pytest.raises(ValueError, match="unknown keys \\['mixup'\\]"):
        datasets.parse_with_protocol(build_parser(), ["--protocol", str(bad)])
    with pytest.raises(ValueError, match="h36m protocol, not for --dataset offline"):
        datasets.parse_with_protocol(build_parser(), ["--dataset", "offline", "--protocol",
                                                      datasets.DEFAULT_PROTOCOLS["h36m"]])


TINY = ["--image-size", str(SIZE), "--d-model", "32", "--heads", "2", "--layers", "1", "--ffn", "64",
        "--batch-size", "2", "--workers", "0", "--threads", "1", "--export-every", "0",
        "--no-progress", "--warmup-steps", "0", "--log-every", "1", "--precision", "fp32"]


def train_csv(out):
    import csv
    return list(csv.DictReader(open(os.path.join(out, "train.csv"))))


def test_train_on_h36m_and_offline_end_to_end(h36m_root, offline_root, tmp_path):
    from transfusion_pose import train
    out = str(tmp_path / "h36m")
    # the protocol's 20 epochs of 1 group x 2 pairs would be 20 steps: 2 epochs here
    assert train.main(TINY + ["--dataset", "h36m", "--root", h36m_root, "--out", out,
                              "--epochs", "2", "--val-every", "2", "--val-pairs", "2"]) == 0
    rows = train_csv(out)
    assert [int(r["step"]) for r in rows] == [1, 2] and all(np.isfinite(float(r["loss"])) for r in rows)
    assert os.path.isfile(os.path.join(out, "model_best.pt"))
    args = json.load(open(os.path.join(out, "args.json")))
    assert args["variant"] == "fusion_gpe_world" and args["decay_at"] == [5.0, 7.5]
    out = str(tmp_path / "offline")
    assert train.main(TINY + ["--dataset", "offline", "--root", offline_root, "--val-root", offline_root,
                              "--out", out, "--steps", "2", "--val-every", "2", "--val-pairs", "2"]) == 0
    assert [int(r["step"]) for r in train_csv(out)] == [1, 2]
    # resumes from its checkpoint like a synthetic run
    assert train.main(TINY + ["--dataset", "offline", "--root", offline_root, "--out", out,
                              "--steps", "3", "--val-every", "0", "--resume"]) == 0
    assert [int(r["step"]) for r in train_csv(out)] == [1, 2, 3]
    with pytest.raises(ValueError, match="--root: --dataset offline needs"):
        train.main(["--dataset", "offline", "--out", out])
    with pytest.raises(ValueError, match="--root, --epochs: only with --dataset h36m or offline"):
        train.main(["--root", offline_root, "--epochs", "1", "--out", out])
    with pytest.raises(ValueError, match="--gestures: only with --dataset synth"):
        train.main(["--dataset", "offline", "--root", offline_root, "--gestures", "0.2",
                    "--out", out])
    with pytest.raises(ValueError, match="--gestures: expected a share"):
        train.main(["--gestures", "2", "--out", out])


def test_dataset_stream_is_a_function_of_the_step(offline_root):
    from types import SimpleNamespace
    ds = datasets.OfflinePairs(offline_root, SIZE)
    args = SimpleNamespace(seed=0, batch_size=2, image_size=SIZE, gpe_frame="pair", channels=20,
                           supervise_all_channels=False)
    stream = train_data.DatasetStream(ds, args, 0)
    epoch = sorted(stream.item(s) for s in range(len(ds)))
    assert epoch == list(range(len(ds)))  # every pair once per epoch
    later = next(iter(train_data.DatasetStream(ds, args, 1)))
    it = iter(stream)
    next(it)
    assert torch.equal(next(it)["images"], later["images"])


def tiny_model(path):
    from transfusion_pose.export import export_torchscript
    from transfusion_pose.model import TransFusion, TransFusionConfig, randomize_weights
    config = TransFusionConfig(image_size=SIZE, d_model=32, heads=2, layers=1, ffn=64)
    export_torchscript(randomize_weights(TransFusion(config), 0).eval(), config, path, gpe_frame="world")
    return path


def test_evaluate_on_h36m_and_offline_through_the_pipeline(h36m_root, offline_root, tmp_path):
    from transfusion_pose import evaluate
    try:
        evaluate.find_binary(None, evaluate.PIPELINE_CANDIDATES, "offline_pipeline")
    except ValueError as exc:
        pytest.skip(str(exc))
    model = tiny_model(str(tmp_path / "tiny.pt"))
    for dataset, root, name in (("h36m", h36m_root, "h36m"), ("offline", offline_root, "offline")):
        out = tmp_path / f"eval_{dataset}"
        assert evaluate.main(["--models", model, "--dataset", dataset, "--root", root,
                              "--bench-dir", str(tmp_path / "bench"), "--out", str(out)]) == 0
        m = json.load(open(out / "results.json"))["results"][name]["tiny"]
        # h36m: the protocol's S9 + S11 test groups, every 64th: 1 frame here
        assert m["frames"] == (1 if dataset == "h36m" else FRAMES)
        assert np.isfinite(m["mpjpe_mm"]) and 0.0 <= m["jdr"] <= 1.0
        assert m["jdr_threshold_px"] == pytest.approx(evaluate.JDR_RADIUS_PX)  # any model size
        assert m["view_rule"] == ("official" if dataset == "h36m" else "weighted")  # the protocol's
        summary = m["pipeline_summaries"][0]  # the C++ summary of the same files
        assert m["mpjpe_mm"] == pytest.approx(summary["mpjpe_mm"], rel=1e-9)
        assert m["jdr"] == pytest.approx(summary["jdr"], rel=1e-9)
