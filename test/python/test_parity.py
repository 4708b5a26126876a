"""The Python side of test/data/parity/geometry.json (make_geometry.py wrote it from this package;
test/core/test_parity.cpp checks the C++ core against the same numbers): crops, GPE rays in the
world and pair frames, the flip test's mirrored rays and channel table, projection, undistortion
and heatmap decoding must still give them."""
import json
import os

import numpy as np
import pytest

from transfusion_pose.crop import Crop
from transfusion_pose.gpe import crop_rays, pair_frame
from transfusion_pose.heatmap_decoding import decode_heatmaps
from transfusion_pose.mirror import UNION_MIRROR, mirror_token_rays
from transfusion_pose.rig import load_rig

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
with open(os.path.join(REPO, "test", "data", "parity", "geometry.json")) as f:
    FIXTURE = json.load(f)


@pytest.mark.parametrize("case", FIXTURE["cases"], ids=lambda c: f"{c['rig']}:{'-'.join(c['pair'])}")
def test_geometry_matches_the_shared_fixture(case):
    rig = load_rig(os.path.join(REPO, case["rig"]))
    a, b = (rig.camera(n).model for n in case["pair"])
    M = pair_frame(a, b)
    np.testing.assert_allclose(M, case["pair_frame"], atol=1e-12)
    tokens = case["tokens"]
    for view in case["views"]:
        cam = rig.camera(view["camera"]).model
        for c in view["crops"]:
            crop = (Crop.from_root(cam, np.array(case["root"]), case["size"]) if c["kind"] == "root"
                    else Crop(np.array(c["center"]), c["side"], case["size"]))
            np.testing.assert_allclose(crop.center, c["center"], atol=1e-9)
            np.testing.assert_allclose(crop.side, c["side"], atol=1e-9)
            np.testing.assert_allclose(crop.affine(), c["affine"], atol=1e-9)
            np.testing.assert_allclose(crop_rays(cam, crop, case["stride"])[tokens],
                                       c["rays_world"], atol=2e-7)
            pair_rays = crop_rays(cam, crop, case["stride"], "pair", M)
            np.testing.assert_allclose(pair_rays[tokens], c["rays_pair"], atol=2e-7)
            mirrored = mirror_token_rays(pair_rays, case["size"] // case["stride"])
            np.testing.assert_allclose(mirrored[tokens], c["rays_pair_mirrored"], atol=2e-7)
        world = np.array(view["world_points"])
        np.testing.assert_allclose(cam.project(world), view["projected"], atol=1e-9)
        np.testing.assert_allclose(cam.project_pinhole(world), view["pinhole"], atol=1e-9)
        np.testing.assert_allclose(cam.undistort(np.array(view["distorted_pixels"])),
                                   view["undistorted"], atol=1e-6)


@pytest.mark.parametrize("decoding", ["official", "subpixel", "subpixel_blur"])
def test_heatmap_decoding_matches_the_shared_fixture(decoding):
    h = FIXTURE["heatmaps"]
    crop = Crop(np.array(h["center"]), h["side"], 128)
    joints, conf = decode_heatmaps(np.array(h["maps"], np.float32), crop, h["channels"],
                                   subpixel=decoding != "official",
                                   subpixel_blur=h["subpixel_blur_sigma"] if decoding == "subpixel_blur"
                                   else 0.0)
    want = h[decoding]
    valid = np.array(want["confidence"]) > 0
    np.testing.assert_allclose(joints[valid], np.array(want["joints"])[valid], atol=1e-9)
    np.testing.assert_allclose(conf, want["confidence"], atol=1e-7)
    assert valid.tolist() == [True, True, True, False]


def test_the_flip_tests_channel_table_matches_the_shared_fixture():
    assert list(UNION_MIRROR) == FIXTURE["union_mirror"]
