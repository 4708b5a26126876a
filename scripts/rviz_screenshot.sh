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
  xwd -root -silent > /tmp/rviz_screenshot.xwd
  kill -INT \$launch
  wait \$launch || true
"
# XWD (24-bit TrueColor in 4 bytes a pixel, as Xvfb writes it) to PNG with numpy and OpenCV.
/usr/bin/python3 - /tmp/rviz_screenshot.xwd "$OUT" <<'EOF_PY'
import sys
import cv2
import numpy as np
raw = open(sys.argv[1], "rb").read()
h = np.frombuffer(raw[:100], dtype=">u4")
header_size, width, height, byte_order, bpp, bytes_per_line, ncolors = (
    int(h[0]), int(h[4]), int(h[5]), int(h[7]), int(h[11]), int(h[12]), int(h[19]))
if bytes_per_line < 4 * width:  # Xvfb pads depth 24 to 4 bytes a pixel (bpp says 24 or 32)
    sys.exit(f"rviz_screenshot: expected 4 bytes per pixel, got {bytes_per_line}/{width} ({bpp} bpp)")
start = header_size + 12 * ncolors
rows = np.frombuffer(raw[start:start + bytes_per_line * height], dtype=np.uint8)
pixels = rows.reshape(height, bytes_per_line)[:, :4 * width].reshape(height, width, 4)
bgr = pixels[:, :, :3] if byte_order == 0 else pixels[:, :, 3:0:-1]  # LSBFirst: B G R X
cv2.imwrite(sys.argv[2], np.ascontiguousarray(bgr))
EOF_PY
echo "wrote $OUT"
