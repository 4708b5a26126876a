"""The command-line scripts: they import the package from the devel space (catkin_python_setup)
instead of editing sys.path, and each answers --help; `rosrun transfusion_pose TOOL` finds each
C++ tool (src/tools/) and each script."""
import glob
import os
import shutil
import subprocess
import sys

import pytest

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
SCRIPTS = sorted(glob.glob(os.path.join(REPO, "scripts", "*.py")))
TOOLS = sorted(os.path.splitext(os.path.basename(p))[0]
               for p in glob.glob(os.path.join(REPO, "src", "tools", "*.cpp")))


def test_no_script_edits_sys_path():
    offenders = [os.path.basename(p) for p in SCRIPTS if "sys.path" in open(p).read()]
    assert not offenders


@pytest.mark.parametrize("script", SCRIPTS, ids=os.path.basename)
def test_script_answers_help(script):
    res = subprocess.run([sys.executable, script, "--help"], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip()


@pytest.mark.parametrize("tool", TOOLS + ["rig_tf_publisher.py"])
def test_rosrun_finds_the_tool(tool):
    """rosrun skips <package>/build/, where scripts/setup.sh puts the devel space: the README's
    `rosrun transfusion_pose offline_pipeline ...` must still run it (one match, no prompt)."""
    if shutil.which("rosrun") is None or not os.environ.get("ROS_PACKAGE_PATH"):
        pytest.skip("no ROS environment (source build/devel/setup.bash)")
    res = subprocess.run(["rosrun", "transfusion_pose", tool, "--help"], capture_output=True,
                         text=True, timeout=120, stdin=subprocess.DEVNULL, cwd="/")
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "usage:" in res.stdout + res.stderr
