"""Choosing the checkpoint to ship, as the model card does it (models/MODEL_CARD.md, History).

Every export of a long run is scored on the selection split (other worlds of the three
benchmark kinds and of the --rule-extras benchmarks, gestures_h36m by default; the test split is
reported, never used to choose). The shipped model is replaced only when a candidate's mean MPJPE
over those benchmarks is at least --margin (1 mm) lower than the shipped model's and none of them
is more than --margin worse: neighbouring exports differ by 2-4 mm, each replacement adds about
25 MB to the git history, and a gain on held arm postures must not pay for a loss elsewhere.
`--rule-extras none` is the rule of sessions 12-24 (the mean of the three kinds, no test
per benchmark).

  watch   score --shipped once, then copy each export of --run (its model_latest.pt at a
          multiple of --every steps) to --exports/TAG_STEP.pt, score it, add it to the ledger;
          the run keeps each as exports/step_N.pt, from which a restarted watch takes the
          ones after its tag's newest ledger row (for runs from before that, an export
          overwritten before the watch copied it is made again from the run's checkpoint of
          its step while the run keeps it);
          --test-every N also scores the test split (defaults and the official decoding) at
          multiples of N, for the card; the --rule-extras benchmarks are scored on their
          selection split, --extra-benchmarks (e.g. gestures_h36m) on their test split for the
          record
  score   the same for given models (weight averages, the shipped file)
  report  the ranking, the rule's verdict against --shipped, card table rows and a plot
  gain    fusion against single view (the issue's "fusion >= 15 % lower MPJPE than single
          view", occluded frames included): the test split's MPJPE (all frames, the occluded
          frames, the hidden joints) of a fusion model and single-view models from the ledger
          and their evaluations' results.json, and the relative difference, both decodings;
          --parts N evaluates them on N worlds of the test split instead (4 worlds of 25 frames
          are noise-sized for a 15 % criterion) with 95 % intervals over the worlds, and
          against the mean of the single-view models when there are several
  curve-rows
          the rows of docs/long_run_curve.csv for a run's exports: the test split with the
          official decoding from the ledger, val PCK from the run's val.csv

The ledger (--exports/scores.csv) has one row per (model file, split, decoding) of the three
kinds; a model file is known by its MD5, so a copy or a rename is not scored twice. The other
benchmarks have their own ledger (--exports/extras.csv), one row per (model file, benchmark,
split), with the wrists' error; the rule joins their selection rows. Evaluations take a lock in
--exports, so a `score` beside a `watch` waits instead of sharing the cores with it.
"""
import argparse
import csv
import datetime
import fcntl
import hashlib
import json
import math
import os
import shutil
import sys
import time

import numpy as np

from transfusion_pose.evaluate import BENCHMARKS, DEFAULT_BENCHMARKS, GROSS_ERROR_MM as GROSS_MM
from transfusion_pose.evaluate import TRIANGULATION, WORLD_MEANS
from transfusion_pose.export import read_metadata
from transfusion_pose.skeleton import JOINTS

MARGIN_MM = 1.0
# Benchmarks besides the three kinds whose selection split enters the rule (session 25): the held
# arm postures the issue asks to teach, on which the chain since session 23 and the shipped file
# differ most (MODEL_CARD.md, History).
RULE_EXTRAS = ("gestures_h36m",)
LEDGER = "scores.csv"
KINDS = sorted(DEFAULT_BENCHMARKS)  # h36m_s9, synth_seen, synth_unseen
OTHER_BENCHMARKS = sorted(set(BENCHMARKS) - set(KINDS))  # what --rule-extras/--extra-benchmarks take
METRICS = (("mpjpe", "mpjpe_mm"), ("hidden", "mpjpe_hidden_joints_mm"), ("jdr", "jdr"),
           ("collapse", "lr_collapse"))
FIELDS = (["label", "kind", "step", "split", "decoding", "mean"]
          + [f"{b}_{m}" for b in KINDS for m, _ in METRICS]
          + ["md5", "model", "scored_utc", "subpixel_blur", "triangulation"])
# The triangulation column: rows scored with another one than evaluate.TRIANGULATION are not
# compared (_read_rows): the ray midpoint with relative rejection (session 37) is ~1 mm better on
# the same 2D joints than the DLT with 20-px rejection of the rows before the column.
EXTRAS = "extras.csv"
# An extra benchmark's row: the metrics above, the share of joints > 150 mm, the wrists (the tail
# the postures were added for, MODEL_CARD.md session 23).
WRISTS = ("lwri", "rwri")
EXTRA_FIELDS = (["label", "kind", "step", "benchmark", "split", "decoding"]
                + [m for m, _ in METRICS] + ["gross"] + [f"{j}_mpjpe" for j in WRISTS]
                + ["md5", "model", "scored_utc", "subpixel_blur", "triangulation"])
# evaluate.py flags of each decoding: the nodelets' defaults, and the official code's.
DECODINGS = {"defaults": [], "official": ["--no-subpixel", "--no-left-right-check",
                                          "--max-bone-ratio", "0"]}


def decoding_blur(decoding):
    """The peak smoothing a decoding runs with: the pair fusion's default for "defaults" (read
    from PairFusionOptions), none for the official decoding. The ledgers keep it per row, since
    "defaults" rows scored before the default changed are not comparable with later ones."""
    if decoding != "defaults":
        return 0.0
    from transfusion_pose.evaluate import default_subpixel_blur
    return default_subpixel_blur()


def md5_of(path):
    h = hashlib.md5()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def model_kind_and_step(metadata):
    """('export' | 'average', step): an average's step is its newest member's."""
    provenance = (metadata or {}).get("provenance") or {}
    members = provenance.get("weight_average_of")
    if members:
        steps = [m.get("step") for m in members if m.get("step") is not None]
        return "average", max(steps) if steps else None
    return "export", provenance.get("step")


def metric_cells(metrics):
    """{METRICS name: value} of one benchmark's evaluate.py metrics (rates in %, mm as they are)."""
    return {name: round(100 * metrics[key], 2) if name in ("jdr", "collapse") else
            round(metrics[key], 3) for name, key in METRICS}


def row_from_results(results, label):
    """A ledger row's metrics from evaluate.py's results.json (dict) for `label`."""
    row = {}
    for bench in KINDS:
        for name, value in metric_cells(results["results"][bench][label]).items():
            row[f"{bench}_{name}"] = value
    row["mean"] = round(sum(row[f"{b}_mpjpe"] for b in KINDS) / len(KINDS), 3)
    return row


def _read_rows(path, every_triangulation=False):
    """A ledger's rows: those scored with this TRIANGULATION (all with every_triangulation)."""
    if not os.path.isfile(path):
        return []
    with open(path) as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r["step"] = int(r["step"]) if r["step"] else None
        r["subpixel_blur"] = float(r.get("subpixel_blur") or 0.0)  # rows before the column: none
        r["triangulation"] = r.get("triangulation") or "dlt"
    return [r for r in rows if every_triangulation or r["triangulation"] == TRIANGULATION]


def _append_row(path, fields, row):
    """Append `row` (scored now: with this TRIANGULATION unless it says otherwise); a file written
    with fewer columns (an older ledger) is rewritten first."""
    row = {"triangulation": TRIANGULATION, **row}
    header = None
    if os.path.isfile(path):
        with open(path, newline="") as f:
            header = next(csv.reader(f), None)
    if header is not None and header != list(fields):
        with open(path, newline="") as f:
            old = list(csv.DictReader(f))
        with open(path + ".tmp", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows({k: r.get(k) or "" for k in fields} for r in old)
        os.replace(path + ".tmp", path)
    with open(path, "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        if header is None:
            writer.writeheader()
        writer.writerow({k: row.get(k, "") for k in fields})


def read_ledger(exports, every_triangulation=False):
    rows = _read_rows(os.path.join(exports, LEDGER), every_triangulation)
    for r in rows:
        r["mean"] = float(r["mean"])
    return rows


def append_ledger(exports, row):
    _append_row(os.path.join(exports, LEDGER), FIELDS, row)


def selection_rows(rows, blur=None):
    """The rows the choice is made on: the selection split with the defaults (those scored with
    the peak smoothing `blur`, when given)."""
    return [r for r in rows if r["split"] == "selection" and r["decoding"] == "defaults"
            and (blur is None or r.get("subpixel_blur", 0.0) == blur)]


def rule_rows(rows, extras=(), blur=None, rule_extras=()):
    """The selection rows (selection_rows) as copies with each rule extra's selection MPJPE
    (`BENCH_mpjpe`, from the extras ledger rows of the same file and smoothing; None when not
    scored) and `rule_mean`, the mean over the three kinds and the extras (None when one is
    missing)."""
    out = []
    for r in selection_rows(rows, blur):
        r = dict(r)
        for b in rule_extras:
            e = _scored(extras, r["md5"], r["subpixel_blur"], benchmark=b, split="selection",
                        decoding="defaults")
            r[f"{b}_mpjpe"] = float(e["mpjpe"]) if e else None
        if rule_extras:
            values = [r[f"{b}_mpjpe"] for b in (*KINDS, *rule_extras)]
            r["rule_mean"] = (None if None in values
                              else round(sum(map(float, values)) / len(values), 3))
        else:
            r["rule_mean"] = float(r["mean"])
        out.append(r)
    return out


def verdict(rows, shipped_md5, margin=MARGIN_MM, blur=None, extras=(), rule_extras=()):
    """-> (best candidate row or None, shipped row or None, whether the rule ships the candidate)
    over the ledger's selection rows with the defaults (scored with the peak smoothing `blur`),
    joined with the `rule_extras` benchmarks' selection rows of `extras` (rule_rows). A candidate
    ships when its rule mean is at least `margin` under the shipped model's and no benchmark of the
    rule is more than `margin` worse; the best is the lowest rule mean among those that pass the
    second test (else among all), candidates without a score on every benchmark are left out."""
    rows = rule_rows(rows, extras, blur, rule_extras)
    shipped = next((r for r in rows if r["md5"] == shipped_md5), None)
    candidates = sorted((r for r in rows if r["md5"] != shipped_md5 and r["rule_mean"] is not None),
                        key=lambda r: r["rule_mean"])
    benches = (*KINDS, *rule_extras) if rule_extras else ()

    def no_worse(r):
        return (shipped is None or shipped["rule_mean"] is None
                or all(float(r[f"{b}_mpjpe"]) <= float(shipped[f"{b}_mpjpe"]) + margin
                       for b in benches))
    fair = [r for r in candidates if no_worse(r)]
    best = (fair or candidates or [None])[0]
    ships = best is not None and no_worse(best) and (
        shipped is None or (shipped["rule_mean"] is not None
                            and best["rule_mean"] <= shipped["rule_mean"] - margin))
    return best, shipped, ships


def card_row(row, bold=False, rule_extras=()):
    """The card's table row: MPJPE / hidden joints mm / JDR % / L/R collapse % per kind, mean;
    with `rule_extras` (a rule_rows row) also their MPJPE and the rule's mean."""
    cells = [" / ".join(f"{float(row[f'{b}_{m}']):.1f}" for m, _ in METRICS) for b in KINDS]
    cells.append(f"{float(row['mean']):.1f}")
    for key in [f"{b}_mpjpe" for b in rule_extras] + (["rule_mean"] if rule_extras else []):
        cells.append("-" if row[key] is None else f"{float(row[key]):.1f}")
    if bold:
        cells = [f"**{c}**" for c in cells]
    return f"| {row['label']} | " + " | ".join(cells) + " |"


class ScoringLock:
    """One evaluation at a time per exports folder (flock: released if the process dies)."""

    def __init__(self, exports):
        self.path = os.path.join(exports, ".scoring.lock")

    def __enter__(self):
        self.f = open(self.path, "w")
        fcntl.flock(self.f, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc):
        fcntl.flock(self.f, fcntl.LOCK_UN)
        self.f.close()


def evaluate_model(model, label, split, decoding, out, args, benchmarks=None, parts=None):
    """Run evaluate.py (the C++ offline_pipeline, GT-root crops) on one model -> results dict;
    `benchmarks` None: its default three; `parts` None: the split's number of worlds."""
    from transfusion_pose import evaluate
    argv = ["--models", model, "--labels", label, "--split", split, "--reuse", "--out", out,
            "--threads", str(args.threads)] + DECODINGS[decoding]
    if benchmarks:
        argv += ["--benchmarks", *benchmarks]
    if parts:
        argv += ["--parts", str(parts)]
    if args.bench_dir:
        argv += ["--bench-dir", args.bench_dir]
    evaluate.main(argv)
    with open(os.path.join(out, "results.json")) as f:
        return json.load(f)


def _scored(rows, digest, blur, **fields):
    """The ledger row of this file, scored with this peak smoothing, matching `fields`, or None."""
    return next((r for r in rows if r["md5"] == digest and r["subpixel_blur"] == blur
                 and all(r[k] == v for k, v in fields.items())), None)


def _utc_now():
    return datetime.datetime.utcnow().strftime("%Y-%m-%dT%H:%M:%SZ")


def _score_once(model, label, rows, append, match, blur, out, run, metrics, args):
    """The ledger row of `model` for `match` (a dict of ledger fields) and this peak smoothing,
    or a new one: run(out) -> results.json's content, metrics(results) -> the row's metrics,
    appended by append(row). -> (row, whether it is new)."""
    digest = md5_of(model)
    known = _scored(rows, digest, blur, **match)
    if known:
        return known, False
    kind, step = model_kind_and_step(read_metadata(model))
    with ScoringLock(args.exports):
        results = run(out)
    row = {"label": label, "kind": kind, "step": step, **match, "md5": digest, "model": model,
           "subpixel_blur": blur, "triangulation": TRIANGULATION, **metrics(results),
           "scored_utc": _utc_now()}
    append(row)
    return row, True


def score(model, label, split, decoding, args, evaluate_fn=evaluate_model):
    """Score `model` unless the ledger has its file for this split and decoding -> ledger row."""
    row, new = _score_once(
        model, label, read_ledger(args.exports), lambda r: append_ledger(args.exports, r),
        {"split": split, "decoding": decoding}, decoding_blur(decoding),
        os.path.join(args.eval_dir, f"{split}_{decoding}_{label}"),
        lambda out: evaluate_fn(model, label, split, decoding, out, args),
        lambda results: row_from_results(results, label), args)
    if new:
        print(f"{label}: {split} ({decoding}) "
              + " / ".join(f"{row[f'{b}_mpjpe']:.1f}" for b in KINDS)
              + f" mm, mean {row['mean']:.2f}", flush=True)
    return row


def extra_row_from_results(results, label, benchmark):
    """An extras.csv row's metrics from evaluate.py's results.json for `label` on `benchmark`."""
    m = results["results"][benchmark][label]
    row = metric_cells(m)
    row["gross"] = round(100 * m["gross_joints"], 2)
    for j in WRISTS:
        row[f"{j}_mpjpe"] = round(m["mpjpe_per_joint_mm"][JOINTS.index(j)], 3)
    return row


def read_extras(exports):
    return _read_rows(os.path.join(exports, EXTRAS))


def score_extra(model, label, benchmark, split, args, evaluate_fn=evaluate_model):
    """Score `model` on one extra benchmark (defaults) unless extras.csv has its file there."""
    row, new = _score_once(
        model, label, read_extras(args.exports),
        lambda r: _append_row(os.path.join(args.exports, EXTRAS), EXTRA_FIELDS, r),
        {"benchmark": benchmark, "split": split, "decoding": "defaults"},
        decoding_blur("defaults"), os.path.join(args.eval_dir, f"{benchmark}_{split}_{label}"),
        lambda out: evaluate_fn(model, label, split, "defaults", out, args, benchmarks=[benchmark]),
        lambda results: extra_row_from_results(results, label, benchmark), args)
    if new:
        print(f"{label}: {benchmark} {split} (defaults) {row['mpjpe']:.1f} mm, wrists "
              + " / ".join(f"{row[f'{j}_mpjpe']:.0f}" for j in WRISTS) + " mm", flush=True)
    return row


def score_for_rule(model, label, args, evaluate_fn=evaluate_model):
    """What the rule reads of `model`: the three kinds' and the rule extras' selection split (the
    latter under the label the ledger knows the file by). -> the ledger's label"""
    label = score(model, label, "selection", "defaults", args, evaluate_fn)["label"]
    for benchmark in args.rule_extras:
        score_extra(model, label, benchmark, "selection", args, evaluate_fn)
    return label


def extra_card_row(row):
    """| label | MPJPE / hidden joints mm / JDR % / L/R collapse % | joints > 150 mm % | wrists mm |"""
    metrics = " / ".join(f"{float(row[m]):.1f}" for m, _ in METRICS)
    wrists = " / ".join(f"{float(row[f'{j}_mpjpe']):.0f}" for j in WRISTS)
    return f"| {row['label']} | {metrics} | {float(row['gross']):.1f} | {wrists} |"


def export_path(exports, tag, step):
    return os.path.join(exports, f"{tag}_{step}.pt")


def snapshot_export(run, exports, tag, every, seen, step):
    """Copy the run's export of `step` (its exports/step_N.pt, or model_latest.pt of that step,
    read from its metadata, for runs from before those were kept) to exports/TAG_STEP.pt when it
    is a new export at a multiple of `every` steps (a stop's export in between is left alone)
    -> (path, step) or None."""
    from transfusion_pose.checkpoints import copy_atomic, step_export_path
    if step is None or step % every or step in seen:
        return None
    seen.add(step)
    path = export_path(exports, tag, step)
    kept = step_export_path(run, step)
    if not os.path.isfile(path) and os.path.isfile(kept):
        copy_atomic(kept, path)
    elif not os.path.isfile(path):
        shutil.copyfile(os.path.join(run, "model_latest.pt"), path + ".tmp")
        if (read_metadata(path + ".tmp") or {}).get("provenance", {}).get("step") != step:
            os.remove(path + ".tmp")  # replaced while copying: the next poll takes the new one
            seen.discard(step)
            return None
        os.replace(path + ".tmp", path)
    return path, step


def validation_at(run, step):
    """The run's validation of `step` (its val.csv row) as an export's metrics, or {}."""
    from transfusion_pose.plots import read_csv
    val = read_csv(os.path.join(run, "val.csv"))
    hits = [i for i, s in enumerate(val.get("step", ())) if s == step]
    if not hits:
        return {}
    return {k: float(v[hits[0]]) for k, v in val.items()
            if k not in ("step", "time_s") and not math.isnan(v[hits[0]])}


def recover_missed(run, exports, tag, every, seen, below):
    """The exports after this watch's newest one and under step `below` that it never saw
    (model_latest.pt overwritten first: by a stop, or while a scoring outlasted --every steps):
    copied from the run's exports/step_N.pt, or, for runs from before those were kept, exported
    again from its checkpoints of those steps while it keeps them (3 of them); a step without
    either is named on stdout. -> [(path, step)]"""
    from transfusion_pose.checkpoints import (checkpoint_path, copy_atomic, export_checkpoint,
                                              step_export_path)
    got = []
    for step in range(max(seen) + every, below, every) if seen else ():
        seen.add(step)
        path = export_path(exports, tag, step)
        kept = step_export_path(run, step)
        if os.path.isfile(kept):
            if not os.path.isfile(path):
                copy_atomic(kept, path)
            got.append((path, step))
            continue
        ck = checkpoint_path(os.path.join(run, "checkpoints"), step)
        try:
            if not os.path.isfile(path):
                export_checkpoint(ck, path, validation_at(run, step))
        except (OSError, ValueError, RuntimeError) as e:  # mostly: rotated away meanwhile
            print(f"watch: the export of step {step} was overwritten before it was copied and "
                  f"cannot be made again from {ck} ({e}); not scored", flush=True)
            continue
        print(f"watch: the export of step {step} was overwritten before it was copied; "
              f"exported again from {ck}", flush=True)
        got.append((path, step))
    return got


def new_exports(run, exports, tag, every, seen):
    """The exports to score now, oldest first -> [(path, step)]."""
    _, latest = model_kind_and_step(read_metadata(os.path.join(run, "model_latest.pt")))
    got = recover_missed(run, exports, tag, every, seen, latest) if latest else []
    snapshot = snapshot_export(run, exports, tag, every, seen, latest)
    return got + ([snapshot] if snapshot else [])


def watch(args, evaluate_fn=evaluate_model, polls=None):
    """Score each new export of --run as it comes; `polls` bounds the loop (tests)."""
    # A restarted watch goes on after the newest step of its tag in the ledger (recover_missed
    # takes the ones in between from the run), instead of from the run's newest export.
    prefix = f"{args.tag}_"
    seen = {r["step"] for r in read_ledger(args.exports, every_triangulation=True)
            if r["label"].startswith(prefix)
            and r["label"][len(prefix):].isdigit()}
    n = 0
    if args.shipped and os.path.isfile(args.shipped):  # the rule's reference, once per file
        score_for_rule(args.shipped, "shipped", args, evaluate_fn)
        for benchmark in args.extra_benchmarks:
            score_extra(args.shipped, "shipped", benchmark, "test", args, evaluate_fn)
    while polls is None or n < polls:
        n += 1
        got = new_exports(args.run, args.exports, args.tag, args.every, seen)
        for path, step in got:
            label = score_for_rule(path, f"{args.tag}_{step}", args, evaluate_fn)
            if args.test_every and step % args.test_every == 0:
                for decoding in DECODINGS:
                    score(path, label, "test", decoding, args, evaluate_fn)
            for benchmark in args.extra_benchmarks:
                score_extra(path, label, benchmark, "test", args, evaluate_fn)
        if got:
            report(args)
        elif polls is None or n < polls:
            time.sleep(args.poll)
    return 0


def by_step(row):
    """Sort key: the exports by step, then the rows without one (averages of none, the shipped)."""
    return row["step"] is None, row["step"] or 0, row["label"]


def report(args):
    rows = read_ledger(args.exports)
    shipped_md5 = md5_of(args.shipped) if args.shipped and os.path.isfile(args.shipped) else None
    blur = decoding_blur("defaults")  # rows scored with other defaults are not compared
    extras = [r for r in read_extras(args.exports) if r["subpixel_blur"] == blur]
    rule_extras = tuple(args.rule_extras)
    best, shipped, ships = verdict(rows, shipped_md5, args.margin, blur, extras, rule_extras)
    selection = sorted(rule_rows(rows, extras, blur, rule_extras),
                       key=lambda r: (r["rule_mean"] is None, r["rule_mean"] or 0.0))
    print(f"selection split, defaults (subpixel_blur {blur:g}; MPJPE / hidden joints mm / JDR % / "
          f"L/R collapse %; the rule's mean over {', '.join((*KINDS, *rule_extras))}):")
    columns = [*KINDS, "mean"] + ([*rule_extras, "rule mean"] if rule_extras else [])
    print("| model | " + " | ".join(columns) + " |")
    print("|---|" + "---|" * len(columns))
    for r in selection:
        print(card_row(r, bold=best is not None and r["md5"] == best["md5"] and ships,
                       rule_extras=rule_extras))
    for decoding in DECODINGS:
        test = [r for r in rows if r["split"] == "test" and r["decoding"] == decoding
                and r["subpixel_blur"] == decoding_blur(decoding)]
        if test:
            print(f"test split, {decoding}:")
            for r in sorted(test, key=by_step):
                print(card_row(r))
    for benchmark, split in sorted({(r["benchmark"], r["split"]) for r in extras}):
        role = ("in the rule" if split == "selection" and benchmark in rule_extras
                else "not in the rule")
        print(f"{benchmark}, {split} split, defaults, {role} (MPJPE / hidden joints mm / "
              f"JDR % / L/R collapse % | joints > {GROSS_MM:g} mm % | wrists mm):")
        for r in sorted((r for r in extras if (r["benchmark"], r["split"]) == (benchmark, split)),
                        key=by_step):
            print(extra_card_row(r))
    if best is None:
        print("no candidate scored yet")
    elif shipped is None or shipped["rule_mean"] is None:
        print(f"best candidate {best['label']} ({best['rule_mean']:.2f} mm); the shipped model is "
              f"not scored (score --models {args.shipped})")
    else:
        print(f"best candidate {best['label']} {best['rule_mean']:.2f} mm against the shipped "
              f"{shipped['label']} {shipped['rule_mean']:.2f} mm: "
              + ("ship it" if ships else f"keep the shipped model (needs <= "
                 f"{shipped['rule_mean'] - args.margin:.2f}, no benchmark more than "
                 f"{args.margin:g} mm worse)"), flush=True)
    plotted = [r for r in selection if r["rule_mean"] is not None]
    if plotted:
        from transfusion_pose.plots import plot_selection
        plot_selection(plotted, shipped if shipped and shipped["rule_mean"] is not None else None,
                       args.margin, os.path.join(args.exports, "selection.png"),
                       benchmarks=(*KINDS, *rule_extras))
    return 0


GAIN_METRICS = ("mpjpe", "occluded", "hidden")  # all frames, occluded frames, hidden joints


def _occluded_mpjpe(eval_dir, row, bench):
    """The occluded-frame MPJPE of a ledger row's benchmark, from its evaluation's results.json
    (the ledger keeps the hidden joints only), or NaN when that folder is gone."""
    path = os.path.join(eval_dir, f"{row['split']}_{row['decoding']}_{row['label']}",
                        "results.json")
    try:
        with open(path) as f:
            return float(json.load(f)["results"][bench][row["label"]]["mpjpe_occluded_mm"])
    except (OSError, KeyError, ValueError, TypeError):
        return float("nan")


def fusion_gain(rows, fusion, singles, eval_dir):
    """[{decoding, single, KIND_{mpjpe,occluded,hidden}: (fusion mm, single mm, % change)}] for
    each decoding and each single-view label: the test split's newest row of each model with
    that decoding's own smoothing; the change is (fusion - single) / single, negative when
    fusion is better. A label without both rows of a decoding is left out of it."""
    def newest(label, decoding):
        found = [r for r in rows if r["label"] == label and r["split"] == "test"
                 and r["decoding"] == decoding and r["subpixel_blur"] == decoding_blur(decoding)]
        return max(found, key=lambda r: r["scored_utc"]) if found else None

    def value(row, b, m):
        return (_occluded_mpjpe(eval_dir, row, b) if m == "occluded"
                else float(row[f"{b}_{m}"]))
    out = []
    for decoding in DECODINGS:
        f = newest(fusion, decoding)
        for single in singles:
            s = newest(single, decoding)
            if f is None or s is None:
                continue
            entry = {"decoding": decoding, "single": single}
            for b in KINDS:
                for m in GAIN_METRICS:
                    a, c = value(f, b, m), value(s, b, m)
                    entry[f"{b}_{m}"] = (a, c, 100.0 * (a - c) / c)
            out.append(entry)
    return out


def print_gain(entries, title):
    """The gain table: cells (fusion mm, single mm, % change[, interval low, high])."""
    def cell(v):
        text = f"{v[0]:.1f} / {v[1]:.1f} / {v[2]:+.1f} %"
        return text + (f" [{v[3]:+.1f}, {v[4]:+.1f}]" if len(v) == 5 else "")
    print(title)
    print("| decoding | single view | " + " | ".join(f"{b} {m}" for b in KINDS
                                                   for m in GAIN_METRICS) + " |")
    print("|---|---|" + "---|" * (len(GAIN_METRICS) * len(KINDS)))
    for e in entries:
        cells = [cell(e[f"{b}_{m}"]) for b in KINDS for m in GAIN_METRICS]
        print(f"| {e['decoding']} | {e['single']} | " + " | ".join(cells) + " |")


# GAIN_METRICS' keys in evaluate.py's per-world means (evaluate.WORLD_MEANS, in its order).
GAIN_WORLD_KEYS = dict(zip(GAIN_METRICS, WORLD_MEANS))
RESAMPLES = 2000


def world_sums(results, bench, label, metric):
    """(sums, counts) arrays over the worlds of one model's benchmark in an evaluate.py
    results.json: each world's mean times the number of values it averages."""
    mean_key, count_key = GAIN_WORLD_KEYS[metric]
    worlds = results["results"][bench][label]["worlds"]
    counts = np.array([w[count_key] for w in worlds], float)
    means = np.nan_to_num(np.array([w[mean_key] for w in worlds], float))  # NaN only where n = 0
    return means * counts, counts


def paired_change(fusion, single, resamples=RESAMPLES, seed=0):
    """(% change, 2.5th and 97.5th percentile) of (fusion - single) / single, the pooled means of
    (sums, counts) over the same worlds, the interval by resampling the worlds with replacement
    (both models together: the worlds, not the models, are what varies between test sets)."""
    (fs, fc), (ss, sc) = fusion, single
    if len(fs) != len(ss):
        raise ValueError(f"the models were scored on {len(fs)} and {len(ss)} worlds")

    def change(i):
        return 100.0 * (fs[i].sum(-1) / fc[i].sum(-1)) / (ss[i].sum(-1) / sc[i].sum(-1)) - 100.0
    with np.errstate(invalid="ignore", divide="ignore"):
        point = float(change(np.arange(len(fs))))
        rng = np.random.default_rng(seed)
        draws = change(rng.integers(0, len(fs), size=(resamples, len(fs))))
    lo, hi = np.nanpercentile(draws, [2.5, 97.5]) if np.isfinite(draws).any() else (np.nan,) * 2
    return point, float(lo), float(hi)


def fusion_gain_worlds(fusion, singles, resamples=RESAMPLES):
    """[{decoding, single, KIND_METRIC: (fusion mm, single mm, % change, lo, hi)}] from evaluate.py
    results.json contents: fusion {decoding: (label, results)}, singles {decoding: [(label,
    results)]}. With several single-view models a row "mean of N" compares against their mean
    per world (the export-to-export noise of the baseline averaged out)."""
    out = []
    for decoding, (flabel, fres) in fusion.items():
        group = singles.get(decoding, [])
        rows = [(label, [(label, res)]) for label, res in group]
        if len(group) > 1:
            rows.append((f"mean of {len(group)}", group))
        for name, members in rows:
            entry = {"decoding": decoding, "single": name}
            for b in KINDS:
                for m in GAIN_METRICS:
                    f = world_sums(fres, b, flabel, m)
                    each = [world_sums(res, b, label, m) for label, res in members]
                    s = tuple(np.mean([e[i] for e in each], axis=0) for i in range(2))
                    change, lo, hi = paired_change(f, s, resamples)
                    entry[f"{b}_{m}"] = (f[0].sum() / f[1].sum(), s[0].sum() / s[1].sum(),
                                         change, lo, hi)
            out.append(entry)
    return out


def ledger_model(rows, label):
    """(label, model file): `label` itself when it is a file (labelled by its name, so that a
    clean clone compares the shipped files), else the file of its newest ledger row."""
    if os.path.isfile(label):
        return os.path.splitext(os.path.basename(label))[0], label
    found = [r for r in rows if r["label"] == label]
    if not found:
        raise ValueError(f"--fusion/--single: {label} is not in the ledger (score it first)")
    model = max(found, key=lambda r: r["scored_utc"])["model"]
    if not os.path.isfile(model):
        raise ValueError(f"--fusion/--single: {label}'s model {model} is gone")
    return label, model


def gain_on_worlds(args, evaluate_fn=evaluate_model):
    """`gain --parts N`: evaluate the fusion and single-view models (files, or labels of the
    ledger) on N worlds of the test split, both decodings (reusing pose files of an earlier run),
    and print the change with intervals over the worlds."""
    rows = read_ledger(args.exports)
    fusion_label, fusion_model = ledger_model(rows, args.fusion)
    models = dict([(fusion_label, fusion_model)] + [ledger_model(rows, s) for s in args.single])
    fusion, singles, frames = {}, {}, None
    for decoding in args.decodings:
        for label, model in models.items():
            out = os.path.join(args.eval_dir, f"test{args.parts}_{decoding}_{label}")
            with ScoringLock(args.exports):
                res = evaluate_fn(model, label, "test", decoding, out, args, parts=args.parts)
            frames = res.get("frames_per_part", frames)
            if label == fusion_label:
                fusion[decoding] = (label, res)
            else:
                singles.setdefault(decoding, []).append((label, res))
    print_gain(fusion_gain_worlds(fusion, singles, args.resamples),
               f"fusion ({fusion_label}) against single view, test split of {args.parts} worlds x "
               f"{frames} frames (MPJPE mm fusion / single view / change % [95 % interval over "
               "worlds]; all frames, the occluded frames, the hidden joints):")
    return 0


CURVE_METRICS = ("mpjpe", "collapse", "jdr")  # the curve's columns per kind, in its order
CURVE_FIELDS = (["run", "stage", "pairs_k"] + [f"{b}_{m}" for m in CURVE_METRICS for b in KINDS]
                + ["val_pck"])


def curve_rows(rows, run, name, stage, pairs_k, pairs_per_step, tag=None):
    """docs/long_run_curve.csv rows (dicts of CURVE_FIELDS) of the exports of one training chain:
    its test-split official-decoding scores, oldest step first. `stage` is a format string with
    {step}; `pairs_k` the training pairs (thousands) seen before the chain's step 0."""
    test = [r for r in rows if r["split"] == "test" and r["decoding"] == "official"
            and r["kind"] == "export" and r["step"] is not None
            and (tag is None or r["label"].startswith(f"{tag}_"))]
    out = []
    for r in sorted(test, key=lambda r: r["step"]):
        val = validation_at(run, r["step"]) if run else {}
        row = {"run": name, "stage": stage.format(step=r["step"]),
               "pairs_k": f"{pairs_k + pairs_per_step * r['step'] / 1000:g}",
               "val_pck": f"{val['val_pck']:.3f}" if "val_pck" in val else ""}
        for b in KINDS:
            for m in CURVE_METRICS:
                row[f"{b}_{m}"] = f"{float(r[f'{b}_{m}']):.1f}"
        out.append(row)
    return out


def append_curve_rows(path, rows):
    """Add the rows the csv (comment lines, then its header) lacks, by run and stage -> count."""
    with open(path, newline="") as f:
        lines = [line for line in f if not line.startswith("#")]
    header = next(csv.reader(lines[:1]), None)
    if header != CURVE_FIELDS:
        raise ValueError(f"{path}: expected the header {','.join(CURVE_FIELDS)}, got {header}")
    have = {(r["run"], r["stage"]) for r in csv.DictReader(lines)}
    new = [r for r in rows if (r["run"], r["stage"]) not in have]
    with open(path, "a", newline="") as f:
        csv.DictWriter(f, fieldnames=CURVE_FIELDS, lineterminator="\n").writerows(new)
    return len(new)


def _benchmark_list(text):
    """--rule-extras: 'none' or comma-separated benchmark names other than the three kinds."""
    names = [] if text == "none" else text.split(",")
    bad = [n for n in names if n not in OTHER_BENCHMARKS]
    if bad:
        raise argparse.ArgumentTypeError(f"{','.join(bad)}: expected 'none' or names of "
                                         f"{', '.join(OTHER_BENCHMARKS)}")
    return names


def build_parser():
    p = argparse.ArgumentParser(prog="select_checkpoint.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--exports", default="runs/exports",
                   help="folder of the exports' copies, the ledger (scores.csv) and selection.png")
    p.add_argument("--shipped", default="models/transfusion_pose.pt",
                   help="the model the rule compares against")
    p.add_argument("--margin", type=float, default=MARGIN_MM,
                   help="mm a candidate's selection mean must be under the shipped model's")
    p.add_argument("--eval-dir", default="runs/eval", help="evaluate.py --out folders go here")
    p.add_argument("--bench-dir", default=None, help="evaluate.py --bench-dir (default: its own)")
    p.add_argument("--threads", type=int, default=1, help="inference threads (beside a training run: 1)")
    p.add_argument("--rule-extras", type=_benchmark_list, default=list(RULE_EXTRAS),
                   metavar="NAME[,NAME]",
                   help="benchmarks whose selection split the rule reads besides the three kinds, "
                   f"comma-separated (default {','.join(RULE_EXTRAS)}; 'none': sessions 12-24's rule)")
    sub = p.add_subparsers(dest="command", required=True)

    def add_extras(parser):
        parser.add_argument("--extra-benchmarks", nargs="+", default=[],
                            choices=OTHER_BENCHMARKS,
                            help="also these benchmarks' test split (defaults) into extras.csv, "
                            "for the record; the rule never reads a test split")
    w = sub.add_parser("watch", help="score each export of a run as it comes")
    w.add_argument("--run", required=True, help="the training run's --out folder")
    w.add_argument("--tag", required=True, help="file and label prefix of this session's exports")
    w.add_argument("--every", type=int, default=500, help="score exports at multiples of this step")
    w.add_argument("--test-every", type=int, default=1000,
                   help="also the test split at multiples of this step (0: never)")
    w.add_argument("--poll", type=float, default=60.0, help="seconds between looks at the run")
    add_extras(w)
    s = sub.add_parser("score", help="score given models on the selection split")
    s.add_argument("--models", nargs="+", required=True)
    s.add_argument("--labels", nargs="+", default=None, help="default: the file names")
    s.add_argument("--test", action="store_true", help="also the test split, both decodings")
    add_extras(s)
    sub.add_parser("report", help="the ranking, the rule's verdict, card rows and the plot")
    g = sub.add_parser("gain", help="fusion against single view on the test split")
    g.add_argument("--fusion", required=True,
                   help="the fusion model's ledger label (with --parts: or its file)")
    g.add_argument("--single", nargs="+", required=True,
                   help="single-view models' ledger labels (with --parts: or their files)")
    g.add_argument("--parts", type=int, default=None,
                   help="evaluate the models on this many worlds of the test split instead of "
                   "reading the ledger's 4, with 95 %% intervals over the worlds")
    g.add_argument("--decodings", nargs="+", choices=list(DECODINGS), default=list(DECODINGS),
                   help="the decodings to compare (default: both)")
    g.add_argument("--resamples", type=int, default=RESAMPLES,
                   help="bootstrap resamples of the worlds for --parts")
    c = sub.add_parser("curve-rows", help="docs/long_run_curve.csv rows of a chain's exports")
    c.add_argument("--run", default=None, help="the training run's --out folder (val_pck from its "
                   "val.csv; without it the column is empty)")
    c.add_argument("--name", required=True, help="the csv's run column, e.g. 'fusion restart 4'")
    c.add_argument("--stage", required=True, help="the stage column, {step} the export's step, "
                   "e.g. 'long 5000+6000+4500+20500+30000 restart +{step} (lr 5e-5; mirrored pairs)'")
    c.add_argument("--pairs-k", type=float, required=True,
                   help="training pairs seen before the chain's step 0, thousands")
    c.add_argument("--pairs-per-step", type=int, default=8, help="pairs per training step")
    c.add_argument("--tag", default=None, help="only the exports labelled TAG_STEP")
    c.add_argument("--append", default=None, metavar="CSV",
                   help="add the rows it lacks to this csv (docs/long_run_curve.csv) instead of "
                   "printing them")
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    os.makedirs(args.exports, exist_ok=True)
    if args.margin < 0:
        raise ValueError(f"--margin: expected >= 0 mm, got {args.margin}")
    if args.command == "watch":
        if args.every <= 0 or args.test_every < 0:
            raise ValueError(f"--every/--test-every: expected > 0 / >= 0, got {args.every} / "
                             f"{args.test_every}")
        if not os.path.isdir(args.run):
            raise ValueError(f"--run: {args.run} is not a folder")
        return watch(args)
    if args.command == "curve-rows":
        if args.pairs_k < 0 or args.pairs_per_step <= 0:
            raise ValueError(f"--pairs-k/--pairs-per-step: expected >= 0 / > 0, got "
                             f"{args.pairs_k} / {args.pairs_per_step}")
        if "{step}" not in args.stage:
            raise ValueError(f"--stage: expected a {{step}} field, got {args.stage!r}")
        rows = curve_rows(read_ledger(args.exports), args.run, args.name, args.stage, args.pairs_k,
                          args.pairs_per_step, args.tag)
        if args.append:
            print(f"{append_curve_rows(args.append, rows)} rows added to {args.append}")
        else:
            writer = csv.DictWriter(sys.stdout, fieldnames=CURVE_FIELDS, lineterminator="\n")
            writer.writerows(rows)
        return 0
    if args.command == "gain" and args.parts is not None:
        if args.parts < 2 or args.resamples < 100:
            raise ValueError(f"--parts/--resamples: expected >= 2 / >= 100, got {args.parts} / "
                             f"{args.resamples}")
        return gain_on_worlds(args)
    if args.command == "gain":
        entries = [e for e in fusion_gain(read_ledger(args.exports), args.fusion, args.single,
                                          args.eval_dir) if e["decoding"] in args.decodings]
        if not entries:
            raise ValueError(f"--fusion/--single: no test-split rows of {args.fusion} together "
                             f"with any of {', '.join(args.single)} in the ledger (score --test)")
        print_gain(entries, f"fusion ({args.fusion}) against single view, test split (MPJPE mm "
                   "fusion / single view / change %; all frames, the occluded frames, the hidden "
                   "joints):")
        return 0
    if args.command == "score":
        labels = args.labels or [os.path.splitext(os.path.basename(m))[0] for m in args.models]
        if len(labels) != len(args.models):
            raise ValueError(f"--labels: {len(labels)} labels for {len(args.models)} models")
        for m in args.models:
            if read_metadata(m) is None:
                raise ValueError(f"--models: {m} is not an exported model")
        for model, label in zip(args.models, labels):
            label = score_for_rule(model, label, args)
            if args.test:
                for decoding in DECODINGS:
                    score(model, label, "test", decoding, args)
            for benchmark in args.extra_benchmarks:
                score_extra(model, label, benchmark, "test", args)
    return report(args)


if __name__ == "__main__":
    sys.exit(main())
