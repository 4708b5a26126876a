"""Random camera rigs: 2-8 cameras on a ring around the capture area, aimed at the person.

Each camera gets its own radius (2.5-6 m), height (0.5-3 m), horizontal field of view (40-90 deg),
resolution (640x480 .. 1280x1024), a small roll and a mild plumb_bob lens (checked to be
invertible over the whole image). Cameras are named cam1..camN in ring order and paired with
their ring neighbours: (cam1, cam2), (cam3, cam4), ...; an odd last camera pairs with cam1.
"""
import numpy as np

from ..camera_model import CameraModel
from ..rig import rig_from_models

RESOLUTIONS = ((640, 480), (800, 600), (1000, 1000), (1024, 768), (1280, 720), (1280, 960),
               (1280, 1024))


def look_at(centre, target, roll=0.0):
    """World->camera rotation of an optical frame at ``centre`` looking at ``target`` (z up)."""
    z = np.asarray(target, dtype=np.float64) - np.asarray(centre, dtype=np.float64)
    if np.linalg.norm(z) < 1e-9:
        raise ValueError("look_at: target equals the camera centre")
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-6:  # looking straight up or down
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    return np.stack([x, y, z])


def _lens_is_invertible(D, corner_r):
    """True if the radial distortion r_d(r) keeps increasing up to the image corner."""
    r = np.linspace(0, corner_r * 1.3, 200)
    r2 = r * r
    rd = r * (1 + D[0] * r2 + D[1] * r2 * r2 + D[4] * r2 ** 3)
    return bool(np.all(np.diff(rd) > 0))


def sample_lens(rng, corner_r):
    for _ in range(100):
        D = np.array([rng.uniform(-0.25, 0.1), rng.uniform(-0.05, 0.12),
                      rng.normal(0, 5e-4), rng.normal(0, 5e-4), rng.uniform(-0.02, 0.02)])
        if _lens_is_invertible(D, corner_r):
            return D
    return np.zeros(5)


def sample_camera(rng, name, centre, radius, height, angle, target, fov_deg, resolution):
    w, h = resolution
    fx = 0.5 * w / np.tan(np.radians(fov_deg) / 2)
    K = np.array([[fx, 0, (w - 1) / 2 + rng.normal(0, 0.01 * w)],
                  [0, fx * rng.uniform(0.995, 1.005), (h - 1) / 2 + rng.normal(0, 0.01 * h)],
                  [0, 0, 1]])
    C = np.array([centre[0] + radius * np.cos(angle), centre[1] + radius * np.sin(angle), height])
    R = look_at(C, target, roll=rng.normal(0, np.radians(3)))
    corner_r = np.hypot(w, h) / 2 / fx
    return CameraModel(w, h, K, sample_lens(rng, corner_r), "plumb_bob", R, C, name)


def sample_rig(rng, n_cameras=None, radius=(2.5, 6.0), height=(0.5, 3.0), fov=(40.0, 90.0),
               resolutions=RESOLUTIONS, centre=(0.0, 0.0), aim_jitter=0.4):
    """A random Rig. n_cameras: int or None (2..8); radius, height, fov: (low, high) ranges."""
    if n_cameras is None:
        n_cameras = int(rng.integers(2, 9))
    if not isinstance(n_cameras, (int, np.integer)) or n_cameras < 1:
        raise ValueError(f"sample_rig: n_cameras must be a positive integer, got {n_cameras!r}")
    for label, rng_ in (("radius", radius), ("height", height), ("fov", fov)):
        lo, hi = rng_
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0 or hi < lo:
            raise ValueError(f"sample_rig: {label} must be a positive (low, high) range, "
                             f"got {rng_}")
    if fov[1] >= 170:
        raise ValueError(f"sample_rig: fov must stay below 170 degrees, got {fov}")
    if not resolutions:
        raise ValueError("sample_rig: resolutions must not be empty")
    start = rng.uniform(0, 2 * np.pi)
    step = 2 * np.pi / n_cameras
    models = []
    for i in range(n_cameras):
        angle = start + i * step + rng.uniform(-0.25, 0.25) * step
        target = np.array([centre[0], centre[1], rng.uniform(0.7, 1.2)])
        target[:2] += rng.normal(0, aim_jitter, 2)
        res = resolutions[rng.integers(len(resolutions))]
        models.append(sample_camera(rng, f"cam{i + 1}", centre, rng.uniform(*radius),
                                    rng.uniform(*height), angle, target, rng.uniform(*fov), res))
    pairs = neighbour_pairs([m.name for m in models])
    return rig_from_models(models, pairs)


def neighbour_pairs(names):
    """[(n0, n1), (n2, n3), ...] along the ring; an odd last camera pairs with the first."""
    pairs = [(names[i], names[i + 1]) for i in range(0, len(names) - 1, 2)]
    if len(names) % 2 == 1 and len(names) > 1:
        pairs.append((names[-1], names[0]))
    return pairs
