"""Error budget of a model's 3D error (CLI: scripts/error_budget.py --help): how much of it the
2D precision explains and how much the gross 2D errors, from the pose files evaluate.py wrote
(their 2D joints per view) and the benchmarks' ground truth.

Every row triangulates each joint with the same plain weighted midpoint (the point nearest the
views' rays in least squares, heatmap confidences as weights), not the package's triangulation
with its checks, so that the rows compare with each other; the package's MPJPE on the same
frames is printed beside them. A 2D error is measured in crop pixels (the network's input:
crop side -> the model's image size), the scale at which the network is precise or not.

  predicted    the network's 2D joints
  oracle_drop  the same without the views more than --gross-px off (an outlier rejection that
               knows the truth; a joint keeps its two least wrong views)
  shuffled     oracle_drop's views and weights, the true 2D joints plus the network's own errors
               up to --gross-px, each view's drawn from another joint and frame: what those
               errors would cost were they independent across views (against oracle_drop: the
               part the views of a joint share, which more views cannot average out)
  precision    the true 2D joints plus Gaussian noise of the network's own spread without the
               gross errors (per axis, the RMS of the errors up to --gross-px)
  precision/2  the same with half that noise: a network twice as precise (for example at twice
               the input resolution, were its precision in cells the same) without gross errors
"""
import argparse
import json
import math
import os

import numpy as np

ROWS = ("predicted", "oracle_drop", "shuffled", "precision", "precision/2")


def triangulate(cameras, uv, weights):
    """Weighted midpoint of the rays through pixels `uv` (V x 2) of `cameras` -> 3-vector, or None
    with fewer than two usable views (or parallel rays)."""
    a, b, used = np.zeros((3, 3)), np.zeros(3), 0
    for cam, p, w in zip(cameras, uv, weights):
        if not (w > 0) or not np.all(np.isfinite(p)):
            continue
        d = cam.pixel_to_ray(np.asarray(p, np.float64)[None])[0]
        off_ray = np.eye(3) - np.outer(d, d)  # projects onto the plane normal to the ray
        a += w * off_ray
        b += w * off_ray @ cam.C
        used += 1
    if used < 2 or np.linalg.cond(a) > 1e12:
        return None
    return np.linalg.solve(a, b)


def _views(frame, gt_frame, rig, image_size):
    """-> (cameras, predicted, true (V x J x 2 image px), confidence (V x J), px per crop px (V))
    of the views both files have."""
    from transfusion_pose.evaluate import _joints2d
    names = [n for n in frame.get("views", {}) if n in gt_frame.get("views", {})]
    cams = [rig.camera(n).model for n in names]
    pred = np.array([_joints2d(frame["views"][n]) for n in names]).reshape(len(names), -1, 2)
    true = np.array([_joints2d(gt_frame["views"][n]) for n in names]).reshape(len(names), -1, 2)
    conf = np.array([frame["views"][n].get("confidence") or [1.0] * pred.shape[1]
                     for n in names], float).reshape(len(names), -1)
    # crop = [x, y, width, height] of the square crop in image px
    scale = np.array([frame["views"][n]["crop"][2] / image_size for n in names], float)
    return cams, pred, true, conf, scale


def budget(frames, gross_px=8.0, seed=0):
    """frames: [(pose frame, ground-truth frame, rig, model image size)] -> dict with the 2D error
    statistics (crop px) and each row's MPJPE (mm), plus the package's own ("pipeline")."""
    from transfusion_pose.evaluate import _joints3d
    rng = np.random.default_rng(seed)
    errors, vectors, per_view = [], [], []
    for frame, gt, rig, size in frames:
        cams, pred, true, conf, scale = _views(frame, gt, rig, size)
        delta = (pred - true) / scale[:, None, None]  # crop px
        err = np.linalg.norm(delta, axis=2)
        errors.append(err[np.isfinite(err)])
        vectors.append(delta[np.isfinite(err) & (err <= gross_px)])
        per_view.append((cams, pred, true, conf, scale, err, _joints3d(gt, "ground truth"),
                         _joints3d(frame, "poses") if frame.get("joints_3d") else None))
    all_err = np.concatenate(errors) if errors else np.zeros(0)
    fine = all_err[all_err <= gross_px]
    pool = np.concatenate(vectors) if vectors else np.zeros((0, 2))
    sigma = float(np.sqrt(np.mean(fine ** 2) / 2)) if fine.size else 0.0  # per axis
    out = {r: [] for r in ROWS + ("pipeline",)}
    for cams, pred, true, conf, scale, err, truth, pipeline in per_view:
        for j in range(truth.shape[0]):
            x = truth[j]
            if pipeline is not None and np.all(np.isfinite(pipeline[j])):
                out["pipeline"].append(np.linalg.norm(pipeline[j] - x) * 1e3)
            w = np.clip(np.nan_to_num(conf[:, j]), 0, None)
            e = np.nan_to_num(err[:, j], nan=np.inf)
            keep = e <= gross_px
            if keep.sum() < 2:  # the two least wrong views
                keep = np.zeros_like(keep)
                keep[np.argsort(e)[:2]] = True
            noise = rng.normal(0.0, 1.0, true[:, j].shape) * scale[:, None]  # crop px -> image px
            drawn = pool[rng.integers(0, len(pool), len(cams))] * scale[:, None] if len(pool) else 0
            tries = {"predicted": (pred[:, j], w), "oracle_drop": (pred[:, j], w * keep),
                     "shuffled": (true[:, j] + drawn, w * keep),
                     "precision": (true[:, j] + sigma * noise, np.ones(len(cams))),
                     "precision/2": (true[:, j] + 0.5 * sigma * noise, np.ones(len(cams)))}
            for row, (uv, weights) in tries.items():
                p = triangulate(cams, uv, weights)
                if p is not None:
                    out[row].append(np.linalg.norm(p - x) * 1e3)
    mpjpe = {r: (float(np.mean(v)) if v else math.nan) for r, v in out.items()}
    return {"error_2d_crop_px": {
        "mean": float(all_err.mean()) if all_err.size else math.nan,
        "median": float(np.median(all_err)) if all_err.size else math.nan,
        "p90": float(np.percentile(all_err, 90)) if all_err.size else math.nan,
        "gross_fraction": float(np.mean(all_err > gross_px)) if all_err.size else math.nan,
        "sigma_fine": sigma},
        "mpjpe_mm": mpjpe, "joints": {r: len(v) for r, v in out.items()}, "gross_px": gross_px}


def frames_of_evaluation(folder, label=None):
    """The (pose frame, gt frame, rig, image size) of every benchmark in an evaluate.py --out folder
    (its results.json names the benchmark folders and the models) -> {benchmark: [...]}."""
    from transfusion_pose.evaluate import evaluation_parts, load_pose_file, model_image_size
    from transfusion_pose.rig import load_rig
    got = {}
    for bench, (model, parts) in evaluation_parts(folder, label).items():
        size = model_image_size(model)[0]
        frames = []
        for pose_path, part in parts:
            poses = load_pose_file(pose_path)
            gt = {f["id"]: f for f in load_pose_file(os.path.join(part, "gt.json"))["frames"]}
            rig = load_rig(os.path.join(part, "rig.yaml"))
            frames += [(f, gt[f["id"]], rig, size) for f in poses["frames"] if f["id"] in gt]
        got[bench] = frames
    return got


def markdown(results):
    head = ("| benchmark | 2D error crop px (mean / median / p90) | > gross | sigma (fine) | "
            "pipeline | " + " | ".join(ROWS) + " |")
    lines = [head, "|" + "---|" * (5 + len(ROWS))]
    for bench, r in results.items():
        e, m = r["error_2d_crop_px"], r["mpjpe_mm"]
        lines.append(f"| {bench} | {e['mean']:.2f} / {e['median']:.2f} / {e['p90']:.2f} | "
                     f"{100 * e['gross_fraction']:.1f} % | {e['sigma_fine']:.2f} | "
                     f"{m['pipeline']:.1f} | "
                     + " | ".join(f"{m[row]:.1f}" for row in ROWS) + " |")
    return "\n".join(lines)


def build_parser():
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    from transfusion_pose.evaluate import add_evaluation_args
    add_evaluation_args(p)
    p.add_argument("--gross-px", type=float, default=8.0,
                   help="a view's 2D joint this many crop px off is a gross error (2 heatmap cells)")
    p.add_argument("--seed", type=int, default=0, help="of the precision rows' noise")
    p.add_argument("--out", default=None, help="write the budget as JSON here")
    p.add_argument("--plot", default=None, help="and its MPJPE rows as bars per benchmark (PNG)")
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    if not (args.gross_px > 0):
        raise SystemExit("--gross-px: must be > 0")
    from tqdm import tqdm
    results = {}
    for bench, frames in tqdm(frames_of_evaluation(args.evaluation, args.label).items(),
                              desc="error budget"):
        results[bench] = budget(frames, args.gross_px, args.seed)
    print(markdown(results))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)
    if args.plot:
        from transfusion_pose.plots import plot_model_comparison
        plot_model_comparison({b: {row: {"mpjpe_mm": r["mpjpe_mm"][row]}
                                   for row in ("pipeline",) + ROWS}
                               for b, r in results.items()}, args.plot, metrics=("mpjpe_mm",))
    return 0
