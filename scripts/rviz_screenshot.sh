#!/usr/bin/env bash
# Screenshot of rviz showing the live graph on a bag (docs/rviz_screenshot.png): replays BAG in a
# loop through launch/replay.launch with rviz:=true on a virtual X display, waits, grabs the
# screen. Needs the build of scripts/setup.sh (sourced here) and xvfb.
#   scripts/rviz_screenshot.sh BAG OUT.png [WAIT_S] [extra replay.launch args, e.g. use_roi:=true]
set -eo pipefail
if [ $# -lt 2 ]; then
  echo "usage: $0 BAG OUT.png [WAIT_S] [replay.launch args...]" >&2
  exit 2
fi
REPO="$(cd "$(dirname "$0")/.." && pwd)"
BAG="$(realpath "$1")"
OUT="$(realpath -m "$2")"
WAIT="${3:-40}"
shift $(($# < 3 ? $# : 3))
export PATH="/usr/bin:/bin:/usr/sbin:/sbin:$PATH"
# shellcheck disable=SC1091
source "$REPO/build/devel/setup.bash"
export ROS_HOSTNAME=localhost ROS_MASTER_URI=http://localhost:11411
export MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=4294967295
export LIBGL_ALWAYS_SOFTWARE=1
xvfb-run -a -s "-screen 0 1600x1000x24" bash -c "
  roslaunch -p 11411 transfusion_pose replay.launch bag:='$BAG' loop:=true rviz:=true $* \
    > /tmp/rviz_screenshot.log 2>&1 &
  launch=\$!
  sleep '$WAIT'
  xwd -root -silent | convert xwd:- png:'$OUT'
  kill -INT \$launch
  wait \$launch || true
"
echo "wrote $OUT"
