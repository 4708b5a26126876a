"""The command-line scripts: they import the package from the devel space (catkin_python_setup)
instead of editing sys.path, and each answers --help."""
import glob
import os
import subprocess
import sys

import pytest

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
SCRIPTS = sorted(glob.glob(os.path.join(REPO, "scripts", "*.py")))


def test_no_script_edits_sys_path():
    offenders = [os.path.basename(p) for p in SCRIPTS if "sys.path" in open(p).read()]
    assert not offenders


@pytest.mark.parametrize("script", SCRIPTS, ids=os.path.basename)
def test_script_answers_help(script):
    res = subprocess.run([sys.executable, script, "--help"], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip()
