"""TransFusion model: official structure (keys, shapes, parameter count), PE, forward semantics."""
import os

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from transfusion_pose.model import (IMAGENET_MEAN, IMAGENET_STD, TransFusion, TransFusionConfig,
                                    count_flops, preprocess_crops, randomize_weights,
                                    sine_position_embedding)

# Official 256_fusion_enc3_GPE state_dict (reference Appendix): key, shape, dtype, in order.
OFFICIAL_STATE_DICT = """
pos_embedding                                            [1024, 1, 256] float32
conv1.weight                                             [64, 3, 7, 7] float32
bn1.weight                                               [64] float32
bn1.bias                                                 [64] float32
bn1.running_mean                                         [64] float32
bn1.running_var                                          [64] float32
bn1.num_batches_tracked                                  [] int64
layer1.0.conv1.weight                                    [64, 64, 1, 1] float32
layer1.0.bn1.weight                                      [64] float32
layer1.0.bn1.bias                                        [64] float32
layer1.0.bn1.running_mean                                [64] float32
layer1.0.bn1.running_var                                 [64] float32
layer1.0.bn1.num_batches_tracked                         [] int64
layer1.0.conv2.weight                                    [64, 64, 3, 3] float32
layer1.0.bn2.weight                                      [64] float32
layer1.0.bn2.bias                                        [64] float32
layer1.0.bn2.running_mean                                [64] float32
layer1.0.bn2.running_var                                 [64] float32
layer1.0.bn2.num_batches_tracked                         [] int64
layer1.0.conv3.weight                                    [256, 64, 1, 1] float32
layer1.0.bn3.weight                                      [256] float32
layer1.0.bn3.bias                                        [256] float32
layer1.0.bn3.running_mean                                [256] float32
layer1.0.bn3.running_var                                 [256] float32
layer1.0.bn3.num_batches_tracked                         [] int64
layer1.0.downsample.0.weight                             [256, 64, 1, 1] float32
layer1.0.downsample.1.weight                             [256] float32
layer1.0.downsample.1.bias                               [256] float32
layer1.0.downsample.1.running_mean                       [256] float32
layer1.0.downsample.1.running_var                        [256] float32
layer1.0.downsample.1.num_batches_tracked                [] int64
layer1.1.conv1.weight                                    [64, 256, 1, 1] float32
layer1.1.bn1.weight                                      [64] float32
layer1.1.bn1.bias                                        [64] float32
layer1.1.bn1.running_mean                                [64] float32
layer1.1.bn1.running_var                                 [64] float32
layer1.1.bn1.num_batches_tracked                         [] int64
layer1.1.conv2.weight                                    [64, 64, 3, 3] float32
layer1.1.bn2.weight                                      [64] float32
layer1.1.bn2.bias                                        [64] float32
layer1.1.bn2.running_mean                                [64] float32
layer1.1.bn2.running_var                                 [64] float32
layer1.1.bn2.num_batches_tracked                         [] int64
layer1.1.conv3.weight                                    [256, 64, 1, 1] float32
layer1.1.bn3.weight                                      [256] float32
layer1.1.bn3.bias                                        [256] float32
layer1.1.bn3.running_mean                                [256] float32
layer1.1.bn3.running_var                                 [256] float32
layer1.1.bn3.num_batches_tracked                         [] int64
layer1.2.conv1.weight                                    [64, 256, 1, 1] float32
layer1.2.bn1.weight                                      [64] float32
layer1.2.bn1.bias                                        [64] float32
layer1.2.bn1.running_mean                                [64] float32
layer1.2.bn1.running_var                                 [64] float32
layer1.2.bn1.num_batches_tracked                         [] int64
layer1.2.conv2.weight                                    [64, 64, 3, 3] float32
layer1.2.bn2.weight                                      [64] float32
layer1.2.bn2.bias                                        [64] float32
layer1.2.bn2.running_mean                                [64] float32
layer1.2.bn2.running_var                                 [64] float32
layer1.2.bn2.num_batches_tracked                         [] int64
layer1.2.conv3.weight                                    [256, 64, 1, 1] float32
layer1.2.bn3.weight                                      [256] float32
layer1.2.bn3.bias                                        [256] float32
layer1.2.bn3.running_mean                                [256] float32
layer1.2.bn3.running_var                                 [256] float32
layer1.2.bn3.num_batches_tracked                         [] int64
layer2.0.conv1.weight                                    [128, 256, 1, 1] float32
layer2.0.bn1.weight                                      [128] float32
layer2.0.bn1.bias                                        [128] float32
layer2.0.bn1.running_mean                                [128] float32
layer2.0.bn1.running_var                                 [128] float32
layer2.0.bn1.num_batches_tracked                         [] int64
layer2.0.conv2.weight                                    [128, 128, 3, 3] float32
layer2.0.bn2.weight                                      [128] float32
layer2.0.bn2.bias                                        [128] float32
layer2.0.bn2.running_mean                                [128] float32
layer2.0.bn2.running_var                                 [128] float32
layer2.0.bn2.num_batches_tracked                         [] int64
layer2.0.conv3.weight                                    [512, 128, 1, 1] float32
layer2.0.bn3.weight                                      [512] float32
layer2.0.bn3.bias                                        [512] float32
layer2.0.bn3.running_mean                                [512] float32
layer2.0.bn3.running_var                                 [512] float32
layer2.0.bn3.num_batches_tracked                         [] int64
layer2.0.downsample.0.weight                             [512, 256, 1, 1] float32
layer2.0.downsample.1.weight                             [512] float32
layer2.0.downsample.1.bias                               [512] float32
layer2.0.downsample.1.running_mean                       [512] float32
layer2.0.downsample.1.running_var                        [512] float32
layer2.0.downsample.1.num_batches_tracked                [] int64
layer2.1.conv1.weight                                    [128, 512, 1, 1] float32
layer2.1.bn1.weight                                      [128] float32
layer2.1.bn1.bias                                        [128] float32
layer2.1.bn1.running_mean                                [128] float32
layer2.1.bn1.running_var                                 [128] float32
layer2.1.bn1.num_batches_tracked                         [] int64
layer2.1.conv2.weight                                    [128, 128, 3, 3] float32
layer2.1.bn2.weight                                      [128] float32
layer2.1.bn2.bias                                        [128] float32
layer2.1.bn2.running_mean                                [128] float32
layer2.1.bn2.running_var                                 [128] float32
layer2.1.bn2.num_batches_tracked                         [] int64
layer2.1.conv3.weight                                    [512, 128, 1, 1] float32
layer2.1.bn3.weight                                      [512] float32
layer2.1.bn3.bias                                        [512] float32
layer2.1.bn3.running_mean                                [512] float32
layer2.1.bn3.running_var                                 [512] float32
layer2.1.bn3.num_batches_tracked                         [] int64
layer2.2.conv1.weight                                    [128, 512, 1, 1] float32
layer2.2.bn1.weight                                      [128] float32
layer2.2.bn1.bias                                        [128] float32
layer2.2.bn1.running_mean                                [128] float32
layer2.2.bn1.running_var                                 [128] float32
layer2.2.bn1.num_batches_tracked                         [] int64
layer2.2.conv2.weight                                    [128, 128, 3, 3] float32
layer2.2.bn2.weight                                      [128] float32
layer2.2.bn2.bias                                        [128] float32
layer2.2.bn2.running_mean                                [128] float32
layer2.2.bn2.running_var                                 [128] float32
layer2.2.bn2.num_batches_tracked                         [] int64
layer2.2.conv3.weight                                    [512, 128, 1, 1] float32
layer2.2.bn3.weight                                      [512] float32
layer2.2.bn3.bias                                        [512] float32
layer2.2.bn3.running_mean                                [512] float32
layer2.2.bn3.running_var                                 [512] float32
layer2.2.bn3.num_batches_tracked                         [] int64
layer2.3.conv1.weight                                    [128, 512, 1, 1] float32
layer2.3.bn1.weight                                      [128] float32
layer2.3.bn1.bias                                        [128] float32
layer2.3.bn1.running_mean                                [128] float32
layer2.3.bn1.running_var                                 [128] float32
layer2.3.bn1.num_batches_tracked                         [] int64
layer2.3.conv2.weight                                    [128, 128, 3, 3] float32
layer2.3.bn2.weight                                      [128] float32
layer2.3.bn2.bias                                        [128] float32
layer2.3.bn2.running_mean                                [128] float32
layer2.3.bn2.running_var                                 [128] float32
layer2.3.bn2.num_batches_tracked                         [] int64
layer2.3.conv3.weight                                    [512, 128, 1, 1] float32
layer2.3.bn3.weight                                      [512] float32
layer2.3.bn3.bias                                        [512] float32
layer2.3.bn3.running_mean                                [512] float32
layer2.3.bn3.running_var                                 [512] float32
layer2.3.bn3.num_batches_tracked                         [] int64
reduce.weight                                            [256, 512, 1, 1] float32
pos_3d_linear.weight                                     [256, 3] float32
pos_3d_linear.bias                                       [256] float32
global_encoder.layers.0.self_attn.in_proj_weight         [768, 256] float32
global_encoder.layers.0.self_attn.in_proj_bias           [768] float32
global_encoder.layers.0.self_attn.out_proj.weight        [256, 256] float32
global_encoder.layers.0.self_attn.out_proj.bias          [256] float32
global_encoder.layers.0.linear1.weight                   [1024, 256] float32
global_encoder.layers.0.linear1.bias                     [1024] float32
global_encoder.layers.0.linear2.weight                   [256, 1024] float32
global_encoder.layers.0.linear2.bias                     [256] float32
global_encoder.layers.0.norm1.weight                     [256] float32
global_encoder.layers.0.norm1.bias                       [256] float32
global_encoder.layers.0.norm2.weight                     [256] float32
global_encoder.layers.0.norm2.bias                       [256] float32
global_encoder.layers.1.self_attn.in_proj_weight         [768, 256] float32
global_encoder.layers.1.self_attn.in_proj_bias           [768] float32
global_encoder.layers.1.self_attn.out_proj.weight        [256, 256] float32
global_encoder.layers.1.self_attn.out_proj.bias          [256] float32
global_encoder.layers.1.linear1.weight                   [1024, 256] float32
global_encoder.layers.1.linear1.bias                     [1024] float32
global_encoder.layers.1.linear2.weight                   [256, 1024] float32
global_encoder.layers.1.linear2.bias                     [256] float32
global_encoder.layers.1.norm1.weight                     [256] float32
global_encoder.layers.1.norm1.bias                       [256] float32
global_encoder.layers.1.norm2.weight                     [256] float32
global_encoder.layers.1.norm2.bias                       [256] float32
global_encoder.layers.2.self_attn.in_proj_weight         [768, 256] float32
global_encoder.layers.2.self_attn.in_proj_bias           [768] float32
global_encoder.layers.2.self_attn.out_proj.weight        [256, 256] float32
global_encoder.layers.2.self_attn.out_proj.bias          [256] float32
global_encoder.layers.2.linear1.weight                   [1024, 256] float32
global_encoder.layers.2.linear1.bias                     [1024] float32
global_encoder.layers.2.linear2.weight                   [256, 1024] float32
global_encoder.layers.2.linear2.bias                     [256] float32
global_encoder.layers.2.norm1.weight                     [256] float32
global_encoder.layers.2.norm1.bias                       [256] float32
global_encoder.layers.2.norm2.weight                     [256] float32
global_encoder.layers.2.norm2.bias                       [256] float32
deconv_layers.0.weight                                   [256, 256, 4, 4] float32
deconv_layers.1.weight                                   [256] float32
deconv_layers.1.bias                                     [256] float32
deconv_layers.1.running_mean                             [256] float32
deconv_layers.1.running_var                              [256] float32
deconv_layers.1.num_batches_tracked                      [] int64
final_layer.weight                                       [20, 256, 1, 1] float32
final_layer.bias                                         [20] float32
"""


def official_listing():
    rows = []
    for line in OFFICIAL_STATE_DICT.strip().splitlines():
        key, rest = line.split(None, 1)
        shape, dtype = rest.rsplit(None, 1)
        dims = [int(x) for x in shape.strip("[]").split(",") if x.strip()]
        rows.append((key, dims, dtype))
    return rows


def small_model(seed=0, **overrides):
    cfg = TransFusionConfig(image_size=64, **overrides)
    return randomize_weights(TransFusion(cfg), seed).eval()


def inputs(cfg, batch=1, seed=0):
    gen = torch.Generator().manual_seed(seed)
    images = torch.randn(batch, 2, 3, cfg.image_size, cfg.image_size, generator=gen)
    rays = torch.randn(batch, 2, cfg.tokens_per_view, 3, generator=gen)
    return images, rays / rays.norm(dim=-1, keepdim=True)


def test_official_state_dict_keys_shapes_and_order():
    model = TransFusion(TransFusionConfig())
    state = model.state_dict()
    expected = official_listing()
    assert len(expected) == 192
    got = [(k, list(v.shape), str(v.dtype).replace("torch.", "")) for k, v in state.items()]
    assert got == expected


def test_official_parameter_counts():
    model = TransFusion(TransFusionConfig())
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    assert trainable == 5_000_532
    assert not model.pos_embedding.requires_grad
    floats = sum(v.numel() for v in model.state_dict().values() if v.dtype == torch.float32)
    assert floats == 5_273_300
    assert sum(1 for v in model.state_dict().values() if v.dtype == torch.int64) == 25


def test_sine_position_embedding_reference_values():
    pe = TransFusion(TransFusionConfig()).pos_embedding
    assert tuple(pe.shape) == (1024, 1, 256)
    t = 3 * 32 + 5  # row 3, column 5
    assert pe[t, 0, 0].item() == pytest.approx(0.70711, abs=1e-5)    # sin(4/32 * 2pi), y
    assert pe[t, 0, 128].item() == pytest.approx(0.92388, abs=1e-5)  # sin(6/32 * 2pi), x
    assert pe[t, 0, 1].item() == pytest.approx(np.cos(4 / 32 * 2 * np.pi), abs=1e-5)
    # channel pair (2i, 2i+1) shares frequency 10000^(2i/128)
    y = 4 / 32 * 2 * np.pi
    assert pe[t, 0, 10].item() == pytest.approx(np.sin(y / 10000 ** (10 / 128)), abs=1e-5)
    assert pe[t, 0, 11].item() == pytest.approx(np.cos(y / 10000 ** (10 / 128)), abs=1e-5)
    small = sine_position_embedding(8, 256)
    assert tuple(small.shape) == (64, 1, 256)


def test_forward_shapes_and_gpe_output():
    model = small_model()
    cfg = model.config
    images, rays = inputs(cfg, batch=2)
    with torch.no_grad():
        heatmaps, gpe = model(images, rays)
    assert tuple(heatmaps.shape) == (2, 2, 20, 16, 16)
    assert tuple(gpe.shape) == (2, 2, 64, 256)
    # gpe_out is the GPE linear of the normalised rays
    expected = model.pos_3d_linear(rays[1, 0, 5])
    assert torch.allclose(gpe[1, 0, 5], expected, atol=1e-6)
    assert heatmaps.abs().max() > 0.1


def test_rays_are_normalised_inside():
    model = small_model()
    images, rays = inputs(model.config)
    with torch.no_grad():
        a, _ = model(images, rays)
        b, _ = model(images, rays * 7.5)
    assert (a - b).abs().max().item() < 1e-5


def test_gpe_none_ignores_rays():
    model = small_model(gpe="none")
    assert model.pos_3d_linear is None
    assert not any(k.startswith("pos_3d_linear") for k in model.state_dict())
    images, rays = inputs(model.config)
    with torch.no_grad():
        a, gpe = model(images, rays)
        b, _ = model(images, torch.randn_like(rays))
    assert gpe is None
    assert torch.equal(a, b)


def test_fusion_view_order_does_not_matter():
    model = small_model()
    images, rays = inputs(model.config)
    with torch.no_grad():
        a, _ = model(images, rays)
        b, _ = model(images.flip(1), rays.flip(1))
    assert (a - b.flip(1)).abs().max().item() < 1e-4


def test_fusion_couples_views_and_no_fusion_does_not():
    for fusion in (True, False):
        model = small_model(fusion=fusion)
        images, rays = inputs(model.config)
        changed = images.clone()
        changed[:, 1] = torch.randn_like(changed[:, 1])
        with torch.no_grad():
            a, _ = model(images, rays)
            b, _ = model(changed, rays)
        view0_diff = (a[:, 0] - b[:, 0]).abs().max().item()
        if fusion:
            assert view0_diff > 1e-3  # view 0 attends to view 1
        else:
            assert view0_diff == 0.0   # single-view TransPose baseline


def test_no_fusion_equals_single_view_runs():
    model = small_model(fusion=False)
    images, rays = inputs(model.config)
    with torch.no_grad():
        both, _ = model(images, rays)
        # each view alone as a batch of one-view groups
        alone, _ = model(images.reshape(2, 1, *images.shape[2:]), rays.reshape(2, 1, -1, 3))
    assert (both[0] - alone[:, 0]).abs().max().item() < 1e-5


def test_per_head_attention_matches_mha():
    ref = small_model()
    cfg = TransFusionConfig(image_size=64, attention="per_head")
    per_head = TransFusion(cfg).eval()
    per_head.load_state_dict(ref.state_dict())
    images, rays = inputs(cfg, batch=2)
    with torch.no_grad():
        a, _ = ref(images, rays)
        b, _ = per_head(images, rays)
    assert (a - b).abs().max().item() < 1e-4


def test_encoder_layer_matches_hand_written_post_norm():
    model = small_model()
    layer = model.global_encoder.layers[0]
    gen = torch.Generator().manual_seed(4)
    src = torch.randn(10, 1, 256, generator=gen)
    pos = torch.randn(10, 1, 256, generator=gen)
    with torch.no_grad():
        got = layer(src, pos)
        w, b = layer.self_attn.in_proj_weight, layer.self_attn.in_proj_bias
        x, p = src[:, 0], pos[:, 0]
        q = (x + p) @ w[:256].T + b[:256]
        k = (x + p) @ w[256:512].T + b[256:512]
        v = x @ w[512:].T + b[512:]
        heads = []
        for h in range(8):
            s = slice(32 * h, 32 * (h + 1))
            att = torch.softmax(q[:, s] @ k[:, s].T / np.sqrt(32), dim=-1)
            heads.append(att @ v[:, s])
        attn = torch.cat(heads, 1) @ layer.self_attn.out_proj.weight.T + layer.self_attn.out_proj.bias
        y = layer.norm1(x + attn)
        y = layer.norm2(y + layer.linear2(torch.relu(layer.linear1(y))))
    assert (got[:, 0] - y).abs().max().item() < 1e-5


def test_forward_rejects_bad_shapes():
    model = small_model()
    images, rays = inputs(model.config)
    with pytest.raises(ValueError, match="images"):
        model(images[:, :, :, :32], rays)
    with pytest.raises(ValueError, match="rays"):
        model(images, rays[:, :, :10])


def test_config_validation():
    with pytest.raises(ValueError, match="image_size"):
        TransFusionConfig(image_size=100)
    with pytest.raises(ValueError, match="gpe"):
        TransFusionConfig(gpe="learnable")
    with pytest.raises(ValueError, match="attention"):
        TransFusionConfig(attention="flash")
    with pytest.raises(ValueError, match="unknown fields"):
        TransFusionConfig.from_dict({"image_size": 64, "colour": 1})
    cfg = TransFusionConfig(image_size=128)
    assert TransFusionConfig.from_dict(cfg.to_dict()) == cfg
    assert (cfg.tokens_per_side, cfg.tokens_per_view, cfg.heatmap_size) == (16, 256, 32)


def test_preprocess_crops_bgr_channel_for_channel():
    crop = np.zeros((8, 8, 3), np.uint8)
    crop[..., 0] = 255  # blue
    crop[0, 0] = (10, 20, 30)
    x = preprocess_crops([crop, crop])
    assert tuple(x.shape) == (2, 3, 8, 8) and x.dtype == torch.float32
    # channel 0 is B, normalised with the first ImageNet statistics (no BGR->RGB swap)
    assert x[0, 0, 1, 1].item() == pytest.approx((1.0 - IMAGENET_MEAN[0]) / IMAGENET_STD[0], abs=1e-6)
    assert x[0, 1, 1, 1].item() == pytest.approx(-IMAGENET_MEAN[1] / IMAGENET_STD[1], abs=1e-6)
    assert x[1, 2, 0, 0].item() == pytest.approx((30 / 255 - IMAGENET_MEAN[2]) / IMAGENET_STD[2],
                                                 abs=1e-6)
    with pytest.raises(ValueError, match="crops"):
        preprocess_crops([crop.astype(np.float32)])
    with pytest.raises(ValueError, match="crops"):
        preprocess_crops([])


def test_count_flops_matches_bakeoff_budget():
    # 18.46 GMAC with 17 channels as measured; 20 channels add 2*3*256*64*64 MACs.
    flops = count_flops(TransFusionConfig())
    assert flops == pytest.approx(2 * (18.46e9 + 2 * 3 * 256 * 64 * 64), rel=2e-3)
    assert count_flops(TransFusionConfig(image_size=128)) == pytest.approx(6.82e9, rel=5e-3)


# ------------------------------------------------------------------ phase deconvolution, bf16
def test_phase_deconv_equals_conv_transpose():
    from transfusion_pose.model import deconv_phase_weights, phase_deconv
    torch.manual_seed(0)
    deconv = torch.nn.ConvTranspose2d(16, 12, 4, stride=2, padding=1, bias=False)
    x = torch.randn(3, 16, 5, 5)
    ref = deconv(x)
    out = phase_deconv(x, deconv_phase_weights(deconv.weight))
    assert out.shape == ref.shape == (3, 12, 10, 10)
    assert torch.allclose(out, ref, atol=1e-5)


def test_bf16_conv_transpose_trap_is_known():
    """torch 1.13 (Debian 12): a bf16 ConvTranspose2d(k4, s2, p1) on 16x16 gives 8x8, silently.
    If a torch update fixes it this test still passes; the guard below is what matters."""
    deconv = torch.nn.ConvTranspose2d(8, 8, 4, stride=2, padding=1, bias=False)
    fp32 = deconv(torch.randn(1, 8, 16, 16)).shape
    assert fp32 == (1, 8, 32, 32)
    bf16 = deconv.bfloat16()(torch.randn(1, 8, 16, 16).bfloat16()).shape
    assert bf16 in ((1, 8, 32, 32), (1, 8, 8, 8))  # 8x8 is the trap


def _no_bf16_conv_transpose(monkeypatch):
    real = torch.nn.functional.conv_transpose2d

    def guarded(x, *args, **kwargs):
        if x.dtype == torch.bfloat16:
            raise AssertionError("a bf16 path used ConvTranspose2d (wrong output size in torch 1.13)")
        return real(x, *args, **kwargs)
    monkeypatch.setattr(torch.nn.functional, "conv_transpose2d", guarded)


def test_bf16_compute_matches_fp32_and_never_uses_conv_transpose(monkeypatch):
    from transfusion_pose.precision import Bf16Compute
    _no_bf16_conv_transpose(monkeypatch)
    torch.manual_seed(0)
    cfg = TransFusionConfig(image_size=32, d_model=32, heads=2, layers=1, ffn=64)
    master = randomize_weights(TransFusion(cfg), 1)
    compute = Bf16Compute(master)
    images = torch.randn(2, 2, 3, 32, 32)
    rays = torch.nn.functional.normalize(torch.randn(2, 2, cfg.tokens_per_view, 3), dim=-1)
    compute.train(False)
    with torch.no_grad():
        ref, ref_gpe = master(images, rays)
        out, gpe = compute(images, rays)
    assert out.dtype == torch.float32 and out.shape == ref.shape == (2, 2, 20, 8, 8)
    assert (out - ref).abs().max() <= 0.05 * ref.abs().max()
    assert (gpe - ref_gpe).abs().max() <= 0.02 * ref_gpe.abs().max()
    # training: fp32 gradients on every trainable master parameter, BN shared and fp32
    compute.train(True)
    heatmaps, gpe_out = compute(images, rays)
    (heatmaps.pow(2).mean() + gpe_out.pow(2).mean()).backward()
    compute.grads_to_master()
    for name, p in master.named_parameters():
        if p.requires_grad:
            assert p.grad is not None and p.grad.dtype == torch.float32, name
            assert torch.isfinite(p.grad).all(), name
    assert compute.model.bn1 is master.bn1 and master.bn1.weight.dtype == torch.float32
    assert compute.model.conv1.weight.dtype == torch.bfloat16
    # a changed master weight reaches the compute copy on the next call
    with torch.no_grad():
        master.final_layer.bias.add_(1.0)
    compute.train(False)
    with torch.no_grad():
        shifted, _ = compute(images, rays)
    assert (shifted - out).mean().item() == pytest.approx(1.0, abs=0.05)


@pytest.mark.xfail(strict=True, reason="known defect of Debian's torch 1.13: with trained weights "
                   "the bf16 backward through the attention gives backbone gradients several "
                   "times too large and nearly orthogonal to fp32's, so train.py defaults to fp32; "
                   "this test passes (and must then lose its xfail) once Bf16Compute is fixed")
def test_bf16_training_gradients_agree_with_fp32_on_the_shipped_model():
    from transfusion_pose.checkpoints import init_state
    from transfusion_pose.losses import transfusion_loss, symmetric_epipolar_target
    from transfusion_pose.precision import Bf16Compute
    from transfusion_pose.skeleton import UNION_JOINTS
    from transfusion_pose.targets import supervised_channels
    from transfusion_pose.train_data import collate, make_example, make_sampler, sample_views
    shipped = os.path.join(os.path.dirname(__file__), "..", "..", "models", "transfusion_pose.pt")
    cfg = TransFusionConfig(image_size=128, channels=len(UNION_JOINTS), dropout=0.0)
    master = TransFusion(cfg)
    master.load_state_dict(init_state(shipped, cfg))
    sup = supervised_channels(cfg.channels, False)
    compute = Bf16Compute(master)

    def gradients(forward, b):
        master.zero_grad(set_to_none=True)
        compute.train(True)
        heatmaps, gpe_out = forward(b["images"], b["rays"])
        field = symmetric_epipolar_target(b["rays_world"][:, 0], b["centres"][:, 0],
                                          b["rays_world"][:, 1], b["centres"][:, 1], 10.0)
        transfusion_loss(heatmaps, b["target"], b["weight"], gpe_out, field, 1.0)[0].backward()
        if forward is compute:
            compute.grads_to_master()
        return master.reduce.weight.grad.flatten().clone()

    # Several batches: on one batch a model can agree by chance (the session-13 weight average did
    # on seed 12345, cosine 0.90, and not on seeds 1 and 2: 0.64 and 0.43).
    for seed in (12345, 1, 2):
        sampler = make_sampler(seed, 128, scale_jitter=0.0, shift_jitter=0.0)
        b = collate([make_example(sample_views(sampler.sample(i)), 128, "pair", sup)
                     for i in range(4)])
        bf16, fp32 = gradients(compute, b), gradients(master, b)
        assert F.cosine_similarity(bf16, fp32, dim=0) > 0.9, f"batch seed {seed}"
        assert 0.8 < float(bf16.norm() / fp32.norm()) < 1.25, f"batch seed {seed}"
