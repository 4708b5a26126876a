"""PyTorch eager baseline for the C++ runner: parity fixtures and timing on the same inputs.

Two modes (python3 -m transfusion_pose.benchmark_eager ...):
  --write-fixture DIR   export a seeded random model to DIR/model.pt, write seeded inputs
                        (DIR/crop0.png, crop1.png BGR; DIR/rays.bin float32 [2,L,3]) and the eager
                        heatmaps DIR/eager_heatmaps.bin (float32 [2,C,h,w]) + DIR/fixture.json
  --model M --inputs DIR  time the eager model rebuilt from M on DIR's crops/rays, write
                        DIR/eager_heatmaps.bin and a JSON report (--report) with timings and FLOPs
Run it with MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=4294967295 so large tensors are not
page-faulted in on every forward (~3.4 ms/MiB of fresh pages measured on the build VM), as the C++ runner does via mallopt.
"""
import argparse
import json
import os
import statistics
import sys
import time

if __name__ == "__main__":  # before numpy/torch load OpenBLAS: a fair fp32 baseline
    from transfusion_pose.cpu import reexec_with_fast_blas
    reexec_with_fast_blas(["-m", "transfusion_pose.benchmark_eager"] + sys.argv[1:])

import cv2
import numpy as np
import torch
from tqdm import tqdm

from transfusion_pose.export import (EXPORT_GRAPHS, export_torchscript, load_eager_from_export,
                                    load_exported)
from transfusion_pose.heatmap_decoding import heatmap_argmax
from transfusion_pose.model import (ATTENTION_MODES, TransFusion, TransFusionConfig, count_flops,
                                    preprocess_crops, randomize_weights)

CROP_FILES = ("crop0.png", "crop1.png")
RAYS_FILE = "rays.bin"
EAGER_HEATMAPS_FILE = "eager_heatmaps.bin"
FIXTURE_FILE = "fixture.json"
MODEL_FILE = "model.pt"


def synthetic_crops(size, seed):
    """Two BGR uint8 crops with smooth structure plus noise (more realistic than pure noise)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64) / size
    crops = []
    for view in range(2):
        base = np.stack([np.sin(6.3 * (xx + 0.3 * view) + c) * np.cos(4.1 * yy + 2 * c)
                         for c in range(3)], axis=2)
        img = 127.5 + 80.0 * base + rng.normal(0.0, 25.0, base.shape)
        crops.append(np.clip(img, 0, 255).astype(np.uint8))
    return crops


def synthetic_rays(tokens, seed):
    rng = np.random.default_rng(seed + 1)
    rays = rng.normal(size=(2, tokens, 3))
    rays /= np.linalg.norm(rays, axis=2, keepdims=True)
    return rays.astype(np.float32)


def read_inputs(directory, tokens):
    crops = []
    for name in CROP_FILES:
        path = os.path.join(directory, name)
        img = cv2.imread(path, cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"inputs: cannot read crop {path}")
        crops.append(img)
    path = os.path.join(directory, RAYS_FILE)
    rays = np.fromfile(path, dtype=np.float32)
    if rays.size != 2 * tokens * 3:
        raise ValueError(f"inputs: {path} holds {rays.size} floats, expected 2*{tokens}*3")
    return crops, rays.reshape(2, tokens, 3)


def flat_peaks(heatmaps):
    """[2,C,h,w] -> [2,C] flat index y*w + x of the decoder's peak (heatmap_decoding's rule, the
    first maximum): the decoding-relevant summary the C++ side compares."""
    xy, _ = heatmap_argmax(heatmaps)
    return (xy[..., 1] * heatmaps.shape[-1] + xy[..., 0]).astype(np.int64)


def write_fixture(directory, image_size, seed, attention="mha", channels=20, graph="fast"):
    os.makedirs(directory, exist_ok=True)
    config = TransFusionConfig(image_size=image_size, channels=channels, attention=attention)
    torch.manual_seed(seed)
    model = randomize_weights(TransFusion(config), seed).eval()
    model_path = os.path.join(directory, MODEL_FILE)
    export_torchscript(model, config, model_path, gpe_frame="world", graph=graph,
                       provenance={"source": f"random weights, seed {seed} (parity fixture)"})
    crops = synthetic_crops(image_size, seed)
    for name, img in zip(CROP_FILES, crops):
        if not cv2.imwrite(os.path.join(directory, name), img):
            raise ValueError(f"write_fixture: cannot write {name} into {directory}")
    rays = synthetic_rays(config.tokens_per_view, seed)
    rays.tofile(os.path.join(directory, RAYS_FILE))
    # Eager reference from the archive's own weights, as the C++ side sees them.
    eager = load_eager_from_export(model_path)
    with torch.inference_mode():
        heatmaps, _ = eager(preprocess_crops(crops)[None], torch.from_numpy(rays)[None])
    heatmaps = heatmaps[0].float().numpy().astype(np.float32)
    heatmaps.tofile(os.path.join(directory, EAGER_HEATMAPS_FILE))
    info = {"model": MODEL_FILE, "graph": graph, "image_size": image_size, "channels": config.channels,
            "heatmap_size": config.heatmap_size, "tokens_per_view": config.tokens_per_view,
            "crops": list(CROP_FILES), "rays": RAYS_FILE, "heatmaps": EAGER_HEATMAPS_FILE,
            "heatmap_abs_max": float(np.abs(heatmaps).max()),
            "argmax": flat_peaks(heatmaps).tolist()}
    with open(os.path.join(directory, FIXTURE_FILE), "w") as f:
        json.dump(info, f, indent=1)
    return info


def export_at_size(model_path, image_size, out_path):
    """The same architecture and weights at another crop size (the frozen sine PE regenerated),
    for timing a 128-px model's network at 256 px."""
    _, metadata = load_exported(model_path)
    eager = load_eager_from_export(model_path)
    config = TransFusionConfig.from_dict({**metadata["config"], "image_size": image_size})
    model = TransFusion(config)
    state = {k: v for k, v in eager.state_dict().items() if k != "pos_embedding"}
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing != ["pos_embedding"] or unexpected:
        raise ValueError(f"export-at: {model_path}: weights do not fit ({missing}, {unexpected})")
    provenance = {"resized_from": os.path.abspath(model_path), "for": "benchmark only"}
    return export_torchscript(model.eval(), config, out_path, gpe_frame=metadata["gpe_frame"],
                              provenance=provenance)


def time_eager(model_path, inputs_dir, threads, runs, warmup, attention="mha", precision="fp32"):
    from transfusion_pose.cpu import blas_core
    torch.set_num_threads(threads)
    _, metadata = load_exported(model_path)
    eager = load_eager_from_export(model_path)
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    eager.to(dtype)  # bf16: the deconvolution runs as phase convolutions (model.head_forward)
    if attention != "as-exported":
        for layer in eager.global_encoder.layers:
            layer.attention = attention
        eager.config.attention = attention
    config = eager.config
    crops, rays = read_inputs(inputs_dir, config.tokens_per_view)
    rays_t = torch.from_numpy(rays)[None]
    pre_ms, inf_ms = [], []
    with torch.inference_mode():
        for i in tqdm(range(warmup + runs), desc="eager", file=sys.stderr, leave=False):
            t0 = time.perf_counter()
            images = preprocess_crops(crops)[None].to(dtype)
            t1 = time.perf_counter()
            heatmaps, _ = eager(images, rays_t.to(dtype))
            t2 = time.perf_counter()
            if i >= warmup:
                pre_ms.append((t1 - t0) * 1e3)
                inf_ms.append((t2 - t1) * 1e3)
    heatmaps = heatmaps[0].float().numpy().astype(np.float32)
    heatmaps.tofile(os.path.join(inputs_dir, EAGER_HEATMAPS_FILE))
    flops = count_flops(config)
    med = statistics.median(inf_ms)
    return {"threads": threads, "runs": runs, "warmup": warmup, "attention": config.attention,
            "precision": precision, "blas_core": blas_core(),
            "image_size": config.image_size, "gpe_frame": metadata["gpe_frame"],
            "preprocess_ms_median": statistics.median(pre_ms), "preprocess_ms_min": min(pre_ms),
            "inference_ms_median": med, "inference_ms_min": min(inf_ms),
            "flops": flops, "gflops_per_s": flops / (med * 1e-3) / 1e9,
            "heatmaps": EAGER_HEATMAPS_FILE}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write-fixture", metavar="DIR", help="write a parity fixture into DIR")
    mode.add_argument("--model", help="exported model to time in eager mode")
    mode.add_argument("--export-at", type=int, metavar="SIZE",
                      help="write --source's architecture and weights at crop SIZE to --out")
    parser.add_argument("--source", help="exported model to resize (--export-at)")
    parser.add_argument("--out", help="output model path (--export-at)")
    parser.add_argument("--precision", choices=("fp32", "bf16"), default="fp32",
                        help="eager precision (--model; default fp32)")
    parser.add_argument("--inputs", help="directory with crop0.png, crop1.png, rays.bin (--model)")
    parser.add_argument("--image-size", type=int, default=64, help="fixture crop size (default 64)")
    parser.add_argument("--channels", type=int, default=20, help="fixture heatmap channels")
    parser.add_argument("--seed", type=int, default=0, help="fixture seed")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--attention", choices=("as-exported",) + ATTENTION_MODES, default="mha",
                        help="eager attention implementation (default mha, the reference path)")
    parser.add_argument("--graph", choices=sorted(EXPORT_GRAPHS), default="fast",
                        help="exported graph of the fixture model (default fast)")
    parser.add_argument("--report", help="write the timing report JSON here (default: stdout)")
    args = parser.parse_args(argv)
    try:
        if args.write_fixture:
            attention = "mha" if args.attention == "as-exported" else args.attention
            info = write_fixture(args.write_fixture, args.image_size, args.seed, attention,
                                 args.channels, args.graph)
            print(json.dumps(info))
            return 0
        if args.export_at:
            if not args.source or not args.out:
                parser.error("--export-at needs --source and --out")
            print(json.dumps(export_at_size(args.source, args.export_at, args.out)["config"]))
            return 0
        if not args.inputs:
            parser.error("--inputs: required with --model")
        if args.threads <= 0 or args.runs <= 0 or args.warmup < 0:
            parser.error("--threads/--runs must be positive, --warmup non-negative")
        report = time_eager(args.model, args.inputs, args.threads, args.runs, args.warmup,
                            args.attention, args.precision)
    except ValueError as exc:
        print(f"benchmark_eager: error: {exc}", file=sys.stderr)
        return 2
    text = json.dumps(report, indent=1)
    if args.report:
        with open(args.report, "w") as f:
            f.write(text)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
