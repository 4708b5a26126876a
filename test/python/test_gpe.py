"""GPE rays (token grid, crop rays, pair frame) and the epipolar field."""
import numpy as np
import pytest
import torch

from transfusion_pose.camera_model import CameraModel
from transfusion_pose.crop import Crop
from transfusion_pose.epipolar_field import epipolar_field
from transfusion_pose.gpe import crop_rays, pair_frame, token_grid


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def look_at(centre, target, name):
    """Camera at `centre` looking at `target` (world z up), OpenCV optical axes."""
    z = np.asarray(target, float) - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # world -> camera
    K = [[1150.0, 0, 510.0], [0, 1148.0, 495.0], [0, 0, 1]]
    return CameraModel(1000, 1000, K, [0.1, -0.05, 0.001, 0.0, 0.0], "plumb_bob", R, centre, name)


def rig(transform=None):
    """Two cameras 3.4 m apart watching a point near the origin; optional rigid world change."""
    ca, cb = np.array([-1.8, -4.5, 1.6]), np.array([1.6, -4.9, 1.5])
    target = np.array([0.1, 0.2, 0.9])
    if transform is not None:
        Q, t = transform
        ca, cb, target = Q @ ca + t, Q @ cb + t, Q @ target + t
        up = Q @ np.array([0, 0, 1.0])
        # rebuild look-at with the rotated up vector so the cameras are the same rigid rig
        cams = []
        for c, name in ((ca, "a"), (cb, "b")):
            z = target - c
            z /= np.linalg.norm(z)
            x = np.cross(z, up)
            x /= np.linalg.norm(x)
            y = np.cross(z, x)
            cams.append(CameraModel(1000, 1000, [[1150.0, 0, 510.0], [0, 1148.0, 495.0], [0, 0, 1]],
                                    [0.1, -0.05, 0.001, 0.0, 0.0], "plumb_bob", np.stack([x, y, z]), c,
                                    name))
        return cams, target
    return [look_at(ca, target, "a"), look_at(cb, target, "b")], target


def test_token_grid_reference_points():
    grid = token_grid(256, 8)
    assert grid.shape == (1024, 2)
    np.testing.assert_array_equal(grid[0], (3.5, 3.5))
    np.testing.assert_array_equal(grid[1], (11.5, 3.5))    # x fastest
    np.testing.assert_array_equal(grid[32], (3.5, 11.5))
    np.testing.assert_array_equal(grid[-1], (251.5, 251.5))
    with pytest.raises(ValueError, match="stride"):
        token_grid(100, 8)


def test_crop_rays_point_through_token_centres():
    (cam, _), target = rig()
    crop = Crop(cam.project(target[None])[0], 420.0, 128)
    rays = crop_rays(cam, crop)
    assert rays.shape == (256, 3) and rays.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-6)
    # a point along each ray projects (pinhole, no distortion) back onto its token centre
    points = cam.C + 3.0 * rays.astype(np.float64)
    cam_pts = (points - cam.C) @ cam.R.T
    uv = cam_pts[:, :2] / cam_pts[:, 2:] * [cam.K[0, 0], cam.K[1, 1]] + cam.K[:2, 2]
    np.testing.assert_allclose(crop.to_crop(uv), token_grid(128), atol=2e-3)
    # official formula: R^T K^-1 [u, v, 1] through the inverse crop affine
    u, v = crop.to_image(token_grid(128))[7]
    d = cam.R.T @ np.array([(u - cam.K[0, 2]) / cam.K[0, 0], (v - cam.K[1, 2]) / cam.K[1, 1], 1.0])
    np.testing.assert_allclose(rays[7], d / np.linalg.norm(d), atol=1e-6)


def test_pair_frame_orthonormal_and_aligned():
    (a, b), _ = rig()
    M = pair_frame(a, b)
    np.testing.assert_allclose(M @ M.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(M) == pytest.approx(1.0)
    baseline = (b.C - a.C) / np.linalg.norm(b.C - a.C)
    np.testing.assert_allclose(M[0], baseline, atol=1e-12)
    mean_axis = a.R[2] + b.R[2]
    assert np.dot(M[2], mean_axis) > 0 and abs(np.dot(M[2], baseline)) < 1e-12
    with pytest.raises(ValueError, match="cam_b"):
        pair_frame(a, a)


def test_pair_frame_rays_independent_of_world_frame():
    (a, b), target = rig()
    Q = rotation([0.3, -0.5, 0.8], 1.1)
    t = np.array([12.0, -3.0, 0.7])
    (a2, b2), target2 = rig((Q, t))
    M, M2 = pair_frame(a, b), pair_frame(a2, b2)
    np.testing.assert_allclose(M2, M @ Q.T, atol=1e-9)
    for cam, cam2 in ((a, a2), (b, b2)):
        crop = Crop(cam.project(target[None])[0], 400.0, 64)
        crop2 = Crop(cam2.project(target2[None])[0], 400.0, 64)
        np.testing.assert_allclose(crop.center, crop2.center, atol=1e-6)
        world, world2 = crop_rays(cam, crop), crop_rays(cam2, crop2)
        assert np.abs(world - world2).max() > 0.1  # world-frame rays move with the world
        pair = crop_rays(cam, crop, frame="pair", pair_rotation=M)
        pair2 = crop_rays(cam2, crop2, frame="pair", pair_rotation=M2)
        np.testing.assert_allclose(pair, pair2, atol=1e-6)
    with pytest.raises(ValueError, match="pair_rotation"):
        crop_rays(a, crop, frame="pair")
    with pytest.raises(ValueError, match="frame"):
        crop_rays(a, crop, frame="camera")


def field_inputs():
    (a, b), target = rig()
    ra = crop_rays(a, Crop(a.project(target[None])[0], 420.0, 256)).astype(np.float64)
    rb = crop_rays(b, Crop(b.project(target[None])[0], 420.0, 256)).astype(np.float64)
    return a, b, ra, rb


def test_epipolar_field_shape_range():
    a, b, ra, rb = field_inputs()
    f = epipolar_field(ra, a.C, rb, b.C, gamma=10)
    assert f.shape == (1024, 1024)
    assert f.min() >= 1e-5 and f.max() <= 1.0
    assert f.max() > 0.99 and f.min() < 0.05   # epipolar lines cross the crop, most pairs do not match
    assert 0.01 < f.mean() < 0.9


def test_epipolar_field_is_one_for_corresponding_rays():
    (a, b), _ = rig()
    rng = np.random.default_rng(1)
    X = rng.normal([0.1, 0.2, 0.9], 0.5, size=(40, 3))
    da, db = X - a.C, X - b.C  # rays of the same 3-D points: coplanar with the baseline
    fab = epipolar_field(da, a.C, db, b.C)
    fba = epipolar_field(db, b.C, da, a.C)
    np.testing.assert_allclose(np.diag(fab), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.diag(fba), 1.0, atol=1e-9)


def test_epipolar_field_symmetry_and_official_transpose_slip():
    a, b, ra, rb = field_inputs()
    fab = epipolar_field(ra, a.C, rb, b.C)
    fba = epipolar_field(rb, b.C, ra, a.C)
    # same epipolar-plane criterion seen from either view: fab ~ fba^T (exact where either is 1)
    sym = np.abs(fab - fba.T).mean()
    slip = np.abs(fab - fba).mean()  # official gt adds ef_21 without the transpose (official lib/core/function.py)
    assert sym < 0.03
    assert sym < slip


def test_epipolar_field_torch_matches_numpy_and_batches():
    a, b, ra, rb = field_inputs()
    ref = epipolar_field(ra[:50], a.C, rb[:60], b.C, gamma=10)
    t = epipolar_field(torch.tensor(ra[None, :50]), torch.tensor(a.C[None]),
                       torch.tensor(rb[None, :60]), torch.tensor(b.C[None]), gamma=10)
    assert tuple(t.shape) == (1, 50, 60)
    np.testing.assert_allclose(t[0].numpy(), ref, atol=1e-9)
    with pytest.raises(ValueError, match="rays_a"):
        epipolar_field(ra[:, :2], a.C, rb, b.C)
    with pytest.raises(ValueError, match="gamma"):
        epipolar_field(ra, a.C, rb, b.C, gamma=0)
