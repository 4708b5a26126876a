"""Per-pixel ray casting with a depth test, for any grid of ORIGINAL-image pixel positions.

The grid is an (H, W, 2) array of distorted pixel coordinates of the camera's image; every grid
pixel is undistorted into its world ray, so one code path renders full frames (the pixel grid)
and crops (a crop's inverse-affine grid, giving the crop image directly, distortion included).
Grid pixels outside the original image render black, like cv2.warpAffine's constant border.

Speed: rays are grouped in square tiles; each tile keeps the cone that bounds its rays, and a
solid is intersected only with the tiles whose cones meet its bounding sphere (screen-space
culling) and whose farthest static depth lies beyond it (depth culling). Shading is deferred:
each pixel is shaded once, by the solid that won the depth test. The static part of the scene
(room and objects) can be rendered once per camera and reused for every frame.
"""
from dataclasses import dataclass

import cv2
import numpy as np

from .appearance import finish_image, head_colour, no_jitter
from .primitives import Ellipsoid, RoundCone
from .scene import FLOOR

LABEL_OUTSIDE = 0   # grid pixel outside the original image
LABEL_ROOM = 1      # + scene.FLOOR .. scene.WALL_Y1
LABEL_OBJECT = 10   # + index into scene.objects
LABEL_BODY = 100    # + index into body.parts


def image_grid(width, height):
    """(H, W, 2) grid of the integer pixel positions of a full image (u = column, v = row)."""
    if width <= 0 or height <= 0:
        raise ValueError(f"image_grid: size must be positive, got {width}x{height}")
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    return np.stack([u, v], axis=-1)


def crop_grid(center, side, size):
    """(size, size, 2) original-image positions of the pixels of a square crop.

    This is the inverse of the official crop affine (official lib/dataset/joints_dataset.py __getitem__): crop pixel x maps to
    center + (x - size/2) * side / size, so the rendered crop equals warpAffine of the image."""
    if side <= 0 or size <= 0:
        raise ValueError(f"crop_grid: side and size must be positive, got {side}, {size}")
    k = np.arange(size, dtype=np.float64)
    u = center[0] + (k - size / 2) * (side / size)
    v = center[1] + (k - size / 2) * (side / size)
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu, vv], axis=-1)


@dataclass
class RayGrid:
    """Tile-major rays of one camera for one pixel grid."""
    camera: object
    origin: np.ndarray   # (3,) camera centre
    dirs: np.ndarray     # (T, P, 3) unit world directions
    valid: np.ndarray    # (T, P) grid pixel inside the original image (and not padding)
    pixels: np.ndarray   # (T, P, 2) original-image pixel positions
    shape: tuple         # (H, W) of the grid
    tile: int
    tiles: tuple         # (tiles_y, tiles_x)
    axis: np.ndarray     # (T, 3) axis of each tile's bounding cone
    half: np.ndarray     # (T,) half-angle of that cone (radians)
    live: np.ndarray     # (T,) tile has at least one valid pixel

    def untile(self, a):
        """(T, P, ...) -> (H, W, ...)."""
        ty, tx = self.tiles
        t = self.tile
        rest = a.shape[2:]
        full = a.reshape(ty, tx, t, t, *rest).swapaxes(1, 2).reshape(ty * t, tx * t, *rest)
        return full[:self.shape[0], :self.shape[1]]

    def pixel_scale(self):
        """Grid pixels per original-image pixel (1 for full frames, size/side for crops)."""
        p = self.untile(self.pixels)
        if p.shape[1] > 1:
            step = np.median(np.linalg.norm(p[:, 1] - p[:, 0], axis=-1))
        elif p.shape[0] > 1:
            step = np.median(np.linalg.norm(p[1] - p[0], axis=-1))
        else:
            step = 1.0
        return 1.0 / max(step, 1e-9)


def ray_grid(camera, grid, tile=None):
    """RayGrid of ``camera`` through the (H, W, 2) original-image pixel positions ``grid``."""
    grid = np.asarray(grid, dtype=np.float64)
    if grid.ndim != 3 or grid.shape[2] != 2 or grid.shape[0] == 0 or grid.shape[1] == 0:
        raise ValueError(f"ray_grid: grid must have shape (H, W, 2), got {grid.shape}")
    H, W = grid.shape[:2]
    if tile is None:
        tile = 8 if H * W <= 300 * 300 else 16
    ty, tx = -(-H // tile), -(-W // tile)
    pad = ((0, ty * tile - H), (0, tx * tile - W))
    padded = np.pad(grid, pad + ((0, 0),), mode="edge")
    real = np.pad(np.ones((H, W), bool), pad)

    def to_tiles(a):
        rest = a.shape[2:]
        return a.reshape(ty, tile, tx, tile, *rest).swapaxes(1, 2).reshape(ty * tx, tile * tile,
                                                                           *rest)

    pixels = to_tiles(padded)
    valid = to_tiles(real) & camera.in_image(pixels.reshape(-1, 2)).reshape(pixels.shape[:2])
    dirs = np.empty(pixels.shape[:2] + (3,))
    dirs[:] = camera.R[2]  # invalid pixels look down the optical axis; they are never shaded
    if valid.any():
        guess = to_tiles(np.pad(_undistort_guess(camera, grid), pad + ((0, 0),), mode="edge"))
        dirs[valid] = camera.pixel_to_ray(pixels[valid], initial=guess[valid])
    live = valid.any(axis=1)
    summed = np.where(valid[..., None], dirs, 0.0).sum(axis=1)
    norm = np.linalg.norm(summed, axis=1, keepdims=True)
    axis = np.where(norm > 1e-12, summed / np.maximum(norm, 1e-12), camera.R[2])
    cos_min = np.where(valid, np.einsum("tpk,tk->tp", dirs, axis), 1.0).min(axis=1)
    half = np.arccos(np.clip(cos_min, -1, 1)) + 1e-6
    return RayGrid(camera, camera.C.copy(), dirs, valid, pixels, (H, W), tile, (ty, tx), axis,
                   half, live)


GUESS_STEP = 8  # grid pixels between exactly undistorted points of the start-value lattice


def _undistort_guess(camera, grid):
    """(H, W, 2) start values for undistorting ``grid``: the exact solution on every
    GUESS_STEP-th grid row and column, bilinearly interpolated in grid-index space. Newton's
    method then needs 1-2 iterations instead of 4-6 (the result is exact either way)."""
    H, W = grid.shape[:2]
    xd = (grid[..., 0] - camera.K[0, 2]) / camera.K[0, 0]
    yd = (grid[..., 1] - camera.K[1, 2]) / camera.K[1, 1]
    plain = np.stack([xd, yd], axis=-1)
    if H < 2 * GUESS_STEP or W < 2 * GUESS_STEP or not np.any(camera.D):
        return plain
    rows = np.unique(np.r_[np.arange(0, H, GUESS_STEP), H - 1])
    cols = np.unique(np.r_[np.arange(0, W, GUESS_STEP), W - 1])
    sub = grid[np.ix_(rows, cols)].reshape(-1, 2)
    coarse = camera.undistort_normalized(sub).reshape(rows.size, cols.size, 2)
    # points far outside the lens' valid range may not converge: fall back to the plain guess
    bad = ~np.all(np.isfinite(coarse) & (np.abs(coarse) < 10), axis=-1)
    coarse[bad] = plain[np.ix_(rows, cols)][bad]
    ri = np.interp(np.arange(H), rows, np.arange(rows.size))
    ci = np.interp(np.arange(W), cols, np.arange(cols.size))
    r0 = np.minimum(ri.astype(int), rows.size - 2)
    c0 = np.minimum(ci.astype(int), cols.size - 2)
    fr = (ri - r0)[:, None, None]
    fc = (ci - c0)[None, :, None]
    top = coarse[r0][:, c0] * (1 - fc) + coarse[r0][:, c0 + 1] * fc
    bottom = coarse[r0 + 1][:, c0] * (1 - fc) + coarse[r0 + 1][:, c0 + 1] * fc
    return top * (1 - fr) + bottom * fr


@dataclass
class Layers:
    depth: np.ndarray    # (T, P) distance along the ray (metres); -inf outside the image
    label: np.ndarray    # (T, P) int32, see LABEL_*
    colour: np.ndarray   # (T, P, 3) float32 display-space BGR
    far: np.ndarray      # (T,) farthest static depth in each tile (for depth culling)

    def copy(self):
        return Layers(self.depth.copy(), self.label.copy(), self.colour.copy(), self.far)


def _candidate_tiles(rg, centre, radius, far=None):
    v = centre - rg.origin
    dist = float(np.linalg.norm(v))
    if dist <= radius:
        return np.flatnonzero(rg.live)
    cos_t = rg.axis @ (v / dist)
    limit = np.minimum(rg.half + np.arcsin(radius / dist), np.pi)
    ok = rg.live & (cos_t >= np.cos(limit))
    if far is not None:
        ok &= (dist - radius) < far
    return np.flatnonzero(ok)


def cast(solid, rg, layers, value):
    """Depth-test ``solid`` into ``layers`` (in place), writing label ``value`` where it wins."""
    cand = _candidate_tiles(rg, *solid.bound(), far=layers.far)
    if cand.size == 0:
        return 0
    t = solid.intersect(rg.origin, rg.dirs[cand].reshape(-1, 3)).reshape(cand.size, -1)
    sub = layers.depth[cand]
    closer = t < sub
    if closer.any():
        layers.depth[cand] = np.where(closer, t, sub)
        lab = layers.label[cand]
        lab[closer] = value
        layers.label[cand] = lab
    return int(closer.sum())


def _groups(labels_flat, index):
    """{label: flat pixel indices} for the pixels ``index``."""
    if index.size == 0:
        return {}
    vals = labels_flat[index]
    order = np.argsort(vals, kind="stable")
    vals = vals[order]
    cuts = np.flatnonzero(np.diff(vals)) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts, [vals.size]])
    return {int(vals[s]): index[order[s:e]] for s, e in zip(starts, ends)}


def _hit_points(rg, layers, idx):
    d = rg.dirs.reshape(-1, 3)[idx]
    return rg.origin + layers.depth.reshape(-1)[idx, None] * d


def _static_geometry(scene, rg):
    """Layers (depth and label only) of the room and scene objects."""
    T, P = rg.valid.shape
    t, surface = scene.room.intersect(rg.origin, rg.dirs.reshape(-1, 3))
    depth = t.reshape(T, P)
    depth[~rg.valid] = -np.inf
    label = (LABEL_ROOM + surface).reshape(T, P).astype(np.int32)
    label[~rg.valid] = LABEL_OUTSIDE
    far = np.where(rg.valid, depth, -np.inf).max(axis=1)
    layers = Layers(depth, label, np.zeros((T, P, 3), np.float32), far)
    for k, obj in enumerate(scene.objects):
        cast(obj.solid, rg, layers, LABEL_OBJECT + k)
    layers.far = np.where(rg.valid, layers.depth, -np.inf).max(axis=1)
    return layers


def _shade_static(scene, rg, layers, index):
    """Shade the room/object pixels ``index`` (flat) of ``layers`` in place."""
    flat = layers.label.reshape(-1)
    colour = layers.colour.reshape(-1, 3)
    light = scene.light
    for value, idx in _groups(flat, index).items():
        pts = _hit_points(rg, layers, idx)
        if value < LABEL_OBJECT:
            surf = value - LABEL_ROOM
            alb = scene.room.colour(surf, pts)
            n = scene.room.normal(np.full(idx.size, surf))
        else:
            obj = scene.objects[value - LABEL_OBJECT]
            alb = obj.material.sample(obj.solid.surface_uv(pts))
            n = obj.solid.normal(pts)
        colour[idx] = alb * (light.shade(n)[:, None] * light.tint)


def _shade_body(scene, rg, layers, body, look, index):
    flat = layers.label.reshape(-1)
    colour = layers.colour.reshape(-1, 3)
    light = scene.light
    for value, idx in _groups(flat, index).items():
        part = body.parts[value - LABEL_BODY]
        pts = _hit_points(rg, layers, idx)
        if part.region == "head":
            alb = head_colour(look, part.solid.local(pts))
        else:
            alb = look.materials[part.region].sample(part.solid.surface_uv(pts))
        colour[idx] = alb * (light.shade(part.solid.normal(pts))[:, None] * light.tint)


def render_static(scene, rg):
    """Shaded Layers of the room and scene objects (no person), to reuse across frames."""
    layers = _static_geometry(scene, rg)
    flat = layers.label.reshape(-1)
    _shade_static(scene, rg, layers, np.flatnonzero(flat != LABEL_OUTSIDE))
    return layers


def _shadow_blobs(body):
    """Spheres (centre, radius) that stand in for the body when casting floor shadows."""
    blobs = []
    for part in body.parts:
        s = part.solid
        if isinstance(s, RoundCone):
            for w in np.linspace(0, 1, max(2, int(s.length / 0.12) + 1)):
                blobs.append((s.a + w * (s.b - s.a), s.ra + w * (s.rb - s.ra)))
        elif isinstance(s, Ellipsoid):
            blobs.append((s.centre, float(np.mean(s.radii))))
    c = np.array([b[0] for b in blobs])
    r = np.array([b[1] for b in blobs])
    return c, r


SHADOW_MAP_SIZE = 64  # cells across the shadow map on the floor


def _floor_shadow(scene, rg, layers, body):
    """Darken floor pixels under the person: soft shadows of spheres cast along the light.

    The unblocked light fraction is computed on a small floor-aligned map around the shadow
    and sampled bilinearly at the floor pixels, so the cost does not grow with image size."""
    L = scene.light.direction
    if L[2] < 0.05:
        return
    centres, radii = _shadow_blobs(body)
    foot = centres[:, :2] - L[:2] * (centres[:, 2:3] / L[2])  # where each blob's shadow lands
    sigma = 0.6 * radii * (1 + 0.15 * centres[:, 2])
    lo = (foot - 3 * sigma[:, None] / L[2]).min(axis=0)
    hi = (foot + 3 * sigma[:, None] / L[2]).max(axis=0)
    mid, reach = 0.5 * (lo + hi), float(0.5 * np.linalg.norm(hi - lo))
    cand = _candidate_tiles(rg, np.array([mid[0], mid[1], 0.0]), reach)
    if cand.size == 0:
        return
    P = rg.valid.shape[1]
    idx = (cand[:, None] * P + np.arange(P)).reshape(-1)
    idx = idx[layers.label.reshape(-1)[idx] == LABEL_ROOM + FLOOR]
    if idx.size == 0:
        return
    n = SHADOW_MAP_SIZE
    cell = (hi - lo) / (n - 1)
    lh = L[:2] / max(np.linalg.norm(L[:2]), 1e-9)
    # map cells in the (along light, across light) frame, relative to each blob's footprint
    gx = lo[0] + np.arange(n) * cell[0]
    gy = lo[1] + np.arange(n) * cell[1]
    fa = foot @ lh
    fp = foot @ np.array([-lh[1], lh[0]])
    ga = gx[None, :] * lh[0] + gy[:, None] * lh[1]          # (n, n)
    gp = -gx[None, :] * lh[1] + gy[:, None] * lh[0]
    # the shadow of a sphere stretches by 1/sin(elevation) along the light
    q = (((ga.reshape(1, -1) - fa[:, None]) * L[2]) ** 2 + (gp.reshape(1, -1) - fp[:, None]) ** 2)
    q /= (2 * sigma * sigma)[:, None]
    # clipped: exp results in the denormal range are ~50x slower to compute
    unblocked = np.prod(1 - 0.85 * np.exp(-np.minimum(q, 60)), axis=0)
    light = scene.light
    diffuse = light.intensity * L[2]
    factor = ((light.ambient + diffuse * unblocked) / (light.ambient + diffuse)) ** (1 / 2.2)
    fmap = factor.reshape(n, n).astype(np.float32)
    xy = _hit_points(rg, layers, idx)[:, :2]
    mx = ((xy[:, 0] - lo[0]) / cell[0]).astype(np.float32).reshape(1, -1)
    my = ((xy[:, 1] - lo[1]) / cell[1]).astype(np.float32).reshape(1, -1)
    f = np.ones(idx.size, np.float32)
    for start in range(0, idx.size, 30000):  # cv2.remap maps stay below 32767 columns
        sl = slice(start, start + 30000)
        f[sl] = cv2.remap(fmap, mx[:, sl], my[:, sl], cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=1.0).reshape(-1)
    colour = layers.colour.reshape(-1, 3)
    colour[idx] *= f[:, None]


def render_layers(scene, rg, body=None, look=None, static=None):
    """Layers with the person (PosedBody ``body`` dressed as BodyAppearance ``look``).

    static: render_static Layers of the same rays to start from (cached); without it only the
    pixels that stay visible are shaded."""
    if body is not None and look is None:
        raise ValueError("render_layers: a body needs its appearance (look)")
    if static is not None:
        layers = static.copy()
    else:
        layers = _static_geometry(scene, rg)
    if body is not None:
        for i, part in enumerate(body.parts):
            cast(part.solid, rg, layers, LABEL_BODY + i)
    flat = layers.label.reshape(-1)
    if static is None:
        _shade_static(scene, rg, layers,
                      np.flatnonzero((flat != LABEL_OUTSIDE) & (flat < LABEL_BODY)))
    if body is not None:
        _floor_shadow(scene, rg, layers, body)
        _shade_body(scene, rg, layers, body, look, np.flatnonzero(flat >= LABEL_BODY))
    return layers


@dataclass
class RenderResult:
    image: np.ndarray    # (H, W, 3) uint8 BGR
    label: np.ndarray    # (H, W) int32, see LABEL_*
    depth: np.ndarray    # (H, W) ray distance in metres (-inf outside the image)

    @property
    def body_mask(self):
        return self.label >= LABEL_BODY


def finish(layers, rg, jitter=None, rng=None):
    """RenderResult from Layers: camera effects applied, outside-image pixels black."""
    jitter = jitter or no_jitter()
    rng = rng if rng is not None else np.random.default_rng(0)
    colour = rg.untile(layers.colour)
    label = rg.untile(layers.label)
    cam = rg.camera
    pix = rg.untile(rg.pixels)
    radius = np.hypot(pix[..., 0] - cam.K[0, 2], pix[..., 1] - cam.K[1, 2]) / \
        (0.5 * np.hypot(cam.width, cam.height))
    image = finish_image(colour, jitter, rng, radius.astype(np.float32), rg.pixel_scale())
    image[label == LABEL_OUTSIDE] = 0
    return RenderResult(image, label, rg.untile(layers.depth))


def render(scene, camera, grid, body=None, look=None, jitter=None, rng=None, rays=None,
           static=None):
    """Render ``scene`` (and optionally a dressed person) through ``grid`` of ``camera``.

    rays / static: a RayGrid and its render_static Layers to reuse across frames."""
    rg = rays if rays is not None else ray_grid(camera, grid)
    layers = render_layers(scene, rg, body, look, static)
    return finish(layers, rg, jitter, rng)
