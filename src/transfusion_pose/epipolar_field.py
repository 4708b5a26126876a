"""Epipolar field: the soft correspondence prior between the tokens of two views (paper Eq. 3-4).

For a token ray d_a of view a, the plane through C_a, C_b and that ray has normal
n = normalize(d_a x (C_b - C_a)). A token ray d_b of view b lies on that epipolar plane
exactly when n . d_b = 0, so S' = (1 - |n . d_b|)^gamma is 1 on the epipolar line and decays off
it; values are clamped below at 1e-5 as in the official loss target (official lib/core/function.py training loss).
Works on numpy arrays (La,3)/(3,) or on torch tensors with leading batch dimensions
(..., La, 3)/(..., 3), so the training loss can use it directly.
"""
import numpy as np

FIELD_FLOOR = 1e-5


def _epipolar_field_numpy(rays_a, centre_a, rays_b, centre_b, gamma):
    da = np.asarray(rays_a, dtype=np.float64)
    db = np.asarray(rays_b, dtype=np.float64)
    baseline = np.asarray(centre_b, dtype=np.float64) - np.asarray(centre_a, dtype=np.float64)
    n = np.cross(da, baseline[..., None, :])
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    db = db / np.maximum(np.linalg.norm(db, axis=-1, keepdims=True), 1e-12)
    cos = np.abs(n @ np.swapaxes(db, -1, -2))
    field = np.clip(1.0 - cos, 0.0, 1.0) ** gamma
    return np.maximum(field, FIELD_FLOOR)


def _epipolar_field_torch(rays_a, centre_a, rays_b, centre_b, gamma):
    import torch
    import torch.nn.functional as F

    baseline = (centre_b - centre_a).unsqueeze(-2).expand_as(rays_a)
    n = F.normalize(torch.cross(rays_a, baseline, dim=-1), dim=-1, eps=1e-12)
    db = F.normalize(rays_b, dim=-1, eps=1e-12)
    cos = (n @ db.transpose(-1, -2)).abs()
    field = (1.0 - cos).clamp(0.0, 1.0).pow(gamma)
    return field.clamp_min(FIELD_FLOOR)


def epipolar_field(rays_a, centre_a, rays_b, centre_b, gamma=10):
    """(La, Lb) field between ray directions of view a and view b (camera centres in metres)."""
    if gamma <= 0:
        raise ValueError(f"gamma: expected a positive exponent, got {gamma}")
    try:
        import torch
        is_torch = isinstance(rays_a, torch.Tensor)
    except ImportError:  # numpy-only environments still get the field
        is_torch = False
    if not is_torch:
        rays_a, centre_a, rays_b, centre_b = (np.asarray(a, dtype=np.float64)
                                              for a in (rays_a, centre_a, rays_b, centre_b))
    for name, arr in (("rays_a", rays_a), ("rays_b", rays_b)):
        if arr.ndim < 2 or arr.shape[-1] != 3:
            raise ValueError(f"{name}: expected shape (..., L, 3), got {tuple(arr.shape)}")
    for name, arr in (("centre_a", centre_a), ("centre_b", centre_b)):
        if arr.shape[-1] != 3:
            raise ValueError(f"{name}: expected shape (..., 3), got {tuple(arr.shape)}")
    if is_torch:
        return _epipolar_field_torch(rays_a, centre_a, rays_b, centre_b, gamma)
    return _epipolar_field_numpy(rays_a, centre_a, rays_b, centre_b, gamma)
