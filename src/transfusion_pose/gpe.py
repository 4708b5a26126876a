"""Geometry positional encoding (GPE) inputs: the per-token camera rays of a crop.

Each stride-8 token of the crop gets the unit direction of the ray through its cell centre
(official lib/dataset/joints_dataset.py __getitem__): crop pixel -> original pixel through the inverse crop affine -> pinhole
K^-1 (no distortion, as the official) -> world frame. The network learns W_e on these
directions, so the frame they are expressed in is part of the model: 'world' is the official
(absolute H36M frame, rig-specific), 'pair' expresses them in a frame built from the two cameras
of a pair, which makes the encoding independent of where the rig sits in the world.
"""
import numpy as np

RAY_FRAMES = ("world", "pair")


def token_grid(size, stride=8):
    """(L,2) crop-pixel centres of the stride x stride token cells, x fastest (t = row*n + col).

    Official formula idx*stride + stride/2 - 0.5: the cell centre when pixel i spans [i-0.5, i+0.5].
    """
    if int(size) != size or size <= 0:
        raise ValueError(f"size: expected a positive integer, got {size}")
    if int(stride) != stride or stride <= 0 or size % stride != 0:
        raise ValueError(f"stride: expected a positive divisor of size {size}, got {stride}")
    n = int(size) // int(stride)
    centres = np.arange(n, dtype=np.float64) * stride + stride / 2.0 - 0.5
    gx, gy = np.meshgrid(centres, centres)  # gx varies along columns -> x fastest when raveled
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def _optical_axis_world(camera):
    # Camera z axis in world coordinates: third row of the world->camera rotation.
    return np.asarray(camera.R, dtype=np.float64)[2]


def pair_frame(cam_a, cam_b):
    """(3,3) rotation world -> pair frame of two cameras.

    x along the baseline C_a -> C_b; z = mean optical axis made orthogonal to x; y = z x x
    (right-handed). Rows are the pair axes expressed in the world frame.
    """
    ca = np.asarray(cam_a.C, dtype=np.float64).reshape(3)
    cb = np.asarray(cam_b.C, dtype=np.float64).reshape(3)
    baseline = cb - ca
    length = np.linalg.norm(baseline)
    if length < 1e-9:
        raise ValueError("cam_b: camera centres coincide, the pair has no baseline")
    x = baseline / length
    z = _optical_axis_world(cam_a) + _optical_axis_world(cam_b)
    z = z - np.dot(z, x) * x
    zn = np.linalg.norm(z)
    if zn < 1e-9:
        raise ValueError("cam_b: mean optical axis is parallel to the baseline, pair frame undefined")
    z = z / zn
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=0)


def crop_rays(camera, crop, stride=8, frame="world", pair_rotation=None):
    """(L,3) float32 unit ray directions of the crop's token centres in `frame`.

    frame='world': official GPE input. frame='pair': world directions rotated by
    `pair_rotation` (from pair_frame), required in that case.
    """
    if frame not in RAY_FRAMES:
        raise ValueError(f"frame: expected one of {RAY_FRAMES}, got {frame!r}")
    grid = token_grid(crop.size, stride)
    uv = crop.to_image(grid)
    K = np.asarray(camera.K, dtype=np.float64)
    R = np.asarray(camera.R, dtype=np.float64)
    homog = np.concatenate([uv, np.ones((uv.shape[0], 1))], axis=1)
    # Pinhole only: the official rays ignore lens distortion (official joints_dataset.py rays: R^T K^-1 [u,v,1], no distortion term).
    rays_cam = np.linalg.solve(K, homog.T).T
    rays = rays_cam @ R  # R^T @ d for each row: camera -> world
    if frame == "pair":
        if pair_rotation is None:
            raise ValueError("pair_rotation: required when frame='pair' (use pair_frame(cam_a, cam_b))")
        M = np.asarray(pair_rotation, dtype=np.float64)
        if M.shape != (3, 3):
            raise ValueError(f"pair_rotation: expected (3,3), got {M.shape}")
        rays = rays @ M.T
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    return rays.astype(np.float32)
