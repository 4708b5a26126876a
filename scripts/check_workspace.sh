#!/usr/bin/env bash
# Builds the package the way most ROS users do, in a catkin workspace of its own (catkin_make,
# devel space in the workspace, not build/), and checks that the README's entry points resolve
# there: rospack, rosrun of the C++ tools and a Python script, the Python package from the
# workspace's devel space, the launch files, `catkin_make run_tests` on one rostest (the full
# graph, with the test data its target prepares), and the install space (`catkin_make install`,
# nothing but install/setup.bash sourced: rospack, rosrun, the Python package, and the test bag
# replayed through the installed graph into skeletons). The tracked files of this checkout (with
# local edits) are copied in; scripts/setup.sh must have installed the dependencies. .ci/run
# calls it.
# Usage: scripts/check_workspace.sh [WORKSPACE_DIR]   (default: a temporary folder, removed after)
set -eo pipefail  # no -u: catkin's setup.bash reads unset variables
cd "$(dirname "$0")/.."
export PATH="/usr/bin:/bin:/usr/sbin:/sbin:$PATH"  # Debian's python, never pyenv's
unset PYTHONPATH CMAKE_PREFIX_PATH ROS_PACKAGE_PATH TRANSFUSION_POSE_TEST_DATA
case "${1:-}" in
  -h|--help) sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
esac
WS="${1:-}"
if [ -z "$WS" ]; then
  WS="$(mktemp -d /tmp/transfusion_pose_ws.XXXXXX)"
  trap 'rm -rf "$WS"' EXIT
fi
PKG="$WS/src/transfusion_pose"
mkdir -p "$PKG"
git ls-files -z | tar --null -T - -cf - | tar -xf - -C "$PKG"
fail() { echo "check_workspace.sh: $*" >&2; exit 1; }
# The checks the devel and the install space share; each says what is wrong and returns 1.
package_in() {
  [ "$(rospack find transfusion_pose)" = "$1" ] || { echo "rospack finds $(rospack find transfusion_pose), not $1"; return 1; }
}
python_from() {
  local mod
  mod="$(cd / && /usr/bin/python3 -c 'import transfusion_pose.msg, transfusion_pose; print(transfusion_pose.__file__)')"
  case "$mod" in
    "$1"*) ;;
    *) echo "python imports transfusion_pose from $mod, not from $1"; return 1 ;;
  esac
}
(cd "$WS" && catkin_make -DCMAKE_BUILD_TYPE=Release -DPYTHON_EXECUTABLE=/usr/bin/python3 \
  -j"$(nproc)" > "$WS/catkin_make.log" 2>&1) || { tail -40 "$WS/catkin_make.log"; fail "catkin_make failed in $WS"; }
source "$WS/devel/setup.bash"
package_in "$PKG" || fail "the devel space does not find the package"
# The package's own rosrun test (every C++ tool and the relayed script), run on the workspace copy.
(cd / && /usr/bin/python3 -m pytest -q -p no:cacheprovider -k rosrun "$PKG/test/python/test_scripts.py") \
  || fail "rosrun does not find the tools in $WS (test_scripts.py -k rosrun)"
python_from "$WS/devel/" || fail "the Python package is not the devel space's"
for launch in transfusion_pose.launch "replay.launch bag:=X.bag rig:=RIG.yaml" demo.launch; do
  # shellcheck disable=SC2086  # the launch file and its arguments, split on purpose
  roslaunch --files transfusion_pose $launch > /dev/null || fail "roslaunch cannot resolve $launch"
done
# A rostest the way a workspace user runs it: its run_tests target writes the data first.
(cd "$WS" && catkin_make run_tests_transfusion_pose_rostest_test_ros_full_graph.test \
  > "$WS/run_tests.log" 2>&1) || { tail -40 "$WS/run_tests.log"; fail "catkin_make run_tests failed in $WS"; }
[ -d "$WS/build/transfusion_pose/test_data" ] || fail "run_tests did not write $WS/build/transfusion_pose/test_data"
catkin_test_results "$WS/build/test_results" || { tail -40 "$WS/run_tests.log"; fail "full_graph failed under catkin_make run_tests in $WS"; }
# The install space, as a deployment uses it: a new environment with only install/setup.bash.
(cd "$WS" && catkin_make install > "$WS/install.log" 2>&1) || { tail -40 "$WS/install.log"; fail "catkin_make install failed in $WS"; }
install_space() {
  unset PYTHONPATH CMAKE_PREFIX_PATH ROS_PACKAGE_PATH LD_LIBRARY_PATH TRANSFUSION_POSE_TEST_DATA
  source "$WS/install/setup.bash"
  local data="$WS/build/transfusion_pose/test_data"
  package_in "$WS/install/share/transfusion_pose" || return 1
  (cd / && rosrun transfusion_pose offline_pipeline --help > /dev/null) || { echo "rosrun offline_pipeline"; return 1; }
  python_from "$WS/install/" || return 1
  # A master of its own (port from the PID), so a running ROS graph is not disturbed.
  export ROS_HOSTNAME=localhost ROS_MASTER_URI="http://localhost:$((20000 + $$ % 10000))" ROS_HOME="$WS/ros_home"
  roslaunch -p "${ROS_MASTER_URI##*:}" transfusion_pose replay.launch bag:="$data/main.bag" \
    rig:="$data/rig.yaml" rviz:=false > "$WS/install_replay.log" 2>&1 &
  local launch=$! ok=0
  for _ in $(seq 60); do rostopic list > /dev/null 2>&1 && break; sleep 1; done
  timeout 120 rostopic echo -n 5 /triangulation/skeleton/header/stamp > /dev/null || ok=1
  kill -INT "$launch" 2> /dev/null || true
  wait "$launch" || true
  [ "$ok" = 0 ] || { tail -20 "$WS/install_replay.log"; echo "no 5 skeletons from the installed graph within 120 s"; return 1; }
}
(install_space) || fail "the install space does not work ($WS/install)"
echo "check_workspace.sh: catkin_make, rospack, rosrun (C++ and Python), the Python package, the launch files, catkin_make run_tests (full_graph) and the install space (a replayed bag) work in $WS"
