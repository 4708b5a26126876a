"""TransFusion network (Ma et al., BMVC 2021): TransPose-R-A3 with cross-view fusion and GPE.

Module and parameter names follow the official `multiview_transpose.py` exactly (lib/models/multiview_transpose.py), so official checkpoints load with strict=True:
  backbone  conv1/bn1/relu/maxpool + layer1 (3 Bottlenecks) + layer2 (4 Bottlenecks, stride in
            the 3x3) -> stride 8, 512 ch; `reduce` 1x1 512->d_model, no bias
  tokens    per view (size/8)^2, row-major; 2-D sine PE `pos_embedding` [L,1,d] (frozen) plus,
            with gpe='geometry', `pos_3d_linear`(unit ray direction) (the GPE)
  encoder   `global_encoder.layers.{i}`: post-norm DETR layers, PE added to Q and K only, in
            every layer, no final norm; with fusion the views' tokens form one sequence
  head      `deconv_layers` (ConvTranspose 4/2/1 + BN + ReLU) and `final_layer` 1x1 -> channels
"""
import dataclasses
import math

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from transfusion_pose.targets import HEATMAP_STRIDE

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
TOKEN_STRIDE = 8
GPE_MODES = ("geometry", "none")
ATTENTION_MODES = ("mha", "per_head")
BN_MOMENTUM = 0.1


@dataclasses.dataclass
class TransFusionConfig:
    image_size: int = 256
    d_model: int = 256
    heads: int = 8
    layers: int = 3
    ffn: int = 1024
    channels: int = 20
    fusion: bool = True      # False: single-view TransPose baseline (views never attend to each other)
    gpe: str = "geometry"    # 'geometry' (official GPE) | 'none' (2-D sine PE only)
    dropout: float = 0.1     # official encoder dropout; inactive at inference
    attention: str = "mha"   # 'mha' (nn.MultiheadAttention) | 'per_head' (same weights, one head at a time)

    def __post_init__(self):
        if self.image_size <= 0 or self.image_size % TOKEN_STRIDE:
            raise ValueError(f"image_size: expected a positive multiple of {TOKEN_STRIDE}, "
                             f"got {self.image_size}")
        for name in ("d_model", "heads", "layers", "ffn", "channels"):
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"{name}: expected a positive integer, got {getattr(self, name)}")
        if self.d_model % 2 or self.d_model % self.heads:
            raise ValueError(f"d_model: must be even and divisible by heads={self.heads}, "
                             f"got {self.d_model}")
        if self.gpe not in GPE_MODES:
            raise ValueError(f"gpe: expected one of {GPE_MODES}, got {self.gpe!r}")
        if self.attention not in ATTENTION_MODES:
            raise ValueError(f"attention: expected one of {ATTENTION_MODES}, got {self.attention!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout: expected a probability in [0, 1), got {self.dropout}")

    @property
    def tokens_per_side(self):
        return self.image_size // TOKEN_STRIDE

    @property
    def tokens_per_view(self):
        return self.tokens_per_side ** 2

    @property
    def heatmap_size(self):
        return self.image_size // HEATMAP_STRIDE

    def to_dict(self):
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values):
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"config: unknown fields {sorted(unknown)}")
        return cls(**values)


# ConvTranspose2d(k4, s2, p1) as four 2x2 "phase" convolutions: output row 2i+a takes input rows
# (i-1, i) with kernel rows (3, 1) for a=0 and rows (i, i+1) with kernel rows (2, 0) for a=1, the
# same for columns. oneDNN runs them (aten's slow_conv_transpose2d is ~3x slower), autograd flows
# through the weight slicing, and it avoids the torch 1.13 bf16 ConvTranspose2d trap (a 16x16
# input gives an 8x8 output; pinned by test_model.py).
DECONV_TAPS = ([3, 1], [2, 0])


def deconv_phase_weights(weight):
    """ConvTranspose2d weight [in, out, 4, 4] -> the four conv2d weights [out, in, 2, 2] of the
    phases (a, b) in the order 00, 01, 10, 11."""
    if tuple(weight.shape[2:]) != (4, 4):
        raise ValueError(f"deconv weight: expected [in, out, 4, 4], got {tuple(weight.shape)}")
    return [weight[:, :, DECONV_TAPS[a]][:, :, :, DECONV_TAPS[b]].permute(1, 0, 2, 3)
            for a in (0, 1) for b in (0, 1)]


def phase_deconv(x, phase_weights):
    """x [N, in, n, n] -> [N, out, 2n, 2n], equal to conv_transpose2d(x, weight, stride=2,
    padding=1) for phase_weights = deconv_phase_weights(weight)."""
    v, _, n, _ = x.shape
    phases = []
    for k, w in enumerate(phase_weights):
        a, b = divmod(k, 2)
        padded = F.pad(x, (1 - b, b, 1 - a, a))  # the two input taps of this phase
        phases.append(F.conv2d(padded, w))
    d = phases[0].shape[1]
    y = torch.stack(phases, 2).reshape(v, d, 2, 2, n, n)
    return y.permute(0, 1, 4, 2, 5, 3).reshape(v, d, 2 * n, 2 * n)  # interleave rows, columns


def set_attention_dropout(model, p):
    """Dropout on the attention weights only (the [heads, N, N] maps, most of dropout's cost);
    the residual and FFN dropouts keep config.dropout."""
    if not 0.0 <= p < 1.0:
        raise ValueError(f"attention dropout: expected a probability in [0, 1), got {p}")
    for layer in model.global_encoder.layers:
        layer.self_attn.dropout = float(p)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, inplanes, planes, stride=1, downsample=None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes, momentum=BN_MOMENTUM)
        # ResNet v1.5: the stride sits in the 3x3, as in the official backbone
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes, momentum=BN_MOMENTUM)
        self.conv3 = nn.Conv2d(planes, planes * self.expansion, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * self.expansion, momentum=BN_MOMENTUM)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x):
        residual = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + residual)


def _make_resnet_stage(inplanes, planes, blocks, stride):
    downsample = None
    if stride != 1 or inplanes != planes * Bottleneck.expansion:
        downsample = nn.Sequential(
            nn.Conv2d(inplanes, planes * Bottleneck.expansion, 1, stride=stride, bias=False),
            nn.BatchNorm2d(planes * Bottleneck.expansion, momentum=BN_MOMENTUM))
    blocks_list = [Bottleneck(inplanes, planes, stride, downsample)]
    blocks_list += [Bottleneck(planes * Bottleneck.expansion, planes) for _ in range(1, blocks)]
    return nn.Sequential(*blocks_list)


def sine_position_embedding(tokens_per_side, d_model, temperature=10000.0):
    """[L,1,d] DETR sine PE (normalize=True, scale 2*pi, eps 1e-6), y channels before x.

    Token t = r*n + c; channels 2i/2i+1 = sin/cos(y/10000^(2i/(d/2))), then the same for x.
    """
    n = tokens_per_side
    half = d_model // 2
    steps = torch.arange(1, n + 1, dtype=torch.float32)
    coord = steps / (steps[-1] + 1e-6) * (2 * math.pi)  # positions 1..n normalised to (0, 2*pi]
    i = torch.arange(half, dtype=torch.float32)
    freq = temperature ** (2 * torch.div(i, 2, rounding_mode="floor") / half)
    angles = coord[:, None] / freq  # [n, half]
    enc = torch.empty(n, half)
    enc[:, 0::2] = angles[:, 0::2].sin()
    enc[:, 1::2] = angles[:, 1::2].cos()
    y_part = enc[:, None, :].expand(n, n, half)  # row r
    x_part = enc[None, :, :].expand(n, n, half)  # column c
    pos = torch.cat([y_part, x_part], dim=2).reshape(n * n, 1, d_model)
    return pos.contiguous()


def _per_head_attention(mha, query, value):
    """nn.MultiheadAttention maths (q = k = query) computed one head at a time.

    Peak memory is one head's [B, N, N] score matrix instead of all heads' at once; the
    parameters are those of `mha`, so checkpoints are unaffected. query/value: [N, B, E].
    """
    n, b, e = query.shape
    h = mha.num_heads
    dh = e // h
    w, bias = mha.in_proj_weight, mha.in_proj_bias
    qk = F.linear(query, w[: 2 * e], bias[: 2 * e])
    v = F.linear(value, w[2 * e:], bias[2 * e:])
    q = (qk[..., :e] / math.sqrt(dh)).reshape(n, b * h, dh).transpose(0, 1)  # [B*h, N, dh]
    k = qk[..., e:].reshape(n, b * h, dh).transpose(0, 1)
    v = v.reshape(n, b * h, dh).transpose(0, 1)
    outs = []
    for head in range(h):
        sel = slice(head, b * h, h)  # rows of this head for every batch element
        scores = torch.bmm(q[sel], k[sel].transpose(1, 2))
        outs.append(torch.bmm(torch.softmax(scores, dim=-1), v[sel]))  # [B, N, dh]
    out = torch.stack(outs, dim=1).reshape(b * h, n, dh)  # back to (batch, head) order
    out = out.transpose(0, 1).reshape(n, b, e)
    return F.linear(out, mha.out_proj.weight, mha.out_proj.bias)


class TransformerEncoderLayer(nn.Module):
    """Post-norm DETR encoder layer: q = k = src + pos, v = src."""

    def __init__(self, d_model, heads, ffn, dropout, attention="mha"):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d_model, heads, dropout=dropout)
        self.linear1 = nn.Linear(d_model, ffn)
        self.dropout = nn.Dropout(dropout)
        self.linear2 = nn.Linear(ffn, d_model)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.dropout1 = nn.Dropout(dropout)
        self.dropout2 = nn.Dropout(dropout)
        self.attention = attention

    def forward(self, src, pos):
        q = src + pos
        if self.attention == "per_head" and not (self.training and self.self_attn.dropout > 0):
            attn = _per_head_attention(self.self_attn, q, src)
        else:
            # need_weights=False: the averaged attention map is never used and costs an extra pass
            attn = self.self_attn(q, q, value=src, need_weights=False)[0]
        src = self.norm1(src + self.dropout1(attn))
        ff = self.linear2(self.dropout(F.relu(self.linear1(src))))
        return self.norm2(src + self.dropout2(ff))


class TransformerEncoder(nn.Module):
    def __init__(self, layer_factory, num_layers):
        super().__init__()
        self.layers = nn.ModuleList([layer_factory() for _ in range(num_layers)])

    def forward(self, src, pos):
        for layer in self.layers:  # PE enters every layer (official pe_only_at_begin=False)
            src = layer(src, pos)
        return src


class TransFusion(nn.Module):
    def __init__(self, config=None):
        super().__init__()
        self.config = config if config is not None else TransFusionConfig()
        cfg = self.config
        self.pos_embedding = nn.Parameter(
            sine_position_embedding(cfg.tokens_per_side, cfg.d_model), requires_grad=False)
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64, momentum=BN_MOMENTUM)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self.layer1 = _make_resnet_stage(64, 64, 3, stride=1)
        self.layer2 = _make_resnet_stage(256, 128, 4, stride=2)
        self.reduce = nn.Conv2d(512, cfg.d_model, 1, bias=False)
        if cfg.gpe == "geometry":
            # Output size is hard-coded to 256 in the official code; equal to d_model there.
            self.pos_3d_linear = nn.Linear(3, cfg.d_model)
        else:
            self.pos_3d_linear = None
        self.global_encoder = TransformerEncoder(
            lambda: TransformerEncoderLayer(cfg.d_model, cfg.heads, cfg.ffn, cfg.dropout,
                                            cfg.attention),
            cfg.layers)
        self.deconv_layers = nn.Sequential(
            nn.ConvTranspose2d(cfg.d_model, cfg.d_model, 4, stride=2, padding=1, output_padding=0,
                               bias=False),
            nn.BatchNorm2d(cfg.d_model, momentum=BN_MOMENTUM),
            nn.ReLU(inplace=True))
        self.final_layer = nn.Conv2d(cfg.d_model, cfg.channels, 1)
        # Training-time switch (not part of the config or the state_dict): run the deconvolution
        # as phase convolutions; same maths, faster, and the only correct form in bf16.
        self.use_phase_deconv = False
        self._init_weights()

    def _init_weights(self):
        # Training-time init as the official: xavier for the encoder matrices, N(0, 0.001) for
        # the head, unit/zero BN; the backbone keeps torch's default (ImageNet/COCO weights are
        # normally loaded on top).
        for p in self.global_encoder.parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)
        for m in list(self.deconv_layers.modules()) + [self.final_layer]:
            if isinstance(m, (nn.ConvTranspose2d, nn.Conv2d)):
                nn.init.normal_(m.weight, std=0.001)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def backbone_forward(self, x):
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.reduce(self.layer2(self.layer1(x)))

    def head_forward(self, x):
        """The deconvolution head without the final 1x1: ConvTranspose + BN + ReLU."""
        deconv, bn, relu = self.deconv_layers
        if self.use_phase_deconv or x.dtype == torch.bfloat16:
            return relu(bn(phase_deconv(x, deconv_phase_weights(deconv.weight))))
        return self.deconv_layers(x)

    def forward(self, images, rays):
        """images [B,V,3,H,W], rays [B,V,L,3] -> (heatmaps [B,V,C,H/4,W/4], gpe_out [B,V,L,d] | None)."""
        cfg = self.config
        if images.dim() != 5 or images.shape[2] != 3:
            raise ValueError(f"images: expected [B, V, 3, H, W], got {tuple(images.shape)}")
        b, v, _, hgt, wid = images.shape
        if hgt != cfg.image_size or wid != cfg.image_size:
            raise ValueError(f"images: expected {cfg.image_size}x{cfg.image_size} crops, "
                             f"got {hgt}x{wid}")
        n = cfg.tokens_per_side
        tokens = n * n
        d = cfg.d_model
        feat = self.backbone_forward(images.reshape(b * v, 3, hgt, wid))   # [B*V, d, n, n]
        feat = feat.reshape(b, v, d, tokens).permute(1, 3, 0, 2)            # [V, L, B, d]
        pos = self.pos_embedding.reshape(1, tokens, 1, d).expand(v, tokens, b, d)
        gpe_out = None
        if self.pos_3d_linear is not None:
            if rays is None or tuple(rays.shape) != (b, v, tokens, 3):
                shape = None if rays is None else tuple(rays.shape)
                raise ValueError(f"rays: expected [{b}, {v}, {tokens}, 3], got {shape}")
            gpe_out = self.pos_3d_linear(F.normalize(rays, p=2, dim=-1, eps=1e-12))  # [B,V,L,d]
            pos = pos + gpe_out.permute(1, 2, 0, 3)
        if cfg.fusion:
            # Official fusion: all views' tokens in one sequence, full cross-view attention.
            out = self.global_encoder(feat.reshape(v * tokens, b, d), pos.reshape(v * tokens, b, d))
            out = out.reshape(v, tokens, b, d)
        else:
            # Views are separate sequences (batch entries), so they never attend to each other.
            seq = feat.permute(1, 2, 0, 3).reshape(tokens, b * v, d)
            out = self.global_encoder(seq, pos.permute(1, 2, 0, 3).reshape(tokens, b * v, d))
            out = out.reshape(tokens, b, v, d).permute(2, 0, 1, 3)
        x = out.permute(2, 0, 3, 1).reshape(b * v, d, n, n)  # [B*V, d, n, n]
        heatmaps = self.final_layer(self.head_forward(x))
        heatmaps = heatmaps.reshape(b, v, cfg.channels, heatmaps.shape[-2], heatmaps.shape[-1])
        return heatmaps, gpe_out


def preprocess_crops(crops):
    """list of BGR uint8 HxWx3 crops -> float32 tensor [N,3,H,W] as the official input.

    /255 then the ImageNet mean/std applied channel-for-channel to B, G, R (the official never
    converts to RGB; official lib/dataset/joints_dataset.py __getitem__). Same float32 ops as torchvision's ToTensor+Normalize.
    """
    if len(crops) == 0:
        raise ValueError("crops: expected at least one image")
    arrays = []
    for i, crop in enumerate(crops):
        crop = np.asarray(crop)
        if crop.dtype != np.uint8 or crop.ndim != 3 or crop.shape[2] != 3:
            raise ValueError(f"crops[{i}]: expected a BGR uint8 HxWx3 image, got "
                             f"{crop.dtype} {crop.shape}")
        if crop.shape != np.asarray(crops[0]).shape:
            raise ValueError(f"crops[{i}]: size {crop.shape} differs from crops[0] "
                             f"{np.asarray(crops[0]).shape}")
        arrays.append(crop)
    x = torch.from_numpy(np.stack(arrays)).permute(0, 3, 1, 2).contiguous().float().div(255)
    mean = torch.tensor(IMAGENET_MEAN, dtype=torch.float32).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, dtype=torch.float32).view(1, 3, 1, 1)
    return x.sub(mean).div(std)


def randomize_weights(model, seed=0):
    """Deterministic, well-conditioned random weights (tests, benchmarks; not for training).

    He-scaled weights, small biases, BN with non-trivial running statistics and a damped last
    BN per Bottleneck so activations stay O(1) through the residual stream.
    """
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name == "pos_embedding":
                continue
            if p.dim() > 1:
                fan_in = p[0].numel()
                p.copy_(torch.randn(p.shape, generator=gen) * math.sqrt(2.0 / fan_in))
            elif name.endswith("bias"):
                p.copy_(torch.randn(p.shape, generator=gen) * 0.02)
            else:
                p.copy_(1.0 + 0.1 * torch.randn(p.shape, generator=gen))
        for m in model.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.running_mean.copy_(0.1 * torch.randn(m.running_mean.shape, generator=gen))
                m.running_var.copy_(1.0 + 0.2 * torch.rand(m.running_var.shape, generator=gen))
            if isinstance(m, Bottleneck):
                m.bn3.weight.mul_(0.3)
    return model


def count_flops(config):
    """Analytic FLOPs (2 x MACs) of one forward over two views at `config`."""
    s = config.image_size
    views = 2
    macs = 0

    def conv(cin, cout, k, hw_out):
        return cin * cout * k * k * hw_out * hw_out

    h = s // 2
    macs += conv(3, 64, 7, h)
    h //= 2  # maxpool
    cin = 64
    for blk in range(3):
        macs += conv(cin, 64, 1, h) + conv(64, 64, 3, h) + conv(64, 256, 1, h)
        if blk == 0:
            macs += conv(64, 256, 1, h)
        cin = 256
    for blk in range(4):
        h_in = h
        if blk == 0:
            h //= 2
        macs += conv(cin, 128, 1, h_in) + conv(128, 128, 3, h) + conv(128, 512, 1, h)
        if blk == 0:
            macs += conv(256, 512, 1, h)
        cin = 512
    macs += conv(512, config.d_model, 1, h)
    tokens = h * h
    d = config.d_model
    seq = views * tokens if config.fusion else tokens
    n_seq = 1 if config.fusion else views
    per_layer = views * tokens * (4 * d * d + 2 * d * config.ffn)   # qkv, out, FFN
    per_layer += n_seq * 2 * seq * seq * d                             # QK^T and AV
    head_macs = d * d * 16 * h * h  # ConvTranspose 4x4: 16 taps per input pixel
    head_macs += d * config.channels * (2 * h) ** 2
    macs = macs * views + config.layers * per_layer + head_macs * views
    if config.gpe == "geometry":
        macs += views * tokens * 3 * d
    return 2 * macs
