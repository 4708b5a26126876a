"""Sequence benchmark of the live crop policy (CLI: scripts/evaluate_sequence.py --help).

A sequence dataset (scripts/make_dataset.py --motion walk [--absent FROM TO]) is run through the
C++ offline_pipeline twice: with the paper's ground-truth root crops (--crop gt) and as a live
user would, from a cold start with no ROI (--crop feedback, optionally with the person
localiser; with the temporal filter at the sequence's rate, as the triangulation nodelet runs by
default, and the same run's skeletons unfiltered). Reported on the frames where the person is
present:
  * MPJPE (mm) over the frames both runs triangulated, and the frames each run missed;
  * lock-on delay: frames from the start of each present segment (the cold start, and the
    re-entry after an --absent gap) until the predicted root is within LOCK_RADIUS_M of the true
    one;
  * frames without the person (absent.json) on which a skeleton was published anyway.
"""
import argparse
import json
import os
import sys

import numpy as np

from transfusion_pose.evaluate import (PIPELINE_CANDIDATES, _joints3d, find_binary,
                                       load_pose_file, run_pipeline)

LOCK_RADIUS_M = 0.25


def _roots(pose, ids):
    by_id = {str(f["id"]): f for f in pose["frames"]}
    out = {}
    for i in ids:
        f = by_id.get(i)
        out[i] = None if f is None else _joints3d(f, "pose file")
    return out


def segments(ids, absent):
    """Contiguous runs of present frame ids (in order)."""
    runs, cur = [], []
    for i in ids:
        if i in absent:
            if cur:
                runs.append(cur)
            cur = []
        else:
            cur.append(i)
    if cur:
        runs.append(cur)
    return runs


def sequence_metrics(pred, gt, ids, absent, lock_radius=LOCK_RADIUS_M):
    """Metrics of one run (loaded pose files). ids: every frame id in order; absent: set of ids
    without the person. -> dict (per-frame errors kept for the paired comparison)."""
    truth = _roots(gt, [i for i in ids if i not in absent])
    predicted = _roots(pred, ids)
    errors, missed = {}, 0
    for i, X in truth.items():
        P = predicted.get(i)
        ok = P is not None and np.isfinite(P).all(axis=1)
        if P is None or not ok.any():
            missed += 1
            continue
        errors[i] = float(1000 * np.linalg.norm(P[ok] - X[ok], axis=1).mean())
    locks = []
    for run in segments(ids, absent):
        delay = None
        for k, i in enumerate(run):
            P = predicted.get(i)
            if P is not None and np.isfinite(P[0]).all() and \
                    np.linalg.norm(P[0] - truth[i][0]) <= lock_radius:
                delay = k
                break
        locks.append(delay)
    ghosts = sum(1 for i in absent if predicted.get(i) is not None
                 and np.isfinite(predicted[i]).all(axis=1).any())
    return {"errors_mm": errors, "missed_frames": missed, "present_frames": len(truth),
            "lock_delays": locks, "skeletons_while_absent": ghosts, "absent_frames": len(absent)}


def compare(reference, live):
    """MPJPE of both runs over the frames both triangulated, and the ratio live / reference."""
    common = sorted(set(reference["errors_mm"]) & set(live["errors_mm"]))
    ref = float(np.mean([reference["errors_mm"][i] for i in common])) if common else float("nan")
    liv = float(np.mean([live["errors_mm"][i] for i in common])) if common else float("nan")
    return {"common_frames": len(common), "mpjpe_gt_crop_mm": ref, "mpjpe_live_mm": liv,
            "ratio": liv / ref if common else float("nan")}


def frame_ids(dataset):
    """All frame ids of a dataset folder (from the first camera's images), in order."""
    with open(os.path.join(dataset, "gt.json")) as f:
        gt = json.load(f)
    cams = sorted(d for d in os.listdir(dataset) if os.path.isdir(os.path.join(dataset, d)))
    ids = sorted(os.path.splitext(n)[0] for n in os.listdir(os.path.join(dataset, cams[0]))
                 if n.endswith(".png"))
    absent = set()
    path = os.path.join(dataset, "absent.json")
    if os.path.isfile(path):
        with open(path) as f:
            absent = set(json.load(f)["absent_frames"])
    return ids, absent, gt


def sequence_rate(gt, default=10.0):
    """Frame rate (Hz) of a sequence from its ground truth's stamps (median step), for the
    filter's clock; default where the stamps do not give one."""
    stamps = [f["stamp"] for f in gt.get("frames", []) if "stamp" in f]
    steps = np.diff(stamps)
    steps = steps[steps > 0]
    return float(1.0 / np.median(steps)) if len(steps) else default


def build_parser():
    p = argparse.ArgumentParser(prog="evaluate_sequence.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", required=True, help="sequence folder (make_dataset.py --motion)")
    p.add_argument("--model", default=os.path.join("models", "transfusion_pose.pt"))
    p.add_argument("--localiser", default=os.path.join("models", "localiser.pt"),
                   help="person localiser for the live run ('' : none, full frame until a skeleton)")
    p.add_argument("--localiser-every", type=int, default=5,
                   help="also confirm the track every N frames (offline_pipeline's default 5)")
    p.add_argument("--out", default=os.path.join("runs", "eval_sequence"))
    p.add_argument("--pipeline", default=os.environ.get("TRANSFUSION_OFFLINE_PIPELINE"))
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--flip-test", action="store_true",
                   help="offline_pipeline --flip-test in both runs (each pair also mirrored)")
    p.add_argument("--no-filter", action="store_true",
                   help="the live run without the temporal filter (by default it runs with it, "
                        "as the triangulation nodelet's ~filter does, and the same run's "
                        "unfiltered skeletons are scored too)")
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    if not os.path.isfile(os.path.join(args.dataset, "gt.json")):
        raise SystemExit(f"evaluate_sequence.py: --dataset {args.dataset} is not a sequence folder "
                         "(no gt.json; make one with make_dataset.py --motion)")
    os.makedirs(args.out, exist_ok=True)
    pipeline = find_binary(args.pipeline, PIPELINE_CANDIDATES, "offline_pipeline")
    ids, absent, gt = frame_ids(args.dataset)
    rate = sequence_rate(gt)
    runs = {}
    common = ["--flip-test"] if args.flip_test else []
    extra = list(common)
    if args.localiser:
        extra += ["--localiser", args.localiser, "--localiser-every", str(args.localiser_every)]
    unfiltered_json = os.path.join(args.out, "live_unfiltered.json")
    if not args.no_filter:
        extra += ["--filter", "--rate", f"{rate:g}", "--unfiltered-out", unfiltered_json]
    for name, crop, flags in (("gt_crop", "gt", common), ("live", "feedback", extra)):
        out_json = os.path.join(args.out, f"{name}.json")
        summary, wall = run_pipeline(pipeline, args.dataset, args.model, out_json, crop,
                                     args.threads, extra_args=flags)
        runs[name] = sequence_metrics(load_pose_file(out_json), gt, ids, absent)
        runs[name]["pipeline"] = summary
        runs[name]["wall_s"] = round(wall, 1)
    filtered = {}
    if not args.no_filter:
        raw = sequence_metrics(load_pose_file(unfiltered_json), gt, ids, absent)
        filtered = {"mpjpe_live_unfiltered_mm": compare(runs["gt_crop"], raw)["mpjpe_live_mm"],
                    "live_unfiltered_skeletons_while_absent": raw["skeletons_while_absent"]}
    result = {"dataset": os.path.abspath(args.dataset), "frames": len(ids),
              "absent_frames": len(absent), "localiser": args.localiser or None,
              "flip_test": args.flip_test, "live_filter": not args.no_filter,
              "rate_hz": round(rate, 3),
              **compare(runs["gt_crop"], runs["live"]), **filtered,
              "live_lock_delays": runs["live"]["lock_delays"],
              "live_missed_frames": runs["live"]["missed_frames"],
              "gt_crop_missed_frames": runs["gt_crop"]["missed_frames"],
              "live_skeletons_while_absent": runs["live"]["skeletons_while_absent"],
              "localiser_ms_per_view": (runs["live"]["pipeline"] or {}).get("localiser_ms_per_view"),
              "localiser_runs": (runs["live"]["pipeline"] or {}).get("localiser_runs")}
    with open(os.path.join(args.out, "sequence.json"), "w") as f:
        json.dump(result, f, indent=1)
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
