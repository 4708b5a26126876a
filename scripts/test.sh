#!/usr/bin/env bash
# Runs every test of transfusion_pose (gtest + Python + rostest) on the build of scripts/setup.sh and
# exits non-zero on any failure. ctest's summary line is the last word.
set -eo pipefail  # no -u: catkin's setup.bash reads unset variables
cd "$(dirname "$0")/.."
export PATH="/usr/bin:/bin:/usr/sbin:/sbin:$PATH"  # Debian's python, never pyenv's
export ROS_HOSTNAME=localhost ROS_MASTER_URI=http://localhost:11311
export ROS_HOME="${ROS_HOME:-$PWD/build/ros_home}"
# Keep big buffers resident (fresh pages are expensive); torch + OpenCV share OpenMP's pool.
export MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=4294967295
source build/devel/setup.bash
export TRANSFUSION_POSE_TEST_DATA="$PWD/build/test_data"  # where `make tests` writes the rostest data
make -C build -j"$(nproc)" tests
rm -rf build/test_results
status=0
(cd build && ctest --output-on-failure) || status=$?
catkin_test_results build/test_results >/dev/null || status=1
exit $status
