"""--init-backbone (checkpoints.backbone_state): a torchvision-layout ResNet-50 state dict and a
TransPose-R-A3 checkpoint, both made here with random values, map onto TransFusion by key name:
every key of the file is loaded or listed by name, shapes are checked, errors name the keys."""
import os

import pytest
import torch

from transfusion_pose import checkpoints
from transfusion_pose.model import TransFusion, TransFusionConfig

RESNET50_STAGES = ((64, 3), (128, 4), (256, 6), (512, 3))  # (planes, blocks); expansion 4


def resnet50_state_dict(seed=0):
    """torchvision.models.resnet50().state_dict() key names and shapes, random values (torchvision
    is not a dependency; the layout is torchvision's Bottleneck ResNet)."""
    g = torch.Generator().manual_seed(seed)
    state = {}

    def bn(prefix, n):
        state.update({f"{prefix}.weight": torch.rand(n, generator=g) + 0.5,
                      f"{prefix}.bias": torch.randn(n, generator=g),
                      f"{prefix}.running_mean": torch.randn(n, generator=g),
                      f"{prefix}.running_var": torch.rand(n, generator=g) + 0.5,
                      f"{prefix}.num_batches_tracked": torch.tensor(7)})

    def conv(key, cout, cin, k):
        state[key] = torch.randn(cout, cin, k, k, generator=g) * 0.05

    conv("conv1.weight", 64, 3, 7)
    bn("bn1", 64)
    inplanes = 64
    for stage, (planes, blocks) in enumerate(RESNET50_STAGES, start=1):
        for b in range(blocks):
            p = f"layer{stage}.{b}"
            conv(f"{p}.conv1.weight", planes, inplanes, 1)
            bn(f"{p}.bn1", planes)
            conv(f"{p}.conv2.weight", planes, planes, 3)
            bn(f"{p}.bn2", planes)
            conv(f"{p}.conv3.weight", planes * 4, planes, 1)
            bn(f"{p}.bn3", planes * 4)
            if b == 0:
                conv(f"{p}.downsample.0.weight", planes * 4, inplanes, 1)
                bn(f"{p}.downsample.1", planes * 4)
            inplanes = planes * 4
    state["fc.weight"] = torch.randn(1000, 2048, generator=g)
    state["fc.bias"] = torch.randn(1000, generator=g)
    return state


def tiny_model():
    return TransFusion(TransFusionConfig(image_size=32, d_model=32, heads=2, layers=1, ffn=64))


def test_torchvision_resnet50_every_key_mapped_or_listed(tmp_path):
    state = resnet50_state_dict()
    assert len(state) == 320  # torchvision's resnet50 state dict has 320 entries
    path = str(tmp_path / "resnet50.pth")
    torch.save(state, path)
    model = tiny_model()
    loaded, report = checkpoints.backbone_state(path, model)
    kept = [k for k in state if k.startswith(("conv1.", "bn1.", "layer1.", "layer2."))]
    assert report["source"] == "torchvision"
    # stem 1 + 5, layer1 3 x 18 + 6 (downsample), layer2 4 x 18 + 6
    assert sorted(report["loaded"]) == sorted(kept) and len(kept) == 144
    assert report["unused"] == [k for k in state if k.startswith(("layer3.", "layer4.", "fc."))]
    assert set(report["loaded"]) | set(report["unused"]) == set(state)  # none ignored silently
    assert not set(report["loaded"]) & set(report["unused"])
    # every backbone key of the model comes from the file; the rest keeps its initialisation
    mine = model.state_dict()
    assert set(report["fresh"]) == set(mine) - set(kept)
    assert all(k.startswith(("reduce.", "global_encoder.", "deconv_layers.", "final_layer.",
                             "pos_embedding", "pos_3d_linear.")) for k in report["fresh"])
    result = model.load_state_dict(loaded, strict=False)
    assert not result.unexpected_keys
    after = model.state_dict()
    for k in kept:
        assert torch.equal(after[k], state[k]), k
    lines = checkpoints.backbone_report(path, report)
    assert "144 keys loaded" in lines[0] and "176 keys of the file are not used" in lines[1]
    assert "layer3.0.conv1.weight" in lines[1] and "layer4.2.bn3.running_var" in lines[1]
    assert "fc.weight" in lines[1] and "fc.bias" in lines[1]


def test_shape_mismatch_and_missing_keys_are_errors_naming_them(tmp_path):
    state = resnet50_state_dict()
    state["layer1.0.conv2.weight"] = torch.zeros(64, 64, 5, 5)
    state["bn1.bias"] = torch.zeros(32)
    path = str(tmp_path / "bad.pth")
    torch.save(state, path)
    with pytest.raises(ValueError) as err:
        checkpoints.backbone_state(path, tiny_model())
    assert "2 keys have other shapes" in str(err.value)
    assert "layer1.0.conv2.weight (64, 64, 5, 5) (this model (64, 64, 3, 3))" in str(err.value)
    assert "bn1.bias" in str(err.value)
    state = resnet50_state_dict()
    del state["layer2.3.bn3.running_var"]
    torch.save(state, path)
    with pytest.raises(ValueError, match="lacks backbone keys: layer2.3.bn3.running_var"):
        checkpoints.backbone_state(path, tiny_model())
    torch.save({"epoch": 3}, path)
    with pytest.raises(ValueError, match="holds no state dict of tensors"):
        checkpoints.backbone_state(path, tiny_model())


def test_transpose_r_a3_checkpoint_loads_encoder_and_head_lists_the_rest(tmp_path):
    # TransPose-R-A3 (COCO 256x192): the same module names, d 256, 3 layers, FFN 1024, 8 heads,
    # 17 output joints, a 2-D sine embedding for its 32 x 24 token grid; saved with DataParallel.
    a3 = TransFusionConfig(image_size=256, d_model=256, heads=8, layers=3, ffn=1024, channels=17,
                           gpe="none")
    theirs = TransFusion(a3).state_dict()
    theirs["pos_embedding"] = torch.zeros(32 * 24, 1, 256)
    path = str(tmp_path / "tp_r_256x192_enc3_d256_h1024_mh8.pth")
    torch.save({"state_dict": {"module." + k: v for k, v in theirs.items()}}, path)
    model = TransFusion(TransFusionConfig(image_size=64, d_model=256, heads=8, layers=3, ffn=1024))
    loaded, report = checkpoints.backbone_state(path, model)
    assert report["source"] == "transpose"
    assert sorted(report["unused"]) == sorted(["pos_embedding", "final_layer.weight", "final_layer.bias"])
    assert set(report["loaded"]) == set(theirs) - set(report["unused"])
    assert any(k.startswith("global_encoder.layers.2.") for k in report["loaded"])
    assert any(k.startswith("deconv_layers.") for k in report["loaded"])
    assert set(report["fresh"]) == {k for k in model.state_dict()
                                    if k.startswith(("pos_3d_linear.", "final_layer.", "pos_embedding"))}
    model.load_state_dict(loaded, strict=False)
    assert torch.equal(model.state_dict()["reduce.weight"], theirs["reduce.weight"])


def test_train_init_backbone_prints_what_it_did(tmp_path, capsys, monkeypatch):
    from transfusion_pose import train, train_data
    from test_train import StubSampler
    monkeypatch.setattr(train_data, "make_sampler", lambda seed, size, **kw: StubSampler(seed, size))
    path = str(tmp_path / "resnet50.pth")
    torch.save(resnet50_state_dict(), path)
    out = str(tmp_path / "run")
    assert train.main(["--image-size", "32", "--d-model", "32", "--heads", "2", "--layers", "1",
                       "--ffn", "64", "--batch-size", "2", "--workers", "0", "--threads", "1",
                       "--val-every", "0", "--export-every", "0", "--no-progress", "--steps", "1",
                       "--precision", "fp32", "--out", out, "--cache-dir", str(tmp_path),
                       "--init-backbone", path]) == 0
    text = capsys.readouterr().out
    assert "init-backbone: " + path + " (torchvision layout)" in text
    assert "not used by this architecture: layer3.0.conv1.weight" in text
    assert os.path.isfile(os.path.join(out, "model_latest.pt"))
    with pytest.raises(ValueError, match="either --init-from or --init-backbone"):
        train.main(["--init-backbone", path, "--init-from", path, "--out", out])
