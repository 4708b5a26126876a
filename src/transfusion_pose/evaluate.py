"""Evaluate exported models through the C++ offline_pipeline on held-out benchmark sets.

Benchmarks (generated once by scripts/make_dataset.py, then reused), each made of --parts
dataset folders (one world = rig, room, occluders, person per folder) of --frames random poses:
  synth_unseen  random 4-camera rigs with 1-4 occluders, seeds from BENCHMARK_SEED_BASE (disjoint
                from training and validation), i.e. rigs the models never saw
  synth_seen    4-camera rigs of training samples (train seed 0), with new rooms/people/poses:
                the reference for how much accuracy unseen rigs cost
  h36m_s9       the Human3.6M S9 rig (config/rigs/h36m_s9.yaml) with synthetic bodies, occluders
  gestures_h36m the same rig, every pose's arms in a held posture (crossed, behind the back,
                phone, hands on hips, clasped; synth/pose.py GESTURES); opt-in (--benchmarks),
                not one of the DEFAULT_BENCHMARKS that the checkpoint rule averages
--split selection gives other worlds of the same three kinds (folders NAME_selection; 12 worlds
per kind by default, the test split 4): choose a checkpoint there, then report it on the default
test split, whose numbers the choice did not see.
Real data instead of the benchmarks: --dataset h36m --root DIR (H36M-Toolbox data: the
protocol's test subjects, written once in the offline layout with the images linked, see
datasets.py) or --dataset offline --root DIR (rig.yaml + frames + gt.json folders).
For each (model, part) the real inference path runs (`offline_pipeline --crop gt` by default)
and the pooled pose files are scored here against gt.json, with the definitions of the
pipeline's own summary (src/core/evaluation.cpp; test_evaluate_parity.py): MPJPE in mm in the world frame without
alignment (per frame mean over joints, then over frames), per joint, on frames where some joint
is occluded in some view, the 2-D JDR (within JDR_RADIUS_PX original px, for every model), and the
left/right collapse rate (a left and right joint triangulated onto the same limb).
Writes OUT/results.json, OUT/results.md and per-joint plots; prints the markdown table.
"""
import argparse
import functools
import json
import math
import os
import shutil
import subprocess
import sys
import time

import numpy as np

from transfusion_pose.skeleton import FLIP_PAIRS, JOINTS
from transfusion_pose.train_data import BENCHMARK_SEED_BASE

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
# The build that scripts/setup.sh makes, then the devel spaces of the sourced workspaces.
PIPELINE_CANDIDATES = tuple(
    [os.path.join(REPO, "build", "devel", "lib", "transfusion_pose", "offline_pipeline")] +
    [os.path.join(prefix, "lib", "transfusion_pose", "offline_pipeline")
     for prefix in os.environ.get("CMAKE_PREFIX_PATH", "").split(os.pathsep) if prefix])
BENCHMARK_NETWORK_CANDIDATES = tuple(p.replace("offline_pipeline", "benchmark_network")
                                     for p in PIPELINE_CANDIDATES)
TRAINING_RIG = "training"
BENCHMARKS = {
    "synth_unseen": dict(seed=BENCHMARK_SEED_BASE, rig=None, cameras=4),
    "synth_seen": dict(seed=BENCHMARK_SEED_BASE + 2000, rig=TRAINING_RIG, cameras=4),
    "h36m_s9": dict(seed=BENCHMARK_SEED_BASE + 1000,
                    rig=os.path.join(REPO, "config", "rigs", "h36m_s9.yaml"), cameras=4),
    "gestures_h36m": dict(seed=BENCHMARK_SEED_BASE + 3000,
                          rig=os.path.join(REPO, "config", "rigs", "h36m_s9.yaml"), cameras=4,
                          gestures=1.0),
}
# What evaluate.py runs without --benchmarks, and the three whose mean chooses the checkpoint.
DEFAULT_BENCHMARKS = ("h36m_s9", "synth_seen", "synth_unseen")
# Two splits of each benchmark, never the same worlds: "selection" chooses between checkpoints,
# "test" reports the chosen one (choosing on the reported sets would bias it low). A split shifts
# the world seeds (and synth_seen's training-rig index) by its offsets; parts must stay below
# MAX_PARTS so that no two benchmarks or splits share a seed. The selection split has more worlds
# (its default parts): on 4 worlds per kind the ranking of checkpoints did not carry over to the
# test split (MODEL_CARD.md, session 13).
SPLITS = {"test": dict(seed_offset=0, rig_offset=0, suffix="", parts=4),
          "selection": dict(seed_offset=500, rig_offset=100, suffix="_selection", parts=12)}
MAX_PARTS = 100


def _split(split):
    if split not in SPLITS:
        raise ValueError(f"--split: unknown split {split!r} (known: {sorted(SPLITS)})")
    return SPLITS[split]


def split_parts(split, parts=None):
    """--parts, or the split's default number of worlds per benchmark when it is None."""
    return _split(split)["parts"] if parts is None else parts


def benchmark_worlds(name, split, parts):
    """[(folder name, world seed, training-rig index or None)] of `parts` worlds of benchmark
    `name` in `split`."""
    if name not in BENCHMARKS:
        raise ValueError(f"--benchmarks: unknown benchmark {name!r} (known: {sorted(BENCHMARKS)})")
    sp = _split(split)
    if not 1 <= parts <= MAX_PARTS:
        raise ValueError(f"--parts: must lie in [1, {MAX_PARTS}], got {parts}")
    spec = BENCHMARKS[name]
    rig_index = (lambda k: k + sp["rig_offset"]) if spec["rig"] == TRAINING_RIG else (lambda k: None)
    return [(name + sp["suffix"], spec["seed"] + sp["seed_offset"] + k, rig_index(k))
            for k in range(parts)]


# ---------------------------------------------------------------------------------------------
# Pose files and metrics


def evaluation_parts(folder, label=None):
    """The pose files of an evaluate.py --out folder (its results.json names the benchmark parts
    and the models) -> {benchmark: (model path, [(pose file, part folder)])} of the model
    `label` (default: the only one). ValueError naming the flag (--evaluation, --label)."""
    path = os.path.join(folder, "results.json")
    if not os.path.isfile(path):
        raise ValueError(f"--evaluation: {path} does not exist (an evaluate.py --out folder)")
    with open(path) as f:
        report = json.load(f)
    got = {}
    for bench, labels in report["results"].items():
        if label is None and len(labels) != 1:
            raise ValueError(f"--label: {folder} holds {sorted(labels)}; name one")
        name = label if label is not None else next(iter(labels))
        if name not in labels:
            raise ValueError(f"--label: no {name!r} in {folder} ({sorted(labels)})")
        got[bench] = (labels[name].get("model"),
                      [(os.path.join(folder, f"{bench}__{name}__part{k}.json"), part)
                       for k, part in enumerate(report["benchmarks"][bench])])
    return got


def add_evaluation_args(parser):
    """--evaluation and --label, the arguments of evaluation_parts, for the tools that read an
    evaluate.py --out folder."""
    parser.add_argument("--evaluation", required=True,
                        help="an evaluate.py --out folder (results.json and the pose files)")
    parser.add_argument("--label", default=None,
                        help="the model's label there (when it holds several)")


def load_pose_file(path):
    """Pose JSON (pose_file.h format) -> dict; ValueError naming the file when malformed."""
    if not os.path.isfile(path):
        raise ValueError(f"pose file {path}: does not exist")
    try:
        with open(path) as f:
            data = json.load(f)
    except json.JSONDecodeError as exc:
        raise ValueError(f"pose file {path}: invalid JSON ({exc})")
    if not isinstance(data, dict) or not isinstance(data.get("frames"), list):
        raise ValueError(f"pose file {path}: expected an object with a 'frames' list")
    names = data.get("joint_names", list(JOINTS))
    if list(names) != list(JOINTS):
        raise ValueError(f"pose file {path}: joint_names {names} are not the H36M 17")
    return data


def _joints3d(frame, source):
    pts = np.array([[np.nan] * 3 if p is None else [np.nan if c is None else c for c in p]
                    for p in frame.get("joints_3d", [])], dtype=np.float64).reshape(-1, 3)
    if pts.shape[0] != len(JOINTS):
        raise ValueError(f"{source}: frame {frame.get('id')}: expected {len(JOINTS)} joints_3d, "
                         f"got {pts.shape[0]}")
    return pts


def _joints2d(view):
    return np.array([[np.nan, np.nan] if p is None else [np.nan if c is None else c for c in p]
                     for p in view.get("joints_2d", [])], dtype=np.float64).reshape(-1, 2)


# A joint counts as hidden when this many views cannot see it (occluder or self-occlusion).
HIDDEN_MIN_VIEWS = 2
# Left and right predictions closer than this fraction of their true distance count as collapsed
# onto one limb (true knees are ~20 cm apart; 25 % leaves room for ordinary errors).
LR_COLLAPSE_RATIO = 0.25
# A joint this far from the truth is on the wrong limb or elsewhere (a wrong skeleton, not a
# noisy one): the tail that a mean hides. On the h36m_s9 selection split the session-22 model's
# wrists had a median error of 43-46 mm and a mean of 83-92 mm, about half of it from the 11-13 %
# of frames beyond this.
GROSS_ERROR_MM = 150.0
# In an image, left/right pairs closer than this (px) are not counted: in a side view the two
# knees may overlap, and then the same point is right for both.
LR_MIN_IMAGE_DIST_PX = 8.0


def lr_collapse_counts(pred, true, min_true_dist=0.0):
    """(collapsed, counted) over the left/right joint pairs of one skeleton (3-D or 2-D points):
    a pair counts where both predictions exist and the true distance exceeds min_true_dist."""
    collapsed = counted = 0
    for r, l in FLIP_PAIRS:
        dp, dt = np.linalg.norm(pred[r] - pred[l]), np.linalg.norm(true[r] - true[l])
        if np.isfinite(dp) and np.isfinite(dt) and dt > min_true_dist:
            counted += 1
            collapsed += int(dp < LR_COLLAPSE_RATIO * dt)
    return collapsed, counted


def jdr_threshold(image_size):
    """Official JDR radius in original pixels: 0.5 * image_size / 10."""
    return 0.5 * image_size / 10.0


# The JDR radius of the summaries and tables (kJdrRadiusPx in evaluation.h): the official rule
# at the 128-px input of the models shipped up to session 38, kept for every model so that models
# of another input size are scored at the same radius (the rule would widen it with the input).
JDR_RADIUS_PX = 6.4


def evaluate_poses(pred, gt, jdr_radius_px):
    """Metrics of a prediction pose file against ground truth (both loaded dicts).

    MPJPE per frame = mean over the triangulated joints (missing ones are counted, not scored),
    then mean over frames; 'occluded' frames are those where the truth marks some joint of some
    view as not visible (as the C++ evaluation; with self-occlusion that is most frames), and
    'hidden joints' are the joints not visible in at least HIDDEN_MIN_VIEWS views, where a
    single view cannot see them and fusion has to help. 'lr_collapse' is the fraction of
    (frame, left/right joint pair) where the two predictions lie closer than LR_COLLAPSE_RATIO x
    their true distance: a network that has not learnt which limb is left puts both on one limb;
    'lr_collapse_2d' counts the same per view in the image. 'gross_joints' is the fraction of the
    triangulated joints more than GROSS_ERROR_MM off (and per joint, with the median error).
    frames, missing_joints, mpjpe_mm (and per joint), occluded_frames, mpjpe_occluded_mm, jdr
    (and per joint) and jdr_visible are defined as the C++ summary of offline_pipeline --gt
    (src/core/evaluation.cpp); test_evaluate_parity.py pins the two to each other.
    """
    gt_frames = {str(f["id"]): f for f in gt["frames"]}
    frame_err, occl_err, hidden_err = [], [], []
    per_joint = [[] for _ in JOINTS]
    missing = unmatched = 0
    lr_3d, lr_2d = np.zeros(2, int), np.zeros(2, int)  # (collapsed, counted) pairs
    jdr_hits = np.zeros(len(JOINTS))
    jdr_count = np.zeros(len(JOINTS))
    matched = occluded_frames = 0
    visible_hits = visible_total = 0
    for f in pred["frames"]:
        g = gt_frames.get(str(f["id"]))
        if g is None:
            unmatched += 1
            continue
        matched += 1
        p3, g3 = _joints3d(f, "prediction"), _joints3d(g, "ground truth")
        err = np.linalg.norm(p3 - g3, axis=1) * 1000.0  # metres -> mm
        # As the C++ evaluation: a joint counts as triangulated when finite and seen by a view.
        views_3d = f.get("num_views")
        ok = np.isfinite(err) & (np.asarray(views_3d) > 0 if views_3d else True)
        missing += int((~ok).sum())
        lr_3d += lr_collapse_counts(p3, g3)
        if ok.any():
            frame_err.append(err[ok].mean())
            for j in np.nonzero(ok)[0]:
                per_joint[j].append(err[j])
        vis = [np.asarray(v.get("visible", [True] * len(JOINTS)), bool) for v in g.get("views", {}).values()]
        occluded = any(not v.all() for v in vis)
        occluded_frames += int(occluded)
        if vis:
            hidden = (np.sum([~v for v in vis], axis=0) >= HIDDEN_MIN_VIEWS) & ok
            hidden_err += list(err[hidden])
        if occluded and ok.any():
            occl_err.append(err[ok].mean())
        for cam, gv in g.get("views", {}).items():
            pv = f.get("views", {}).get(cam)
            if pv is None or not pv.get("joints_2d"):
                continue
            p2, g2 = _joints2d(pv), _joints2d(gv)
            lr_2d += lr_collapse_counts(p2, g2, LR_MIN_IMAGE_DIST_PX)
            d = np.linalg.norm(p2 - g2, axis=1)
            # An invalid joint (confidence <= 0) is no detection, wherever it lies.
            conf = np.asarray(pv.get("confidence") or [1.0] * len(JOINTS), np.float64)
            hit = (np.nan_to_num(d, nan=np.inf) <= jdr_radius_px) & (conf > 0)
            vis = np.asarray(gv.get("visible", [True] * len(JOINTS)), dtype=bool)
            jdr_hits += hit
            jdr_count += 1
            visible_hits += int((hit & vis).sum())
            visible_total += int(vis.sum())
    nan = float("nan")

    def mean(x):
        return float(np.mean(x)) if len(x) else nan
    with np.errstate(invalid="ignore", divide="ignore"):
        jdr_joint = jdr_hits / jdr_count
    scored = sum(len(e) for e in per_joint)
    gross = [int(np.sum(np.asarray(e) > GROSS_ERROR_MM)) for e in per_joint]
    return {
        "frames": matched, "unmatched_frames": unmatched, "missing_joints": missing,
        "mpjpe_mm": mean(frame_err),
        "mpjpe_per_joint_mm": [mean(e) for e in per_joint],
        "median_per_joint_mm": [float(np.median(e)) if e else nan for e in per_joint],
        "gross_error_mm": GROSS_ERROR_MM,
        "gross_joints": sum(gross) / scored if scored else nan,
        "gross_per_joint": [g / len(e) if e else nan for g, e in zip(gross, per_joint)],
        "occluded_frames": occluded_frames, "mpjpe_occluded_mm": mean(occl_err),
        "hidden_joints": len(hidden_err), "mpjpe_hidden_joints_mm": mean(hidden_err),
        # how many values each mean averages (frames with a triangulated joint): what pooling
        # worlds needs (world_means)
        "scored_frames": len(frame_err), "scored_occluded_frames": len(occl_err),
        "jdr_threshold_px": jdr_radius_px,
        "jdr": float(np.nanmean(jdr_joint)) if jdr_count.any() else nan,
        "jdr_per_joint": [float(x) for x in jdr_joint],
        # pooled over the visible (joint, view) cases, as the C++ summary
        "jdr_visible": visible_hits / visible_total if visible_total else nan,
        "lr_collapse": lr_3d[0] / lr_3d[1] if lr_3d[1] else nan,
        # the same per view in the image: whether the network (not the triangulation) collapsed
        "lr_collapse_2d": lr_2d[0] / lr_2d[1] if lr_2d[1] else nan,
        "lr_pairs_2d": int(lr_2d[1]),
    }


# Each world's means and how many values each averages, for intervals over worlds (a world is one
# rig, room and person: its frames are not independent of each other, the worlds are).
WORLD_MEANS = (("mpjpe_mm", "scored_frames"), ("mpjpe_occluded_mm", "scored_occluded_frames"),
               ("mpjpe_hidden_joints_mm", "hidden_joints"))


def world_means(pred, gt, jdr_radius_px):
    """{mean key: value, count key: n} of WORLD_MEANS for one world's pose files."""
    m = evaluate_poses(pred, gt, jdr_radius_px)
    return {k: m[k] for pair in WORLD_MEANS for k in pair}


# ---------------------------------------------------------------------------------------------
# Benchmarks and the C++ pipeline


def find_binary(explicit, candidates, name):
    for path in ([explicit] if explicit else []) + list(candidates):
        if path and os.path.isfile(path) and os.access(path, os.X_OK):
            return path
    found = shutil.which(name)
    if found:
        return found
    raise ValueError(f"--{name.replace('_', '-')}: no {name} binary found (tried "
                     f"{[explicit] if explicit else []} + {list(candidates)}); build it with "
                     f"bash {os.path.join(REPO, 'scripts', 'setup.sh')}")


def ensure_benchmark(name, root, parts, frames, regenerate=False, split="test"):
    """Generate (or reuse) benchmark `name` of `split`: folders root/<folder>/part<k>, k < parts,
    each a dataset of `frames` frames of its world seed (benchmark_worlds). Returns the folders."""
    spec = BENCHMARKS[name]
    dirs = []
    for k, (folder, seed, rig_index) in enumerate(benchmark_worlds(name, split, parts)):
        out = os.path.join(root, folder, f"part{k}")
        dirs.append(out)
        gt = os.path.join(out, "gt.json")
        if not regenerate and os.path.isfile(os.path.join(out, "rig.yaml")) and os.path.isfile(gt):
            with open(gt) as f:
                if len(json.load(f)["frames"]) == frames:
                    continue
        if os.path.isdir(out):
            shutil.rmtree(out)
        cmd = [sys.executable, os.path.join(REPO, "scripts", "make_dataset.py"), "--out", out,
               "--frames", str(frames), "--seed", str(seed), "--occluders"]
        rig = spec["rig"]
        if rig == TRAINING_RIG:
            rig = training_rig_file(rig_index, spec["cameras"],
                                    os.path.join(root, folder, f"rig_part{k}.yaml"))
        cmd += ["--rig", rig] if rig else ["--random-rig", str(spec["cameras"])]
        if spec.get("gestures"):
            cmd += ["--gestures", f"{spec['gestures']:g}"]
        print("+ " + " ".join(cmd), flush=True)
        subprocess.run(cmd, check=True)
    return dirs


def training_rig_file(k, cameras, path, train_seed=0):
    """Write the rig of the k-th training sample (PairSampler seed train_seed) that has `cameras`
    cameras to `path`: PairSampler.sample(i) draws its rig first from default_rng([seed, i])."""
    from transfusion_pose.rig import save_rig
    from transfusion_pose.synth.rig_sampler import sample_rig
    found = -1
    for i in range(100000):
        rig = sample_rig(np.random.default_rng([train_seed, i]), None)
        if len(rig.cameras) == cameras:
            found += 1
            if found == k:
                os.makedirs(os.path.dirname(path), exist_ok=True)
                save_rig(rig, path)
                return path
    raise ValueError(f"cameras: no training rig with {cameras} cameras found")


def pooled(files, prefixes):
    """Concatenate pose files (dicts), prefixing frame ids so parts never collide."""
    frames = []
    for data, prefix in zip(files, prefixes):
        for f in data["frames"]:
            frames.append(dict(f, id=f"{prefix}/{f['id']}"))
    return {"joint_names": list(JOINTS), "frames": frames}


def run_pipeline(binary, bench_dir, model, out_json, crop="gt", threads=2, timeout=None,
                 precision="fp32", extra_args=()):
    """Run offline_pipeline; -> (the JSON summary line it prints, wall seconds)."""
    cmd = [binary, "--rig", os.path.join(bench_dir, "rig.yaml"), "--frames", bench_dir,
           "--model", model, "--out", out_json, "--gt", os.path.join(bench_dir, "gt.json"),
           "--crop", crop, "--threads", str(threads), "--precision", precision, *extra_args]
    print("+ " + " ".join(cmd), flush=True)
    t0 = time.time()
    res = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         timeout=timeout)
    wall = time.time() - t0
    if res.returncode != 0:
        raise RuntimeError(f"offline_pipeline failed ({res.returncode}) on {model} / {bench_dir}:\n"
                           f"{res.stderr[-2000:]}")
    summary = None
    for line in reversed(res.stdout.strip().splitlines()):
        try:
            summary = json.loads(line)
            break
        except json.JSONDecodeError:
            continue
    return summary, wall


def benchmark_speed(binary, model, threads=2, precision="fp32"):
    """The last JSON line of `benchmark_network --model` (cpp_ms, eager_*_ms, ratios), or None."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    res = subprocess.run([binary, "--model", model, "--threads", str(threads), "--precision",
                          precision], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=env)
    if res.returncode != 0:
        print(f"benchmark_network failed: {res.stderr[-500:]}", file=sys.stderr)
        return None
    for line in reversed(res.stdout.strip().splitlines()):
        try:
            return json.loads(line)
        except json.JSONDecodeError:
            continue
    return {"raw": res.stdout[-2000:]}


def model_image_size(model_path):
    """-> (input size, metadata) of an exported model, read from the archive's metadata alone (the
    C++ pipeline loads the graph; loading it here too would cost a second read per benchmark)."""
    from transfusion_pose.export import checked_metadata, read_metadata
    meta = checked_metadata(model_path, read_metadata(model_path))
    return int(meta["image_size"]), meta


# ---------------------------------------------------------------------------------------------
# Reporting


def _fmt(v, digits=1):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v:.{digits}f}"


def markdown_table(results):
    """results[bench][label] = metrics -> markdown (one row per model)."""
    benches = list(results)
    labels = list(dict.fromkeys(l for b in benches for l in results[b]))
    head = ["model"] + [f"{b} {m}" for b in benches
                        for m in ("MPJPE mm", "occluded-frame MPJPE mm", "hidden-joint MPJPE mm",
                                  "JDR %", "L/R collapse %", f"joints > {GROSS_ERROR_MM:g} mm %")]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label in labels:
        cells = [label]
        for b in benches:
            m = results[b].get(label)
            if m is None:
                cells += ["not measured"] * 6
            else:
                cells += [_fmt(m["mpjpe_mm"]), _fmt(m["mpjpe_occluded_mm"]),
                          _fmt(m.get("mpjpe_hidden_joints_mm")),
                          _fmt(100 * m["jdr"] if m["jdr"] == m["jdr"] else m["jdr"]),
                          _fmt(100 * m["lr_collapse"] if "lr_collapse" in m else None),
                          _fmt(100 * m["gross_joints"] if "gross_joints" in m else None)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# The C++ triangulation the pose files come from (triangulation.h): since session 37 the weighted
# rule's ray midpoint with rejection relative to the crop; records and ledger rows from before
# carry none ("dlt": the DLT with 20-px rejection) and are not reused or compared.
TRIANGULATION = "midpoint"


def run_or_reuse(pipeline, part, model, out_json, args):
    """run_pipeline, recording the run next to its pose file; with --reuse an earlier record of
    the same model file on the same part stands in for it. -> (summary, wall seconds or None)."""
    key = {"model": os.path.abspath(model), "model_bytes": os.path.getsize(model),
           "model_mtime": os.path.getmtime(model), "part": os.path.abspath(part),
           "crop": args.crop, "precision": args.precision, "triangulation": TRIANGULATION}
    if args.view_rule != "weighted":  # records of earlier runs (weighted) stay reusable
        key["view_rule"] = args.view_rule
    # Records of earlier runs (the official decoding, no left/right check) stay reusable.
    if args.subpixel:
        key["subpixel"] = True
    if args.left_right_check:
        key["left_right_check"] = True
    if args.flip_test:  # records of earlier runs (no flip test) stay reusable with it off
        key["flip_test"] = True
    bones = max_bone_ratio(args)
    if bones > 0:  # records of earlier runs (no bone-length check) stay reusable with it off
        key["max_bone_ratio"] = bones
    blur = subpixel_blur(args)
    if args.subpixel and blur > 0:  # records of earlier runs (no smoothing) stay reusable
        key["subpixel_blur"] = blur
    record = reused_run(out_json, key) if args.reuse else None
    if record is not None:
        return record["summary"], record["wall_s"]
    summary, seconds = run_pipeline(pipeline, part, model, out_json, args.crop, args.threads,
                                    precision=args.precision,
                                    extra_args=("--view-rule", args.view_rule,
                                                "--subpixel" if args.subpixel else "--no-subpixel",
                                                "--subpixel-blur", repr(blur),
                                                "--left-right-check" if args.left_right_check
                                                else "--no-left-right-check",
                                                "--max-bone-ratio", repr(bones))
                                    + (("--flip-test",) if args.flip_test else ()))
    with open(out_json + ".run", "w") as f:
        json.dump({"key": key, "summary": summary, "wall_s": seconds}, f)
    return summary, seconds


def max_bone_ratio(args):
    """The bone-length check in force: --max-bone-ratio, or offline_pipeline's default (read from
    TriangulationOptions, where the nodelets take it from too)."""
    if args.max_bone_ratio is not None:
        return float(args.max_bone_ratio)
    return _default_bone_ratio()


def subpixel_blur(args):
    """The peak smoothing in force: --subpixel-blur, or offline_pipeline's default (read from
    PairFusionOptions, where the nodelets take it from too)."""
    if getattr(args, "subpixel_blur", None) is not None:
        return float(args.subpixel_blur)
    return default_subpixel_blur()


@functools.lru_cache(maxsize=None)
def default_subpixel_blur():
    """PairFusionOptions::subpixel_blur's initialiser (read once per process)."""
    return float(_parameters().field_default("include/transfusion_pose/pipeline.h",
                                             "PairFusionOptions", "subpixel_blur"))


@functools.lru_cache(maxsize=None)
def _default_bone_ratio():
    # read once per process: every part of every model asks
    return float(_parameters().field_default("include/transfusion_pose/triangulation.h",
                                             "TriangulationOptions", "max_bone_ratio"))


def _parameters():
    """cfg/parameters.py, the reader of the C++ option defaults (no ROS imports)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("parameters", os.path.join(REPO, "cfg",
                                                                              "parameters.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def reused_run(out_json, run_key):
    """The record of an earlier offline_pipeline run of the same model file on the same part
    (written next to its pose file), or None."""
    try:
        with open(out_json + ".run") as f:
            record = json.load(f)
    except (OSError, json.JSONDecodeError):
        return None
    return record if record.get("key") == run_key and os.path.isfile(out_json) else None


def build_parser():
    p = argparse.ArgumentParser(prog="evaluate.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--models", nargs="+", required=True, help="exported TorchScript models")
    p.add_argument("--labels", nargs="*", default=None, help="table labels (default: file names)")
    p.add_argument("--benchmarks", nargs="+", choices=sorted(BENCHMARKS),
                   default=list(DEFAULT_BENCHMARKS))
    p.add_argument("--bench-dir", default=os.path.join(REPO, "runs", "benchmarks"),
                   help="where benchmark sets are generated / reused")
    p.add_argument("--split", choices=sorted(SPLITS), default="test",
                   help="test: the reported benchmark sets; selection: other worlds of the same "
                        "kinds, for choosing between checkpoints without biasing the test numbers")
    p.add_argument("--parts", type=int, default=None,
                   help="dataset folders (worlds) per benchmark (default: 4 for the test split, "
                        "12 for selection)")
    p.add_argument("--frames", type=int, default=25, help="frames per folder")
    p.add_argument("--regenerate", action="store_true", help="rebuild the benchmark sets")
    p.add_argument("--crop", choices=("gt", "feedback", "full"), default="gt")
    p.add_argument("--reuse", action="store_true",
                   help="keep the pose files in --out of earlier runs of the same model file on "
                        "the same part (an interrupted evaluation resumes)")
    p.add_argument("--pipeline", default=os.environ.get("TRANSFUSION_OFFLINE_PIPELINE"),
                   help="offline_pipeline binary (default: the build dirs, then PATH)")
    p.add_argument("--benchmark-network", default=None,
                   help="benchmark_network binary for speed (default: next to the pipeline)")
    p.add_argument("--speed", action="store_true", help="also measure pairs/s with benchmark_network")
    p.add_argument("--threads", type=int, default=2, help="inference threads (pipeline, benchmark)")
    p.add_argument("--precision", choices=("fp32", "bf16", "auto"), default="fp32",
                   help="network precision of the C++ runs (default fp32, the exact path)")
    p.add_argument("--out", default=os.path.join(REPO, "runs", "eval"))
    p.add_argument("--dataset", choices=("synth", "h36m", "offline"), default="synth",
                   help="synth: the --benchmarks; h36m: the protocol's test subjects of the "
                        "H36M-Toolbox data under --root, written once in the offline layout "
                        "(images linked) under --bench-dir/h36m; offline: the folder(s) under --root")
    p.add_argument("--root", default=None, help="the data set's folder (h36m, offline)")
    p.add_argument("--protocol", default=None,
                   help="protocol YAML (default for h36m: config/protocols/h36m_paper.yaml)")
    p.add_argument("--view-rule", choices=("weighted", "official"), default="weighted",
                   help="offline_pipeline --view-rule: which views triangulate a joint "
                        "(the h36m protocol: official, as the paper's test)")
    p.add_argument("--jdr-radius", type=float, default=JDR_RADIUS_PX, metavar="PX",
                   help="JDR radius in original pixels, the same for every model (default "
                        "%(default)s; the official 0.5 x input size / 10 gives 12.8 for the "
                        "paper's 256-px input)")
    p.add_argument("--no-left-right-check", dest="left_right_check", action="store_false",
                   help="triangulate each view's left/right labels as the network gave them (by "
                        "default they are checked against the other views, as the nodelets do)")
    p.add_argument("--max-bone-ratio", type=float, default=None, metavar="R",
                   help="offline_pipeline --max-bone-ratio: a joint further than R x its limb's "
                        "nominal length from its parent is solved again from the views that fit "
                        "(default: the triangulation's own, TriangulationOptions; 0: off, as the "
                        "official code)")
    p.add_argument("--flip-test", action="store_true",
                   help="offline_pipeline --flip-test: also run every pair mirrored left-right and "
                        "average the heatmaps (twice the network time; pair-frame models only)")
    p.add_argument("--subpixel-blur", type=float, default=None, metavar="SIGMA",
                   help="offline_pipeline --subpixel-blur: the sub-cell fit reads the heatmap "
                        "smoothed by a Gaussian of SIGMA heatmap cells around the peak (default: "
                        "the pair fusion's own, PairFusionOptions; 0: the raw map)")
    p.add_argument("--no-subpixel", dest="subpixel", action="store_false",
                   help="the official decoding (each joint at its heatmap cell, TEST.POST_PROCESS "
                        "false); by default each peak is refined between cells, as the nodelets "
                        "do (offline_pipeline --subpixel)")
    return p


def dataset_parts(args, protocol):
    """{benchmark name: [offline folders]} of --dataset."""
    from transfusion_pose import datasets
    if args.dataset == "synth":
        if args.root:
            raise ValueError("--root: only with --dataset h36m or offline")
        return {b: ensure_benchmark(b, args.bench_dir, args.parts, args.frames, args.regenerate,
                                    args.split)
                for b in args.benchmarks}
    if not args.root:
        raise ValueError(f"--root: --dataset {args.dataset} needs the data set's folder")
    if args.dataset == "offline":
        return {"offline": datasets.offline_folders(args.root)}
    # offline_pipeline --crop gt cuts the H36M-Toolbox box (_infer_box) around the GT root, the
    # rule the records' center/scale were made with.
    test_set = datasets.h36m_pairs(args, protocol, "validation")
    print(f"evaluate.py: h36m: {len(test_set.groups)} test groups ({test_set.root})", flush=True)
    return {"h36m": datasets.h36m_to_offline(test_set, os.path.join(args.bench_dir, "h36m"))}


def main(argv=None):
    from transfusion_pose.datasets import parse_with_protocol
    args, protocol = parse_with_protocol(build_parser(), argv)
    args.parts = split_parts(args.split, args.parts)
    labels = args.labels or [os.path.splitext(os.path.basename(m))[0] for m in args.models]
    if len(labels) != len(args.models):
        raise ValueError(f"--labels: {len(labels)} labels for {len(args.models)} models")
    for m in args.models:
        if not os.path.isfile(m):
            raise ValueError(f"--models: {m} does not exist")
    os.makedirs(args.out, exist_ok=True)
    pipeline = find_binary(args.pipeline, PIPELINE_CANDIDATES, "offline_pipeline")
    from tqdm import tqdm
    results = {}
    benches = dataset_parts(args, protocol)
    jobs = [(b, l, m) for b in benches for l, m in zip(labels, args.models)]
    model_meta = {m: model_image_size(m) for m in args.models}
    for bench, label, model in tqdm(jobs, desc="evaluate"):
        _, meta = model_meta[model]
        preds, gts, summaries, wall = [], [], [], 0.0
        for k, part in enumerate(benches[bench]):
            out_json = os.path.join(args.out, f"{bench}__{label}__part{k}.json")
            summary, seconds = run_or_reuse(pipeline, part, model, out_json, args)
            summaries.append(summary)
            wall = None if wall is None or seconds is None else wall + seconds  # None: unknown
            preds.append(load_pose_file(out_json))
            gts.append(load_pose_file(os.path.join(part, "gt.json")))
        names = [f"part{k}" for k in range(len(preds))]
        radius = args.jdr_radius
        metrics = evaluate_poses(pooled(preds, names), pooled(gts, names), radius)
        metrics.update({"model": os.path.abspath(model), "pipeline_summaries": summaries,
                        "worlds": [world_means(p, g, radius) for p, g in zip(preds, gts)],
                        "pipeline_wall_s": None if wall is None else round(wall, 2), "crop": args.crop,
                        "precision": args.precision, "view_rule": args.view_rule,
                        "subpixel": args.subpixel, "subpixel_blur": subpixel_blur(args),
                        "left_right_check": args.left_right_check,
                        "max_bone_ratio": max_bone_ratio(args), "flip_test": args.flip_test,
                        "gpe_frame": meta.get("gpe_frame"), "fusion": meta.get("fusion"),
                        "provenance": meta.get("provenance")})
        results.setdefault(bench, {})[label] = metrics
    speed = {}
    if args.speed:
        binary = find_binary(args.benchmark_network, BENCHMARK_NETWORK_CANDIDATES, "benchmark_network")
        for label, model in zip(labels, args.models):
            speed[label] = benchmark_speed(binary, model, args.threads, args.precision)
    table = markdown_table(results)
    report = {"results": results, "speed": speed, "crop": args.crop, "split": args.split,
              "parts": args.parts,
              "frames_per_part": args.frames,
              "benchmarks": {b: [os.path.abspath(d) for d in dirs] for b, dirs in benches.items()},
              "command": " ".join([os.path.basename(sys.argv[0])] + (argv or sys.argv[1:]))}
    with open(os.path.join(args.out, "results.json"), "w") as f:
        json.dump(report, f, indent=1, allow_nan=True)
    with open(os.path.join(args.out, "results.md"), "w") as f:
        f.write(table + "\n")
    from transfusion_pose.plots import plot_model_comparison, plot_per_joint
    for bench in results:
        plot_per_joint(results[bench], list(JOINTS), os.path.join(args.out, f"per_joint_{bench}.png"),
                       title=f"MPJPE per joint, {bench}")
    plot_model_comparison(results, os.path.join(args.out, "comparison.png"))
    print(table)
    if speed:
        print(json.dumps(speed))
    return 0


if __name__ == "__main__":
    sys.exit(main())
