#!/usr/bin/env bash
# Creates the data of the rostests in OUTDIR (scripts/test.sh passes build/test_data and exports
# TRANSFUSION_POSE_TEST_DATA to it):
#   rig.yaml      the H36M S9 rig scaled to 320 px wide (fast to render, same geometry)
#   main.bag      30 frames at 5 Hz with true person ROIs (full graph, MPJPE, loop tests)
#   dropout.bag   40 frames at 5 Hz, cam2's topics missing for frames 10..24
#   fast.bag      120 frames at 30 Hz (overload tests: enough skeletons at 2.5x on a slow machine)
#   model.pt      models/transfusion_pose.pt when it exists, else a seeded random 128 px export
#   model.json    {"random": true|false, "source": ...}
# Skips the work when its inputs (this script, the bag writer, the synth engine, the rig, the
# shipped model) are unchanged since the last run.
set -eo pipefail
if [ $# -ne 1 ]; then
  echo "usage: $0 OUTDIR" >&2
  exit 2
fi
export PATH="/usr/bin:/bin:/usr/sbin:/sbin:$PATH"  # Debian's python, never pyenv's
export MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=4294967295
REPO="$(cd "$(dirname "$0")/../.." && pwd)"
OUT="$1"
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"
RIG="$REPO/config/rigs/h36m_s9.yaml"
SHIPPED="$REPO/models/transfusion_pose.pt"
WIDTH=320

key="$( (cat "$0" "$REPO/scripts/make_test_bag.py" "$REPO/scripts/export_model.py" \
          "$RIG" "$REPO"/config/rigs/h36m_s9/*.yaml "$REPO"/src/transfusion_pose/*.py \
          "$REPO"/src/transfusion_pose/synth/*.py;
        if [ -f "$SHIPPED" ]; then stat -c '%s %Y' "$SHIPPED"; fi) | sha256sum | cut -d' ' -f1)"
if [ -f "$OUT/.prepared" ] && [ "$(cat "$OUT/.prepared")" = "$key" ]; then
  echo "prepare.sh: $OUT is up to date"
  exit 0
fi
rm -f "$OUT/.prepared"

# The generated messages (for the Skeleton3D ground truth) need the devel space on PYTHONPATH.
python_path="$REPO/src"
for devel in "$REPO/build/devel" "${CMAKE_PREFIX_PATH%%:*}"; do
  if [ -d "$devel/lib/python3/dist-packages" ]; then
    python_path="$devel/lib/python3/dist-packages:$python_path"
    break
  fi
done
export PYTHONPATH="$python_path${PYTHONPATH:+:$PYTHONPATH}"

echo "prepare.sh: scaled rig -> $OUT/rig.yaml"
/usr/bin/python3 - "$RIG" "$OUT/rig.yaml" "$WIDTH" <<'EOF'
import sys
from transfusion_pose.rig import Rig, RigCamera, load_rig, save_rig
rig = load_rig(sys.argv[1])
width = int(sys.argv[3])
cameras = [RigCamera(c.name, c.image_topic, c.camera_info_topic, c.frame_id,
                     c.model.scaled(width / c.model.width)) for c in rig.cameras]
save_rig(Rig(rig.world_frame, cameras, list(rig.pairs)), sys.argv[2])
EOF

bag() {
  local name="$1"
  shift
  echo "prepare.sh: $name"
  nice -n 10 /usr/bin/python3 "$REPO/scripts/make_test_bag.py" --rig "$OUT/rig.yaml" \
    --out "$OUT/$name.tmp" "$@"
  mv "$OUT/$name.tmp" "$OUT/$name"
}
bag main.bag --frames 30 --rate 5 --seed 1 --roi
bag dropout.bag --frames 40 --rate 5 --seed 2 --drop-camera cam2 --drop-from 10 --drop-to 24
bag fast.bag --frames 120 --rate 30 --seed 3

if [ -f "$SHIPPED" ]; then
  echo "prepare.sh: model: $SHIPPED"
  cp "$SHIPPED" "$OUT/model.pt"
  printf '{"random": false, "source": "%s"}\n' "$SHIPPED" > "$OUT/model.json"
else
  echo "prepare.sh: model: seeded random 128 px export (no $SHIPPED)"
  nice -n 10 /usr/bin/python3 "$REPO/scripts/export_model.py" --out "$OUT/model.pt" \
    --image-size 128 --seed 0
  printf '{"random": true, "source": "scripts/export_model.py --image-size 128 --seed 0"}\n' \
    > "$OUT/model.json"
fi
echo "$key" > "$OUT/.prepared"
echo "prepare.sh: done ($OUT)"
