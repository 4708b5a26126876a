#!/usr/bin/python3
"""Writes test/data/parity/geometry.json: inputs and the Python package's outputs for the concepts
that exist in both languages (crop affine and the root box rule, GPE token rays in the world and
the pair frame, the flip test's mirrored pair-frame rays and left/right channel table, projection
with distortion, undistortion, heatmap decoding with and without the sub-cell peak refinement), on
two rigs of the repository. Read by
test/core/test_parity.cpp and test/python/test_parity.py: if either side's geometry changes, one
of them fails. Regenerate only on purpose (a deliberate change of the maths), and say so.

    PYTHONPATH=src /usr/bin/python3 test/data/parity/make_geometry.py
"""
import json
import os

import numpy as np

from transfusion_pose.crop import Crop
from transfusion_pose.gpe import crop_rays, pair_frame
from transfusion_pose.heatmap_decoding import decode_heatmaps
from transfusion_pose.mirror import UNION_MIRROR, mirror_token_rays
from transfusion_pose.rig import load_rig

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.abspath(os.path.join(HERE, "..", "..", ".."))
SIZE, STRIDE = 128, 8
SUBPIXEL_BLUR = 1.0  # sigma of the decoding fixture's smoothed sub-cell fit, heatmap cells
TOKENS = list(range(0, (SIZE // STRIDE) ** 2, 7))  # a spread of the 256 tokens: a small file
CASES = [
    # rig (repository-relative), pair, a root seen by both cameras (world, m)
    ("config/rigs/h36m_s9.yaml", ("cam1", "cam3"), (-0.2, 0.3, 0.9)),
    ("config/rigs/h36m_s9.yaml", ("cam2", "cam4"), (0.4, -0.5, 1.0)),
    ("test/data/rigs/valid_two_cameras.yaml", ("left", "right"), (0.0, 0.1, 1.5)),
]


def rays(all_rays):
    return np.round(all_rays[TOKENS].astype(float), 7).tolist()  # float32 rays: 7 digits


def crop_entry(cam, kind, c, M):
    pair_rays = crop_rays(cam, c, STRIDE, "pair", M)
    return {"kind": kind, "center": c.center.tolist(), "side": float(c.side),
            "affine": np.asarray(c.affine()).tolist(),
            "rays_world": rays(crop_rays(cam, c, STRIDE)),
            "rays_pair": rays(pair_rays),
            # the rays of the crop mirrored left-right (the flip test's second pass)
            "rays_pair_mirrored": rays(mirror_token_rays(pair_rays, SIZE // STRIDE))}


def case(rig_path, pair, root):
    rig = load_rig(os.path.join(REPO, rig_path))
    a, b = rig.camera(pair[0]).model, rig.camera(pair[1]).model
    M = pair_frame(a, b)
    rng = np.random.default_rng(7)
    views = []
    for cam in (a, b):
        crops = [("root", Crop.from_root(cam, np.array(root), SIZE)),
                 ("explicit", Crop(np.array([cam.width * 0.4, cam.height * 0.55]),
                                   0.5 * max(cam.width, cam.height), SIZE))]
        world = np.array(root) + rng.uniform(-0.8, 0.8, size=(6, 3))
        pixels = rng.uniform([0, 0], [cam.width, cam.height], size=(6, 2))
        views.append({
            "camera": cam.name,
            "crops": [crop_entry(cam, kind, c, M) for kind, c in crops],
            "world_points": world.tolist(),
            "projected": cam.project(world).tolist(),
            "pinhole": cam.project_pinhole(world).tolist(),
            "distorted_pixels": pixels.tolist(),
            "undistorted": cam.undistort(pixels).tolist(),
        })
    return {"rig": rig_path, "pair": list(pair), "root": list(root), "size": SIZE,
            "stride": STRIDE, "tokens": TOKENS, "pair_frame": M.tolist(), "views": views}


def heatmaps():
    """Small heatmaps whose peaks exercise each branch of the decoding: a noisy Gaussian between
    cells, one on the border (no neighbour on one side), a peak beside a zero (no logarithm: the
    plain parabola), a flat negative map (invalid)."""
    size = 16
    yy, xx = np.mgrid[0:size, 0:size]
    rng = np.random.default_rng(11)

    def gaussian(x, y):
        return np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * 2.0 ** 2))
    maps = np.stack([gaussian(5.3, 9.7) + rng.normal(0, 0.01, (size, size)),
                     gaussian(0.2, 15.0),
                     np.where(xx == 7, 0.0, gaussian(7.6, 4.4)),
                     np.full((size, size), -0.1)]).astype(np.float32)
    maps[2, 4, 8] = 0.8  # the peak (8, 4): its left neighbour is 0
    crop = Crop(np.array([518.02, 455.64]), 443.02, SIZE)
    channels = [0, 1, 2, 3]
    out = {"center": crop.center.tolist(), "side": float(crop.side), "channels": channels,
           "subpixel_blur_sigma": SUBPIXEL_BLUR,
           "maps": [[[float(v) for v in row] for row in m] for m in maps]}
    for key, subpixel, blur in (("official", False, 0.0), ("subpixel", True, 0.0),
                                ("subpixel_blur", True, SUBPIXEL_BLUR)):
        joints, conf = decode_heatmaps(maps, crop, channels, subpixel=subpixel, subpixel_blur=blur)
        out[key] = {"joints": joints.tolist(), "confidence": conf.tolist()}
    return out


def main():
    doc = {"about": "written by make_geometry.py from the Python package; see its docstring",
           "cases": [case(*c) for c in CASES], "heatmaps": heatmaps(),
           "union_mirror": list(UNION_MIRROR)}
    with open(os.path.join(HERE, "geometry.json"), "w") as f:
        json.dump(doc, f, indent=None, separators=(",", ":"))
        f.write("\n")


if __name__ == "__main__":
    main()
