"""Gaussian heatmap targets and target weights, as the official training (official lib/core/function.py training loss).

Each supervised joint gets an unnormalised Gaussian (peak 1, sigma 2 heatmap px) in a
(6*sigma+1)^2 = 13x13 window centred at heatmap pixel int(x/stride + 0.5), the official
rounding, so training agrees with the plain-argmax decoder (heatmap index i <-> crop pixel
stride*i). Joints outside the crop, and channels that are not supervised, get weight 0 and an
all-zero map.

`unbiased=True` centres each Gaussian at the joint's exact heatmap position x/stride instead
(DARK's unbiased encoding, Zhang et al., CVPR 2020), in the same window. The rounding puts the
target up to half a cell (2 crop px) off the joint, and the network learns that bias: on the
validation pairs the rounding alone is 1.55 px mean, about the sub-cell decoder's 1.6 px median
error (MODEL_CARD.md, session 24). The log-parabola decoder is exact for such a Gaussian.
"""
import numpy as np

from transfusion_pose.skeleton import UNION_JOINTS, UNION_TO_H36M

HEATMAP_SIGMA = 2.0
HEATMAP_STRIDE = 4


def gaussian_window(sigma=HEATMAP_SIGMA, offset=(0.0, 0.0)):
    """(2r+1, 2r+1) float32 Gaussian, r = 3*sigma (official tmp_size), its centre `offset` (x, y)
    cells from the window's centre (0: peak 1 at the centre, the official target)."""
    if not sigma > 0:
        raise ValueError(f"sigma: expected a positive number, got {sigma}")
    radius = int(3 * sigma)
    x = np.arange(2 * radius + 1, dtype=np.float32) - np.float32(offset[0])
    y = np.arange(2 * radius + 1, dtype=np.float32)[:, None] - np.float32(offset[1])
    return np.exp(-((x - radius) ** 2 + (y - radius) ** 2) / (2 * sigma ** 2)).astype(np.float32)


def supervised_channels(channels=len(UNION_JOINTS), include_unsupervised_union=False):
    """Boolean mask [channels] of the channels that carry a loss.

    Default: the 17 union channels of the H36M joints (UNION_TO_H36M), as the official;
    `include_unsupervised_union` also supervises thorax/upper_neck/head_top (8, 10, 13).
    """
    mask = np.zeros(channels, dtype=bool)
    if include_unsupervised_union or channels != len(UNION_JOINTS):
        mask[:] = True
    else:
        mask[UNION_TO_H36M] = True
    return mask


def heatmap_targets(joints_crop, image_size, stride=HEATMAP_STRIDE, sigma=HEATMAP_SIGMA,
                    supervised=None, joint_weight=None, unbiased=False):
    """Targets for one view.

    joints_crop: (C,2) joint positions in crop pixels (the channel order of the network).
    supervised: optional (C,) bool mask (default all); joint_weight: optional (C,) extra weight
    (e.g. 0 to drop a joint); unbiased: the Gaussian at x/stride, not at its rounded cell (the
    module's docstring). Returns (target [C, S, S] float32, weight [C] float32), S =
    image_size // stride. A joint gets weight 0 if it lies outside the crop (x or y < 0 or >=
    image_size, official rule) or its window misses the heatmap entirely.
    """
    joints = np.asarray(joints_crop, dtype=np.float64)
    if joints.ndim != 2 or joints.shape[1] != 2:
        raise ValueError(f"joints_crop: expected shape (C, 2), got {joints.shape}")
    if int(image_size) != image_size or image_size <= 0 or image_size % stride:
        raise ValueError(f"image_size: expected a positive multiple of stride {stride}, got {image_size}")
    channels = joints.shape[0]
    size = int(image_size) // int(stride)
    weight = np.ones(channels, dtype=np.float32)
    if supervised is not None:
        supervised = np.asarray(supervised, dtype=bool)
        if supervised.shape != (channels,):
            raise ValueError(f"supervised: expected shape ({channels},), got {supervised.shape}")
        weight *= supervised
    if joint_weight is not None:
        joint_weight = np.asarray(joint_weight, dtype=np.float32)
        if joint_weight.shape != (channels,):
            raise ValueError(f"joint_weight: expected shape ({channels},), got {joint_weight.shape}")
        weight *= joint_weight
    finite = np.all(np.isfinite(joints), axis=1)
    inside = finite & (joints[:, 0] >= 0) & (joints[:, 1] >= 0) & \
        (joints[:, 0] < image_size) & (joints[:, 1] < image_size)
    weight[~inside] = 0.0

    target = np.zeros((channels, size, size), dtype=np.float32)
    window = gaussian_window(sigma)
    radius = window.shape[0] // 2
    for c in range(channels):
        if weight[c] <= 0.5:
            continue
        mu_x = int(joints[c, 0] / stride + 0.5)
        mu_y = int(joints[c, 1] / stride + 0.5)
        x0, y0 = mu_x - radius, mu_y - radius          # window corner in heatmap pixels
        x1, y1 = mu_x + radius + 1, mu_y + radius + 1
        if x0 >= size or y0 >= size or x1 <= 0 or y1 <= 0:
            weight[c] = 0.0
            continue
        hx0, hx1 = max(0, x0), min(size, x1)
        hy0, hy1 = max(0, y0), min(size, y1)
        w = gaussian_window(sigma, (joints[c, 0] / stride - mu_x, joints[c, 1] / stride - mu_y)) \
            if unbiased else window
        target[c, hy0:hy1, hx0:hx1] = w[hy0 - y0:hy1 - y0, hx0 - x0:hx1 - x0]
    return target, weight
