#!/usr/bin/python3
"""Thin CLI around transfusion_pose.evaluate.main (see --help)."""
import sys

from transfusion_pose.evaluate import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
