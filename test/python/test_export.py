"""TorchScript export (metadata, reload, eager rebuild) and the official-checkpoint converter CLI."""
import os
import subprocess
import sys

import pytest
import torch

from transfusion_pose.export import (FORMAT_VERSION, example_inputs, export_torchscript,
                                     load_eager_from_export, load_exported)
from transfusion_pose.model import TransFusion, TransFusionConfig, randomize_weights
from transfusion_pose.skeleton import JOINTS, UNION_TO_H36M

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONVERTER = os.path.join(REPO, "scripts", "convert_checkpoint.py")


def seeded(cfg, seed=0):
    return randomize_weights(TransFusion(cfg), seed).eval()


def eager_pair(model, images, rays):
    with torch.no_grad():
        return model(images[None], rays[None])[0][0]


def run_converter(*args):
    env = dict(os.environ, MALLOC_MMAP_MAX_="0", MALLOC_TRIM_THRESHOLD_="4294967295")
    return subprocess.run([sys.executable, CONVERTER, *args], capture_output=True, text=True,
                          env=env, timeout=600)


@pytest.mark.parametrize("graph", ["reference", "fast"])
def test_export_reload_matches_eager(tmp_path, graph):
    cfg = TransFusionConfig(image_size=64)
    model = seeded(cfg, 1)
    path = str(tmp_path / "m.pt")
    meta = export_torchscript(model, cfg, path, gpe_frame="world", graph=graph,
                              provenance={"source": "test", "steps": 0})
    module, loaded = load_exported(path)
    assert loaded == meta
    images, rays = example_inputs(cfg, seed=7)
    with torch.no_grad():
        out = module(images, rays)
    ref = eager_pair(model, images, rays)
    assert tuple(out.shape) == (2, 20, 16, 16)
    if graph == "reference":
        assert torch.equal(out, ref)
    else:
        assert (out - ref).abs().max().item() < 1e-4
        assert torch.equal(out.flatten(2).argmax(-1), ref.flatten(2).argmax(-1))
    # frozen + optimised like the C++ runner does after loading
    opt = torch.jit.optimize_for_inference(torch.jit.freeze(module))
    with torch.no_grad():
        assert (opt(images, rays) - ref).abs().max().item() < 1e-4


def test_metadata_contents(tmp_path):
    cfg = TransFusionConfig(image_size=64, fusion=False, gpe="none")
    path = str(tmp_path / "m.pt")
    export_torchscript(seeded(cfg), cfg, path, gpe_frame="none", provenance={"data": "synthetic"})
    _, meta = load_exported(path)
    assert meta["format_version"] == FORMAT_VERSION == 1
    assert (meta["image_size"], meta["token_stride"], meta["heatmap_stride"]) == (64, 8, 4)
    assert meta["channels"] == 20
    assert meta["union_to_h36m"] == UNION_TO_H36M
    assert meta["joint_names"] == list(JOINTS)
    assert meta["color_order"] == "BGR"
    assert meta["mean"] == [0.485, 0.456, 0.406] and meta["std"] == [0.229, 0.224, 0.225]
    assert meta["gpe_frame"] == "none" and meta["fusion"] is False
    assert meta["config"] == cfg.to_dict()
    assert meta["provenance"]["data"] == "synthetic" and "exported_utc" in meta["provenance"]


def test_export_rejects_inconsistent_gpe_frame(tmp_path):
    cfg = TransFusionConfig(image_size=64)
    with pytest.raises(ValueError, match="gpe_frame"):
        export_torchscript(seeded(cfg), cfg, str(tmp_path / "m.pt"), gpe_frame="none")
    with pytest.raises(ValueError, match="gpe_frame"):
        export_torchscript(seeded(cfg), cfg, str(tmp_path / "m.pt"), gpe_frame="camera")
    with pytest.raises(ValueError, match="path"):
        load_exported(str(tmp_path / "missing.pt"))


def test_load_eager_from_export_rebuilds_weights(tmp_path):
    cfg = TransFusionConfig(image_size=64, attention="per_head")
    model = seeded(cfg, 2)
    path = str(tmp_path / "m.pt")
    export_torchscript(model, cfg, path, gpe_frame="pair")
    eager = load_eager_from_export(path)
    assert eager.config == cfg and not eager.training
    ref_state = model.state_dict()
    got_state = eager.state_dict()
    assert list(got_state) == list(ref_state)
    assert all(torch.equal(got_state[k], ref_state[k]) for k in ref_state)


def official_checkpoint(seed=3, image_size=64):
    """A state_dict in the official format (the released files hold exactly model.state_dict())."""
    return seeded(TransFusionConfig(image_size=image_size), seed).state_dict()


@pytest.mark.parametrize("layout", ["plain", "wrapped", "module_prefix", "wrapped_module_prefix"])
def test_convert_checkpoint_layouts(tmp_path, layout):
    state = official_checkpoint()
    if "module_prefix" in layout:
        state = {"module." + k: v for k, v in state.items()}
    obj = {"epoch": 20, "model": "multiview_transpose", "state_dict": state, "perf": 0.9} \
        if layout.startswith("wrapped") else state
    ckpt = tmp_path / "model_best.pth.tar"
    torch.save(obj, ckpt)
    out = tmp_path / "model.pt"
    res = run_converter("--checkpoint", str(ckpt), "--out", str(out), "--image-size", "64",
                        "--graph", "reference")
    assert res.returncode == 0, res.stderr
    module, meta = load_exported(str(out))
    assert meta["provenance"]["source"] == str(ckpt)
    assert meta["gpe_frame"] == "world" and meta["channels"] == 20
    source = TransFusion(TransFusionConfig(image_size=64)).eval()
    source.load_state_dict(official_checkpoint())
    images, rays = example_inputs(source.config, seed=11)
    with torch.no_grad():
        assert torch.equal(module(images, rays), eager_pair(source, images, rays))


def test_convert_official_256_checkpoint_at_smaller_size(tmp_path):
    # A 256-px checkpoint carries the 1024-token sine PE; a 64-px export regenerates it.
    state = official_checkpoint(seed=5, image_size=256)
    assert tuple(state["pos_embedding"].shape) == (1024, 1, 256)
    ckpt = tmp_path / "ckpt.pth"
    torch.save(state, ckpt)
    out = tmp_path / "model.pt"
    res = run_converter("--checkpoint", str(ckpt), "--out", str(out), "--image-size", "64")
    assert res.returncode == 0, res.stderr
    module, meta = load_exported(str(out))
    assert meta["image_size"] == 64 and meta["graph"] == "fast"
    source = TransFusion(TransFusionConfig(image_size=64)).eval()
    state64 = {k: v for k, v in state.items() if k != "pos_embedding"}
    source.load_state_dict(state64, strict=False)
    images, rays = example_inputs(source.config, seed=12)
    ref = eager_pair(source, images, rays)
    with torch.no_grad():
        out_t = module(images, rays)
    assert (out_t - ref).abs().max().item() < 1e-4
    assert torch.equal(out_t.flatten(2).argmax(-1), ref.flatten(2).argmax(-1))


def test_convert_rejects_bad_checkpoints(tmp_path):
    good = official_checkpoint()
    missing = dict(good)
    del missing["layer1.0.conv1.weight"]
    wrong = dict(good)
    wrong["reduce.weight"] = torch.zeros(256, 512, 3, 3)
    extra = dict(good)
    extra["pos_3d"] = torch.zeros(2, 64, 1, 256)  # learnable-PE ablation key
    cases = {"missing.pth": (missing, "layer1.0.conv1.weight"),
             "wrong.pth": (wrong, "reduce.weight"),
             "extra.pth": (extra, "pos_3d")}
    for name, (state, needle) in cases.items():
        torch.save(state, tmp_path / name)
    (tmp_path / "garbage.pth").write_bytes(b"\x00\x01 definitely not a checkpoint" * 10)
    torch.save({"epoch": 3}, tmp_path / "no_weights.pth")
    cases["garbage.pth"] = (None, "torch.load")
    cases["no_weights.pth"] = (None, "state_dict")
    cases["not_there.pth"] = (None, "not a file")
    for name, (_, needle) in cases.items():
        path = str(tmp_path / name)
        out = tmp_path / (name + ".pt")
        res = run_converter("--checkpoint", path, "--out", str(out), "--image-size", "64")
        assert res.returncode != 0, name
        assert path in res.stderr, res.stderr
        assert needle in res.stderr, res.stderr
        assert not out.exists()
