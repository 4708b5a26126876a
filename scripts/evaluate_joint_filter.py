#!/usr/bin/python3
"""Thin CLI around transfusion_pose.joint_filter_eval.main (see --help)."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src"))

from transfusion_pose.joint_filter_eval import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
