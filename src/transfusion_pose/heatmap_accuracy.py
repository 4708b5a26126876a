"""The 2-D accuracy of exported models' heatmaps on the fixed validation pairs (CLI:
scripts/evaluate_heatmaps.py).

For every H36M joint inside the crop of each view: the error in crop pixels of the decoding the
nodelets run (sub-cell peak through a `--subpixel-blur` smoothing) and of the cell argmax (the
official decoding), and how far the decoded sub-cell offset follows the true one: for the joints
whose argmax is the true cell, the slope of a line fit of the decoded offset on the true offset,
per axis (1: unbiased; 0: the decoder only ever returns the cell centre). The model card's 2D
numbers (Known limits, sessions 24-25) come from here.
"""
import argparse
import json
import os
from types import SimpleNamespace

import numpy as np

from transfusion_pose.crop import Crop
from transfusion_pose.heatmap_decoding import decode_heatmaps, heatmap_argmax
from transfusion_pose.skeleton import UNION_JOINTS, UNION_TO_H36M
from transfusion_pose.targets import HEATMAP_STRIDE


def decode_views(heatmaps, image_size, subpixel_blur):
    """[N, V, C, h, w] heatmaps -> [N, V, 17, 2] crop-pixel joints, the nodelets' sub-cell decoding
    (decode_heatmaps on a crop that is the whole input)."""
    crop = Crop((image_size / 2.0, image_size / 2.0), float(image_size), image_size)
    n, v = heatmaps.shape[:2]
    out = np.empty((n, v, len(UNION_TO_H36M), 2))
    for i in range(n):
        for k in range(v):
            out[i, k] = decode_heatmaps(heatmaps[i, k], crop, UNION_TO_H36M, True,
                                        subpixel_blur)[0]
    return out


def accuracy(heatmaps, joints_crop, image_size, subpixel_blur=1.0):
    """-> dict of the 2-D errors (crop px) and the sub-cell slope; joints_crop [N, V, C, 2] are the
    true union-channel joints in crop pixels."""
    gt = np.asarray(joints_crop, dtype=np.float64)[:, :, UNION_TO_H36M]
    inside = ((gt >= 0) & (gt < image_size)).all(axis=-1)
    # The cell argmax in crop pixels, as the training validation reads it (invalid peaks at 0, as
    # decode_heatmaps returns them).
    xy, peak = heatmap_argmax(np.asarray(heatmaps)[:, :, UNION_TO_H36M])
    cell = xy * HEATMAP_STRIDE
    cell[peak <= 0] = 0.0
    fine = decode_views(heatmaps, image_size, subpixel_blur)
    err_cell = np.linalg.norm(cell - gt, axis=-1)[inside]
    err_fine = np.linalg.norm(fine - gt, axis=-1)[inside]
    # Offsets in heatmap cells from the argmax cell's centre, where that cell is the true one.
    true_off = (gt - cell) / HEATMAP_STRIDE
    fine_off = (fine - cell) / HEATMAP_STRIDE
    same_cell = inside & (np.abs(true_off) <= 0.5).all(axis=-1)
    slopes = [float(np.polyfit(true_off[..., a][same_cell], fine_off[..., a][same_cell], 1)[0])
              if same_cell.sum() > 1 else float("nan") for a in (0, 1)]
    return {"joints": int(inside.sum()), "subpixel_blur": subpixel_blur,
            "error_px_mean": float(err_fine.mean()), "error_px_median": float(np.median(err_fine)),
            "argmax_error_px_mean": float(err_cell.mean()),
            "argmax_error_px_median": float(np.median(err_cell)),
            "subcell_joints": int(same_cell.sum()), "subcell_slope_x": slopes[0],
            "subcell_slope_y": slopes[1]}


def model_heatmaps(model_path, val, threads=2):
    """The exported model's heatmaps [N, 2, C, h, w] of the validation pairs (both views at once,
    as the pair nodelet runs them)."""
    import torch
    torch.set_num_threads(threads)
    model = torch.jit.load(model_path).eval()
    with torch.no_grad():
        return np.stack([model(val["images"][i], val["rays"][i]).numpy()
                         for i in range(val["images"].shape[0])])


def build_parser():
    p = argparse.ArgumentParser(prog="evaluate_heatmaps.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--models", nargs="+", required=True, help="exported models (.pt)")
    p.add_argument("--val-cache", default="runs",
                   help="folder of the validation pairs' cache (train.py's; made there if missing)")
    p.add_argument("--val-pairs", type=int, default=64, help="validation pairs (train.py's 64)")
    p.add_argument("--subpixel-blur", type=float, default=None,
                   help="peak smoothing in heatmap cells (default: the pair fusion's default)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", default=None, help="write the results as JSON here")
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    from transfusion_pose.evaluate import default_subpixel_blur, model_image_size
    from transfusion_pose.train_data import validation_set
    blur = default_subpixel_blur() if args.subpixel_blur is None else args.subpixel_blur
    if not (blur >= 0 and np.isfinite(blur)) or args.val_pairs <= 0:
        raise ValueError(f"--subpixel-blur/--val-pairs: expected >= 0 / > 0, got {blur} / "
                         f"{args.val_pairs}")
    results = {}
    for path in args.models:
        size, meta = model_image_size(path)
        val = validation_set(SimpleNamespace(
            val_pairs=args.val_pairs, image_size=size, gpe_frame=meta["gpe_frame"],
            supervise_all_channels=False, channels=len(UNION_JOINTS)), args.val_cache)
        r = accuracy(model_heatmaps(path, val, args.threads), val["joints_crop"].numpy(), size,
                     blur)
        results[path] = r
        print(f"{path}: 2D error {r['error_px_mean']:.2f} px mean, {r['error_px_median']:.2f} "
              f"median (cell argmax {r['argmax_error_px_mean']:.2f} / "
              f"{r['argmax_error_px_median']:.2f}); sub-cell slope x {r['subcell_slope_x']:.3f} "
              f"y {r['subcell_slope_y']:.3f} over {r['subcell_joints']} joints", flush=True)
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)
    return 0
