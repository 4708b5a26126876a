"""TorchScript export of TransFusion for the C++ runner, and official-checkpoint conversion.

The exported archive is a `torch.jit.trace` of a two-view wrapper
    (images [2,3,H,W] float32 normalised BGR, rays [2,L,3] unit directions) -> heatmaps [2,C,H/4,W/4]
with `metadata.json` in its extra files (everything the runner needs to build inputs and decode
outputs). The module is deliberately neither frozen nor optimised here: a frozen module saved from
Python does not load in LibTorch 1.13 (prim::ConstantMKLDNNTensor, seen on LibTorch 1.13); the C++ runner
calls optimize_for_inference after loading instead.
"""
import collections
import datetime
import json
import math
import os
import warnings

import torch
import torch.nn as nn
import torch.nn.functional as F

from transfusion_pose import skeleton
from transfusion_pose.model import (HEATMAP_STRIDE, IMAGENET_MEAN, IMAGENET_STD, TOKEN_STRIDE,
                                    TransFusion, TransFusionConfig, deconv_phase_weights,
                                    phase_deconv, sine_position_embedding)

FORMAT_VERSION = 1
METADATA_FILE = "metadata.json"
GPE_FRAMES = ("world", "pair", "none")
_WRAPPER_PREFIX = "model."


class CheckpointError(ValueError):
    """A checkpoint that cannot become a TransFusion model; the message names the file."""


class TwoViewExport(nn.Module):
    """The exported signature: one pair of views, batch folded away; the model's own forward."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, images, rays):
        heatmaps, _ = self.model(images.unsqueeze(0), rays.unsqueeze(0))
        return heatmaps[0]


def _onednn_linear(x, weight, bias):
    # oneDNN GEMM: on the reference stack aten's fp32 GEMM goes to OpenBLAS with AVX2 kernels,
    # while oneDNN JIT-compiles for the CPU it runs on (AVX-512 there), ~1.6x faster.
    return torch._C._nn.mkldnn_linear(x.to_mkldnn(), weight, bias).to_dense()


class FastTwoViewExport(nn.Module):
    """Same signature, parameters and maths as TwoViewExport, rewritten for CPU inference.

    * every Linear through oneDNN (see _onednn_linear);
    * attention one head at a time, QK^T and AV as oneDNN matmuls with the softmax applied to
      the oneDNN tensor, so only one head's [N,N] scores exists at a time (peak memory / cache);
    * ConvTranspose2d(k4,s2,p1) + BN as four 2x2 "phase" convolutions with the BN folded in,
      interleaved into the 2x output: oneDNN convolutions instead of slow_conv_transpose2d.
    Results differ from the reference graph only by float32 summation order (~1e-6).
    Inference only (mkldnn ops have no autograd here); rebuild the eager model for training.
    """

    def __init__(self, model):
        super().__init__()
        self.model = model
        deconv, bn = model.deconv_layers[0], model.deconv_layers[1]
        if deconv.kernel_size != (4, 4) or deconv.stride != (2, 2) or deconv.padding != (1, 1):
            raise ValueError("model: the fast graph needs the official ConvTranspose2d(k4, s2, p1)")
        with torch.no_grad():
            scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
            self.register_buffer("deconv_shift", (bn.bias - bn.running_mean * scale).clone())
            for k, w in enumerate(deconv_phase_weights(deconv.weight)):
                self.register_buffer(f"deconv_phase_{k // 2}{k % 2}",
                                     (w * scale[:, None, None, None]).contiguous())

    def _attention(self, mha, query, value):
        n, e = query.shape
        heads = mha.num_heads
        dh = e // heads
        w, b = mha.in_proj_weight, mha.in_proj_bias
        qk = _onednn_linear(query, w[: 2 * e], b[: 2 * e])
        v = _onednn_linear(value, w[2 * e:], b[2 * e:])
        q = qk[:, :e] / math.sqrt(dh)
        outs = []
        for h in range(heads):
            cols = slice(h * dh, (h + 1) * dh)
            scores = torch._C._nn.mkldnn_linear(q[:, cols].contiguous().to_mkldnn(),
                                                qk[:, e:][:, cols].contiguous(), None)
            attn = torch.softmax(scores, -1)
            outs.append(torch._C._nn.mkldnn_linear(attn, v[:, cols].t().contiguous(), None).to_dense())
        return _onednn_linear(torch.cat(outs, 1), mha.out_proj.weight, mha.out_proj.bias)

    def _encoder(self, tokens, pos):
        for layer in self.model.global_encoder.layers:
            attn = self._attention(layer.self_attn, tokens + pos, tokens)
            tokens = layer.norm1(tokens + attn)
            hidden = F.relu(_onednn_linear(tokens, layer.linear1.weight, layer.linear1.bias))
            tokens = layer.norm2(tokens + _onednn_linear(hidden, layer.linear2.weight,
                                                         layer.linear2.bias))
        return tokens

    def _deconv_bn_relu(self, x):
        weights = [getattr(self, f"deconv_phase_{a}{b}") for a in (0, 1) for b in (0, 1)]
        return F.relu(phase_deconv(x, weights) + self.deconv_shift.view(1, -1, 1, 1))

    def forward(self, images, rays):
        m = self.model
        cfg = m.config
        n = cfg.tokens_per_side
        tokens = n * n
        d = cfg.d_model
        views = images.shape[0]
        feat = m.backbone_forward(images).flatten(2).permute(0, 2, 1)  # [V, L, d]
        pos = m.pos_embedding.reshape(1, tokens, d)
        if m.pos_3d_linear is not None:
            pos = pos + m.pos_3d_linear(F.normalize(rays, p=2, dim=-1, eps=1e-12))
        pos = pos.expand(views, tokens, d)
        if cfg.fusion:
            out = self._encoder(feat.reshape(views * tokens, d), pos.reshape(views * tokens, d))
        else:
            out = torch.cat([self._encoder(feat[i], pos[i]) for i in range(views)], 0)
        x = out.reshape(views, tokens, d).permute(0, 2, 1).reshape(views, d, n, n)
        return m.final_layer(self._deconv_bn_relu(x))


EXPORT_GRAPHS = {"reference": TwoViewExport, "fast": FastTwoViewExport}


def default_union_to_h36m(channels):
    if channels == len(skeleton.UNION_JOINTS):
        return list(skeleton.UNION_TO_H36M)
    if channels == len(skeleton.JOINTS):
        return list(range(len(skeleton.JOINTS)))
    raise ValueError(f"union_to_h36m: required for a model with {channels} channels "
                     f"(defaults exist for {len(skeleton.UNION_JOINTS)} and {len(skeleton.JOINTS)})")


def parse_provenance(text):
    """argparse type of the CLIs' --provenance: a JSON object (free training/source facts)."""
    import argparse
    try:
        provenance = json.loads(text)
    except ValueError:
        provenance = None
    if not isinstance(provenance, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return provenance


def build_metadata(config, gpe_frame, provenance=None, union_to_h36m=None, graph="fast"):
    if gpe_frame not in GPE_FRAMES:
        raise ValueError(f"gpe_frame: expected one of {GPE_FRAMES}, got {gpe_frame!r}")
    if (config.gpe == "none") != (gpe_frame == "none"):
        raise ValueError(f"gpe_frame: {gpe_frame!r} does not fit a model with gpe={config.gpe!r} "
                         "(use 'none' exactly when the model has no GPE)")
    mapping = default_union_to_h36m(config.channels) if union_to_h36m is None else list(union_to_h36m)
    if len(mapping) != len(skeleton.JOINTS) or min(mapping) < 0 or max(mapping) >= config.channels:
        raise ValueError(f"union_to_h36m: expected {len(skeleton.JOINTS)} channel indices below "
                         f"{config.channels}, got {mapping}")
    return {
        "format_version": FORMAT_VERSION,
        "image_size": config.image_size,
        "token_stride": TOKEN_STRIDE,
        "heatmap_stride": HEATMAP_STRIDE,
        "channels": config.channels,
        "union_to_h36m": [int(c) for c in mapping],
        "joint_names": list(skeleton.JOINTS),
        "color_order": "BGR",
        "mean": list(IMAGENET_MEAN),
        "std": list(IMAGENET_STD),
        "gpe_frame": gpe_frame,
        "fusion": bool(config.fusion),
        "config": config.to_dict(),
        "graph": graph,
        "provenance": dict(provenance or {}),
    }


def example_inputs(config, seed=0):
    """Seeded two-view inputs of the exported signature (images [2,3,H,W], unit rays [2,L,3])."""
    gen = torch.Generator().manual_seed(seed)
    s = config.image_size
    images = torch.randn(2, 3, s, s, generator=gen)
    rays = torch.randn(2, config.tokens_per_view, 3, generator=gen)
    return images, rays / rays.norm(dim=-1, keepdim=True)


def export_torchscript(model, config, path, gpe_frame="world", provenance=None, union_to_h36m=None,
                       graph="fast"):
    """Trace `model` (eval mode) into a TorchScript archive at `path` with metadata.json.

    graph='fast' (default) traces FastTwoViewExport, 'reference' the model's own forward; both
    take the same inputs and give the same heatmaps to float32 rounding.
    """
    if graph not in EXPORT_GRAPHS:
        raise ValueError(f"graph: expected one of {sorted(EXPORT_GRAPHS)}, got {graph!r}")
    if not isinstance(model, TransFusion):
        raise ValueError(f"model: expected a TransFusion, got {type(model).__name__}")
    if model.config != config:
        raise ValueError(f"config: {config} differs from the model's {model.config}")
    provenance = dict(provenance or {})
    provenance.setdefault("exported_utc", datetime.datetime.utcnow().strftime("%Y-%m-%dT%H:%M:%SZ"))
    provenance.setdefault("torch", torch.__version__)
    metadata = build_metadata(config, gpe_frame, provenance, union_to_h36m, graph)
    was_training = model.training
    model.eval()
    wrapper = EXPORT_GRAPHS[graph](model).eval()
    try:
        with torch.no_grad(), warnings.catch_warnings():
            # nn.MultiheadAttention's Python-side checks and our shape checks become constants.
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            inputs = example_inputs(config)
            # Own check instead of check_trace (which re-traces): the graph must reproduce the
            # reference forward of the model on the example inputs.
            traced = torch.jit.trace(wrapper, inputs, check_trace=False)
            expected = TwoViewExport(model)(*inputs)
            error = (traced(*inputs) - expected).abs().max().item()
            if not error <= 1e-3 * max(1.0, expected.abs().max().item()):
                raise ValueError(f"graph: traced {graph!r} graph deviates from the model by {error:.3g}")
    finally:
        model.train(was_training)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise ValueError(f"path: directory {directory} does not exist")
    torch.jit.save(traced, path, _extra_files={METADATA_FILE: json.dumps(metadata, indent=1)})
    return metadata


def read_metadata(path):
    """The metadata.json of an exported archive, read from the zip without loading the graph; None
    while the file is missing or not a complete archive (e.g. still being copied)."""
    import zipfile
    try:
        with zipfile.ZipFile(path) as z:
            name = next(n for n in z.namelist() if n.endswith(f"/extra/{METADATA_FILE}"))
            return json.loads(z.read(name))
    except (OSError, zipfile.BadZipFile, StopIteration, ValueError):
        return None


def load_exported(path):
    """-> (torch.jit.ScriptModule, metadata dict) of an archive written by export_torchscript."""
    if not os.path.isfile(path):
        raise ValueError(f"path: exported model {path} does not exist")
    extra = {METADATA_FILE: ""}
    try:
        module = torch.jit.load(path, map_location="cpu", _extra_files=extra)
    except Exception as exc:  # torch raises RuntimeError subclasses with long C++ traces
        raise ValueError(f"path: {path} is not a TorchScript archive ({str(exc).splitlines()[0]})")
    if not extra[METADATA_FILE]:
        raise ValueError(f"path: {path} has no {METADATA_FILE} (not written by export_torchscript)")
    return module.eval(), checked_metadata(path, json.loads(extra[METADATA_FILE]))


def checked_metadata(path, metadata):
    """metadata (of the archive at path; None: unreadable) if it is this format's, else a
    ValueError naming the file."""
    if metadata is None:
        raise ValueError(f"path: {path} is not an archive written by export_torchscript")
    if metadata.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"path: {path} has format_version {metadata.get('format_version')}, "
                         f"expected {FORMAT_VERSION}")
    return metadata


def load_eager_from_export(path, with_metadata=False):
    """Rebuild the eager TransFusion (eval mode) from an exported archive's config and weights;
    with_metadata: -> (model, the archive's metadata), from the same single read."""
    module, metadata = load_exported(path)
    config = TransFusionConfig.from_dict(metadata["config"])
    state = collections.OrderedDict(
        (k[len(_WRAPPER_PREFIX):], v) for k, v in module.state_dict().items()
        if k.startswith(_WRAPPER_PREFIX))
    model = TransFusion(config)
    model.load_state_dict(state, strict=True)
    return (model.eval(), metadata) if with_metadata else model.eval()


# ---------------------------------------------------------------------------------------------
# Official checkpoint -> TorchScript


def read_checkpoint_state_dict(path):
    """State dict of an official checkpoint: plain, {'state_dict': ...}, with or without 'module.'."""
    if not os.path.isfile(path):
        raise CheckpointError(f"checkpoint {path}: not a file")
    try:
        obj = torch.load(path, map_location="cpu")
    except Exception as exc:
        raise CheckpointError(f"checkpoint {path}: cannot be read by torch.load "
                              f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})")
    if isinstance(obj, dict) and "state_dict" in obj and isinstance(obj["state_dict"], dict):
        obj = obj["state_dict"]  # checkpoint.pth.tar: {epoch, model, state_dict, perf, optimizer}
    if not isinstance(obj, dict) or not obj or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise CheckpointError(f"checkpoint {path}: expected a state_dict of tensors, got "
                              f"{type(obj).__name__}")
    prefix = "module."  # saved from nn.DataParallel
    if all(k.startswith(prefix) for k in obj):
        obj = collections.OrderedDict((k[len(prefix):], v) for k, v in obj.items())
    return collections.OrderedDict(obj)


def _pos_embedding_is_sine(tensor, d_model):
    tokens = tensor.shape[0]
    side = int(round(tokens ** 0.5))
    if side * side != tokens or tensor.shape[1:] != (1, d_model):
        return False
    return torch.allclose(tensor.float(), sine_position_embedding(side, d_model), atol=1e-5)


def model_from_state_dict(state_dict, config, source):
    """Strictly load `state_dict` into TransFusion(config); CheckpointError lists every problem.

    The frozen sine `pos_embedding` is regenerated when the checkpoint's was made for another
    image size (checked to be the sine PE, so no learned values are dropped).
    """
    model = TransFusion(config)
    expected = model.state_dict()
    state = collections.OrderedDict(state_dict)
    pe = state.get("pos_embedding")
    if pe is not None and pe.shape != expected["pos_embedding"].shape \
            and _pos_embedding_is_sine(pe, config.d_model):
        state["pos_embedding"] = expected["pos_embedding"].clone()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    mismatched = [f"{k}: checkpoint {list(state[k].shape)} vs model {list(v.shape)}"
                  for k, v in expected.items() if k in state and state[k].shape != v.shape]
    if missing or unexpected or mismatched:
        lines = [f"checkpoint {source}: does not match TransFusion({config})"]
        for title, items in (("missing keys", missing), ("unexpected keys", unexpected),
                             ("shape mismatches", mismatched)):
            if items:
                lines.append(f"  {title} ({len(items)}):")
                lines += [f"    {item}" for item in items]
        raise CheckpointError("\n".join(lines))
    model.load_state_dict(state, strict=True)
    return model.eval()


def config_for_checkpoint(state_dict, image_size=256, fusion=True, heads=8, **overrides):
    """Official config with the fields a state_dict reveals (channels, GPE, d_model, FFN, layers)."""
    values = dict(image_size=image_size, fusion=fusion, heads=heads)
    if "final_layer.bias" in state_dict:
        values["channels"] = int(state_dict["final_layer.bias"].shape[0])
    values["gpe"] = "geometry" if any(k.startswith("pos_3d_linear.") for k in state_dict) else "none"
    values.update(overrides)
    return TransFusionConfig(**values)


def convert_checkpoint(checkpoint_path, out_path, image_size=256, gpe_frame="world", fusion=True,
                       heads=8, provenance=None, graph="fast"):
    """Official .pth/.pth.tar -> exported TorchScript archive. Returns the metadata written."""
    state = read_checkpoint_state_dict(checkpoint_path)
    config = config_for_checkpoint(state, image_size=image_size, fusion=fusion, heads=heads)
    if config.gpe == "none":
        gpe_frame = "none"
    model = model_from_state_dict(state, config, checkpoint_path)
    info = {"source": os.path.abspath(checkpoint_path), "converted_by": "convert_checkpoint"}
    info.update(provenance or {})
    return export_torchscript(model, config, out_path, gpe_frame=gpe_frame, provenance=info,
                              graph=graph)
