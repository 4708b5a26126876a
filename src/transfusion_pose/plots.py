"""PNG plots of training runs and evaluation results (matplotlib, Agg backend: no display)."""
import csv
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def read_csv(path):
    """CSV -> dict of float numpy columns ({} if the file is missing or empty)."""
    if not os.path.isfile(path):
        return {}
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    out = {}
    for key in rows[0]:
        vals = []
        for r in rows:
            try:
                vals.append(float(r[key]))
            except (TypeError, ValueError):
                vals.append(np.nan)
        out[key] = np.asarray(vals)
    return out


def _smooth(y, window):
    if len(y) < window or window <= 1:
        return y
    kernel = np.ones(window) / window
    return np.convolve(y, kernel, mode="valid")


def plot_training(run_dirs, out_png, labels=None, smooth=20):
    """Loss curves (train.csv) and validation metrics (val.csv) of one or several runs."""
    if isinstance(run_dirs, str):
        run_dirs = [run_dirs]
    labels = labels or [os.path.basename(os.path.normpath(d)) for d in run_dirs]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for i, (run, label) in enumerate(zip(run_dirs, labels)):
        c = f"C{i}"  # one colour per run: train solid, validation dashed
        tr = read_csv(os.path.join(run, "train.csv"))
        va = read_csv(os.path.join(run, "val.csv"))
        if tr:
            k = min(smooth, max(1, len(tr["step"]) // 5))
            steps = tr["step"][k - 1:] if len(tr["step"]) >= k else tr["step"]
            axes[0].plot(steps, _smooth(tr["hm_loss"], k), color=c, label=f"{label} train")
            if np.nanmax(tr["gpe_loss"]) > 0:
                axes[1].plot(steps, _smooth(tr["gpe_loss"], k), color=c, label=f"{label} train")
        if va:
            axes[0].plot(va["step"], va["val_hm_loss"], "o--", ms=3, color=c, label=f"{label} val")
            if np.nanmax(va["val_gpe_loss"]) > 0:
                axes[1].plot(va["step"], va["val_gpe_loss"], "o--", ms=3, color=c, label=f"{label} val")
            axes[2].plot(va["step"], va["val_pck"], "o-", ms=3, color=c, label=f"{label} all")
            axes[2].plot(va["step"], va["val_pck_occluded"], "x:", ms=3, color=c, label=f"{label} occluded")
    axes[0].set_title("heatmap loss (JointsMSE, 2 views)")
    axes[0].set_yscale("log")
    axes[1].set_title("epipolar-field GPE loss")
    axes[2].set_title("validation 2-D PCK (crop px, r = 0.05 x size)")
    axes[2].set_ylim(0, 1)
    for ax in axes:
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_png, dpi=80)
    plt.close(fig)
    return out_png


def plot_per_joint(results, joint_names, out_png, key="mpjpe_per_joint_mm", title="MPJPE per joint"):
    """Grouped bars of a per-joint metric for several models: results = {label: {key: [J]}}."""
    labels = list(results)
    x = np.arange(len(joint_names))
    width = 0.8 / max(len(labels), 1)
    fig, ax = plt.subplots(figsize=(11, 3.6))
    for i, label in enumerate(labels):
        vals = np.asarray(results[label][key], dtype=float)
        ax.bar(x + (i - (len(labels) - 1) / 2) * width, vals, width, label=label)
    ax.set_xticks(x)
    ax.set_xticklabels(joint_names, rotation=45, fontsize=8)
    ax.set_ylabel("mm")
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_png, dpi=80)
    plt.close(fig)
    return out_png


def plot_model_comparison(table, out_png, metrics=("mpjpe_mm", "mpjpe_hidden_joints_mm")):
    """Bars of overall metrics per (benchmark, model): table = {benchmark: {model: {metric: v}}}."""
    benches = list(table)
    fig, axes = plt.subplots(1, len(benches), figsize=(5 * len(benches), 3.6), squeeze=False)
    for ax, bench in zip(axes[0], benches):
        models = list(table[bench])
        x = np.arange(len(models))
        width = 0.8 / len(metrics)
        for i, m in enumerate(metrics):
            vals = [table[bench][k].get(m, np.nan) for k in models]
            ax.bar(x + (i - (len(metrics) - 1) / 2) * width, vals, width, label=m)
        ax.set_xticks(x)
        ax.set_xticklabels(models, rotation=20, fontsize=8)
        ax.set_title(bench)
        ax.set_ylabel("mm")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_png, dpi=80)
    plt.close(fig)
    return out_png


BENCHMARK_NAMES = ("h36m_s9", "synth_seen", "synth_unseen")


def read_curve(path):
    """The long-run curve CSV (docs/long_run_curve.csv: '#' comment lines, then a header) ->
    {run: list of row dicts, numbers as float}, rows in file order."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    runs = {}
    for r in rows:
        row = {k: (v if k in ("run", "stage") else (float(v) if v not in ("", None) else np.nan))
               for k, v in r.items()}
        runs.setdefault(row["run"], []).append(row)
    return runs


def plot_long_run(csv_path, out_png, target_mpjpe=80.0, target_collapse=5.0,
                  setting="GT-root crops, the official decoding without the left/right and bone "
                          "checks (evaluate.py --no-subpixel --no-left-right-check "
                          "--max-bone-ratio 0)"):
    """MPJPE, left/right collapse and JDR per benchmark against training pairs seen, one line
    style per run (the fusion model solid, the single-view baseline dashed), with the targets."""
    runs = read_curve(csv_path)
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    panels = (("mpjpe", "MPJPE (mm)", target_mpjpe), ("collapse", "L/R collapse (%)", target_collapse),
              ("jdr", "JDR (%)", None))
    styles = {"fusion": "o-", "fusion restart": "D-.", "single_view": "s--"}
    for ax, (metric, title, target) in zip(axes, panels):
        for run, rows in runs.items():
            x = [r["pairs_k"] for r in rows]
            for i, bench in enumerate(BENCHMARK_NAMES):
                ax.plot(x, [r[f"{bench}_{metric}"] for r in rows], styles.get(run, "^:"), ms=3,
                        color=f"C{i}", label=f"{run} {bench}")
        if target is not None:
            ax.axhline(target, color="k", lw=0.8, ls=":", label="target")
        ax.set_title(title)
        ax.set_xlabel("training pairs seen (thousands)")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6, ncol=2)
    fig.suptitle(setting, fontsize=9)
    fig.tight_layout()
    fig.savefig(out_png, dpi=80)
    plt.close(fig)
    return out_png


def plot_selection(rows, shipped, margin, out_png, benchmarks=None):
    """Selection-split means of a run's exports and averages (checkpoint_selection.rule_rows)
    over the training step, with the shipped model and the rule's line; `benchmarks` names what
    the rule's mean is over (the axis label)."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for kind, style, label in (("export", "o-", "exports"),
                               ("average", "s", "averages (at their newest member's step)")):
        pts = sorted((r["step"], r["rule_mean"]) for r in rows
                     if r["kind"] == kind and r["step"] is not None)
        if pts:
            ax.plot(*zip(*pts), style, label=label)
    if shipped is not None:
        ax.axhline(shipped["rule_mean"], color="k", label=f"shipped ({shipped['label']})")
        ax.axhline(shipped["rule_mean"] - margin, color="k", ls="--",
                   label=f"shipped - {margin:g} mm")
    ax.set_xlabel("training step")
    ax.set_ylabel("selection MPJPE, the rule's mean (mm)")
    if benchmarks:
        ax.set_title("mean of " + ", ".join(benchmarks), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
