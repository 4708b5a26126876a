"""Square person crop: the affine between original-image pixels and the network's input crop.

Reproduces the official TransFusion crop (H36M-Toolbox generate_labels.py _infer_box; official joints_dataset.py __getitem__): an isotropic square of side
`side` px around `center`, mapped to `size`x`size` by cv2.getAffineTransform on float32 point
triples, exactly as the official get_affine_transform(center, scale=side/200, rot=0) does. The
float32 points make the matrix differ from the closed form by ~3e-5 px; we keep that on purpose
so crops are bit-compatible with the official pipeline.
"""
import cv2
import numpy as np

# The official code expresses box sizes in units of 200 px ("scale").
PIXELS_PER_SCALE_UNIT = 200.0

# H36M-Toolbox box rule around the root joint, in metres in camera x/y at the root depth.
ROOT_BOX_TOP_LEFT = (-1.0, -0.9)
ROOT_BOX_BOTTOM_RIGHT = (1.0, 1.1)


def _as_points(xy, name):
    pts = np.asarray(xy, dtype=np.float64)
    if pts.ndim == 1 and pts.shape[0] == 2:
        return pts[None, :], True
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"{name}: expected shape (N, 2) or (2,), got {pts.shape}")
    return pts, False


def _apply(matrix, pts):
    return pts @ matrix[:, :2].T + matrix[:, 2]


class Crop:
    """A square crop of side `side` original pixels centred at `center`, resampled to `size` px."""

    def __init__(self, center, side, size):
        center = np.asarray(center, dtype=np.float64).reshape(-1)
        if center.shape != (2,) or not np.all(np.isfinite(center)):
            raise ValueError(f"center: expected 2 finite numbers, got {center}")
        side = float(side)
        if not np.isfinite(side) or side <= 0:
            raise ValueError(f"side: expected a positive number of pixels, got {side}")
        if int(size) != size or int(size) <= 0:
            raise ValueError(f"size: expected a positive integer, got {size}")
        self.center = center
        self.side = side
        self.size = int(size)
        self._affine = None
        self._inverse = None

    @property
    def scale(self):
        """The official `scale[0]` (side in units of 200 px)."""
        return self.side / PIXELS_PER_SCALE_UNIT

    def _point_triples(self):
        # Official get_affine_transform with rot=0: the centre, the point half a side above it,
        # and the third point of the right angle (top-left corner); float32 as in the original.
        cx, cy = self.center
        half_src = self.scale * PIXELS_PER_SCALE_UNIT * 0.5
        half_dst = self.size * 0.5
        src = np.zeros((3, 2), dtype=np.float32)
        dst = np.zeros((3, 2), dtype=np.float32)
        src[0] = (cx, cy)
        src[1] = (cx, cy - half_src)
        src[2] = src[1] + np.array([-(src[0, 1] - src[1, 1]), src[0, 0] - src[1, 0]], np.float32)
        dst[0] = (half_dst, half_dst)
        dst[1] = (half_dst, 0.0)
        dst[2] = dst[1] + np.array([-(dst[0, 1] - dst[1, 1]), dst[0, 0] - dst[1, 0]], np.float32)
        return src, dst

    def affine(self):
        """(2,3) float64 matrix mapping original pixels -> crop pixels."""
        if self._affine is None:
            src, dst = self._point_triples()
            self._affine = cv2.getAffineTransform(src, dst)
        return self._affine.copy()

    def inverse_affine(self):
        """(2,3) float64 matrix mapping crop pixels -> original pixels (official inv=1)."""
        if self._inverse is None:
            src, dst = self._point_triples()
            self._inverse = cv2.getAffineTransform(dst, src)
        return self._inverse.copy()

    def to_crop(self, uv):
        """Original-image pixels (N,2) or (2,) -> crop pixels."""
        pts, single = _as_points(uv, "uv")
        out = _apply(self.affine(), pts)
        return out[0] if single else out

    def to_image(self, xy):
        """Crop pixels (N,2) or (2,) -> original-image pixels."""
        pts, single = _as_points(xy, "xy")
        out = _apply(self.inverse_affine(), pts)
        return out[0] if single else out

    def warp(self, image):
        """Resample `image` into the size x size crop (bilinear, black outside), as the official."""
        if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or image.size == 0:
            raise ValueError("image: expected a non-empty HxW or HxWxC numpy array")
        return cv2.warpAffine(image, self.affine(), (self.size, self.size), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    @classmethod
    def from_root(cls, camera, root_world, size):
        """Crop from the H36M-Toolbox box rule: a 2 m x 2 m square around the root joint.

        Corners root+(-1.0,-0.9) m and root+(+1.0,+1.1) m in camera x/y at the root's depth,
        projected with the pinhole part of K only (no distortion, as the official); centre =
        midpoint, side = box width (the official ignores the box height).
        """
        root = np.asarray(root_world, dtype=np.float64).reshape(-1)
        if root.shape != (3,):
            raise ValueError(f"root_world: expected 3 coordinates, got shape {root.shape}")
        K = np.asarray(camera.K, dtype=np.float64)
        R = np.asarray(camera.R, dtype=np.float64)
        C = np.asarray(camera.C, dtype=np.float64).reshape(3)
        root_cam = R @ (root - C)
        if root_cam[2] <= 0:
            raise ValueError(f"root_world: root is behind camera '{getattr(camera, 'name', '?')}' "
                             f"(depth {root_cam[2]:.3f} m)")
        corners = np.array([[root_cam[0] + ROOT_BOX_TOP_LEFT[0], root_cam[1] + ROOT_BOX_TOP_LEFT[1]],
                            [root_cam[0] + ROOT_BOX_BOTTOM_RIGHT[0],
                             root_cam[1] + ROOT_BOX_BOTTOM_RIGHT[1]]])
        u = K[0, 0] * corners[:, 0] / root_cam[2] + K[0, 2]
        v = K[1, 1] * corners[:, 1] / root_cam[2] + K[1, 2]
        center = np.array([(u[0] + u[1]) * 0.5, (v[0] + v[1]) * 0.5])
        return cls(center, u[1] - u[0], size)

    def __repr__(self):
        return (f"Crop(center=({self.center[0]:.3f}, {self.center[1]:.3f}), side={self.side:.3f}, "
                f"size={self.size})")
