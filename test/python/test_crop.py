"""Crop affine (official float32 getAffineTransform), root box rule, and heatmap decoding."""
import numpy as np
import pytest

from transfusion_pose.camera_model import CameraModel
from transfusion_pose.crop import Crop
from transfusion_pose.heatmap_decoding import decode_heatmaps
from transfusion_pose.skeleton import UNION_TO_H36M


def reference_crop():
    # H36M S9 cam1 with a synthetic root (numbers from running the official code): only scale[0] = 2.2151 matters.
    return Crop((518.02, 455.64), 2.2151 * 200, 256)


def test_affine_matches_reference_coefficients():
    A = reference_crop().affine()
    expected = np.array([[0.5778568, 0, -171.34032], [0, 0.5778567, -135.29623]])
    assert A.shape == (2, 3)
    # slopes and zeros to 1e-4; the translations to 5e-3 because the reference's centre and
    # scale are quoted rounded (518.02, 2.2151), which alone moves tx = 128 - cx*a by ~3e-3
    np.testing.assert_allclose(A[:, :2], expected[:, :2], atol=1e-4)
    np.testing.assert_allclose(A[:, 2], expected[:, 2], atol=5e-3)
    # float32 point triples: within ~1e-4 px of the closed form, but not identical to it
    a = 256 / 443.02
    closed = np.array([[a, 0, 128 - 518.02 * a], [0, a, 128 - 455.64 * a]])
    assert np.abs(A - closed).max() < 2e-4


def test_round_trip_and_inverse():
    crop = reference_crop()
    rng = np.random.default_rng(0)
    uv = rng.uniform(0, 1000, size=(50, 2))
    np.testing.assert_allclose(crop.to_image(crop.to_crop(uv)), uv, atol=1e-6)
    xy = rng.uniform(0, 256, size=(50, 2))
    np.testing.assert_allclose(crop.to_crop(crop.to_image(xy)), xy, atol=1e-6)
    # centre maps to the crop centre; a full side maps to the crop size
    np.testing.assert_allclose(crop.to_crop((518.02, 455.64)), (128, 128), atol=1e-3)
    np.testing.assert_allclose(crop.to_crop((518.02 + 443.02 / 2, 455.64))[0], 256, atol=1e-3)
    # inverse 64-px affine slope is side/64 (numbers from running the official code)
    assert Crop((518.02, 455.64), 443.02, 64).inverse_affine()[0, 0] == pytest.approx(6.9221, abs=1e-4)


def test_warp_samples_the_box():
    img = np.zeros((400, 400, 3), np.uint8)
    img[150:250, 100:300] = (255, 0, 0)  # blue band
    crop = Crop((200.0, 200.0), 200.0, 100)
    out = crop.warp(img)
    assert out.shape == (100, 100, 3)
    assert out[50, 50, 0] == 255 and out[50, 50, 2] == 0
    assert out[10, 50, 0] == 0  # above the band
    # outside the image: black border
    far = Crop((0.0, 0.0), 100.0, 50).warp(img)
    assert far[:20, :20].max() == 0
    with pytest.raises(ValueError, match="image"):
        crop.warp(np.zeros((0, 0, 3), np.uint8))


def test_invalid_arguments():
    with pytest.raises(ValueError, match="side"):
        Crop((1, 2), 0, 256)
    with pytest.raises(ValueError, match="center"):
        Crop((np.nan, 2), 10, 256)
    with pytest.raises(ValueError, match="size"):
        Crop((1, 2), 10, 0)


def make_camera():
    K = [[1145.0, 0, 512.5], [0, 1144.0, 515.4], [0, 0, 1]]
    return CameraModel(1000, 1000, K, np.zeros(5), "plumb_bob", np.eye(3), np.zeros(3), name="c")


def test_from_root_box_rule():
    cam = make_camera()
    root = np.array([0.2, -0.1, 5.0])
    crop = Crop.from_root(cam, root, 256)
    # corners root + (-1, -0.9) and root + (1, 1.1) at depth 5, pinhole
    u0, u1 = 1145.0 * (0.2 - 1.0) / 5 + 512.5, 1145.0 * (0.2 + 1.0) / 5 + 512.5
    v0, v1 = 1144.0 * (-0.1 - 0.9) / 5 + 515.4, 1144.0 * (-0.1 + 1.1) / 5 + 515.4
    assert crop.side == pytest.approx(u1 - u0)
    np.testing.assert_allclose(crop.center, ((u0 + u1) / 2, (v0 + v1) / 2))
    assert crop.size == 256
    with pytest.raises(ValueError, match="behind"):
        Crop.from_root(cam, np.array([0, 0, -2.0]), 256)


def test_decode_argmax_mapping_and_first_maximum():
    crop = reference_crop()
    hm = np.zeros((20, 64, 64), np.float32)
    hm[0, 10, 20] = 0.9          # channel 0 -> joint 0 (root)
    hm[9, 40, 5] = 0.7           # channel 9 -> joint 8 (neck)
    hm[19, 3, 7] = 0.5
    hm[19, 3, 9] = 0.5           # tie: the first (row-major) maximum wins
    hm[12] = -0.2                # non-positive peak -> invalid
    joints, conf = decode_heatmaps(hm, crop, UNION_TO_H36M)
    assert joints.shape == (17, 2) and conf.shape == (17,)
    scale = 443.02 / 64
    np.testing.assert_allclose(joints[0], (518.02 + (20 - 32) * scale, 455.64 + (10 - 32) * scale))
    np.testing.assert_allclose(joints[8], (518.02 + (5 - 32) * scale, 455.64 + (40 - 32) * scale))
    np.testing.assert_allclose(joints[16], (518.02 + (7 - 32) * scale, 455.64 + (3 - 32) * scale))
    assert conf[0] == pytest.approx(0.9) and conf[8] == pytest.approx(0.7)
    assert conf[10] == pytest.approx(-0.2)   # joint 10 (head) = channel 12
    np.testing.assert_array_equal(joints[10], (0, 0))
    assert conf[1] == 0 and np.all(joints[1] == 0)  # all-zero map: peak 0 is invalid too


def test_decode_subpixel_recovers_a_gaussian_between_cells():
    crop = Crop((32.0, 32.0), 64.0, 64)  # side / w = 1: heatmap px = image px
    yy, xx = np.mgrid[0:64, 0:64]
    hm = np.zeros((17, 64, 64), np.float32)
    hm[0] = np.exp(-((xx - 20.3) ** 2 + (yy - 29.6) ** 2) / 8.0)  # sigma 2, as the targets
    plain, _ = decode_heatmaps(hm, crop, list(range(17)))
    refined, _ = decode_heatmaps(hm, crop, list(range(17)), subpixel=True)
    np.testing.assert_allclose(plain[0], (20.0, 30.0))
    np.testing.assert_allclose(refined[0], (20.3, 29.6), atol=1e-4)  # exact up to float32
    with pytest.raises(ValueError, match="union_to_h36m"):
        decode_heatmaps(hm, crop, [0, 17])
    with pytest.raises(ValueError, match="hm"):
        decode_heatmaps(hm[0], crop, [0])


def test_heatmap_argmax_is_one_rule_for_numpy_and_torch():
    # decode_heatmaps (numpy) and the training validation (torch) share heatmap_argmax: the first
    # maximum in row-major order, also on ties, with x the column
    import torch
    from transfusion_pose.heatmap_decoding import heatmap_argmax
    hm = np.random.default_rng(4).random((2, 5, 8, 6)).astype(np.float32)
    hm[0, 1] = 0.0                       # all equal: the first pixel
    hm[1, 2, 3, 4] = hm[1, 2, 5, 1] = 2.0  # a tie: the earlier row wins
    xy_np, peak_np = heatmap_argmax(hm)
    xy_t, peak_t = heatmap_argmax(torch.from_numpy(hm))
    assert np.array_equal(xy_np, xy_t.numpy()) and np.array_equal(peak_np, peak_t.numpy())
    assert xy_np[0, 1].tolist() == [0, 0] and xy_np[1, 2].tolist() == [4, 3]
    flat = hm.reshape(2, 5, -1).argmax(-1)
    assert np.array_equal(xy_np[..., 1] * 6 + xy_np[..., 0], flat)
