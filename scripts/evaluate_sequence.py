#!/usr/bin/python3
"""Thin CLI around transfusion_pose.sequence_eval.main (see --help)."""
import sys

from transfusion_pose.sequence_eval import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
