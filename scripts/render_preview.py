#!/usr/bin/python3
"""Contact sheet of synthetic samples: each row one random world seen by several cameras, with
the ground-truth skeleton drawn (green = visible joint, red = occluded or off-image), followed
by the two 2 m training crops of one camera pair."""
import argparse
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")  # single-threaded BLAS, see synth/runtime.py

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from transfusion_pose.skeleton import LIMBS, UNION_TO_H36M  # noqa: E402
from transfusion_pose.synth.body import joint_owners, pose_body  # noqa: E402
from transfusion_pose.synth.pose import MOTIONS, Motion, sample_pose  # noqa: E402
from transfusion_pose.synth.runtime import tune_for_rendering  # noqa: E402
from transfusion_pose.synth.sample import (FrameRenderer, crop_from_root, render_crop,  # noqa: E402
                                           sample_world)


def draw_skeleton(image, uv, visible, scale, thickness=1):
    """Draw the 17 H36M joints (uv in original pixels, drawn at ``scale``) and their limbs."""
    pts = [(int(round(u * scale)), int(round(v * scale))) for u, v in uv]
    for a, b in LIMBS:
        colour = (0, 220, 0) if visible[a] and visible[b] else (0, 0, 220)
        cv2.line(image, pts[a], pts[b], colour, thickness, cv2.LINE_AA)
    for p, vis in zip(pts, visible):
        cv2.circle(image, p, 2 + thickness, (0, 255, 0) if vis else (0, 0, 255),
                   -1 if vis else 1, cv2.LINE_AA)


def fit(image, height):
    w = int(round(image.shape[1] * height / image.shape[0]))
    return cv2.resize(image, (w, height), interpolation=cv2.INTER_AREA)


def make_row(seed, index, cameras, height, crop_size):
    rng = np.random.default_rng([seed, index])
    world = sample_world(rng, n_cameras=cameras, occluders=(1, 3))
    if rng.random() < 0.5:
        pose = sample_pose(rng, world.centre, world.area_radius)
    else:
        motion = Motion(MOTIONS[index % len(MOTIONS)], rng, world.centre, world.area_radius)
        pose = motion.pose(rng.uniform(0, 5))
    frame = FrameRenderer(world).render(pose, rng)
    tiles = []
    for name, view in frame["views"].items():
        img = view["image"]
        s = height / img.shape[0]
        tile = fit(img, height)
        draw_skeleton(tile, view["joints_2d"][UNION_TO_H36M], view["visible"][UNION_TO_H36M], s)
        cv2.putText(tile, name, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                    cv2.LINE_AA)
        tiles.append(tile)
    body = pose_body(world.shape, pose)
    owners = joint_owners(body)
    a, b = world.rig.pairs[0]
    for name in (a, b):
        cam = world.rig.camera(name).model
        center, side = crop_from_root(cam, body.root)
        crop = render_crop(world, body, cam, center, side, crop_size, rng, owners)
        tile = fit(crop["image"], height)
        draw_skeleton(tile, crop["joints_crop"][UNION_TO_H36M], crop["visible"][UNION_TO_H36M],
                      height / crop_size)
        cv2.putText(tile, f"crop {name}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    return np.hstack([np.pad(t, ((0, 0), (0, 2), (0, 0))) for t in tiles])


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="docs/synth_preview.png", help="output PNG")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--samples", type=int, default=3, help="rows (random worlds)")
    ap.add_argument("--cameras", type=int, default=4, help="cameras per world")
    ap.add_argument("--height", type=int, default=150, help="tile height in pixels")
    ap.add_argument("--crop-size", type=int, default=256, help="training crop size")
    ap.add_argument("--max-kb", type=int, default=390, help="shrink tiles until the PNG fits")
    args = ap.parse_args()
    if args.samples < 1 or args.cameras < 2 or args.height < 32:
        ap.error("need --samples >= 1, --cameras >= 2, --height >= 32")
    tune_for_rendering()
    rows = [make_row(args.seed, i, args.cameras, args.height, args.crop_size)
            for i in tqdm(range(args.samples), desc="rendering", unit="sample")]
    width = max(r.shape[1] for r in rows)
    sheet = np.vstack([np.pad(r, ((0, 2), (0, width - r.shape[1]), (0, 0))) for r in rows])
    # fewer grey levels first (sensor noise is what makes the PNG big), then smaller tiles
    scale, levels = 1.0, 4
    while True:
        img = sheet if scale == 1.0 else cv2.resize(sheet, None, fx=scale, fy=scale,
                                                    interpolation=cv2.INTER_AREA)
        img = (img // levels) * levels + levels // 2
        ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        if not ok:
            sys.exit("render_preview: PNG encoding failed")
        if len(buf) <= args.max_kb * 1024 or scale < 0.3:
            break
        if levels < 8:
            levels = 8
        else:
            scale *= 0.9
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "wb") as f:
        f.write(buf.tobytes())
    print(f"wrote {args.out}: {img.shape[1]}x{img.shape[0]}, {len(buf) // 1024} KB")


if __name__ == "__main__":
    main()
