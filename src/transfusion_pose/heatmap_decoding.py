"""Heatmap -> 2-D joints in original-image pixels (official get_max_preds + transform_preds).

Official decoding (official lib/core/inference.py get_max_preds / get_final_preds): argmax over the flattened map (first maximum), confidence =
raw peak, joints whose peak is not positive are invalid. Heatmap index i maps to crop pixel
i * (crop size / heatmap size), i.e. X = cx + (x - w/2) * side / w. The official evaluation runs
without refinement (TEST.POST_PROCESS false). `subpixel=True` refines each peak between cells by
a parabola through the logarithms of the peak and its neighbours, exact for a Gaussian (the
training targets' shape), as the C++ decodeHeatmaps; test/data/parity/geometry.json pins both.
The official quarter-pixel shift is not used: at 32x32 heatmaps a cell is 4 crop pixels.
`subpixel_blur` > 0: the fit reads the map smoothed by a Gaussian of that sigma (heatmap cells)
around the peak (DARK's modulation), as the C++ PairFusionOptions::subpixel_blur.
"""
import numpy as np


def heatmap_argmax(heatmaps):
    """[..., C, h, w] numpy array or torch tensor -> (xy [..., C, 2] heatmap pixels of the first
    maximum, as float; peak [..., C]). The one argmax rule of the package: decode_heatmaps below
    and the training validation (crop pixels = HEATMAP_STRIDE * xy) both use it."""
    w = heatmaps.shape[-1]
    if not isinstance(heatmaps, np.ndarray) and hasattr(heatmaps, "flatten"):  # a torch tensor
        import torch
        flat = heatmaps.flatten(-2)
        idx = flat.argmax(dim=-1)  # the first maximum (torch >= 1.7), like numpy's
        peak = flat.gather(-1, idx[..., None])[..., 0]
        xy = torch.stack([idx % w, torch.div(idx, w, rounding_mode="floor")], dim=-1).float()
        return xy, peak
    flat = np.asarray(heatmaps).reshape(*heatmaps.shape[:-2], -1)
    idx = np.argmax(flat, axis=-1)  # numpy returns the first maximum, like the official
    peak = np.take_along_axis(flat, idx[..., None], axis=-1)[..., 0]
    xy = np.stack([idx % w, idx // w], axis=-1).astype(np.float64)
    return xy, peak


def _parabola_offset(left, centre, right):
    # Vertex of the parabola through (-1, left), (0, centre), (1, right), within half a cell;
    # 0 when the three do not form a proper maximum.
    curvature = left - 2.0 * centre + right
    if not curvature < 0 or not (np.isfinite(left) and np.isfinite(right)):
        return 0.0
    return float(np.clip(0.5 * (left - right) / curvature, -0.5, 0.5))


def _gaussian_offset(left, centre, right):
    # The same through the logarithms (exact for a Gaussian); non-positive neighbours have none.
    if not (left > 0 and right > 0):
        return _parabola_offset(left, centre, right)
    return _parabola_offset(np.log(left), np.log(centre), np.log(right))


def _gaussian_taps(sigma):
    # normalised taps k[0..r], r = ceil(3 sigma), as the C++ gaussianTaps; None: no smoothing
    if sigma <= 0:
        return None
    r = int(np.ceil(3.0 * sigma))
    k = np.exp(-0.5 * np.arange(r + 1) ** 2 / sigma ** 2)
    return k / (k[0] + 2.0 * k[1:].sum())


def _smoothed_at(hm, x, y, taps):
    # the map smoothed by the separable kernel at cell (x, y) only, zeros outside (C++ smoothedAt)
    if taps is None:
        return float(hm[y, x])
    h, w = hm.shape
    r = len(taps) - 1
    total = 0.0
    for dy in range(-r, r + 1):
        if 0 <= y + dy < h:
            row = sum(taps[abs(dx)] * float(hm[y + dy, x + dx])
                      for dx in range(-r, r + 1) if 0 <= x + dx < w)
            total += taps[abs(dy)] * row
    return total


def _refine(hm, x, y, taps=None):
    h, w = hm.shape

    def v(yy, xx):  # one value as float64, as the C++ doubles (not the whole map)
        return _smoothed_at(hm, xx, yy, taps)
    dx = _gaussian_offset(v(y, x - 1), v(y, x), v(y, x + 1)) if 0 < x < w - 1 else 0.0
    dy = _gaussian_offset(v(y - 1, x), v(y, x), v(y + 1, x)) if 0 < y < h - 1 else 0.0
    return dx, dy


def decode_heatmaps(hm, crop, union_to_h36m, subpixel=False, subpixel_blur=0.0):
    """Decode the joints selected by `union_to_h36m` from heatmaps `hm` [C,h,w].

    Returns (joints [J,2] float64 original-image pixels, confidence [J] float64) with
    J = len(union_to_h36m) (17 for H36M). Invalid joints (peak <= 0) are returned as (0,0) with
    their (non-positive) peak as confidence, so any positive threshold rejects them.
    """
    hm = np.asarray(hm)
    if hm.ndim != 3 or hm.shape[1] == 0 or hm.shape[2] == 0:
        raise ValueError(f"hm: expected a [C, h, w] heatmap array, got shape {hm.shape}")
    channels = np.asarray(union_to_h36m, dtype=np.int64).reshape(-1)
    if channels.size == 0 or channels.min() < 0 or channels.max() >= hm.shape[0]:
        raise ValueError(f"union_to_h36m: channel indices must lie in [0, {hm.shape[0]}), "
                         f"got {channels.tolist()}")
    if not (subpixel_blur >= 0 and np.isfinite(subpixel_blur)):
        raise ValueError(f"subpixel_blur: expected >= 0 heatmap cells, got {subpixel_blur}")
    _, h, w = hm.shape
    xy, conf = heatmap_argmax(hm[channels])
    conf = conf.astype(np.float64)
    if subpixel:
        taps = _gaussian_taps(subpixel_blur)
        for j, c in enumerate(channels):
            if conf[j] > 0:
                xy[j] += _refine(hm[c], int(xy[j, 0]), int(xy[j, 1]), taps)
    side = crop.side
    joints = np.empty_like(xy)
    joints[:, 0] = crop.center[0] + (xy[:, 0] - w / 2.0) * side / w
    joints[:, 1] = crop.center[1] + (xy[:, 1] - h / 2.0) * side / h
    joints[conf <= 0] = 0.0
    return joints, conf
