"""CameraModel against OpenCV: projection, undistortion, rays, pose round trip."""
import numpy as np
import cv2
import pytest

from transfusion_pose.camera_model import CameraModel, matrix_to_quaternion, quaternion_to_matrix

LENSES = {
    "plumb_bob": [-0.21, 0.25, -0.0014, -0.001, -0.003],  # Human3.6M-like, fairly strong
    "rational_polynomial": [0.45, -0.08, 0.0008, -0.0006, 0.01, 0.75, 0.02, 0.004],
}


def make_camera(model):
    K = np.array([[820.0, 0, 655.3], [0, 815.5, 498.7], [0, 0, 1]])
    R = cv2.Rodrigues(np.array([0.3, -0.4, 0.2]))[0]
    return CameraModel(1280, 1024, K, LENSES[model], model, R, [0.5, -2.0, 1.4], "c")


def points_in_view(cam, n, seed=0):
    rng = np.random.default_rng(seed)
    xn = rng.uniform(-0.7, 0.7, size=(n, 2))
    z = rng.uniform(1.0, 8.0, size=n)
    Xc = np.column_stack([xn * z[:, None], z])
    return Xc @ cam.R + cam.C  # camera -> world


@pytest.mark.parametrize("model", sorted(LENSES))
def test_project_equals_opencv(model):
    cam = make_camera(model)
    X = points_in_view(cam, 500)
    rvec = cv2.Rodrigues(cam.R)[0]
    tvec = -cam.R @ cam.C
    ref = cv2.projectPoints(X.reshape(-1, 1, 3), rvec, tvec, cam.K, cam.D)[0].reshape(-1, 2)
    uv = cam.project(X)
    assert uv.shape == (500, 2)
    assert np.abs(uv - ref).max() < 1e-9
    assert np.allclose(cam.depth(X), (X - cam.C) @ cam.R[2])


@pytest.mark.parametrize("model", sorted(LENSES))
def test_undistort_inverts_projection(model):
    cam = make_camera(model)
    X = points_in_view(cam, 500, seed=1)
    uv = cam.project(X)
    # undistort(project(X)) is the pinhole projection with the same K
    assert np.abs(cam.undistort(uv) - cam.project_pinhole(X)).max() < 1e-7
    # and the ray through the distorted pixel passes through X
    d = cam.pixel_to_ray(uv)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    to_x = (X - cam.C) / np.linalg.norm(X - cam.C, axis=1, keepdims=True)
    assert np.abs(d - to_x).max() < 1e-9


@pytest.mark.parametrize("model", sorted(LENSES))
def test_undistort_matches_opencv_on_full_grid(model):
    cam = make_camera(model)
    u, v = np.meshgrid(np.arange(0, 1280, 7.0), np.arange(0, 1024, 7.0))
    uv = np.column_stack([u.ravel(), v.ravel()])
    ours = cam.undistort_normalized(uv)
    ref = cv2.undistortPointsIter(uv.reshape(-1, 1, 2), cam.K, cam.D, None, None,
                                  (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 500, 1e-12))
    assert np.abs(ours - ref.reshape(-1, 2)).max() < 1e-8
    # round trip in pixels over the whole image, corners included
    assert np.abs(cam.normalized_to_pixel(ours) - uv).max() < 1e-8


def test_pinhole_ray_ignores_distortion():
    cam = make_camera("plumb_bob")
    uv = np.array([[100.0, 50.0], [655.3, 498.7]])
    d = cam.pixel_to_ray(uv, undistort=False)
    xn = (uv - [655.3, 498.7]) / [820.0, 815.5]
    ref = np.column_stack([xn, np.ones(2)]) @ cam.R
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    assert np.allclose(d, ref, atol=1e-12)
    assert np.allclose(d[1], cam.R[2])  # the principal point looks down the optical axis


def test_pose_round_trip_and_quaternions():
    cam = make_camera("plumb_bob")
    t, q = cam.pose()
    assert np.allclose(t, cam.C) and abs(np.linalg.norm(q) - 1) < 1e-12
    again = CameraModel.from_pose(cam.width, cam.height, cam.K, cam.D, cam.distortion_model, t, q)
    assert np.allclose(again.R, cam.R, atol=1e-12)
    rng = np.random.default_rng(3)
    for _ in range(50):
        R = cv2.Rodrigues(rng.normal(size=3) * 2)[0]
        assert np.allclose(quaternion_to_matrix(matrix_to_quaternion(R)), R, atol=1e-12)
    # identity quaternion: optical frame aligned with the world
    ident = CameraModel.from_pose(10, 10, np.eye(3), np.zeros(5), "plumb_bob", [1, 2, 3],
                                  [0, 0, 0, 1])
    assert np.allclose(ident.R, np.eye(3)) and np.allclose(ident.depth([[1, 2, 5]]), 2)


def test_scaled_camera_keeps_geometry():
    cam = make_camera("plumb_bob")
    half = cam.scaled(0.5)
    assert (half.width, half.height) == (640, 512)
    X = points_in_view(cam, 20, seed=4)
    # pixel centres: u_half = 0.5 * (u + 0.5) - 0.5
    assert np.allclose(half.project(X), 0.5 * (cam.project(X) + 0.5) - 0.5, atol=1e-9)


@pytest.mark.parametrize("kwargs, word", [
    ({"K": np.diag([0.0, 800, 1])}, "focal"),
    ({"K": np.diag([np.nan, 800, 1])}, "focal"),
    ({"D": [0.1, 0.2]}, "plumb_bob"),
    ({"distortion_model": "fisheye"}, "distortion_model"),
    ({"R": np.diag([1.0, 1, -1])}, "rotation"),
    ({"C": [0, np.inf, 0]}, "C"),
    ({"width": 0}, "width"),
])
def test_bad_parameters_raise(kwargs, word):
    args = dict(width=640, height=480, K=np.diag([800.0, 800, 1]), D=np.zeros(5),
                distortion_model="plumb_bob", R=np.eye(3), C=np.zeros(3))
    args.update(kwargs)
    with pytest.raises(ValueError, match=word):
        CameraModel(**args)
