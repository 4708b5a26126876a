#!/usr/bin/python3
"""Thin CLI around transfusion_pose.triangulation_sweep.main (see --help)."""
import sys

from transfusion_pose.triangulation_sweep import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
