#!/usr/bin/python3
"""Thin CLI around transfusion_pose.heatmap_accuracy.main (see --help)."""
import sys

from transfusion_pose.heatmap_accuracy import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
