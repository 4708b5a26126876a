"""A calibrated camera: OpenCV intrinsics/distortion plus its pose in the world frame.

Conventions (as in the official code, H36M-Toolbox camera_data.pkl / project_point_radial): ``R`` rotates world into camera coordinates
and ``C`` is the camera centre in the world, so ``X_cam = R (X_world - C)``. Units are metres.
The camera frame is the ROS optical frame (x right, y down, z forward). ``project`` equals
``cv2.projectPoints`` for the plumb_bob (k1 k2 p1 p2 k3) and rational_polynomial
(k1 k2 p1 p2 k3 k4 k5 k6) models; ``undistort`` is its inverse.
"""
import numpy as np

DISTORTION_SIZES = {"plumb_bob": 5, "rational_polynomial": 8}

# Newton's method for undistortion: a point is done once its step is below _NEWTON_STEP
# (normalised units; the error left is then ~step^2 < 1e-14, i.e. ~1e-11 px), or after
# _NEWTON_MAX_ITER iterations. OpenCV's fixed-point undistortPoints needs 5-30 iterations for the
# same accuracy on wide lenses and diverges on strong rational_polynomial lenses; Newton with the
# analytic Jacobian converges in 3-5.
_NEWTON_STEP = 1e-8
_NEWTON_MAX_ITER = 30


def quaternion_to_matrix(q_xyzw):
    """Rotation matrix of a unit quaternion given as (x, y, z, w)."""
    x, y, z, w = np.asarray(q_xyzw, dtype=np.float64) / np.linalg.norm(q_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quaternion(R):
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's branch choice)."""
    R = np.asarray(R, dtype=np.float64)
    trace = np.trace(R)
    if trace > 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def _as_points(a, dim, name):
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 1 and a.shape[0] == dim:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != dim:
        raise ValueError(f"CameraModel: {name} must have shape (N,{dim}), got {a.shape}")
    return a


class CameraModel:
    """Pinhole camera with OpenCV lens distortion and a world pose (see module docstring)."""

    def __init__(self, width, height, K, D, distortion_model, R, C, name="cam"):
        self.name = str(name)
        self.width = int(width)
        self.height = int(height)
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"CameraModel {self.name}: width/height must be positive, "
                             f"got {width}x{height}")
        self.K = np.array(K, dtype=np.float64).reshape(3, 3) if np.size(K) == 9 else None
        if self.K is None:
            raise ValueError(f"CameraModel {self.name}: K must be 3x3, got {np.shape(K)}")
        if not np.all(np.isfinite(self.K)) or self.K[0, 0] <= 0 or self.K[1, 1] <= 0:
            raise ValueError(f"CameraModel {self.name}: K needs finite positive focal lengths, "
                             f"got fx={self.K[0, 0]} fy={self.K[1, 1]}")
        if distortion_model not in DISTORTION_SIZES:
            raise ValueError(f"CameraModel {self.name}: distortion_model must be one of "
                             f"{sorted(DISTORTION_SIZES)}, got {distortion_model!r}")
        self.distortion_model = distortion_model
        self.D = np.array(D, dtype=np.float64).reshape(-1)
        if self.D.size != DISTORTION_SIZES[distortion_model] or not np.all(np.isfinite(self.D)):
            raise ValueError(f"CameraModel {self.name}: {distortion_model} needs "
                             f"{DISTORTION_SIZES[distortion_model]} finite coefficients, "
                             f"got {self.D.tolist()}")
        self.R = np.array(R, dtype=np.float64).reshape(3, 3) if np.size(R) == 9 else None
        if self.R is None or not np.all(np.isfinite(self.R)) or \
                not np.allclose(self.R @ self.R.T, np.eye(3), atol=1e-6) or \
                np.linalg.det(self.R) < 0:
            raise ValueError(f"CameraModel {self.name}: R must be a 3x3 rotation matrix")
        self.C = np.array(C, dtype=np.float64).reshape(-1)
        if self.C.size != 3 or not np.all(np.isfinite(self.C)):
            raise ValueError(f"CameraModel {self.name}: C must be 3 finite numbers, got {C}")

    # --- construction / pose --------------------------------------------------------------
    @classmethod
    def from_pose(cls, width, height, K, D, model, translation, quat_xyzw, name="cam"):
        """Camera whose optical frame has pose world_T_cam = (translation, quaternion xyzw)."""
        q = np.asarray(quat_xyzw, dtype=np.float64).reshape(-1)
        if q.size != 4 or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
            raise ValueError(f"CameraModel {name}: rotation must be a non-zero finite quaternion "
                             f"(x, y, z, w), got {quat_xyzw}")
        world_R_cam = quaternion_to_matrix(q)
        return cls(width, height, K, D, model, world_R_cam.T, translation, name)

    def pose(self):
        """(translation (3,), quaternion xyzw (4,)) of the optical frame in the world."""
        return self.C.copy(), matrix_to_quaternion(self.R.T)

    def scaled(self, factor, name=None):
        """The same camera with the image resized by ``factor`` (intrinsics scaled; OpenCV's
        pixel-centre convention: u' = factor * (u + 0.5) - 0.5)."""
        if not factor > 0:
            raise ValueError(f"CameraModel.scaled: factor must be positive, got {factor}")
        K = self.K.copy()
        K[0, :] *= factor
        K[1, :] *= factor
        K[0, 2] += 0.5 * factor - 0.5
        K[1, 2] += 0.5 * factor - 0.5
        return CameraModel(round(self.width * factor), round(self.height * factor), K, self.D,
                           self.distortion_model, self.R, self.C, name or self.name)

    @property
    def fx(self):
        return self.K[0, 0]

    @property
    def fy(self):
        return self.K[1, 1]

    @property
    def cx(self):
        return self.K[0, 2]

    @property
    def cy(self):
        return self.K[1, 2]

    # --- geometry --------------------------------------------------------------------------
    def world_to_camera(self, Xw):
        """(N,3) camera-frame coordinates of world points."""
        return (_as_points(Xw, 3, "Xw") - self.C) @ self.R.T

    def depth(self, Xw):
        """(N,) camera z of world points (metres in front of the camera)."""
        return self.world_to_camera(Xw)[:, 2]

    def _distort_xy(self, x, y, jacobian=False):
        """Lens model on coordinate arrays; optionally its Jacobian (dxd/dx, dxd/dy=dyd/dx, dyd/dy)."""
        d = self.D
        k1, k2, p1, p2, k3 = d[:5]
        r2 = x * x + y * y
        num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        if self.distortion_model == "rational_polynomial":
            den = 1 + r2 * (d[5] + r2 * (d[6] + r2 * d[7]))
            radial = num / den
        else:
            den, radial = 1.0, num
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        if not jacobian:
            return xd, yd
        # d(radial)/d(r2), quotient rule for the rational model
        dnum = k1 + r2 * (2 * k2 + 3 * k3 * r2)
        if self.distortion_model == "rational_polynomial":
            dden = d[5] + r2 * (2 * d[6] + 3 * d[7] * r2)
            dradial = (dnum * den - num * dden) / (den * den)
        else:
            dradial = dnum
        jxx = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
        jxy = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
        jyy = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
        return xd, yd, jxx, jxy, jyy

    def distort_normalized(self, xy):
        """Apply the lens model to (N,2) ideal normalised coordinates (x/z, y/z)."""
        xy = _as_points(xy, 2, "xy")
        xd, yd = self._distort_xy(xy[:, 0], xy[:, 1])
        return np.stack([xd, yd], axis=1)

    def normalized_to_pixel(self, xy, distort=True):
        """(N,2) pixels of (N,2) ideal normalised coordinates (with or without lens distortion)."""
        xy = self.distort_normalized(xy) if distort else _as_points(xy, 2, "xy")
        return np.stack([self.K[0, 0] * xy[:, 0] + self.K[0, 2],
                         self.K[1, 1] * xy[:, 1] + self.K[1, 2]], axis=1)

    def project(self, Xw):
        """(N,2) distorted pixel coordinates of world points, equal to cv2.projectPoints."""
        Xc = self.world_to_camera(Xw)
        return self.normalized_to_pixel(Xc[:, :2] / Xc[:, 2:3])

    def project_pinhole(self, Xw):
        """(N,2) pixels of world points with K only (no distortion), as the official box/rays."""
        Xc = self.world_to_camera(Xw)
        return self.normalized_to_pixel(Xc[:, :2] / Xc[:, 2:3], distort=False)

    def undistort_normalized(self, uv, initial=None):
        """(N,2) ideal normalised coordinates of (N,2) distorted pixels (inverse lens model).

        ``initial``: optional (N,2) start values (e.g. interpolated from a coarser grid); the
        result is the same, only fewer Newton iterations are needed."""
        uv = _as_points(uv, 2, "uv")
        if not np.any(self.D):
            return np.stack([(uv[:, 0] - self.K[0, 2]) / self.K[0, 0],
                             (uv[:, 1] - self.K[1, 2]) / self.K[1, 1]], axis=1)
        # The inverse of K is exact; only the lens model needs solving.
        xd = (uv[:, 0] - self.K[0, 2]) / self.K[0, 0]
        yd = (uv[:, 1] - self.K[1, 2]) / self.K[1, 1]
        if initial is None:
            return self._newton_undistort(xd, yd, xd.copy(), yd.copy())
        initial = _as_points(initial, 2, "initial")
        if initial.shape != uv.shape:
            raise ValueError(f"CameraModel: initial must have shape {uv.shape}, "
                             f"got {initial.shape}")
        return self._newton_undistort(xd, yd, initial[:, 0].copy(), initial[:, 1].copy())

    def _newton_undistort(self, xd, yd, x, y):
        """Solve distort(x, y) = (xd, yd) by Newton's method from the start values x, y.

        Convergence is quadratic, so once a step is below _NEWTON_STEP the remaining error is
        ~step^2 (far below 1e-12) and the point is done without another evaluation."""
        active = None  # None = all points (saves the gathers while everything still moves)
        for _ in range(_NEWTON_MAX_ITER):
            xa, ya = (x, y) if active is None else (x[active], y[active])
            fx_, fy_, jxx, jxy, jyy = self._distort_xy(xa, ya, jacobian=True)
            ex = (xd if active is None else xd[active]) - fx_
            ey = (yd if active is None else yd[active]) - fy_
            det = jxx * jyy - jxy * jxy
            det[np.abs(det) < 1e-12] = 1e-12
            dx = (jyy * ex - jxy * ey) / det
            dy = (jxx * ey - jxy * ex) / det
            if active is None:
                x += dx
                y += dy
                keep = np.flatnonzero(np.abs(dx) + np.abs(dy) > _NEWTON_STEP)
                active = keep
            else:
                x[active] = xa + dx
                y[active] = ya + dy
                active = active[np.abs(dx) + np.abs(dy) > _NEWTON_STEP]
            if active.size == 0:
                break
        return np.stack([x, y], axis=1)

    def undistort(self, uv):
        """(N,2) undistorted pixels (same K) of (N,2) distorted pixels."""
        return self.normalized_to_pixel(self.undistort_normalized(uv), distort=False)

    def pixel_to_ray(self, uv, undistort=True, initial=None):
        """(N,3) unit world-frame directions of the rays through (N,2) pixels.

        With ``undistort=False`` the pixels are taken as pinhole (K only), the convention of the
        official GPE rays. ``initial``: start values for undistort_normalized."""
        if undistort:
            xy = self.undistort_normalized(uv, initial)
        else:
            uv = _as_points(uv, 2, "uv")
            xy = np.stack([(uv[:, 0] - self.K[0, 2]) / self.K[0, 0],
                           (uv[:, 1] - self.K[1, 2]) / self.K[1, 1]], axis=1)
        d = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1) @ self.R
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def in_image(self, uv, margin=0.0):
        """(N,) bool: pixel inside the image, i.e. -0.5 <= u < width - 0.5 (+/- margin)."""
        uv = _as_points(uv, 2, "uv")
        return ((uv[:, 0] >= -0.5 - margin) & (uv[:, 0] < self.width - 0.5 + margin) &
                (uv[:, 1] >= -0.5 - margin) & (uv[:, 1] < self.height - 0.5 + margin))

    def __repr__(self):
        return (f"CameraModel(name={self.name!r}, {self.width}x{self.height}, "
                f"fx={self.K[0, 0]:.1f}, {self.distortion_model}, C={np.round(self.C, 3).tolist()})")
