"""The static world around the person: a textured room, occluders and furniture, and the light.

The room is an axis-aligned box (floor z = 0, four walls, a ceiling) with procedural textures
addressed by world coordinates, so every view sees the same floor tiles and wall posters in
correct perspective. Occluders are solid boxes and cylinders inside the capture area; since they
are real 3-D objects, an occluded joint is hidden only in the views whose line of sight they cross.
"""
from dataclasses import dataclass, field

import cv2
import numpy as np

from .appearance import Material, TextureBank, cloth_texture, random_colour, tileable_noise
from .primitives import Box, Cylinder

FLOOR, CEILING, WALL_X0, WALL_X1, WALL_Y0, WALL_Y1 = range(6)


@dataclass
class Light:
    direction: np.ndarray  # (3,) unit vector towards the light (directional light)
    intensity: float
    ambient: float
    tint: np.ndarray       # (3,) BGR

    def shade(self, normals):
        """(M,) display-space brightness of Lambertian surfaces with these normals."""
        lambert = np.maximum(normals @ self.direction, 0.0)
        return np.power(self.ambient + self.intensity * lambert, 1 / 2.2)


@dataclass
class SceneObject:
    solid: object       # primitives.Box or primitives.Cylinder
    material: Material
    occluder: bool      # in the capture area (True) or furniture along the walls (False)


@dataclass
class Room:
    x0: float
    x1: float
    y0: float
    y1: float
    height: float
    floor: Material
    ceiling: Material
    walls: list          # 4 Materials: x0, x1, y0, y1

    def intersect(self, origin, dirs):
        """(t (M,), surface (M,) int) of rays starting inside the room."""
        dx, dy, dz = dirs[:, 0], dirs[:, 1], dirs[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(dx > 0, (self.x1 - origin[0]) / dx, (self.x0 - origin[0]) / dx)
            ty = np.where(dy > 0, (self.y1 - origin[1]) / dy, (self.y0 - origin[1]) / dy)
            tz = np.where(dz > 0, (self.height - origin[2]) / dz, -origin[2] / dz)
        tx = np.where(np.abs(dx) < 1e-12, np.inf, tx)
        ty = np.where(np.abs(dy) < 1e-12, np.inf, ty)
        tz = np.where(np.abs(dz) < 1e-12, np.inf, tz)
        t = np.minimum(np.minimum(tx, ty), tz)
        surface = np.where(t == tz, np.where(dz > 0, CEILING, FLOOR),
                           np.where(t == tx, np.where(dx > 0, WALL_X1, WALL_X0),
                                    np.where(dy > 0, WALL_Y1, WALL_Y0)))
        return t, surface

    def normal(self, surface):
        return np.array([[0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]],
                        dtype=np.float64)[surface]

    def colour(self, surface, points):
        """(M,3) colours of room points on a single surface kind."""
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        if surface == FLOOR:
            return self.floor.sample(np.stack([x, y], axis=1))
        if surface == CEILING:
            return self.ceiling.sample(np.stack([x, y], axis=1))
        along = y if surface in (WALL_X0, WALL_X1) else x
        wall = self.walls[surface - WALL_X0]
        # wall textures run from z = tile_m (row 0) down to the floor (last row)
        return wall.sample(np.stack([along, wall.tile_m - z], axis=1))

    def contains(self, p, margin=0.0):
        return (self.x0 + margin < p[0] < self.x1 - margin and
                self.y0 + margin < p[1] < self.y1 - margin and margin < p[2] < self.height - margin)


@dataclass
class Scene:
    room: Room
    light: Light
    objects: list = field(default_factory=list)   # [SceneObject]

    def occluders(self):
        return [o for o in self.objects if o.occluder]


# --- procedural surfaces ---------------------------------------------------------------------
def floor_texture(rng, size=256):
    """A floor tile spanning one texture period: tiles, planks, carpet, concrete or checker."""
    kind = ["tiles", "planks", "carpet", "concrete", "checker"][rng.integers(5)]
    c1, c2 = random_colour(rng, "floor"), random_colour(rng, "floor")
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    noise = tileable_noise(rng, size, 1.5)
    if kind == "tiles":
        n = int(rng.choice([2, 4, 8]))
        cell = size // n
        ij = (y // cell) * n + (x // cell)
        jitter = rng.uniform(0.85, 1.1, n * n).astype(np.float32)[ij.astype(int)]
        grout = (np.minimum(x % cell, y % cell) < max(2, cell // 25)).astype(np.float32)
        tex = c1 * (jitter * (0.9 + 0.2 * noise))[..., None]
        tex = tex * (1 - grout[..., None]) + c2 * 0.6 * grout[..., None]
    elif kind == "planks":
        n = int(rng.choice([4, 8]))
        row = (y // (size // n)).astype(int)
        shade = rng.uniform(0.75, 1.15, n).astype(np.float32)[row]
        grain = 0.5 + 0.5 * np.sin(2 * np.pi * (x / size * 6 + 3 * noise))
        wood = np.array([0.25, 0.42, 0.6], np.float32) * rng.uniform(0.5, 1.2)
        tex = wood * (shade * (0.85 + 0.2 * grain))[..., None]
        tex[(y % (size // n)) < 2] *= 0.5
    elif kind == "carpet":
        tex = c1 * (0.7 + 0.6 * tileable_noise(rng, size, 0.7))[..., None]
    elif kind == "concrete":
        g = rng.uniform(0.35, 0.75)
        tex = np.full((size, size, 3), g, np.float32) * (0.8 + 0.4 * noise)[..., None]
    else:
        n = int(rng.choice([2, 4]))
        cell = size // n
        w = (((x // cell) + (y // cell)) % 2).astype(np.float32)
        tex = c1 * (1 - w[..., None]) + c2 * w[..., None]
        tex = tex * (0.9 + 0.2 * noise)[..., None]
    return np.clip(tex, 0, 1).astype(np.float32), rng.uniform(0.8, 3.0)


def wall_texture(rng, size=512):
    """One wall: painted, brick or wallpaper, with posters and a skirting board, over a period of
    4.6-8 m (more than any room height) so it does not visibly repeat. Row 0 is z = period,
    the last row the floor."""
    period = rng.uniform(4.6, 8.0)
    px_per_m = size / period
    base = random_colour(rng, "wall")
    kind = ["paint", "brick", "paper"][rng.integers(3)]
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    noise = tileable_noise(rng, size, 2.0)
    if kind == "brick":
        bh, bw = 0.075 * px_per_m, 0.22 * px_per_m
        row = (y // bh).astype(int)
        off = np.where(row % 2 == 0, 0, bw / 2)
        mortar = ((y % bh) < 1.5) | (((x + off) % bw) < 1.5)
        colour = np.array([0.2, 0.25, 0.55], np.float32) * rng.uniform(0.6, 1.3)
        tex = colour * (0.85 + 0.3 * noise)[..., None]
        tex[mortar] = 0.7
    elif kind == "paper":
        tex = cloth_texture(rng, 64, ["stripes", "dots", "plaid", "noise"][rng.integers(4)],
                            [base, base * 0.8, base * 1.1])
        reps = max(1, int(period / rng.uniform(0.3, 1.0)))
        tex = cv2.resize(np.tile(tex, (reps, reps, 1)), (size, size), interpolation=cv2.INTER_AREA)
    else:
        tex = base * (0.9 + 0.15 * noise)[..., None]
    tex = np.ascontiguousarray(tex, np.float32)
    for _ in range(rng.integers(0, 5)):  # posters, pictures, shelves between 0.6 and 2.6 m
        w, h = rng.uniform(0.3, 1.5) * px_per_m, rng.uniform(0.3, 1.2) * px_per_m
        u0 = rng.uniform(0, size - w)
        bottom_z = rng.uniform(0.6, 2.6 - h / px_per_m) if h / px_per_m < 2.0 else 0.6
        v1 = int(size - bottom_z * px_per_m)
        u0, v0, u1 = int(u0), int(v1 - h), int(u0 + w)
        if v1 <= v0 or u1 <= u0 or v0 < 0:
            continue
        tex[v0:v1, u0:u1] = cv2.resize(cloth_texture(rng, 32), (u1 - u0, v1 - v0))
    skirting = int(size - rng.uniform(0.05, 0.15) * px_per_m)
    tex[skirting:] = random_colour(rng, "wall") * 0.7
    return np.clip(tex, 0, 1).astype(np.float32), period


def sample_light(rng):
    az, el = rng.uniform(0, 2 * np.pi), rng.uniform(np.radians(30), np.radians(85))
    d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    tint = np.array([1.0, 1.0, 1.0]) + rng.normal(0, 0.05, 3)
    return Light(d, float(rng.uniform(0.5, 0.9)), float(rng.uniform(0.2, 0.5)),
                 np.clip(tint, 0.85, 1.15).astype(np.float32))


def _object_material(rng, bank=None):
    if rng.random() < 0.5:
        c = random_colour(rng)
        return Material(np.full((8, 8, 3), c, np.float32), 1.0)
    if bank is not None:
        return bank.draw(rng, "cloth", scale=(1.0, 4.0))
    return Material(cloth_texture(rng, 64), rng.uniform(0.3, 1.5))


def scene_bank(seed=0, entries=48):
    """A TextureBank with floor, wall and cloth textures for sample_scene/sample_body_appearance
    (walls at 256 px, enough for training crops)."""
    return TextureBank(seed, entries, {"floor": floor_texture,
                                       "wall": lambda r: wall_texture(r, 256),
                                       "cloth": lambda r: (cloth_texture(r), r.uniform(0.15, 0.6))})


def sample_scene(rng, cameras_xyz, centre=(0.0, 0.0), area_radius=1.5, n_occluders=(0, 4),
                 keep_out=(), n_furniture=(0, 6), bank=None):
    """A random room enclosing the cameras, with occluders in the capture area.

    cameras_xyz: (N,3) camera centres (the room must contain them); centre, area_radius: the
    capture area on the floor; n_occluders: int or (low, high) inclusive; keep_out: [(xy, r)]
    discs no occluder may overlap (the person, for one); bank: a TextureBank (scene_bank) to
    draw textures from instead of making new ones (much faster)."""
    cams = np.atleast_2d(np.asarray(cameras_xyz, dtype=np.float64))
    if area_radius < 0:
        raise ValueError(f"sample_scene: area_radius must be >= 0, got {area_radius}")
    if isinstance(n_occluders, (int, np.integer)):
        n_occluders = (int(n_occluders), int(n_occluders))
    if n_occluders[0] < 0 or n_occluders[1] < n_occluders[0]:
        raise ValueError(f"sample_scene: n_occluders must be >= 0 (or a low <= high range), "
                         f"got {n_occluders}")
    centre = np.asarray(centre, dtype=np.float64)
    lo = np.minimum(cams[:, :2].min(axis=0), centre - area_radius - 1.0)
    hi = np.maximum(cams[:, :2].max(axis=0), centre + area_radius + 1.0)
    lo = lo - rng.uniform(0.4, 3.0, 2)
    hi = hi + rng.uniform(0.4, 3.0, 2)
    height = max(cams[:, 2].max() + rng.uniform(0.2, 1.0), rng.uniform(2.6, 4.5))
    if bank is not None:
        floor = bank.draw(rng, "floor")
        walls = [bank.draw(rng, "wall", scale=(1.0, 1.0)) for _ in range(4)]
    else:
        floor = Material(*floor_texture(rng))
        walls = [Material(*wall_texture(rng)) for _ in range(4)]
    ceil_c = random_colour(rng, "wall") * rng.uniform(0.8, 1.1)
    ceiling = Material(cloth_texture(rng, 64, ["solid", "checker"][rng.integers(2)],
                                     [ceil_c, ceil_c * 0.8, ceil_c]), rng.uniform(0.6, 2.4))
    if rng.random() < 0.6:  # most rooms have one paint colour on all walls
        walls = [walls[0]] * 4
    room = Room(lo[0], hi[0], lo[1], hi[1], height, floor, ceiling, walls)
    scene = Scene(room, sample_light(rng))

    blocked = [(np.asarray(xy, dtype=np.float64), float(r)) for xy, r in keep_out]
    blocked += [(c[:2], 0.6) for c in cams]

    def free(xy, r):
        return all(np.linalg.norm(xy - b) > r + rb for b, rb in blocked)

    n = int(rng.integers(n_occluders[0], n_occluders[1] + 1))
    placed = 0
    for _ in range(50 * max(n, 1)):
        if placed >= n:
            break
        ang, dist = rng.uniform(0, 2 * np.pi), rng.uniform(0.5, area_radius + 1.5)
        xy = centre + dist * np.array([np.cos(ang), np.sin(ang)])
        solid = _random_solid(rng, xy, small=True)
        r = solid.radius if isinstance(solid, Cylinder) else float(np.linalg.norm(solid.half[:2]))
        if not free(xy, r) or not room.contains([xy[0], xy[1], 0.1], margin=r):
            continue
        scene.objects.append(SceneObject(solid, _object_material(rng, bank), True))
        blocked.append((xy, r))
        placed += 1
    # furniture along the walls: clutter for the background, rarely in the way
    for _ in range(int(rng.integers(n_furniture[0], n_furniture[1] + 1))):
        side = rng.integers(4)
        u = rng.uniform(0.1, 0.9)
        xy = np.array([lo[0] + u * (hi[0] - lo[0]), lo[1] + u * (hi[1] - lo[1])])
        inset = rng.uniform(0.3, 0.6)
        if side == 0:
            xy[0] = lo[0] + inset
        elif side == 1:
            xy[0] = hi[0] - inset
        elif side == 2:
            xy[1] = lo[1] + inset
        else:
            xy[1] = hi[1] - inset
        solid = _random_solid(rng, xy, small=False, max_height=height - 0.1)
        if free(xy, 0.3):
            scene.objects.append(SceneObject(solid, _object_material(rng, bank), False))
    return scene


def _random_solid(rng, xy, small, max_height=3.0):
    if rng.random() < 0.55:
        half = (rng.uniform(0.15, 0.6, 2) if small else rng.uniform(0.2, 0.5, 2))
        h = rng.uniform(0.3, 1.3) if small else rng.uniform(0.5, min(2.2, max_height))
        yaw = rng.uniform(0, np.pi)
        c, s = np.cos(yaw), np.sin(yaw)
        axes = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        return Box([xy[0], xy[1], h / 2], [half[0], half[1], h / 2], axes)
    r = rng.uniform(0.05, 0.3) if small else rng.uniform(0.1, 0.35)
    h = rng.uniform(0.4, 2.0) if small else rng.uniform(0.5, min(2.5, max_height))
    return Cylinder([xy[0], xy[1], 0.0], r, h)
