"""Train TransFusion on synthetic view pairs from random rigs (CLI: scripts/train.py --help).

One step = a batch of view pairs drawn by the synth PairSampler (2-8 camera rigs, occluders,
appearance/colour jitter, crops rendered with scale/translation jitter), turned into official targets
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
from transfusion_pose.cpu import blas_core, resolve_precision
from transfusion_pose.model import (TransFusion, TransFusionConfig, preprocess_crops,
                                    set_attention_dropout)
from transfusion_pose.precision import Bf16Compute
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


def sample_views(sample):
    """The two views of a PairSampler item, as dicts with image, camera, crop, joints, visible."""
    views = sample["views"] if isinstance(sample, dict) else sample
    if len(views) != 2:
        raise ValueError(f"sample: expected 2 views, got {len(views)}")
    out = []
    for v in views:
        missing = [k for k in ("image", "camera", "center", "side", "joints_2d", "visible") if k not in v]
        if missing:
            raise ValueError(f"sample: view lacks {missing}")
        out.append(dict(image=np.asarray(v["image"]), camera=v["camera"],
                        crop=(np.asarray(v["center"], np.float64), float(v["side"])),
                        joints_image=np.asarray(v["joints_2d"], np.float64),
                        visible=np.asarray(v["visible"], bool)))
    return out


def make_example(views, image_size, gpe_frame, supervised):
    """PairExample from two sample views (crop jitter is the sampler's: it renders the jittered
    crop itself, so no black borders appear)."""
    images, crops, cams = [], [], []
    for v in views:
        image = v["image"]
        crop = v["crop"] if isinstance(v["crop"], Crop) else Crop(v["crop"][0], v["crop"][1], image_size)
        if image.shape[:2] != (image_size, image_size):
            raise ValueError(f"image_size: sampler crops are {image.shape[:2]}, expected {image_size}")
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
    from transfusion_pose.synth.sample import PairSampler  # heavy import only when needed
    return PairSampler(seed, image_size=image_size, **kwargs)


class SampleCache:
    """Rendered samples on disk, keyed by (sampler seed, index): variants trained later reuse the
    exact pairs the first run rendered (same data, and rendering is ~40% of a step's CPU).

    A sample is a pure function of (seed, index), so a cache hit equals a fresh render. A lock
    file marks a sample being rendered by another run; stale locks (> 120 s) are ignored.
    """

    LOCK_TIMEOUT_S = 120.0

    def __init__(self, directory, sampler):
        self.dir = directory
        self.sampler = sampler
        if directory:
            os.makedirs(directory, exist_ok=True)

    def _path(self, i):
        return os.path.join(self.dir, f"{i // 1000:05d}", f"{i:08d}.npz")

    def get(self, i):
        if not self.dir:
            return self.sampler.sample(i)
        path = self._path(i)
        lock = path + ".lock"
        deadline = time.time() + self.LOCK_TIMEOUT_S
        while True:
            if os.path.isfile(path):
                try:
                    return self.load(path)
                except Exception:  # a torn/corrupt file: render again
                    break
            os.makedirs(os.path.dirname(path), exist_ok=True)
            try:
                fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
                os.close(fd)
                break
            except FileExistsError:
                try:
                    stale = time.time() - os.path.getmtime(lock) > self.LOCK_TIMEOUT_S
                except OSError:
                    stale = False
                if stale or time.time() > deadline:
                    break
                time.sleep(0.2)
        try:
            sample = self.sampler.sample(i)
            self.save(path, sample)
        finally:
            if os.path.exists(lock):
                os.remove(lock)
        return sample

    @staticmethod
    def save(path, sample):
        arrays = {}
        for k, v in enumerate(sample["views"]):
            cam = v["camera"]
            ok, png = cv2.imencode(".png", v["image"])
            if not ok:
                raise ValueError(f"sample: view {k} image cannot be PNG-encoded")
            arrays.update({f"v{k}_png": png.reshape(-1), f"v{k}_center": v["center"],
                           f"v{k}_side": np.float64(v["side"]), f"v{k}_joints_2d": v["joints_2d"],
                           f"v{k}_visible": v["visible"], f"v{k}_K": cam.K, f"v{k}_D": cam.D,
                           f"v{k}_R": cam.R, f"v{k}_C": cam.C,
                           f"v{k}_wh": np.array([cam.width, cam.height]),
                           f"v{k}_meta": np.array([cam.name, cam.distortion_model])})
        arrays["joints_3d"] = sample["joints_3d"]
        tmp = path + ".tmp.npz"
        np.savez(tmp, **arrays)
        os.replace(tmp, path)

    @staticmethod
    def load(path):
        from transfusion_pose.camera_model import CameraModel
        with np.load(path) as z:
            views = []
            for k in range(2):
                name, model = (str(x) for x in z[f"v{k}_meta"])
                w, h = (int(x) for x in z[f"v{k}_wh"])
                cam = CameraModel(w, h, z[f"v{k}_K"], z[f"v{k}_D"], model, z[f"v{k}_R"],
                                  z[f"v{k}_C"], name)
                views.append({"image": cv2.imdecode(z[f"v{k}_png"], cv2.IMREAD_COLOR),
                              "camera": cam, "center": z[f"v{k}_center"],
                              "side": float(z[f"v{k}_side"]), "joints_2d": z[f"v{k}_joints_2d"],
                              "visible": z[f"v{k}_visible"]})
            return {"views": views, "joints_3d": z["joints_3d"]}


def reuse_schedule(slot, reuse, block):
    """Global sample slot -> (sample index, pass). Slots come in windows of block*reuse: each
    block of `block` rendered samples is shown `reuse` times, in a fresh order each pass, so a
    sample is rendered once and reused (rendering is the data path's cost) but never twice in a
    batch. reuse=1 is the identity (slot i -> sample i, pass 0)."""
    if reuse <= 1:
        return slot, 0
    window, within = divmod(slot, block * reuse)
    pass_, pos = divmod(within, block)
    order = np.random.default_rng([window, pass_, 7]).permutation(block)
    return window * block + int(order[pos]), pass_


def photometric_jitter(image, rng):
    """A reused crop seen anew: per-channel gain, brightness, gamma, sensor noise (uint8 BGR)."""
    x = image.astype(np.float32) / 255.0
    x = x ** rng.uniform(0.8, 1.25)
    x = x * rng.uniform(0.85, 1.15, 3) + rng.uniform(-0.06, 0.06)
    x = x + rng.normal(0.0, rng.uniform(0.0, 0.025), x.shape)
    return np.clip(x * 255.0 + 0.5, 0, 255).astype(np.uint8)


def reused_sample(cache, index, pass_):
    """robust_sample, with the views photometrically re-jittered on passes after the first."""
    sample = robust_sample(cache, index)
    if pass_ == 0:
        return sample
    rng = np.random.default_rng([index, pass_, 11])
    views = [dict(v, image=photometric_jitter(v["image"], rng)) for v in sample["views"]]
    return dict(sample, views=views)


class PairStream(torch.utils.data.IterableDataset):
    """Batches from step `start_step` on: batch s holds slots s*B .. s*B+B-1 (reuse_schedule maps
    a slot to a sample of the training sampler), so the stream (and a resumed run's) is a pure
    function of (seed, step); with several workers, worker w makes the batches s = w mod W (the
    DataLoader interleaves them in order)."""

    def __init__(self, args, start_step):
        super().__init__()
        self.args = args
        self.start_step = start_step

    def __iter__(self):
        a = self.args
        info = torch.utils.data.get_worker_info()
        wid, nworkers = (0, 1) if info is None else (info.id, info.num_workers)
        if info is not None:
            # Ctrl-C (or a kill of the process group, pkill -f) reaches the workers too: only the
            # main process checkpoints and stops, and it ends the workers itself.
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            torch.set_num_threads(1)
            try:  # the renderer's many tiny BLAS calls crawl with a threaded OpenBLAS when loaded
                from transfusion_pose.synth.runtime import limit_blas_threads
                limit_blas_threads(1)
            except ImportError:
                pass
        cv2.setNumThreads(1)
        sampler = make_sampler(a.seed, a.image_size, scale_jitter=a.scale_jitter,
                               shift_jitter=a.shift_jitter)
        cache = SampleCache(a.sample_cache, sampler)
        supervised = supervised_channels(a.channels, a.supervise_all_channels)
        reuse = getattr(a, "reuse", 1)
        step = self.start_step + wid
        while True:
            batch = []
            for k in range(a.batch_size):
                index, pass_ = reuse_schedule(step * a.batch_size + k, reuse, REUSE_BLOCK)
                batch.append(make_example(sample_views(reused_sample(cache, index, pass_)),
                                          a.image_size, a.gpe_frame, supervised))
            yield collate(batch)
            step += nworkers


# Samples per reuse block: a reused sample comes back ~REUSE_BLOCK samples later.
REUSE_BLOCK = 512


# Stand-in indices for samples the sampler cannot make (far beyond any step budget).
SUBSTITUTE_OFFSET = 100_000_000


def robust_sample(cache, index, tries=5):
    """cache.get(index), or, where the sampler raises ValueError for that index (e.g. a pose
    whose root ends up behind a camera), the first of index + k*SUBSTITUTE_OFFSET that works:
    deterministic, so every run and variant gets the same substitute."""
    for k in range(tries):
        try:
            return cache.get(index + k * SUBSTITUTE_OFFSET)
        except ValueError as exc:
            print(f"sample {index + k * SUBSTITUTE_OFFSET}: {exc}; using a substitute", flush=True)
    raise ValueError(f"sample: {tries} substitutes of index {index} failed")


def validation_set(args, cache_dir):
    """The fixed held-out pairs (seed VAL_SEED_BASE, no crop jitter), cached as npz and shared by
    all variants. Cached per GPE frame since the GPE input rays differ; the images are identical."""
    os.makedirs(cache_dir, exist_ok=True)
    sup = "all" if args.supervise_all_channels else "17"
    path = os.path.join(cache_dir, f"val_{args.val_pairs}_{args.image_size}_{args.gpe_frame}_{sup}.npz")
    if os.path.isfile(path):
        with np.load(path) as z:
            return {k: torch.from_numpy(z[k]) for k in z.files}
    sampler = make_sampler(VAL_SEED_BASE, args.image_size, scale_jitter=0.0, shift_jitter=0.0)
    supervised = supervised_channels(args.channels, args.supervise_all_channels)
    from tqdm import tqdm
    examples = [make_example(sample_views(robust_sample(SampleCache(None, sampler), i)),
                             args.image_size, args.gpe_frame, supervised)
                for i in tqdm(range(args.val_pairs), desc="validation pairs", leave=False)]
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


def save_checkpoint(path, model, optimizer, scheduler, step, best, args, keep=3, ema=None):
    state = {"step": step, "model": model.state_dict(), "optimizer": optimizer.state_dict(),
             "scheduler": scheduler.state_dict(), "best": best,
             "config": model.config.to_dict(), "args": vars(args),
             "torch_rng": torch.get_rng_state()}
    if ema is not None:
        state["ema"] = ema.model.state_dict()
    atomic_save(state, path)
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


DEFAULT_LR = 1e-3
TRAIN_FIELDS = ["step", "time_s", "loss", "hm_loss", "gpe_loss", "lr", "pairs_per_s"]
VAL_FIELDS = ["step", "time_s", "val_hm_loss", "val_gpe_loss", "val_pck", "val_pck_occluded",
              "val_err_px"]


def lr_lambda_factory(total_steps, decay_at, warmup_steps, factor=0.1):
    milestones = [int(f * total_steps) for f in decay_at]

    def lr_lambda(step):
        warm = min(1.0, (step + 1) / warmup_steps) if warmup_steps > 0 else 1.0
        return warm * factor ** sum(step >= m for m in milestones)
    return lr_lambda


def set_base_lr(optimizer, scheduler, lr):
    """A resumed scheduler restores the checkpoint's base LR; a new --lr must replace it there and
    in the optimizer (whose current LR the scheduler sets on its next step)."""
    scheduler.base_lrs = [lr for _ in scheduler.base_lrs]
    factor = scheduler.lr_lambdas[0](scheduler.last_epoch)
    for group in optimizer.param_groups:
        group["initial_lr"] = lr
        group["lr"] = lr * factor


def lr_jump_warning(saved_lr, new_lr, step, args):
    """The decays are fractions of --steps, so resuming with a larger --steps (or other --decay-at)
    can raise the learning rate of a run that had already decayed; say so, or None."""
    if new_lr <= saved_lr * 1.01:
        return None
    return (f"train.py: WARNING: resuming {args.out} at step {step} raises the learning rate from "
            f"{saved_lr:.3g} to {new_lr:.3g} (--steps {args.steps} --decay-at "
            f"{' '.join(str(f) for f in args.decay_at)} put the decays at steps "
            f"{[int(f * args.steps) for f in args.decay_at]})")


# ---------------------------------------------------------------------------------------------
# One optimisation step, weight averaging, warm starts


def train_step(model, compute, optimizer, b, args):
    """Forward, loss (fp32), backward, Adam step on the fp32 master weights. `compute` is the
    Bf16Compute of `model` for bf16, or None for fp32. Returns (loss, hm_loss, gpe_loss)."""
    rays = b["rays"] if model.config.gpe == "geometry" else None
    heatmaps, gpe_out = (compute or model)(b["images"], rays)
    field = None
    if gpe_out is not None:
        # The target is frame invariant, so it always comes from the world rays.
        field = symmetric_epipolar_target(b["rays_world"][:, 0], b["centres"][:, 0],
                                          b["rays_world"][:, 1], b["centres"][:, 1], args.gamma)
    loss, hm_loss, gpe_loss = transfusion_loss(heatmaps, b["target"], b["weight"], gpe_out,
                                               field, args.gpe_loss_weight)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if compute is not None:
        compute.grads_to_master()
    optimizer.step()
    return loss, hm_loss, gpe_loss


class Ema:
    """Exponential moving average of a model's weights (BN running statistics copied): a
    constant-LR run that goes on across sessions gets the benefit of an LR decay without one."""

    def __init__(self, model, decay):
        if not 0.0 < decay < 1.0:
            raise ValueError(f"ema: expected a decay in (0, 1), got {decay}")
        import copy
        self.decay = decay
        self.model = copy.deepcopy(model).eval()
        for p in self.model.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, model):
        for (_, e), (_, p) in zip(self.model.named_parameters(), model.named_parameters()):
            e.lerp_(p.detach(), 1.0 - self.decay)
        for (_, e), (_, b) in zip(self.model.named_buffers(), model.named_buffers()):
            e.copy_(b)


def init_state(path, config):
    """Weights to start a run from: an exported TorchScript model (models/transfusion_pose.pt)
    or a training checkpoint / best.pt. The architecture must match; dropout may differ."""
    if not os.path.isfile(path):
        raise ValueError(f"init-from: {path} does not exist")
    import zipfile
    scripted = zipfile.is_zipfile(path) and any(
        n.endswith("/constants.pkl") for n in zipfile.ZipFile(path).namelist())
    obj = None if scripted else torch.load(path, map_location="cpu")
    if isinstance(obj, dict) and "model" in obj:
        state, saved = obj["model"], obj.get("config", {})
    else:
        from transfusion_pose.export import load_eager_from_export
        eager = load_eager_from_export(path)
        state, saved = eager.state_dict(), eager.config.to_dict()
    ignore = ("dropout", "attention")
    mine = {k: v for k, v in config.to_dict().items() if k not in ignore}
    theirs = {k: v for k, v in saved.items() if k not in ignore}
    if theirs and theirs != mine:
        diff = {k: (theirs.get(k), mine.get(k)) for k in mine if theirs.get(k) != mine.get(k)}
        raise ValueError(f"init-from: {path} has another architecture (saved, this run): {diff}")
    return state


# ---------------------------------------------------------------------------------------------
# Training benchmark (--benchmark N)


def _time_steps(model, compute, optimizer, batches, args):
    """Seconds per step and the share of it spent waiting for data, over the given batches."""
    batches = iter(batches)
    train_step(model, compute, optimizer, next(batches), args)  # warm-up: allocation, oneDNN JIT
    wait = 0.0
    n = 0
    t0 = time.perf_counter()
    while True:
        t = time.perf_counter()
        try:
            b = next(batches)
        except StopIteration:
            break
        wait += time.perf_counter() - t
        train_step(model, compute, optimizer, b, args)
        n += 1
    total = time.perf_counter() - t0
    return total / n, wait / total


def benchmark(args, config):
    """The old recipe (fp32, batch 4, dropout 0.1 on attention too, ConvTranspose, one fixed
    batch: no data cost at all) against this run's recipe through its real data path (fresh
    sample cache, --workers, --reuse), the same model size, in one process. Prints JSON last."""
    import tempfile
    n = args.benchmark
    old_args = argparse.Namespace(**{**vars(args), "batch_size": 4})
    old_model = TransFusion(dataclasses.replace(config, dropout=0.1)).train()
    set_attention_dropout(old_model, 0.1)
    sampler = make_sampler(args.seed, args.image_size)
    supervised = supervised_channels(args.channels, args.supervise_all_channels)
    fixed = collate([make_example(sample_views(robust_sample(SampleCache(None, sampler), i)),
                                  args.image_size, args.gpe_frame, supervised) for i in range(4)])
    opt = torch.optim.Adam(old_model.parameters(), lr=1e-4)
    old_s, _ = _time_steps(old_model, None, opt, [fixed] * (n + 1), old_args)
    del old_model, opt

    model = TransFusion(config).train()
    set_attention_dropout(model, args.attention_dropout)
    compute = Bf16Compute(model) if args.precision == "bf16" else None
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    with tempfile.TemporaryDirectory(prefix="bench_samples_") as tmp:
        stream_args = argparse.Namespace(**{**vars(args), "sample_cache": tmp})
        loader = torch.utils.data.DataLoader(PairStream(stream_args, 0), batch_size=None,
                                             num_workers=args.workers)
        data = iter(loader)
        next(data)  # the workers' start-up is not a training cost
        new_s, wait = _time_steps(model, compute, opt, (next(data) for _ in range(n + 1)), args)
        del data, loader
    result = {"fp32_pairs_per_s": round(4 / old_s, 3),
              "fast_pairs_per_s": round(args.batch_size / new_s, 3),
              "ratio": round((args.batch_size / new_s) / (4 / old_s), 3),
              "data_wait_pct": round(100 * wait, 2),
              "precision": args.precision, "batch_size": args.batch_size,
              "threads": args.threads, "workers": args.workers, "reuse": args.reuse,
              "blas_core": blas_core(), "image_size": args.image_size, "steps": n}
    print(json.dumps(result), flush=True)
    return 0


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
    p.add_argument("--batch-size", type=int, default=8,
                   help="view pairs per step (throughput is flat from 4 to 16 on 2 cores)")
    p.add_argument("--precision", choices=("auto", "bf16", "fp32"), default="auto",
                   help="auto: bf16 compute with fp32 master weights where the CPU has AMX-BF16 "
                        "or AVX512-BF16, else fp32 (one line says which and why)")
    p.add_argument("--dropout", type=float, default=0.1, help="residual/FFN dropout (official 0.1)")
    p.add_argument("--attention-dropout", type=float, default=0.0,
                   help="dropout on the attention maps (official 0.1; 0 by default: its masks "
                        "were 22%% of a 2-core training step)")
    p.add_argument("--init-from", default=None,
                   help="start a new run from these weights (an exported .pt such as "
                        "models/transfusion_pose.pt, or a training checkpoint); ignored when "
                        "--resume finds a checkpoint")
    p.add_argument("--ema", type=float, default=0.0,
                   help="exponential moving average of the weights (e.g. 0.999): validation, "
                        "best.pt and the exports use the average (0: off)")
    p.add_argument("--reuse", type=int, default=1,
                   help="show each rendered sample this many times (photometrically re-jittered "
                        "after the first), so rendering keeps up with training")
    p.add_argument("--benchmark", type=int, default=0, metavar="N",
                   help="time N steps of the old recipe (fp32, batch 4, all dropouts 0.1, "
                        "ConvTranspose) and N of this one (its data path included), print one "
                        "JSON line, exit")
    p.add_argument("--image-size", type=int, default=128, help="crop size (official 256)")
    p.add_argument("--lr", type=float, default=None,
                   help="base learning rate (default 1e-3); with --resume it replaces the "
                        "checkpoint's (a warm restart), without it the checkpoint's is kept")
    p.add_argument("--decay-at", type=float, nargs="*", default=[0.5, 0.75],
                   help="fractions of --steps where the LR is multiplied by 0.1")
    p.add_argument("--warmup-steps", type=int, default=200, help="linear LR warm-up (from scratch)")
    p.add_argument("--gamma", type=float, default=10.0, help="epipolar field exponent")
    p.add_argument("--gpe-loss-weight", type=float, default=1.0)
    p.add_argument("--supervise-all-channels", action="store_true",
                   help="also supervise union channels 8/10/13 (thorax, upper_neck, head_top)")
    p.add_argument("--scale-jitter", type=float, default=0.1,
                   help="crop side x U(1-s, 1+s), rendered by the sampler (no rotation)")
    p.add_argument("--shift-jitter", type=float, default=0.05,
                   help="crop centre + U(-t, t) x side, rendered by the sampler")
    p.add_argument("--sample-cache", default=None,
                   help="rendered-sample cache shared by runs (default runs/samples_seed<seed>_<size>; "
                        "'' disables)")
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
    if not 0 <= args.seed < VAL_SEED_BASE:
        raise ValueError(f"seed: training seeds must lie in [0, {VAL_SEED_BASE}) (validation and "
                         "benchmark rigs use the seeds above)")
    variant = VARIANTS[args.variant]
    args.gpe_frame = variant["gpe_frame"]
    args.channels = len(UNION_JOINTS)
    args.out = args.out or os.path.join("runs", args.variant)
    args.cache_dir = args.cache_dir or os.path.dirname(os.path.abspath(args.out))
    if args.sample_cache is None:
        args.sample_cache = os.path.join(args.cache_dir, f"samples_seed{args.seed}_{args.image_size}_"
                                         f"j{args.scale_jitter:g}_{args.shift_jitter:g}")
    ckpt_dir = os.path.join(args.out, "checkpoints")
    os.makedirs(ckpt_dir, exist_ok=True)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)

    config = TransFusionConfig(image_size=args.image_size, d_model=args.d_model, heads=args.heads,
                               layers=args.layers, ffn=args.ffn, channels=args.channels,
                               fusion=variant["fusion"], gpe=variant["gpe"], dropout=args.dropout)
    args.precision, precision_note = resolve_precision(args.precision)
    print(f"train.py: precision {precision_note}; OpenBLAS core {blas_core()}", flush=True)
    if args.benchmark > 0:
        return benchmark(args, config)
    model = TransFusion(config)
    set_attention_dropout(model, args.attention_dropout)
    optimizer = torch.optim.Adam(model.parameters(), lr=args.lr or DEFAULT_LR)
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
        saved_lr = optimizer.param_groups[0]["lr"]
        if args.lr is not None:
            set_base_lr(optimizer, scheduler, args.lr)
        print(f"resumed {args.out} at step {step} (base lr {scheduler.base_lrs[0]:.3g})", flush=True)
        warning = lr_jump_warning(saved_lr,
                                  scheduler.base_lrs[0] * scheduler.lr_lambdas[0](step), step, args)
        if warning:
            print(warning, file=sys.stderr, flush=True)
    elif args.init_from:
        model.load_state_dict(init_state(args.init_from, config), strict=True)
        print(f"initialised from {args.init_from}", flush=True)
    ema = Ema(model, args.ema) if args.ema > 0 else None
    if ema is not None and args.resume and checkpoint_paths(ckpt_dir) and "ema" in ck:
        ema.model.load_state_dict(ck["ema"])
    compute = Bf16Compute(model) if args.precision == "bf16" else None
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
    # In a log file (nohup) a bar line every minute is enough.
    bar = tqdm(total=args.steps, initial=step, desc=args.variant, disable=args.no_progress,
               dynamic_ncols=True, mininterval=0.5 if sys.stderr.isatty() else 60)
    elapsed_before = 0.0
    rows = list(csv.DictReader(open(train_log.path)))
    if rows:
        elapsed_before = float(rows[-1]["time_s"])
    t0 = time.time()
    t_log, pairs_since = time.time(), 0
    model.train()
    data = iter(loader)
    validated = (None, {})  # (step, metrics) of the latest validation, for the exports
    exported_step = None

    def checkpoint():
        save_checkpoint(os.path.join(ckpt_dir, f"step_{step:07d}.pt"), model, optimizer, scheduler,
                        step, best, args, ema=ema)

    def export_latest():
        """model_latest.pt, carrying this step's validation where there was one (the card quotes
        it)."""
        nonlocal exported_step
        export_model(ema.model if ema else model, args, os.path.join(args.out, "model_latest.pt"), step,
                     validated[1] if validated[0] == step else {})
        exported_step = step

    while step < args.steps and stop["signal"] is None:
        b = next(data)
        loss, hm_loss, gpe_loss = train_step(model, compute, optimizer, b, args)
        scheduler.step()
        if ema is not None:
            ema.update(model)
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
            metrics = validate(ema.model if ema else model, val, args)
            validated = (step, metrics)
            val_log.write({"step": step, "time_s": round(elapsed_before + time.time() - t0, 1),
                           **{k: f"{v:.6f}" for k, v in metrics.items()}})
            bar.write(f"step {step}: " + " ".join(f"{k}={v:.4f}" for k, v in metrics.items()))
            if metrics["val_pck"] > best["val_pck"]:
                best = {"val_pck": metrics["val_pck"], "step": step, **metrics}
                shown = ema.model if ema else model
                atomic_save({"step": step, "model": shown.state_dict(), "config": config.to_dict(),
                             "metrics": metrics, "args": vars(args)},
                            os.path.join(args.out, "best.pt"))
                export_model(shown, args, os.path.join(args.out, "model_best.pt"), step, metrics)
            try:
                from transfusion_pose.plots import plot_training
                plot_training(args.out, os.path.join(args.out, "training.png"))
            except Exception as exc:  # a plot must never kill a long run
                bar.write(f"plot failed: {exc}")
        if step % args.ckpt_every == 0:
            checkpoint()
        if args.export_every > 0 and step % args.export_every == 0:
            export_latest()
    checkpoint()
    bar.close()
    if exported_step != step:  # not already exported by --export-every at the last step
        export_latest()  # also on a stop: the next session can ship what this one trained
    if stop["signal"] is not None:
        print(f"stopped by signal {stop['signal']} at step {step}; checkpoint and model_latest.pt "
              "written", flush=True)
    else:
        print(f"done: {step} steps, best val_pck {best['val_pck']:.4f} at step {best['step']}",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
