"""Solid primitives for ray casting: round cone (tapered capsule), ellipsoid, box, vertical cylinder.

All rays of one camera share its centre, so ``intersect(origin, dirs)`` takes one origin (3,) and
unit directions (M,3); many terms of the quadratics are then scalars. Each primitive returns the
distance of the first entry point (np.inf for a miss), the outward normal at a surface point, a
2-D surface coordinate in metres (for textures that stay put on the surface in every view), a
bounding sphere (for screen-space culling) and an ``inside`` test (for joint ownership).
"""
import numpy as np

EPS_T = 1e-6  # hits closer than this (metres) are ignored, e.g. a camera touching a surface


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _sphere_entry(origin, dirs, centre, radius):
    oc = origin - centre
    b = dirs @ oc
    disc = b * b - (oc @ oc - radius * radius)
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc >= 0) & (t > EPS_T), t, np.inf)


def _orthonormal_to(u, ref):
    """A unit vector orthogonal to u, as close to ``ref`` as possible (any if ref is parallel)."""
    e1 = ref - (ref @ u) * u
    if np.linalg.norm(e1) < 1e-6:
        alt = np.array([1.0, 0, 0]) if abs(u[0]) < 0.9 else np.array([0, 1.0, 0])
        e1 = alt - (alt @ u) * u
    return e1 / np.linalg.norm(e1)


class RoundCone:
    """Convex hull of two spheres (a, ra) and (b, rb): a limb segment that tapers.

    The lateral surface is the cone tangent to both spheres; in the (s, q) half-plane (s along
    the axis from a, q the distance from the axis) it is the line q cos(al) + s sin(al) = ra with
    sin(al) = (ra - rb) / L, valid between the tangent points s = ra sin(al) and L + rb sin(al).
    """

    kind = "round_cone"

    def __init__(self, a, b, ra, rb, ref=(0.0, 1.0, 0.0)):
        self.a = np.asarray(a, dtype=np.float64)
        self.b = np.asarray(b, dtype=np.float64)
        self.ra, self.rb = float(ra), float(rb)
        axis = self.b - self.a
        self.length = float(np.linalg.norm(axis))
        if self.length <= abs(self.ra - self.rb) + 1e-9:
            raise ValueError("RoundCone: the spheres must not contain each other "
                             f"(L={self.length:.4f}, ra={self.ra:.4f}, rb={self.rb:.4f})")
        self.u = axis / self.length
        self.sin_al = (self.ra - self.rb) / self.length
        self.cos2_al = 1.0 - self.sin_al ** 2
        self.cos_al = np.sqrt(self.cos2_al)
        self.e1 = _orthonormal_to(self.u, np.asarray(ref, dtype=np.float64))
        self.e2 = np.cross(self.u, self.e1)
        self.mean_radius = 0.5 * (self.ra + self.rb)

    def bound(self):
        centre = 0.5 * (self.a + self.b)
        return centre, 0.5 * self.length + max(self.ra, self.rb)

    def lowest_z(self):
        return min(self.a[2] - self.ra, self.b[2] - self.rb)

    def intersect(self, origin, dirs):
        oa = origin - self.a
        s0 = oa @ self.u
        q0 = oa @ oa
        m = dirs @ self.u
        n = dirs @ oa
        sa, ca2, ra = self.sin_al, self.cos2_al, self.ra
        # (|w|^2 - s^2) cos^2 = (ra - s sin)^2 with w = oa + t d, s = s0 + t m, as A t^2 + 2B t + C
        A = ca2 - m * m
        B = ca2 * (n - s0 * m) + ra * sa * m - sa * sa * s0 * m
        C = ca2 * (q0 - s0 * s0) - ra * ra + 2 * ra * sa * s0 - sa * sa * s0 * s0
        disc = B * B - A * C
        ok = (disc >= 0) & (np.abs(A) > 1e-12)
        sq = np.sqrt(np.maximum(disc, 0.0))
        safe_A = np.where(ok, A, 1.0)
        s_lo, s_hi = ra * sa, self.length + self.rb * sa
        t_side = np.full(dirs.shape[0], np.inf)
        for t in ((-B - sq) / safe_A, (-B + sq) / safe_A):
            s = s0 + t * m
            good = ok & (t > EPS_T) & (s >= s_lo) & (s <= s_hi)
            t_side = np.where(good & (t < t_side), t, t_side)
        t_a = _sphere_entry(origin, dirs, self.a, self.ra)
        t_b = _sphere_entry(origin, dirs, self.b, self.rb)
        return np.minimum(t_side, np.minimum(t_a, t_b))

    def _axial(self, points):
        w = points - self.a
        s = w @ self.u
        radial = w - s[:, None] * self.u
        q = np.linalg.norm(radial, axis=1)
        return w, s, radial, q

    def normal(self, points):
        w, s, radial, q = self._axial(points)
        side = self.cos_al * radial / np.maximum(q, 1e-12)[:, None] + self.sin_al * self.u
        n = np.where((s < self.ra * self.sin_al)[:, None], _unit(w),
                     np.where((s > self.length + self.rb * self.sin_al)[:, None],
                              _unit(points - self.b), side))
        return n

    def surface_uv(self, points):
        """(around, along) in metres: arc length around the axis at the mean radius, and s."""
        _, s, radial, _ = self._axial(points)
        angle = np.arctan2(radial @ self.e2, radial @ self.e1)
        return np.stack([angle * self.mean_radius, s], axis=1)

    def signed_distance(self, points):
        points = np.atleast_2d(points)
        w, s, _, q = self._axial(points)
        # distance to the tangent line, or to the end spheres outside the band
        d_side = q * self.cos_al + s * self.sin_al - self.ra
        d_a = np.linalg.norm(w, axis=1) - self.ra
        d_b = np.linalg.norm(points - self.b, axis=1) - self.rb
        return np.where(s < self.ra * self.sin_al, d_a,
                        np.where(s > self.length + self.rb * self.sin_al, d_b, d_side))

    def inside(self, points, margin=0.0):
        return self.signed_distance(points) < -margin


class Ellipsoid:
    """Ellipsoid with centre, axes (columns of a rotation) and radii along those axes."""

    kind = "ellipsoid"

    def __init__(self, centre, axes, radii):
        self.centre = np.asarray(centre, dtype=np.float64)
        self.axes = np.asarray(axes, dtype=np.float64).reshape(3, 3)
        self.radii = np.asarray(radii, dtype=np.float64).reshape(3)
        if np.any(self.radii <= 0):
            raise ValueError(f"Ellipsoid: radii must be positive, got {self.radii}")
        # maps a world offset to unit-sphere coordinates
        self.to_unit = self.axes.T / self.radii[:, None]
        self.mean_radius = float(np.mean(self.radii))

    def bound(self):
        return self.centre, float(self.radii.max())

    def lowest_z(self):
        return self.centre[2] - np.sqrt(np.sum((self.axes[2] * self.radii) ** 2))

    def intersect(self, origin, dirs):
        o = self.to_unit @ (origin - self.centre)
        d = dirs @ self.to_unit.T
        a = np.einsum("ij,ij->i", d, d)
        b = d @ o
        c = o @ o - 1.0
        disc = b * b - a * c
        t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
        return np.where((disc >= 0) & (t > EPS_T), t, np.inf)

    def local(self, points):
        """Unit-sphere coordinates of points (x, y, z along the ellipsoid's axes)."""
        return (points - self.centre) @ self.to_unit.T

    def normal(self, points):
        return _unit(self.local(points) @ self.to_unit)

    def surface_uv(self, points):
        """(azimuth about axis 3, elevation) arc lengths in metres at the mean radius."""
        p = self.local(points)
        az = np.arctan2(p[:, 0], p[:, 1])
        el = np.arcsin(np.clip(p[:, 2] / np.maximum(np.linalg.norm(p, axis=1), 1e-12), -1, 1))
        return np.stack([az * self.mean_radius, el * self.mean_radius], axis=1)

    def inside(self, points, margin=0.0):
        p = self.local(np.atleast_2d(points))
        # scaled-radius test: margin shrinks the radii
        shrink = np.maximum(1.0 - margin / self.radii.min(), 1e-6)
        return np.linalg.norm(p, axis=1) < shrink


class Box:
    """Oriented box: centre, half extents along the columns of ``axes``."""

    kind = "box"

    def __init__(self, centre, half, axes=np.eye(3)):
        self.centre = np.asarray(centre, dtype=np.float64)
        self.half = np.asarray(half, dtype=np.float64).reshape(3)
        self.axes = np.asarray(axes, dtype=np.float64).reshape(3, 3)
        if np.any(self.half <= 0):
            raise ValueError(f"Box: half extents must be positive, got {self.half}")

    def bound(self):
        return self.centre, float(np.linalg.norm(self.half))

    def lowest_z(self):
        return self.centre[2] - np.abs(self.axes[2]) @ self.half

    def intersect(self, origin, dirs):
        o = (origin - self.centre) @ self.axes
        d = dirs @ self.axes
        d = np.where(np.abs(d) < 1e-12, 1e-12, d)
        inv = 1.0 / d
        t1 = (-self.half - o) * inv
        t2 = (self.half - o) * inv
        t_near = np.minimum(t1, t2).max(axis=1)
        t_far = np.maximum(t1, t2).min(axis=1)
        return np.where((t_far >= t_near) & (t_near > EPS_T), t_near, np.inf)

    def local(self, points):
        return (points - self.centre) @ self.axes

    def normal(self, points):
        p = self.local(points) / self.half
        k = np.argmax(np.abs(p), axis=1)
        n_local = np.zeros_like(p)
        n_local[np.arange(p.shape[0]), k] = np.sign(p[np.arange(p.shape[0]), k])
        return n_local @ self.axes.T

    def surface_uv(self, points):
        """The two in-face local coordinates (metres) of the face each point lies on."""
        p = self.local(points)
        k = np.argmax(np.abs(p / self.half), axis=1)
        u = np.where(k == 0, p[:, 1], p[:, 0])
        v = np.where(k == 2, p[:, 1], p[:, 2])
        return np.stack([u + 0.37 * k, v], axis=1)  # faces offset so they differ

    def inside(self, points, margin=0.0):
        p = np.abs(self.local(np.atleast_2d(points)))
        return np.all(p < self.half - margin, axis=1)


class Cylinder:
    """Upright cylinder: base centre (x, y, z0), radius, height (axis = world z)."""

    kind = "cylinder"

    def __init__(self, base, radius, height):
        self.base = np.asarray(base, dtype=np.float64)
        self.radius, self.height = float(radius), float(height)
        if self.radius <= 0 or self.height <= 0:
            raise ValueError(f"Cylinder: radius and height must be positive, "
                             f"got {radius}, {height}")

    def bound(self):
        return self.base + [0, 0, 0.5 * self.height], float(np.hypot(self.radius,
                                                                      0.5 * self.height))

    def lowest_z(self):
        return self.base[2]

    def intersect(self, origin, dirs):
        o = origin - self.base
        dx, dy, dz = dirs[:, 0], dirs[:, 1], dirs[:, 2]
        a = dx * dx + dy * dy
        b = o[0] * dx + o[1] * dy
        c = o[0] ** 2 + o[1] ** 2 - self.radius ** 2
        disc = b * b - a * c
        t = (-b - np.sqrt(np.maximum(disc, 0.0))) / np.maximum(a, 1e-12)
        z = o[2] + t * dz
        t_side = np.where((disc >= 0) & (a > 1e-12) & (t > EPS_T) & (z >= 0) &
                          (z <= self.height), t, np.inf)
        safe_dz = np.where(np.abs(dz) < 1e-12, 1e-12, dz)
        t_top = (self.height - o[2]) / safe_dz
        px, py = o[0] + t_top * dx, o[1] + t_top * dy
        t_top = np.where((t_top > EPS_T) & (px * px + py * py <= self.radius ** 2) &
                         (o[2] > self.height), t_top, np.inf)
        return np.minimum(t_side, t_top)

    def normal(self, points):
        p = points - self.base
        top = p[:, 2] >= self.height - 1e-6
        side = np.column_stack([p[:, 0], p[:, 1], np.zeros(len(p))]) / self.radius
        return np.where(top[:, None], np.array([0.0, 0, 1]), side)

    def surface_uv(self, points):
        p = points - self.base
        top = p[:, 2] >= self.height - 1e-6
        ang = np.arctan2(p[:, 1], p[:, 0]) * self.radius
        return np.stack([np.where(top, p[:, 0], ang), np.where(top, p[:, 1], p[:, 2])], axis=1)

    def inside(self, points, margin=0.0):
        p = np.atleast_2d(points) - self.base
        return ((p[:, 0] ** 2 + p[:, 1] ** 2 < (self.radius - margin) ** 2) &
                (p[:, 2] > margin) & (p[:, 2] < self.height - margin))
