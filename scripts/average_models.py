#!/usr/bin/python3
"""Thin CLI around transfusion_pose.weight_average.main (see --help)."""
import sys

from transfusion_pose.weight_average import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
