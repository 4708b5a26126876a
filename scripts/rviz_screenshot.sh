#!/usr/bin/env bash
# Screenshot of rviz showing the demo (docs/rviz_screenshot.png, the README's picture): runs
# launch/demo.launch (the demo bag in a loop, rviz) on a virtual X display, waits, grabs the
# screen. Needs the build and the demo data of scripts/setup.sh and xvfb. Its own ROS master on a
# free port and its own temporary directory, so it runs beside a live graph.
#   scripts/rviz_screenshot.sh OUT.png [WAIT_S] [extra demo.launch args, e.g. demo_dir:=DIR]
set -eo pipefail
if [ $# -lt 1 ]; then
  echo "usage: $0 OUT.png [WAIT_S] [demo.launch args...]" >&2
  exit 2
fi
REPO="$(cd "$(dirname "$0")/.." && pwd)"
OUT="$(realpath -m "$1")"
WAIT="${2:-40}"
shift $(($# < 2 ? $# : 2))
export PATH="/usr/bin:/bin:/usr/sbin:/sbin:$PATH"
# shellcheck disable=SC1091
source "$REPO/build/devel/setup.bash"
TMP="$(mktemp -d /tmp/rviz_screenshot.XXXXXX)"
trap 'rm -rf "$TMP"' EXIT
PORT="$(/usr/bin/python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
export ROS_HOSTNAME=localhost ROS_MASTER_URI="http://localhost:$PORT" ROS_HOME="$TMP/ros"
export MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=4294967295
export LIBGL_ALWAYS_SOFTWARE=1
xvfb-run -a -s "-screen 0 1600x1000x24" bash -c "
  roslaunch -p '$PORT' transfusion_pose demo.launch $* > '$TMP/launch.log' 2>&1 &
  launch=\$!
  sleep '$WAIT'
  xwd -root -silent > '$TMP/screen.xwd'
  kill -INT \$launch
  wait \$launch || true
"
# XWD (24-bit TrueColor in 4 bytes a pixel, as Xvfb writes it) to PNG with numpy and OpenCV.
/usr/bin/python3 - "$TMP/screen.xwd" "$OUT" <<'EOF_PY'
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
ys, xs = np.nonzero(bgr.any(axis=2))  # the rviz window on the black root window
if ys.size:
    bgr = bgr[:ys.max() + 1, :xs.max() + 1]
cv2.imwrite(sys.argv[2], np.ascontiguousarray(bgr))
EOF_PY
grep -E "graph ready|ERROR|FATAL" "$TMP/launch.log" | head -5 || true
echo "wrote $OUT"
