"""Training engine: one optimisation step, validation, the learning-rate schedule, the logs and
the training loop (DETR's engine.py to train.py's main.py), plus the --benchmark timing.
"""
import argparse
import csv
import dataclasses
import json
import math
import os
import signal
import sys
import time

import torch

from transfusion_pose import checkpoints, train_data
from transfusion_pose.cpu import blas_core
from transfusion_pose.heatmap_decoding import heatmap_argmax
from transfusion_pose.losses import symmetric_epipolar_target, transfusion_loss
from transfusion_pose.model import TransFusion, set_attention_dropout
from transfusion_pose.precision import Bf16Compute
from transfusion_pose.skeleton import UNION_TO_H36M
from transfusion_pose.targets import HEATMAP_STRIDE, supervised_channels

# 2-D validation threshold: the official JDR radius (0.5 x image_size/10) in crop pixels.
PCK_FRACTION = 0.05


# ---------------------------------------------------------------------------------------------
# Validation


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
        pred = heatmap_argmax(heatmaps[:, :, UNION_TO_H36M])[0] * HEATMAP_STRIDE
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
# Logs and the learning-rate schedule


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


def resume_lr(optimizer, scheduler, step, args):
    """After a resume: a given --lr replaces the checkpoint's base LR (a warm restart), and a
    schedule that would raise the LR is warned about (stderr)."""
    saved_lr = optimizer.param_groups[0]["lr"]
    if args.lr is not None:
        set_base_lr(optimizer, scheduler, args.lr)
    print(f"resumed {args.out} at step {step} (base lr {scheduler.base_lrs[0]:.3g})", flush=True)
    warning = lr_jump_warning(saved_lr, scheduler.base_lrs[0] * scheduler.lr_lambdas[0](step),
                              step, args)
    if warning:
        print(warning, file=sys.stderr, flush=True)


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
# One optimisation step, weight averaging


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
                                               field, args.gpe_loss_weight,
                                               args.ohkm)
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
    td = train_data
    sampler = td.make_sampler(args.seed, args.image_size)
    supervised = supervised_channels(args.channels, args.supervise_all_channels)
    cache = td.SampleCache(None, sampler)
    fixed = td.collate([td.make_example(td.sample_views(td.robust_sample(cache, i)),
                                        args.image_size, args.gpe_frame, supervised)
                        for i in range(4)])
    opt = torch.optim.Adam(old_model.parameters(), lr=1e-4)
    old_s, _ = _time_steps(old_model, None, opt, [fixed] * (n + 1), old_args)
    del old_model, opt

    model = TransFusion(config).train()
    set_attention_dropout(model, args.attention_dropout)
    compute = Bf16Compute(model) if args.precision == "bf16" else None
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    with tempfile.TemporaryDirectory(prefix="bench_samples_") as tmp:
        stream_args = argparse.Namespace(**{**vars(args), "sample_cache": tmp})
        loader = torch.utils.data.DataLoader(td.PairStream(stream_args, 0), batch_size=None,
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
# The training loop


def fit(args, model, optimizer, scheduler, step, best, ema, loader, val):
    """Train from `step` to args.steps (or a SIGTERM/SIGINT: finish the step, checkpoint, exit):
    logs (train.csv, val.csv, training.png), checkpoints every --ckpt-every steps, best.pt and
    model_best.pt at the best validation PCK, model_latest.pt every --export-every (kept as
    exports/step_N.pt) and at the end."""
    config = model.config
    ckpt_dir = os.path.join(args.out, "checkpoints")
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
        checkpoints.save_checkpoint(checkpoints.checkpoint_path(ckpt_dir, step), model,
                                    optimizer, scheduler, step, best, args, ema=ema)

    def export_latest():
        """model_latest.pt, carrying this step's validation where there was one (the card quotes
        it)."""
        nonlocal exported_step
        checkpoints.export_model(ema.model if ema else model, args,
                                 os.path.join(args.out, "model_latest.pt"), step,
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
                checkpoints.atomic_save({"step": step, "model": shown.state_dict(),
                                         "config": config.to_dict(), "metrics": metrics,
                                         "args": vars(args)}, os.path.join(args.out, "best.pt"))
                checkpoints.export_model(shown, args, os.path.join(args.out, "model_best.pt"),
                                         step, metrics)
            try:
                from transfusion_pose.plots import plot_training
                plot_training(args.out, os.path.join(args.out, "training.png"))
            except Exception as exc:  # a plot must never kill a long run
                bar.write(f"plot failed: {exc}")
        if step % args.ckpt_every == 0:
            checkpoint()
        if args.export_every > 0 and step % args.export_every == 0:
            export_latest()
            kept = checkpoints.step_export_path(args.out, step)
            os.makedirs(os.path.dirname(kept), exist_ok=True)
            checkpoints.copy_atomic(os.path.join(args.out, "model_latest.pt"), kept)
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
