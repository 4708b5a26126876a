#!/usr/bin/env bash
# Makes the demo data of launch/demo.launch in build/demo (scripts/setup.sh runs it): a
# 10-second, 10 Hz bag of a synthetic person walking among occluders, seen by the Human3.6M S9
# rig scaled to 480 px wide, with person ROIs, and that scaled rig. Skips the work when done.
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="/usr/bin:/bin:/usr/sbin:/sbin:$PATH"
export MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=4294967295
OUT=build/demo
mkdir -p "$OUT"
if [ -f "$OUT/demo.bag" ] && [ -f "$OUT/rig.yaml" ]; then
  echo "make_demo.sh: $OUT/demo.bag exists"
  exit 0
fi
# The generated messages (the Skeleton3D ground truth) come from the devel space.
export PYTHONPATH="$PWD/build/devel/lib/python3/dist-packages:$PWD/src${PYTHONPATH:+:$PYTHONPATH}"
/usr/bin/python3 scripts/make_test_bag.py --rig config/rigs/h36m_s9.yaml --width 480 \
  --frames 100 --rate 10 --seed 11 --motion walk --occluders --roi \
  --rig-out "$OUT/rig.yaml" --out "$OUT/demo.bag.tmp"
mv "$OUT/demo.bag.tmp" "$OUT/demo.bag"
echo "make_demo.sh: $OUT/demo.bag, $OUT/rig.yaml"
