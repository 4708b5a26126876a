"""Triangulation settings compared on an evaluation's 2D joints (CLI: scripts/sweep_triangulation.py
--help), without running the network again: every pose file of an evaluate.py --out folder is
triangulated again by the C++ triangulate_poses with each setting's flags (offline_pipeline's
triangulation flags), and scored against the benchmark's ground truth. The 2D joints are fixed,
so the settings differ only by the triangulation (view rule, outlier rejection, left/right and
bone-length checks). Choose a setting on the selection split, then report it on the test split.

  --set NAME=FLAGS   a setting: NAME=--max-reprojection-fraction 0.04 (repeatable); the setting
                     "defaults" (no flags) is always first

Prints the MPJPE (mm, frames pooled as evaluate.py pools them) per benchmark and setting and the
mean over the benchmarks; --out writes it as JSON, --plot as bars.
"""
import argparse
import json
import math
import os
import shlex
import subprocess
import tempfile

from transfusion_pose.evaluate import (PIPELINE_CANDIDATES, add_evaluation_args,
                                       evaluation_parts, find_binary)

TRIANGULATE_POSES_CANDIDATES = tuple(c.replace("offline_pipeline", "triangulate_poses")
                                     for c in PIPELINE_CANDIDATES)


def pose_files(folder, label=None):
    """{benchmark: [(pose file, benchmark part folder)]} of an evaluate.py --out folder."""
    return {bench: parts for bench, (_, parts) in evaluation_parts(folder, label).items()}


def triangulate(binary, poses, part, flags, out):
    """triangulate_poses on one part -> its JSON line (dict)."""
    cmd = [binary, "--rig", os.path.join(part, "rig.yaml"), "--in", poses, "--out", out,
           "--gt", os.path.join(part, "gt.json"), *flags]
    res = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"triangulate_poses failed ({res.returncode}) on {poses}:\n"
                           f"{res.stderr.strip()}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def pooled(lines):
    """Frame-weighted MPJPE over parts (evaluate.py's mean over all frames)."""
    total = sum(line["frames"] for line in lines if line.get("mpjpe_mm") is not None)
    if not total:
        return math.nan
    return sum(line["mpjpe_mm"] * line["frames"] for line in lines
               if line.get("mpjpe_mm") is not None) / total


def sweep(files, settings, binary, progress=None):
    """files: pose_files(); settings: {name: [flags]} -> {name: {benchmark: MPJPE mm, "mean": }}."""
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, flags in settings.items():
            row = {}
            for bench, parts in files.items():
                lines = [triangulate(binary, poses, part, flags, os.path.join(tmp, "out.json"))
                         for poses, part in parts]
                row[bench] = pooled(lines)
                if progress is not None:
                    progress.update(len(parts))
            row["mean"] = sum(row[b] for b in files) / len(files)
            results[name] = row
    return results


def parse_setting(text):
    """'NAME=--flag v ...' -> (NAME, [flags])."""
    name, sep, flags = text.partition("=")
    if not sep or not name.strip():
        raise ValueError(f"--set: expected NAME=FLAGS, got {text!r}")
    return name.strip(), shlex.split(flags)


def markdown(results, benchmarks):
    lines = ["| setting | " + " | ".join(benchmarks) + " | mean |",
             "|" + "---|" * (len(benchmarks) + 2)]
    for name, row in results.items():
        lines.append(f"| {name} | " + " | ".join(f"{row[b]:.1f}" for b in benchmarks) +
                     f" | {row['mean']:.2f} |")
    return "\n".join(lines)


def build_parser():
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_evaluation_args(p)
    p.add_argument("--set", action="append", default=[], metavar="NAME=FLAGS",
                   help="a setting's triangulate_poses flags (repeatable)")
    p.add_argument("--binary", default=None, help="triangulate_poses (default: the build dirs)")
    p.add_argument("--out", default=None, help="write the table as JSON here")
    p.add_argument("--plot", default=None, help="and as bars per benchmark (PNG)")
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        settings = {"defaults": []}
        for text in args.set:
            name, flags = parse_setting(text)
            if name in settings:
                raise ValueError(f"--set: {name!r} given twice")
            settings[name] = flags
        files = pose_files(args.evaluation, args.label)
        binary = find_binary(args.binary, TRIANGULATE_POSES_CANDIDATES, "triangulate_poses")
    except ValueError as e:
        raise SystemExit(f"sweep_triangulation: {e}")
    from tqdm import tqdm
    with tqdm(total=len(settings) * sum(len(p) for p in files.values()),
              desc="triangulation settings", unit="part") as bar:
        results = sweep(files, settings, binary, bar)
    print(markdown(results, list(files)))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)
    if args.plot:
        from transfusion_pose.plots import plot_model_comparison
        plot_model_comparison({b: {name: {"mpjpe_mm": row[b]} for name, row in results.items()}
                               for b in files}, args.plot, metrics=("mpjpe_mm",))
    return 0
