#!/usr/bin/python3
"""Render a synthetic multi-view dataset folder (DIR/rig.yaml, DIR/<camera>/<frame>.png,
DIR/gt.json; see transfusion_pose.synth.dataset) for a rig file or a random rig. One world (room,
person, clothes) per dataset; poses are independent random poses, or one smooth --motion."""
import argparse
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")  # single-threaded BLAS, see synth/runtime.py

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from transfusion_pose.rig import load_rig  # noqa: E402
from transfusion_pose.synth.dataset import DatasetWriter  # noqa: E402
from transfusion_pose.synth.pose import MOTIONS  # noqa: E402
from transfusion_pose.synth.rig_sampler import sample_rig  # noqa: E402
from transfusion_pose.synth.runtime import tune_for_rendering  # noqa: E402
from transfusion_pose.synth.sample import (FrameRenderer, capture_area, motion_poses,  # noqa: E402
                                           random_poses, sample_world)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--rig", help="rig YAML file (e.g. config/rigs/h36m_s9.yaml)")
    src.add_argument("--random-rig", type=int, metavar="N", help="random rig of N cameras")
    ap.add_argument("--frames", type=int, default=10, help="number of frames")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--occluders", action="store_true", help="put 1-4 occluders in the scene")
    ap.add_argument("--motion", choices=MOTIONS, help="one smooth motion instead of random poses")
    ap.add_argument("--gestures", type=float, default=0.0, metavar="RATE",
                    help="share of the random poses whose arms take a held posture (crossed, "
                         "behind the back, phone, hands on hips, clasped); 0: the poses of "
                         "earlier sets")
    ap.add_argument("--rate", type=float, default=10.0, help="frame rate for stamps/motion (Hz)")
    ap.add_argument("--start", type=float, default=1000.0, help="stamp of the first frame (s)")
    ap.add_argument("--absent", type=int, nargs=2, metavar=("FROM", "TO"),
                    help="frames FROM..TO (inclusive) without the person: it walks out of every "
                         "view (moved far outside the room); those frames have images but no "
                         "ground truth, and are listed in DIR/absent.json")
    args = ap.parse_args()
    if args.frames < 1 or args.rate <= 0:
        ap.error("--frames must be >= 1 and --rate > 0")
    if not 0.0 <= args.gestures <= 1.0:
        ap.error("--gestures must be in [0, 1]")
    if args.gestures and args.motion:
        ap.error("--gestures: only for random poses (not with --motion)")
    if args.random_rig is not None and args.random_rig < 1:
        ap.error("--random-rig needs at least 1 camera")
    tune_for_rendering()
    rng = np.random.default_rng(args.seed)
    try:
        rig = load_rig(args.rig) if args.rig else sample_rig(rng, args.random_rig)
    except ValueError as e:
        sys.exit(f"make_dataset: {e}")
    centre, radius = capture_area(rig)
    world = sample_world(rng, rig, occluders=(1, 4) if args.occluders else 0,
                         person_xy=centre, keep_radius=radius + 0.6)
    poses = (motion_poses(rng, world, args.motion, args.frames, args.rate) if args.motion
             else random_poses(rng, world, args.frames, args.gestures))
    renderer = FrameRenderer(world)
    absent = set(range(args.absent[0], args.absent[1] + 1)) if args.absent else set()
    absent_ids = []
    with DatasetWriter(args.out, rig) as writer:
        for i, pose in enumerate(tqdm(poses, desc="rendering", unit="frame")):
            if i in absent:
                # 100 m away, behind the room's walls: nobody in any view.
                pose.root_xy = (pose.root_xy[0] + 100.0, pose.root_xy[1])
            frame = renderer.render(pose, rng)
            if i in absent:
                absent_ids.append(writer.add_images_only(i, frame))
            else:
                writer.add(i, args.start + i / args.rate, frame)
    if args.absent:
        import json
        with open(os.path.join(args.out, "absent.json"), "w") as f:
            json.dump({"absent_frames": absent_ids}, f)
    print(f"wrote {args.frames} frames x {len(rig.cameras)} cameras to {args.out}")


if __name__ == "__main__":
    main()
