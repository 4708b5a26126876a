#!/usr/bin/python3
"""Plot the long training run's measured curve (docs/long_run_curve.csv: MPJPE, left/right
collapse and JDR on the three benchmarks against training pairs seen, fusion against the
single-view baseline) into a PNG for the model card.

    /usr/bin/python3 scripts/plot_long_run.py --csv docs/long_run_curve.csv --out docs/long_run_curve.png
"""
import argparse
import os
import sys

from transfusion_pose.plots import plot_long_run

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--csv", default=os.path.join(REPO, "docs", "long_run_curve.csv"),
                   help="the curve table (rows: run, stage, pairs_k, <benchmark>_mpjpe/_collapse/_jdr)")
    p.add_argument("--out", default=os.path.join(REPO, "docs", "long_run_curve.png"))
    args = p.parse_args(argv)
    if not os.path.isfile(args.csv):
        raise SystemExit(f"plot_long_run.py: --csv {args.csv} does not exist")
    print(plot_long_run(args.csv, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
