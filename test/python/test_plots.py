"""The long-run curve table (docs/long_run_curve.csv) parses into runs and plots to a PNG."""
import os

import numpy as np

from transfusion_pose.plots import BENCHMARK_NAMES, plot_long_run, read_curve

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
CURVE = os.path.join(REPO, "docs", "long_run_curve.csv")


def test_curve_table_has_both_runs_with_every_metric():
    runs = read_curve(CURVE)
    assert {"fusion", "single_view"} <= set(runs)
    fusion = runs["fusion"]
    pairs = [r["pairs_k"] for r in fusion]
    assert pairs == sorted(pairs) and len(set(pairs)) == len(pairs)  # one row per budget
    for row in fusion + runs["single_view"]:
        for bench in BENCHMARK_NAMES:
            assert 0 < row[f"{bench}_mpjpe"] < 1000
            assert 0 <= row[f"{bench}_collapse"] <= 100 and 0 <= row[f"{bench}_jdr"] <= 100


def test_plot_long_run_writes_a_png(tmp_path):
    out = plot_long_run(CURVE, str(tmp_path / "curve.png"))
    with open(out, "rb") as f:
        data = f.read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert np.isfinite(read_curve(CURVE)["fusion"][-1]["val_pck"])
