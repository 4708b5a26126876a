"""Train TransFusion on synthetic view pairs from random rigs (CLI: scripts/train.py --help).

One step = a batch of view pairs drawn by the synth PairSampler (2-8 camera rigs, occluders,
appearance jitter), re-cropped with scale/translation jitter, turned into official targets
(targets.py) and optimised with JointsMSE + the epipolar-field GPE loss (losses.py), Adam 1e-3
with x0.1 step decays at fractions of the step budget.

Run outputs in --out (runs/<variant>/): checkpoints/step_*.pt (atomic, every --ckpt-every steps
and on SIGTERM/SIGINT; --resume continues from the latest), best.pt (best validation PCK),
train.csv, val.csv, training.png, model_latest.pt / model_best.pt (TorchScript exports).
Launch with MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=4294967295 in the environment (fresh pages
are slow on the build VM, glibc would otherwise return and re-fault the big activations each step).
"""
import argparse
import csv
import dataclasses
import glob
import json
import math
import os
import re
import signal
import sys
import time

import cv2
import numpy as np
import torch

from transfusion_pose import gpe as gpe_mod
from transfusion_pose.crop import Crop
from transfusion_pose.losses import symmetric_epipolar_target, transfusion_loss
from transfusion_pose.model import TransFusion, TransFusionConfig, preprocess_crops
from transfusion_pose.skeleton import UNION_JOINTS, UNION_TO_H36M
from transfusion_pose.targets import HEATMAP_STRIDE, heatmap_targets, supervised_channels

# Training variants compared in the model card: (fusion, gpe, ray frame of the GPE input).
VARIANTS = {
    "fusion_gpe_pair": dict(fusion=True, gpe="geometry", gpe_frame="pair"),    # shipped
    "fusion_gpe_world": dict(fusion=True, gpe="geometry", gpe_frame="world"),  # official
    "fusion_no_gpe": dict(fusion=True, gpe="none", gpe_frame="none"),
    "single_view": dict(fusion=False, gpe="none", gpe_frame="none"),
}

# Seed ranges: training rigs use seeds below VAL_SEED_BASE, validation pairs one fixed seed at
# VAL_SEED_BASE, benchmarks (evaluate.py) start at BENCHMARK_SEED_BASE: never the same rigs.
VAL_SEED_BASE = 1_000_000
BENCHMARK_SEED_BASE = 2_000_000

# 2-D validation threshold: the official JDR radius (0.5 x image_size/10) in crop pixels.
PCK_FRACTION = 0.05


# ---------------------------------------------------------------------------------------------
# Samples -> network inputs


@dataclasses.dataclass
class PairExample:
    """One training pair, network-ready (numpy; V = 2 views)."""
    images: np.ndarray        # [2,3,S,S] float32 normalised BGR
    rays: np.ndarray          # [2,L,3] float32 GPE input (world or pair frame; zeros for 'none')
    rays_world: np.ndarray    # [2,L,3] float32 world-frame unit directions (epipolar field)
    centres: np.ndarray       # [2,3] float32 camera centres, metres
    target: np.ndarray        # [2,C,S/4,S/4] float32 heatmaps
    weight: np.ndarray        # [2,C] float32 target weights
    joints_crop: np.ndarray   # [2,C,2] float32 GT joints in crop pixels
    occluded: np.ndarray      # [2,C] bool, joint hidden by an occluder or the body


def _field(view, *names):
    for name in names:
        if isinstance(view, dict) and name in view:
            return view[name]
        if hasattr(view, name):
            return getattr(view, name)
    raise ValueError(f"sample: view has none of the fields {names}")


def sample_views(sample):
    """The two views of a PairSampler item, as a list of dicts with the fields we use."""
    views = _field(sample, "views") if not isinstance(sample, (list, tuple)) else sample
    if len(views) != 2:
        raise ValueError(f"sample: expected 2 views, got {len(views)}")
    out = []
    for v in views:
        crop = _field(v, "crop")
        if not isinstance(crop, Crop):
            centre, side = crop
            crop = None if centre is None else (np.asarray(centre, np.float64), float(side))
        out.append(dict(image=np.asarray(_field(v, "image", "crop_image")),
                        camera=_field(v, "camera"),
                        crop=crop,
                        joints_image=np.asarray(_field(v, "joints_2d", "joints_image"), np.float64),
                        visible=np.asarray(_field(v, "visibility", "visible"), bool)))
    return out


def jitter_crop(image, crop, rng, scale_range, shift):
    """Re-crop a crop image with a random zoom s (side * s) and shift (fraction of the side).

    Exact composition new.affine o old.inverse_affine, so joints stay consistent; parts outside
    the old crop come out black (the sampler's margin is small, so keep s near 1).
    """
    s = rng.uniform(*scale_range)
    t = rng.uniform(-shift, shift, size=2) * crop.side
    new = Crop(crop.center + t, crop.side * s, crop.size)
    a = np.vstack([new.affine(), [0, 0, 1]]) @ np.vstack([crop.inverse_affine(), [0, 0, 1]])
    warped = cv2.warpAffine(image, a[:2], (crop.size, crop.size), flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return warped, new


def make_example(views, image_size, gpe_frame, supervised, rng=None, scale_range=(1.0, 1.0),
                 shift=0.0, gamma=10):
    """PairExample from two sample views; rng=None disables the crop jitter (validation)."""
    images, crops, cams = [], [], []
    for v in views:
        image = v["image"]
        crop = v["crop"]
        if not isinstance(crop, Crop):
            crop = Crop(crop[0], crop[1], image_size)
        if image.shape[:2] != (image_size, image_size):
            raise ValueError(f"image_size: sampler crops are {image.shape[:2]}, expected {image_size}")
        if rng is not None and (scale_range != (1.0, 1.0) or shift > 0):
            image, crop = jitter_crop(image, crop, rng, scale_range, shift)
        images.append(image)
        crops.append(crop)
        cams.append(v["camera"])
    rays_world = np.stack([gpe_mod.crop_rays(c, k, frame="world") for c, k in zip(cams, crops)])
    if gpe_frame == "pair":
        rot = gpe_mod.pair_frame(cams[0], cams[1])
        rays = np.stack([gpe_mod.crop_rays(c, k, frame="pair", pair_rotation=rot)
                         for c, k in zip(cams, crops)])
    elif gpe_frame == "world":
        rays = rays_world
    else:
        rays = np.zeros_like(rays_world)
    targets, weights, joints_crop, occluded = [], [], [], []
    for v, crop in zip(views, crops):
        jc = crop.to_crop(v["joints_image"])
        t, w = heatmap_targets(jc, image_size, supervised=supervised)
        targets.append(t)
        weights.append(w)
        joints_crop.append(jc.astype(np.float32))
        occluded.append(~v["visible"])
    return PairExample(
        images=preprocess_crops(images).numpy(),
        rays=rays.astype(np.float32), rays_world=rays_world.astype(np.float32),
        centres=np.stack([np.asarray(c.C, np.float32).reshape(3) for c in cams]),
        target=np.stack(targets), weight=np.stack(weights),
        joints_crop=np.stack(joints_crop), occluded=np.stack(occluded))


def collate(examples):
    """list[PairExample] -> dict of batched torch tensors."""
    return {f.name: torch.from_numpy(np.stack([getattr(e, f.name) for e in examples]))
            for f in dataclasses.fields(PairExample)}


def make_sampler(seed, image_size, **kwargs):
    from transfusion_pose.synth import PairSampler  # heavy import (renderer) only when needed
    return PairSampler(seed, image_size=image_size, **kwargs)


class PairStream(torch.utils.data.IterableDataset):
    """Endless batches from the PairSampler; deterministic in (seed, start_step)."""

    def __init__(self, args, start_step):
        super().__init__()
        self.args = args
        self.start_step = start_step

    def __iter__(self):
        a = self.args
        if torch.utils.data.get_worker_info() is not None:
            # Ctrl-C reaches the whole process group: only the main process checkpoints and stops.
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            torch.set_num_threads(1)
        cv2.setNumThreads(1)
        # A resumed run draws a new (deterministic) stream instead of replaying the first steps.
        seed = a.seed * 1000 + self.start_step // max(a.ckpt_every, 1)
        if seed >= VAL_SEED_BASE:
            raise ValueError(f"seed: training seed {seed} reaches the validation range")
        sampler = iter(make_sampler(seed, a.image_size))
        rng = np.random.default_rng(seed)
        supervised = supervised_channels(a.channels, a.supervise_all_channels)
        while True:
            batch = [make_example(sample_views(next(sampler)), a.image_size, a.gpe_frame,
                                  supervised, rng, (a.scale_min, a.scale_max), a.shift, a.gamma)
                     for _ in range(a.batch_size)]
            yield collate(batch)


def validation_set(args, cache_dir):
    """The fixed held-out pairs (seed VAL_SEED_BASE), cached as npz and shared by all variants.

    Cached per GPE frame since the GPE input rays differ; images/targets are identical.
    """
    os.makedirs(cache_dir, exist_ok=True)
    sup = "all" if args.supervise_all_channels else "17"
    path = os.path.join(cache_dir, f"val_{args.val_pairs}_{args.image_size}_{args.gpe_frame}_{sup}.npz")
    if os.path.isfile(path):
        with np.load(path) as z:
            return {k: torch.from_numpy(z[k]) for k in z.files}
    sampler = iter(make_sampler(VAL_SEED_BASE, args.image_size))
    supervised = supervised_channels(args.channels, args.supervise_all_channels)
    from tqdm import tqdm
    examples = [make_example(sample_views(next(sampler)), args.image_size, args.gpe_frame, supervised)
                for _ in tqdm(range(args.val_pairs), desc="validation pairs", leave=False)]
    batch = collate(examples)
    tmp = path + ".tmp.npz"
    np.savez_compressed(tmp, **{k: v.numpy() for k, v in batch.items()})
    os.replace(tmp, path)
    return batch


# ---------------------------------------------------------------------------------------------
# Validation


def heatmap_argmax_crop(heatmaps):
    """[..., C, h, w] -> [..., C, 2] crop pixels of the first maximum (official decoder, 4*idx)."""
    w = heatmaps.shape[-1]
    idx = heatmaps.flatten(-2).argmax(dim=-1)
    xy = torch.stack([idx % w, torch.div(idx, w, rounding_mode="floor")], dim=-1).float()
    return xy * HEATMAP_STRIDE


@torch.no_grad()
def validate(model, val, args, batch_size=8):
    """Heatmap/GPE loss and 2-D PCK (crop px radius image_size*PCK_FRACTION) on the val pairs.

    PCK is over the 17 H36M joints that lie inside the crop, also reported for occluded ones.
    """
    was_training = model.training
    model.eval()
    n = val["images"].shape[0]
    hm_sum = gpe_sum = 0.0
    errors, occl = [], []
    for i in range(0, n, batch_size):
        b = {k: v[i:i + batch_size] for k, v in val.items()}
        heatmaps, gpe_out = model(b["images"], b["rays"] if model.config.gpe == "geometry" else None)
        field = (symmetric_epipolar_target(b["rays_world"][:, 0], b["centres"][:, 0],
                                           b["rays_world"][:, 1], b["centres"][:, 1], args.gamma)
                 if gpe_out is not None else None)
        _, hm, gp = transfusion_loss(heatmaps, b["target"], b["weight"], gpe_out, field)
        hm_sum += float(hm) * b["images"].shape[0]
        gpe_sum += float(gp) * b["images"].shape[0]
        pred = heatmap_argmax_crop(heatmaps[:, :, UNION_TO_H36M])
        gt = b["joints_crop"][:, :, UNION_TO_H36M]
        inside = ((gt >= 0) & (gt < args.image_size)).all(dim=-1)
        err = (pred - gt).norm(dim=-1)
        errors.append(err[inside])
        occl.append(err[inside & b["occluded"][:, :, UNION_TO_H36M]])
    model.train(was_training)
    errors = torch.cat(errors)
    occl = torch.cat(occl)
    radius = args.image_size * PCK_FRACTION
    return {
        "val_hm_loss": hm_sum / n,
        "val_gpe_loss": gpe_sum / n,
        "val_pck": float((errors <= radius).float().mean()) if errors.numel() else float("nan"),
        "val_pck_occluded": float((occl <= radius).float().mean()) if occl.numel() else float("nan"),
        "val_err_px": float(errors.mean()) if errors.numel() else float("nan"),
    }


# ---------------------------------------------------------------------------------------------
# Checkpoints and logs


def checkpoint_paths(ckpt_dir):
    def step_of(p):
        return int(re.search(r"step_(\d+)\.pt$", p).group(1))
    return sorted(glob.glob(os.path.join(ckpt_dir, "step_*.pt")), key=step_of)


def atomic_save(obj, path):
    tmp = path + ".tmp"
    torch.save(obj, tmp)
    os.replace(tmp, path)  # a kill mid-write leaves the previous file intact


def save_checkpoint(path, model, optimizer, scheduler, step, best, args, keep=3):
    atomic_save({"step": step, "model": model.state_dict(), "optimizer": optimizer.state_dict(),
                 "scheduler": scheduler.state_dict(), "best": best,
                 "config": model.config.to_dict(), "args": vars(args),
                 "torch_rng": torch.get_rng_state()}, path)
    ckpts = checkpoint_paths(os.path.dirname(path))
    for old in ckpts[:-keep]:
        os.remove(old)


def load_checkpoint(path):
    if not os.path.isfile(path):
        raise ValueError(f"resume: checkpoint {path} does not exist")
    return torch.load(path, map_location="cpu")


class CsvLog:
    """Append-only CSV with a fixed header; on resume rows after the resumed step are dropped."""

    def __init__(self, path, fields, resume_step=None):
        self.path, self.fields = path, fields
        rows = []
        if resume_step is not None and os.path.isfile(path):
            with open(path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["step"]) <= resume_step]
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields)
            w.writeheader()
            w.writerows({k: r.get(k, "") for k in fields} for r in rows)

    def write(self, row):
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=self.fields).writerow(row)


TRAIN_FIELDS = ["step", "time_s", "loss", "hm_loss", "gpe_loss", "lr", "pairs_per_s"]
VAL_FIELDS = ["step", "time_s", "val_hm_loss", "val_gpe_loss", "val_pck", "val_pck_occluded",
              "val_err_px"]


def lr_lambda_factory(total_steps, decay_at, warmup_steps, factor=0.1):
    milestones = [int(f * total_steps) for f in decay_at]

    def lr_lambda(step):
        warm = min(1.0, (step + 1) / warmup_steps) if warmup_steps > 0 else 1.0
        return warm * factor ** sum(step >= m for m in milestones)
    return lr_lambda


# ---------------------------------------------------------------------------------------------
# Main


def build_parser():
    p = argparse.ArgumentParser(prog="train.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variant", choices=sorted(VARIANTS), default="fusion_gpe_pair",
                   help="fusion / GPE configuration (default: the shipped fusion_gpe_pair)")
    p.add_argument("--out", default=None, help="run directory (default runs/<variant>)")
    p.add_argument("--resume", action="store_true", help="continue from the latest checkpoint in --out")
    p.add_argument("--steps", type=int, default=12000, help="step budget (LR decays are fractions of it)")
    p.add_argument("--batch-size", type=int, default=4, help="view pairs per step")
    p.add_argument("--image-size", type=int, default=128, help="crop size (official 256)")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--decay-at", type=float, nargs="*", default=[0.5, 0.75],
                   help="fractions of --steps where the LR is multiplied by 0.1")
    p.add_argument("--warmup-steps", type=int, default=200, help="linear LR warm-up (from scratch)")
    p.add_argument("--gamma", type=float, default=10.0, help="epipolar field exponent")
    p.add_argument("--gpe-loss-weight", type=float, default=1.0)
    p.add_argument("--supervise-all-channels", action="store_true",
                   help="also supervise union channels 8/10/13 (thorax, upper_neck, head_top)")
    p.add_argument("--scale-min", type=float, default=0.85, help="crop zoom jitter, side x [min,max]")
    p.add_argument("--scale-max", type=float, default=1.1)
    p.add_argument("--shift", type=float, default=0.08, help="crop shift jitter, fraction of the side")
    p.add_argument("--d-model", type=int, default=256)
    p.add_argument("--heads", type=int, default=8)
    p.add_argument("--layers", type=int, default=3)
    p.add_argument("--ffn", type=int, default=1024)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2, help="torch.set_num_threads for the model")
    p.add_argument("--workers", type=int, default=1, help="data worker processes (0: in-process)")
    p.add_argument("--val-pairs", type=int, default=64)
    p.add_argument("--val-every", type=int, default=500)
    p.add_argument("--ckpt-every", type=int, default=250)
    p.add_argument("--export-every", type=int, default=1000)
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--cache-dir", default=None, help="validation-set cache (default: parent of --out)")
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar (log files only)")
    return p


def export_model(model, args, path, step, metrics):
    from transfusion_pose.export import export_torchscript
    provenance = {"variant": args.variant, "step": step, "trained_by": "transfusion_pose.train",
                  "data": "synth PairSampler random rigs", **{k: round(v, 5) for k, v in metrics.items()}}
    tmp = path + ".tmp.pt"
    export_torchscript(model, model.config, tmp, gpe_frame=args.gpe_frame, provenance=provenance)
    os.replace(tmp, path)


def main(argv=None):
    args = build_parser().parse_args(argv)
    if args.steps <= 0 or args.batch_size <= 0:
        raise ValueError("steps/batch-size: expected positive integers")
    if not (0 < args.scale_min <= args.scale_max):
        raise ValueError(f"scale-min/scale-max: expected 0 < min <= max, got {args.scale_min}, {args.scale_max}")
    variant = VARIANTS[args.variant]
    args.gpe_frame = variant["gpe_frame"]
    args.channels = len(UNION_JOINTS)
    args.out = args.out or os.path.join("runs", args.variant)
    args.cache_dir = args.cache_dir or os.path.dirname(os.path.abspath(args.out))
    ckpt_dir = os.path.join(args.out, "checkpoints")
    os.makedirs(ckpt_dir, exist_ok=True)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)

    config = TransFusionConfig(image_size=args.image_size, d_model=args.d_model, heads=args.heads,
                               layers=args.layers, ffn=args.ffn, channels=args.channels,
                               fusion=variant["fusion"], gpe=variant["gpe"])
    model = TransFusion(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=args.lr)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lr_lambda_factory(args.steps, args.decay_at, args.warmup_steps))
    step, best = 0, {"val_pck": -1.0, "step": -1}
    if args.resume and checkpoint_paths(ckpt_dir):
        ck = load_checkpoint(checkpoint_paths(ckpt_dir)[-1])
        if ck["config"] != config.to_dict():
            raise ValueError(f"resume: checkpoint config {ck['config']} differs from {config.to_dict()}")
        model.load_state_dict(ck["model"])
        optimizer.load_state_dict(ck["optimizer"])
        scheduler.load_state_dict(ck["scheduler"])
        torch.set_rng_state(ck["torch_rng"])
        step, best = ck["step"], ck["best"]
        print(f"resumed {args.out} at step {step}", flush=True)
    with open(os.path.join(args.out, "args.json"), "w") as f:
        json.dump(vars(args), f, indent=1)
    train_log = CsvLog(os.path.join(args.out, "train.csv"), TRAIN_FIELDS, step)
    val_log = CsvLog(os.path.join(args.out, "val.csv"), VAL_FIELDS, step)

    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum  # finish the current step, checkpoint, exit
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    val = validation_set(args, args.cache_dir) if args.val_every > 0 else None
    loader = torch.utils.data.DataLoader(PairStream(args, step), batch_size=None,
                                         num_workers=args.workers,
                                         persistent_workers=args.workers > 0)
    from tqdm import tqdm
    bar = tqdm(total=args.steps, initial=step, desc=args.variant, disable=args.no_progress,
               dynamic_ncols=True)
    elapsed_before = 0.0
    rows = list(csv.DictReader(open(train_log.path)))
    if rows:
        elapsed_before = float(rows[-1]["time_s"])
    t0 = time.time()
    t_log, pairs_since = time.time(), 0
    model.train()
    data = iter(loader)

    def checkpoint():
        save_checkpoint(os.path.join(ckpt_dir, f"step_{step:07d}.pt"), model, optimizer, scheduler,
                        step, best, args)

    while step < args.steps and stop["signal"] is None:
        b = next(data)
        heatmaps, gpe_out = model(b["images"], b["rays"] if config.gpe == "geometry" else None)
        field = None
        if gpe_out is not None:
            # The target is frame invariant, so it always comes from the world rays.
            field = symmetric_epipolar_target(b["rays_world"][:, 0], b["centres"][:, 0],
                                              b["rays_world"][:, 1], b["centres"][:, 1], args.gamma)
        loss, hm_loss, gpe_loss = transfusion_loss(heatmaps, b["target"], b["weight"], gpe_out,
                                                   field, args.gpe_loss_weight)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        scheduler.step()
        step += 1
        pairs_since += args.batch_size
        bar.update(1)
        now = time.time()
        if not math.isfinite(float(loss)):
            raise FloatingPointError(f"loss: {float(loss)} at step {step}")
        if step % args.log_every == 0:
            rate = pairs_since / max(now - t_log, 1e-9)
            train_log.write({"step": step, "time_s": round(elapsed_before + now - t0, 1),
                             "loss": f"{float(loss):.6f}", "hm_loss": f"{float(hm_loss):.6f}",
                             "gpe_loss": f"{float(gpe_loss):.6f}",
                             "lr": f"{scheduler.get_last_lr()[0]:.3g}", "pairs_per_s": f"{rate:.3f}"})
            bar.set_postfix(loss=f"{float(loss):.4f}", gpe=f"{float(gpe_loss):.4f}")
            t_log, pairs_since = now, 0
        if val is not None and (step % args.val_every == 0 or step == args.steps):
            metrics = validate(model, val, args)
            val_log.write({"step": step, "time_s": round(elapsed_before + time.time() - t0, 1),
                           **{k: f"{v:.6f}" for k, v in metrics.items()}})
            bar.write(f"step {step}: " + " ".join(f"{k}={v:.4f}" for k, v in metrics.items()))
            if metrics["val_pck"] > best["val_pck"]:
                best = {"val_pck": metrics["val_pck"], "step": step, **metrics}
                atomic_save({"step": step, "model": model.state_dict(), "config": config.to_dict(),
                             "metrics": metrics, "args": vars(args)},
                            os.path.join(args.out, "best.pt"))
                export_model(model, args, os.path.join(args.out, "model_best.pt"), step, metrics)
            try:
                from transfusion_pose.plots import plot_training
                plot_training(args.out, os.path.join(args.out, "training.png"))
            except Exception as exc:  # a plot must never kill a long run
                bar.write(f"plot failed: {exc}")
        if step % args.ckpt_every == 0:
            checkpoint()
        if args.export_every > 0 and step % args.export_every == 0:
            export_model(model, args, os.path.join(args.out, "model_latest.pt"), step, {})
    checkpoint()
    bar.close()
    if stop["signal"] is not None:
        print(f"stopped by signal {stop['signal']} at step {step}; checkpoint written", flush=True)
    else:
        export_model(model, args, os.path.join(args.out, "model_latest.pt"), step, {})
        print(f"done: {step} steps, best val_pck {best['val_pck']:.4f} at step {best['step']}",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
