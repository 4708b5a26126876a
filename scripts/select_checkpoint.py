#!/usr/bin/python3
"""Thin CLI around transfusion_pose.checkpoint_selection.main (see --help)."""
import sys

from transfusion_pose.checkpoint_selection import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
