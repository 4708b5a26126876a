"""Weight averaging of exported models: the average's tensors are the weighted means of the
members', the exported graph runs them, and models of another kind are refused."""
import pytest
import torch

from transfusion_pose.export import (example_inputs, export_torchscript, load_eager_from_export,
                                     load_exported)
from transfusion_pose.model import TransFusion, TransFusionConfig, randomize_weights
from transfusion_pose.weight_average import average_exports, main

CFG = TransFusionConfig(image_size=64)


def exported(tmp_path, name, seed, cfg=CFG, gpe_frame="pair", step=None):
    model = randomize_weights(TransFusion(cfg), seed).eval()
    for module in model.modules():  # trained-like batch counters (a random model has 0)
        if isinstance(module, torch.nn.BatchNorm2d):
            module.num_batches_tracked.fill_(1000 * seed)
    path = str(tmp_path / name)
    export_torchscript(model, cfg, path, gpe_frame=gpe_frame, provenance={"step": step})
    return path, model.state_dict()


def test_average_is_the_weighted_mean_and_runs(tmp_path):
    a, state_a = exported(tmp_path, "a.pt", 1, step=500)
    b, state_b = exported(tmp_path, "b.pt", 2, step=1000)
    out = str(tmp_path / "avg.pt")
    meta = average_exports([a, b], out, weights=[1.0, 3.0])
    got = load_eager_from_export(out)
    for k, v in got.state_dict().items():
        if v.is_floating_point():
            assert torch.allclose(v, 0.25 * state_a[k] + 0.75 * state_b[k], rtol=1e-5, atol=1e-6), k
        else:
            assert torch.equal(v, state_b[k]), k
    members = meta["provenance"]["weight_average_of"]
    assert [(m["file"], m["step"], m["weight"]) for m in members] == [("a.pt", 500, 1.0),
                                                                      ("b.pt", 1000, 3.0)]
    assert meta["gpe_frame"] == "pair" and meta["config"] == CFG.to_dict()
    module, loaded = load_exported(out)
    assert loaded == meta
    images, rays = example_inputs(CFG, seed=3)
    with torch.no_grad():
        heatmaps = module(images, rays)
        ref = got(images[None], rays[None])[0][0]
    assert (heatmaps - ref).abs().max().item() < 1e-4


def test_equal_weights_by_default_and_cli(tmp_path, capsys):
    a, state_a = exported(tmp_path, "a.pt", 1)
    b, state_b = exported(tmp_path, "b.pt", 2)
    out = str(tmp_path / "avg.pt")
    assert main(["--models", a, b, "--out", out]) == 0
    assert "average of 2 models" in capsys.readouterr().out
    got = load_eager_from_export(out).state_dict()
    key = next(k for k, v in got.items() if v.is_floating_point() and v.numel() > 1)
    assert torch.allclose(got[key], 0.5 * (state_a[key] + state_b[key]), rtol=1e-5, atol=1e-6)


def test_refuses_models_of_another_kind_and_bad_weights(tmp_path):
    a, _ = exported(tmp_path, "a.pt", 1)
    other, _ = exported(tmp_path, "world.pt", 2, gpe_frame="world")
    out = str(tmp_path / "avg.pt")
    with pytest.raises(ValueError, match="world.pt has another gpe_frame"):
        average_exports([a, other], out)
    with pytest.raises(ValueError, match="at least two"):
        average_exports([a], out)
    with pytest.raises(ValueError, match="weights"):
        average_exports([a, a], out, weights=[1.0])
    with pytest.raises(ValueError, match="weights"):
        average_exports([a, a], out, weights=[0.0, 0.0])
