"""Training data and loop of the person localiser (CLI: scripts/train_localiser.py --help).

Data: full frames of random rigs (2-6 cameras, rendered at RENDER_SIDE px on the longer side),
random rooms and occluders, a random pose anywhere in an area twice the capture area (so the
person is seen all over the frame, partly outside it, or not at all), letterboxed to the
localiser's input. Every sample is a pure function of (seed, index) and is cached on disk, so
the data is rendered once and reused for many epochs with flips and photometric jitter.
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import torch

from transfusion_pose import localiser as loc

RENDER_SIDE = 256
VAL_SEED = 1_000_003


def render_sample(seed, index, bank=None):
    """(canvases [V,S,S,3] uint8, scales [V], roots [V,2] original px, inside [V] bool) of one
    random rig, world and pose."""
    from transfusion_pose.rig import Rig, RigCamera
    from transfusion_pose.synth.rig_sampler import sample_rig
    from transfusion_pose.synth.sample import FrameRenderer, random_poses, sample_world
    rng = np.random.default_rng([seed, index])
    rig = sample_rig(rng, int(rng.integers(2, 7)))
    cams = [RigCamera(c.name, c.image_topic, c.camera_info_topic, c.frame_id,
                      c.model.scaled(RENDER_SIDE / max(c.model.width, c.model.height)))
            for c in rig.cameras]
    rig = Rig(rig.world_frame, cams, list(rig.pairs))
    world = sample_world(rng, rig, occluders=(0, 4), bank=bank)
    world.area_radius *= 2.0  # the person all over the frame, sometimes out of it
    frame = FrameRenderer(world).render(random_poses(rng, world, 1)[0], rng)
    canvases, scales, roots, inside = [], [], [], []
    for cam in rig.models():
        view = frame["views"][cam.name]
        canvas, scale = loc.letterbox(view["image"])
        uv = np.asarray(view["joints_2d"][0], np.float64)
        in_front = (cam.R @ (frame["joints_3d"][0] - cam.C))[2] > 0
        ok = bool(in_front and np.all(np.isfinite(uv)) and 0 <= uv[0] < cam.width
                  and 0 <= uv[1] < cam.height)
        canvases.append(canvas)
        scales.append(scale)
        roots.append(uv if ok else np.array([np.nan, np.nan]))
        inside.append(ok)
    return np.stack(canvases), np.array(scales), np.stack(roots), np.array(inside)


class ViewCache:
    """Rendered samples as npz files dir/<index>.npz; views of all samples flattened."""

    def __init__(self, directory, seed):
        self.dir, self.seed = directory, seed
        os.makedirs(directory, exist_ok=True)

    def path(self, i):
        return os.path.join(self.dir, f"{i:07d}.npz")

    def ensure(self, n, desc="rendering"):
        from tqdm import tqdm
        from transfusion_pose.synth.runtime import tune_for_rendering
        from transfusion_pose.synth.scene import scene_bank
        todo = [i for i in range(n) if not os.path.isfile(self.path(i))]
        if not todo:
            return
        tune_for_rendering()
        bank = scene_bank(self.seed % 1000)
        for i in tqdm(todo, desc=desc, unit="sample"):
            c, s, r, v = render_sample(self.seed, i, bank)
            tmp = self.path(i) + ".tmp.npz"
            np.savez(tmp, canvases=c, scales=s, roots=r, inside=v)
            os.replace(tmp, self.path(i))

    def load(self, n):
        parts = {k: [] for k in ("canvases", "scales", "roots", "inside")}
        for i in range(n):
            with np.load(self.path(i)) as z:
                for k in parts:
                    parts[k].append(z[k])
        return {k: np.concatenate(v) for k, v in parts.items()}


def augment(canvases, roots, scales, inside, rng):
    """Horizontal flips of the image part of the canvas (the root is a centre point: nothing to
    swap) and photometric jitter; -> (canvases, targets [N, S/4, S/4] float32)."""
    from transfusion_pose.train_data import photometric_jitter
    out = canvases.copy()
    targets = []
    for k in range(len(out)):
        uv = roots[k].copy()
        if rng.random() < 0.5:
            cols = np.nonzero(out[k].any(axis=(0, 2)))[0]
            w = cols[-1] + 1 if cols.size else out.shape[2]
            out[k, :, :w] = out[k, :, :w][:, ::-1]
            uv[0] = (w - 1 - uv[0] * scales[k]) / scales[k]  # canvas x -> w - 1 - x
        out[k] = photometric_jitter(out[k], rng)
        targets.append(loc.root_target(uv, scales[k], bool(inside[k])))
    return out, np.stack(targets)


@torch.no_grad()
def evaluate(model, val, batch=64, radius_px=None):
    """Detection on validation views: a view with the root inside counts as found when the best
    peak is within max(8, 0.05 * frame side) original px; false positives: a peak above 0.5 in a
    view without the root. Returns dict(recall, false_positive_rate, mean_err_px)."""
    model.eval()
    found, errs, fp = 0, [], 0
    n_in = int(val["inside"].sum())
    n_out = len(val["inside"]) - n_in
    x = loc.normalise(list(val["canvases"]))
    for i in range(0, len(x), batch):
        probs = torch.sigmoid(model(x[i:i + batch]))[:, 0].numpy()
        for k, hm in enumerate(probs):
            j = i + k
            peaks = loc.decode_peaks(hm, val["scales"][j], threshold=0.5 if not val["inside"][j] else 0.05)
            if not val["inside"][j]:
                fp += bool(peaks)
                continue
            if not peaks:
                continue
            err = float(np.hypot(peaks[0][0] - val["roots"][j][0], peaks[0][1] - val["roots"][j][1]))
            side = loc.INPUT_SIZE / val["scales"][j]
            if err <= (radius_px or max(8.0, 0.05 * side)):
                found += 1
            errs.append(err)
    model.train()
    return {"recall": found / max(n_in, 1), "false_positive_rate": fp / max(n_out, 1),
            "median_err_px": float(np.median(errs)) if errs else float("nan"),
            "views_with_root": n_in, "views_without": n_out}


def build_parser():
    p = argparse.ArgumentParser(prog="train_localiser.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="runs/localiser", help="run directory (data cache inside)")
    p.add_argument("--samples", type=int, default=4000, help="training samples (rigs x 2-6 views)")
    p.add_argument("--val-samples", type=int, default=150)
    p.add_argument("--steps", type=int, default=6000)
    p.add_argument("--batch-size", type=int, default=32, help="views per step")
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--width", type=int, default=32, help="network width")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--val-every", type=int, default=500)
    p.add_argument("--render-only", action="store_true", help="render the data cache and stop")
    p.add_argument("--export", default=None, help="also write the final model here (e.g. models/localiser.pt)")
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    if args.samples < 1 or args.steps < 1 or args.batch_size < 1:
        raise ValueError("samples/steps/batch-size: expected positive integers")
    train_cache = ViewCache(os.path.join(args.out, "data_train"), args.seed)
    val_cache = ViewCache(os.path.join(args.out, "data_val"), VAL_SEED)
    val_cache.ensure(args.val_samples, "validation samples")
    train_cache.ensure(args.samples, "training samples")
    if args.render_only:
        return 0
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    data, val = train_cache.load(args.samples), val_cache.load(args.val_samples)
    print(f"localiser: {len(data['inside'])} training views ({int(data['inside'].sum())} with the "
          f"root in view), {len(val['inside'])} validation views", flush=True)
    model = loc.LocaliserNet(args.width)
    opt = torch.optim.Adam(model.parameters(), lr=args.lr)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=args.steps,
                                                pct_start=0.05)
    rng = np.random.default_rng(args.seed)
    log = open(os.path.join(args.out, "train.csv"), "w")
    log.write("step,time_s,loss,recall,false_positive_rate,median_err_px\n")
    from tqdm import tqdm
    t0 = time.time()
    bar = tqdm(range(1, args.steps + 1), desc="localiser", dynamic_ncols=True,
               mininterval=0.5 if sys.stderr.isatty() else 60)
    best = None
    for step in bar:
        idx = rng.integers(0, len(data["canvases"]), args.batch_size)
        c, t = augment(data["canvases"][idx], data["roots"][idx], data["scales"][idx],
                       data["inside"][idx], rng)
        loss = loc.focal_loss(model(loc.normalise(list(c))), torch.from_numpy(t)[:, None])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if step % args.val_every == 0 or step == args.steps:
            m = evaluate(model, val)
            log.write(f"{step},{time.time() - t0:.1f},{float(loss):.5f},{m['recall']:.4f},"
                      f"{m['false_positive_rate']:.4f},{m['median_err_px']:.2f}\n")
            log.flush()
            bar.write(f"step {step}: loss {float(loss):.4f} " + json.dumps(m))
            if best is None or m["recall"] - m["false_positive_rate"] > best[0]:
                best = (m["recall"] - m["false_positive_rate"], step, m)
                torch.save({"model": model.state_dict(), "width": args.width, "step": step,
                            "metrics": m}, os.path.join(args.out, "best.pt"))
    ck = torch.load(os.path.join(args.out, "best.pt"))
    model.load_state_dict(ck["model"])
    provenance = {"trained_by": "transfusion_pose.localiser_train", "step": ck["step"],
                  "samples": args.samples, "views": int(len(data["canvases"])),
                  "steps": args.steps, "batch_size": args.batch_size, **ck["metrics"]}
    for path in [os.path.join(args.out, "localiser.pt")] + ([args.export] if args.export else []):
        loc.export_localiser(model, path, provenance)
    print(f"done: best step {ck['step']} {json.dumps(ck['metrics'])}", flush=True)
    return 0
