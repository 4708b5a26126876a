"""Temporal-filter benchmark (CLI: scripts/evaluate_joint_filter.py --help), named after the C++
unit it measures (joint_filter.h).

A walking sequence (scripts/make_dataset.py --motion walk) goes once through offline_pipeline
with the paper's ground-truth root crops and --filter --unfiltered-out, so the filtered and the
unfiltered skeletons come from the same network outputs. Against the ground truth, both get:
  * accel_error: mean over joints and frames of |a_pred - a_gt|, the second differences (m/s^2)
    on frames whose neighbours are triangulated in both;
  * bone_std_mm: per limb the standard deviation of its length over the sequence, averaged;
  * mpjpe_mm: mean joint error over the (frame, joint) entries both runs have;
  * lag_ms: per joint the time shift of the ground truth that fits the output best (least
    squares, linear interpolation, 5 ms steps), the median over joints (lag_ms_max_joint: the
    largest); positive = late.
Gap benchmark: filter_poses re-runs the filter on the unfiltered skeletons with a joint (or a
whole frame) removed for 1..3 frames every GAP_EVERY frames; the error of the predicted entries
is compared with the filter's usual error at the same entries (the run without removals).
"""
import argparse
import json
import os
import subprocess
import sys

import numpy as np

from transfusion_pose.evaluate import (PIPELINE_CANDIDATES, _joints3d, find_binary,
                                       load_pose_file, run_pipeline)
from transfusion_pose.skeleton import JOINTS

GAP_EVERY = 17  # frames between removals (coprime with 17 joints: every joint gets its turn)
FILTER_POSES_CANDIDATES = tuple(c.replace("offline_pipeline", "filter_poses")
                                for c in PIPELINE_CANDIDATES)
# (parent, child) of skeleton.h's limbs(): the official body.py children lists.
_CHILDREN = [[1, 4, 7], [2], [3], [], [5], [6], [], [8], [9, 11, 14], [10], [], [12], [13], [],
             [15], [16], []]
LIMBS = [(p, c) for p, cs in enumerate(_CHILDREN) for c in cs]


def aligned(pose, ids):
    """(frames, 17, 3) array of a pose file over ids (NaN where absent)."""
    by_id = {str(f["id"]): f for f in pose["frames"]}
    out = np.full((len(ids), len(JOINTS), 3), np.nan)
    for k, i in enumerate(ids):
        if i in by_id:
            out[k] = _joints3d(by_id[i], "pose file")
    return out


def accel_error(P, G, rate):
    """Mean |second difference of P - that of G| (m/s^2) over entries finite in both."""
    a_p = (P[2:] - 2 * P[1:-1] + P[:-2]) * rate * rate
    a_g = (G[2:] - 2 * G[1:-1] + G[:-2]) * rate * rate
    e = np.linalg.norm(a_p - a_g, axis=2)
    return float(np.nanmean(e))


def bone_std_mm(P):
    stds = []
    for p, c in LIMBS:
        lengths = np.linalg.norm(P[:, c] - P[:, p], axis=1)
        lengths = lengths[np.isfinite(lengths)]
        if len(lengths) > 1:
            stds.append(np.std(lengths))
    return float(1000 * np.mean(stds))


def joint_errors_mm(P, G):
    return 1000 * np.linalg.norm(P - G, axis=2)  # NaN where either is missing


def lag_ms(P, G, rate, max_shift_s=0.3, step_s=0.005):
    """Median over joints of the shift s (ms) minimising |P(t) - G(t - s)|^2."""
    return float(np.median(joint_lags_ms(P, G, rate, max_shift_s, step_s)))


def joint_lags_ms(P, G, rate, max_shift_s=0.3, step_s=0.005):
    """Per joint the shift s (ms) minimising |P(t) - G(t - s)|^2 (NaN without data)."""
    t = np.arange(len(G)) / rate
    shifts = np.arange(-max_shift_s, max_shift_s + 1e-9, step_s)
    lags = []
    for j in range(G.shape[1]):
        best, best_cost = None, np.inf
        for s in shifts:
            shifted = np.stack([np.interp(t - s, t, G[:, j, a], left=np.nan, right=np.nan)
                                for a in range(3)], axis=1)
            d = np.sum((P[:, j] - shifted) ** 2, axis=1)
            if np.isfinite(d).sum() < 10:
                continue
            cost = np.nanmean(d)
            if cost < best_cost:
                best, best_cost = s, cost
        lags.append(np.nan if best is None else 1000 * best)
    return np.array(lags)


def metrics(P, G, rate, common):
    """common: boolean (frames, 17) mask of the entries MPJPE is taken over."""
    err = joint_errors_mm(P, G)
    return {"accel_error_m_s2": accel_error(P, G, rate), "bone_std_mm": bone_std_mm(P),
            "mpjpe_mm": float(np.mean(err[common])), "lag_ms": lag_ms(P, G, rate),
            "lag_ms_max_joint": float(np.nanmax(joint_lags_ms(P, G, rate)))}


def _write(pose, frames, path):
    out = dict(pose)
    out["frames"] = frames
    with open(path, "w") as f:
        json.dump(out, f)


def with_gaps(raw, length, whole_frame, every=GAP_EVERY, start=20):
    """A copy of the raw pose frames with gaps -> (frames, [(frame index, joint), ...] removed)."""
    frames = json.loads(json.dumps(raw["frames"]))
    removed = []
    for k, s in enumerate(range(start, len(frames) - length, every)):
        joints = range(len(JOINTS)) if whole_frame else [k % len(JOINTS)]
        for f in range(s, s + length):
            for j in joints:
                frames[f]["joints_3d"][j] = None
                frames[f]["num_views"][j] = 0
                removed.append((f, j))
    return frames, removed


def run_filter_poses(binary, src, dst, rate, extra=()):
    cmd = [binary, "--in", src, "--out", dst, "--rate", str(rate), *extra]
    subprocess.run(cmd, check=True, stdout=subprocess.PIPE)
    return load_pose_file(dst)


def gap_benchmark(binary, raw, G, ids, rate, workdir, extra=()):
    """Prediction error over removed entries vs the filter's error there without the removal."""
    base = aligned(run_filter_poses(binary, raw["_path"], os.path.join(workdir, "refiltered.json"),
                                    rate, extra), ids)
    base_err = joint_errors_mm(base, G)
    raw_err = joint_errors_mm(aligned(raw, ids), G)
    out = {}
    for whole in (False, True):
        for length in (1, 2, 3):
            frames, removed = with_gaps(raw, length, whole)
            path = os.path.join(workdir, f"gaps_{'frame' if whole else 'joint'}_{length}.json")
            _write(raw, frames, path)
            filtered = run_filter_poses(binary, path, path.replace(".json", "_filtered.json"),
                                        rate, extra)
            by_id = {str(f["id"]): f for f in filtered["frames"]}
            P = aligned(filtered, ids)
            err = joint_errors_mm(P, G)
            idx = [(f, j) for f, j in removed
                   if np.isfinite(base_err[f, j]) and np.isfinite(err[f, j])]
            predicted = sum(1 for f, j in removed if by_id[ids[f]].get("status", [0] * 17)[j] == 2)
            pe = float(np.mean([err[f, j] for f, j in idx]))
            usual = float(np.mean([base_err[f, j] for f, j in idx]))
            unf = float(np.nanmean([raw_err[f, j] for f, j in idx]))
            out[f"{'frame' if whole else 'joint'}_{length}"] = {
                "removed": len(removed), "predicted": predicted,
                "predicted_error_mm": pe, "usual_filtered_error_mm": usual,
                "unfiltered_error_mm": unf, "ratio": pe / usual}
    return out


def plot(path, G, raw, filt, rate):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = np.arange(len(G)) / rate
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    j = JOINTS.index("lwri") if "lwri" in JOINTS else 13
    for P, name, style in ((G, "ground truth", "k-"), (raw, "unfiltered", "r."),
                           (filt, "filtered", "b-")):
        axes[0].plot(t, P[:, j, 0], style, label=name, ms=3)
    axes[0].set_ylabel(f"{JOINTS[j]} x (m)")
    axes[0].legend()
    p, c = LIMBS[[i for i, (a, b) in enumerate(LIMBS) if b == j][0]]
    for P, name, style in ((G, "ground truth", "k-"), (raw, "unfiltered", "r."),
                           (filt, "filtered", "b-")):
        axes[1].plot(t, 1000 * np.linalg.norm(P[:, c] - P[:, p], axis=1), style, label=name, ms=3)
    axes[1].set_ylabel(f"{JOINTS[p]}-{JOINTS[c]} length (mm)")
    axes[1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def build_parser():
    p = argparse.ArgumentParser(prog="evaluate_joint_filter.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", required=True, help="walking sequence (make_dataset.py --motion)")
    p.add_argument("--model", default=os.path.join("models", "transfusion_pose.pt"))
    p.add_argument("--out", default=os.path.join("runs", "eval_joint_filter"))
    p.add_argument("--pipeline", default=os.environ.get("TRANSFUSION_OFFLINE_PIPELINE"))
    p.add_argument("--filter-poses", default=os.environ.get("TRANSFUSION_FILTER_POSES"))
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--rate", type=float, default=10.0, help="the sequence's frame rate (Hz)")
    p.add_argument("--reuse", action="store_true",
                   help="keep OUT/unfiltered.json from an earlier run (no network; the filtered "
                        "side then comes from filter_poses)")
    p.add_argument("--filter-arg", action="append", default=[], metavar="FLAG=V",
                   help="extra --filter-<option> for both binaries, e.g. "
                        "--filter-arg=--filter-bone-stiffness=0.8")
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    extra = [x for a in args.filter_arg for x in a.split("=", 1)]
    filter_poses = find_binary(args.filter_poses, FILTER_POSES_CANDIDATES, "filter_poses")
    raw_path = os.path.join(args.out, "unfiltered.json")
    filt_path = os.path.join(args.out, "filtered.json")
    summary = None
    if not (args.reuse and os.path.isfile(raw_path)):
        pipeline = find_binary(args.pipeline, PIPELINE_CANDIDATES, "offline_pipeline")
        summary, _ = run_pipeline(pipeline, args.dataset, args.model, filt_path, "gt",
                                  args.threads, extra_args=["--filter", "--rate", str(args.rate),
                                                            "--unfiltered-out", raw_path, *extra])
    else:
        run_filter_poses(filter_poses, raw_path, filt_path, args.rate, extra)
    gt = load_pose_file(os.path.join(args.dataset, "gt.json"))
    ids = [str(f["id"]) for f in gt["frames"] if f.get("joints_3d")]
    G = aligned(gt, ids)
    raw = load_pose_file(raw_path)
    raw["_path"] = raw_path
    R, F = aligned(raw, ids), aligned(load_pose_file(filt_path), ids)
    common = np.isfinite(R).all(axis=2) & np.isfinite(F).all(axis=2) & np.isfinite(G).all(axis=2)
    m_raw, m_filt = metrics(R, G, args.rate, common), metrics(F, G, args.rate, common)
    gaps = gap_benchmark(filter_poses, raw, G, ids, args.rate, args.out, extra)
    refiltered = aligned(load_pose_file(os.path.join(args.out, "refiltered.json")), ids)
    result = {
        "dataset": os.path.abspath(args.dataset), "frames": len(ids), "rate_hz": args.rate,
        "filter_args": extra, "unfiltered": m_raw, "filtered": m_filt,
        "accel_error_ratio": m_filt["accel_error_m_s2"] / m_raw["accel_error_m_s2"],
        "bone_std_ratio": m_filt["bone_std_mm"] / m_raw["bone_std_mm"],
        "mpjpe_ratio": m_filt["mpjpe_mm"] / m_raw["mpjpe_mm"],
        "added_lag_ms": m_filt["lag_ms"] - m_raw["lag_ms"],
        "mpjpe_entries": int(common.sum()),
        "filtered_missing_entries": int((~np.isfinite(F).all(axis=2)).sum()),
        "unfiltered_missing_entries": int((~np.isfinite(R).all(axis=2)).sum()),
        # filter_poses on the unfiltered file reproduces offline_pipeline --filter
        "refilter_max_diff_mm": float(1000 * np.nanmax(np.abs(refiltered - F))),
        "gaps": gaps, "pipeline": summary}
    with open(os.path.join(args.out, "joint_filter.json"), "w") as f:
        json.dump(result, f, indent=1)
    try:
        plot(os.path.join(args.out, "joint_filter.png"), G, R, F, args.rate)
    except ImportError:
        pass
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
