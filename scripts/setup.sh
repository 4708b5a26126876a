#!/usr/bin/env bash
# Installs every apt dependency of transfusion_pose (as root; sudo only if present) and builds
# the package into build/ (devel space build/devel), RelWithDebInfo, test targets included.
# SKIP_APT=1 skips the install step (for rebuilds on a prepared machine).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${SKIP_APT:-0}" != 1 ]; then
  SUDO=""
  if [ "$(id -u)" != 0 ]; then
    command -v sudo >/dev/null || { echo "setup.sh: run as root (no sudo found)" >&2; exit 1; }
    SUDO=sudo
  fi
  $SUDO apt-get update
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends \
    build-essential cmake catkin catkin-lint libgtest-dev clang-format pyflakes3 \
    ros-message-generation ros-message-runtime ros-std-msgs ros-sensor-msgs ros-geometry-msgs \
    ros-visualization-msgs ros-diagnostic-msgs \
    libroscpp-dev libstd-msgs-dev libsensor-msgs-dev libgeometry-msgs-dev libvisualization-msgs-dev \
    libdiagnostic-msgs-dev libdiagnostic-updater-dev \
    libdynamic-reconfigure-config-init-mutex-dev python3-dynamic-reconfigure \
    libnodeletlib-dev libnodeletlib-tools pluginlib-dev \
    libimage-transport-dev libcv-bridge-dev libmessage-filters-dev \
    libcamera-calibration-parsers-dev libimage-geometry-dev \
    libtf2-ros-dev libtf2-eigen-dev libtf2-geometry-msgs-dev tf2-tools \
    libeigen3-dev libopencv-dev libyaml-cpp-dev nlohmann-json3-dev \
    libtorch-dev python3-torch libopenblas0-openmp \
    librostest-dev python3-rostest python3-roslaunch python3-rosbag rosout rosbash \
    python3-rosnode python3-rostopic python3-std-srvs \
    python3-rospy python3-numpy python3-yaml python3-opencv python3-cv-bridge python3-tqdm \
    python3-matplotlib python3-pytest python3-sensor-msgs python3-geometry-msgs \
    python3-visualization-msgs python3-tf2-msgs python3-tf2-ros python3-diagnostic-msgs \
    rviz xvfb x11-apps
fi
export PATH="/usr/bin:/bin:/usr/sbin:/sbin:$PATH" # Debian's python, never pyenv's
cmake -S . -B build -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DPYTHON_EXECUTABLE=/usr/bin/python3 -DPython3_EXECUTABLE=/usr/bin/python3
make -C build -j"$(nproc)"
make -C build -j"$(nproc)" tests
bash scripts/make_demo.sh
