#!/usr/bin/python3
"""Thin CLI around transfusion_pose.train.main (see --help)."""
import sys

from transfusion_pose.cpu import reexec_with_fast_blas  # noqa: E402

reexec_with_fast_blas()  # before numpy/torch load OpenBLAS
from transfusion_pose.train import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
