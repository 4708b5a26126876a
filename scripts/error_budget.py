#!/usr/bin/python3
"""Thin CLI around transfusion_pose.error_budget.main (see --help)."""
import sys

from transfusion_pose.error_budget import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
