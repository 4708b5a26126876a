"""Materials and camera effects: procedural tileable textures, clothing, skin and hair, and the
per-view image degradations (exposure, white balance, gamma, vignetting, blur, noise, JPEG).

Colours are BGR floats in [0, 1] in display space (what ends up in the image before exposure).
Textures are sampled by surface coordinates in metres, so a pattern sticks to the surface and
looks the same from every view. Clothing is per region (top, bottom, shoes, skin) and therefore
the same on the left and the right side: limb identity must come from the body, not colours.
"""
from dataclasses import dataclass

import cv2
import numpy as np

CLOTH_KINDS = ("solid", "stripes", "checker", "plaid", "noise", "camo", "dots", "denim")


def tileable_noise(rng, size, beta=2.0, low_cut=1.0):
    """(size, size) float32 noise in [0, 1] with a 1/f^beta spectrum; periodic, so it tiles.

    Smooth noise (beta >= 1.5) is made at 64 x 64 and upsampled (periodically): its energy is
    in the low frequencies anyway, and the FFT of big textures dominated the scene cost."""
    if beta >= 1.5 and size > 64:
        small = tileable_noise(rng, 64, beta, low_cut)
        wrapped = np.pad(small, 2, mode="wrap")
        up = cv2.resize(wrapped, None, fx=size / 64, fy=size / 64, interpolation=cv2.INTER_CUBIC)
        off = int(round(2 * size / 64))
        return np.clip(up[off:off + size, off:off + size], 0, 1)
    white = rng.standard_normal((size, size))
    f = np.fft.fftfreq(size) * size
    fr = np.sqrt(f[:, None] ** 2 + f[None, :] ** 2)
    spectrum = np.fft.fft2(white) / np.maximum(fr, low_cut) ** (beta / 2 + 0.5)
    spectrum[0, 0] = 0
    n = np.real(np.fft.ifft2(spectrum))
    n -= n.min()
    return (n / max(n.max(), 1e-9)).astype(np.float32)


def _coords(size):
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    return x, y


def _mix(c1, c2, w):
    w = w[..., None]
    return (np.asarray(c1, np.float32) * (1 - w) + np.asarray(c2, np.float32) * w)


def _smooth_square(phase, sharp=6.0):
    """A square wave with soft edges from a phase array (radians)."""
    return 0.5 + 0.5 * np.tanh(sharp * np.sin(phase))


def random_colour(rng, kind="cloth"):
    """A BGR colour. 'cloth': anything from dark to saturated, 'skin', 'hair', 'wall', 'floor'."""
    if kind == "skin":
        t = rng.random()  # light .. dark skin along a brownish line
        rgb = np.array([0.95, 0.78, 0.66]) * (1 - t) + np.array([0.35, 0.22, 0.15]) * t
        rgb = rgb * rng.uniform(0.92, 1.05) + rng.normal(0, 0.02, 3)
    elif kind == "hair":
        choices = [[0.08, 0.06, 0.05], [0.25, 0.16, 0.09], [0.45, 0.3, 0.15], [0.75, 0.62, 0.4],
                   [0.55, 0.25, 0.1], [0.6, 0.6, 0.6]]
        rgb = np.array(choices[rng.integers(len(choices))]) * rng.uniform(0.8, 1.15)
    elif kind in ("wall", "floor"):
        hsv = np.array([rng.uniform(0, 180), rng.uniform(0, 0.35) * 255, rng.uniform(0.35, 0.95) * 255])
        rgb = cv2.cvtColor(hsv.astype(np.uint8)[None, None], cv2.COLOR_HSV2RGB)[0, 0] / 255.0
    else:
        hsv = np.array([rng.uniform(0, 180), rng.uniform(0, 1.0) * 255,
                        rng.uniform(0.08, 1.0) * 255])
        rgb = cv2.cvtColor(hsv.astype(np.uint8)[None, None], cv2.COLOR_HSV2RGB)[0, 0] / 255.0
    return np.clip(rgb[::-1], 0.02, 1.0).astype(np.float32)  # BGR


def cloth_texture(rng, size=64, kind=None, colours=None):
    """A tileable (size, size, 3) clothing texture of one of CLOTH_KINDS."""
    kind = kind or CLOTH_KINDS[rng.integers(len(CLOTH_KINDS))]
    if kind not in CLOTH_KINDS:
        raise ValueError(f"cloth_texture: kind must be one of {CLOTH_KINDS}, got {kind!r}")
    c = colours if colours is not None else [random_colour(rng) for _ in range(3)]
    x, y = _coords(size)
    two_pi = 2 * np.pi / size
    if kind == "solid":
        tex = _mix(c[0], c[0] * 0.85, tileable_noise(rng, size, 1.0))
    elif kind == "stripes":
        fx, fy = [(0, rng.integers(2, 9)), (rng.integers(2, 9), 0),
                  (rng.integers(1, 5), rng.integers(1, 5))][rng.integers(3)]
        tex = _mix(c[0], c[1], _smooth_square(two_pi * (fx * x + fy * y), rng.uniform(2, 12)))
    elif kind == "checker":
        n = rng.integers(2, 7)
        w = _smooth_square(two_pi * n * x) * _smooth_square(two_pi * n * y)
        w = w + (1 - _smooth_square(two_pi * n * x)) * (1 - _smooth_square(two_pi * n * y))
        tex = _mix(c[0], c[1], w)
    elif kind == "plaid":
        n = rng.integers(2, 6)
        wx = _smooth_square(two_pi * n * x, 3) * 0.6
        wy = _smooth_square(two_pi * n * y, 3) * 0.6
        tex = _mix(_mix(c[0], c[1], wx), c[2], wy)
    elif kind == "noise":
        tex = _mix(c[0], c[1], tileable_noise(rng, size, rng.uniform(1.0, 3.0)))
    elif kind == "camo":
        n1, n2 = tileable_noise(rng, size, 3.0), tileable_noise(rng, size, 3.0)
        tex = _mix(_mix(c[0], c[1], (n1 > 0.5).astype(np.float32)), c[2],
                   (n2 > 0.6).astype(np.float32))
    elif kind == "dots":
        n = rng.integers(3, 9)
        cell = size / n
        d = np.hypot((x % cell) - cell / 2, (y % cell) - cell / 2)
        tex = _mix(c[0], c[1], np.clip((cell * rng.uniform(0.15, 0.35) - d), 0, 1))
    else:  # denim: blue-grey weave
        base = np.array([0.45, 0.3, 0.18], np.float32) * rng.uniform(0.5, 1.3)
        weave = 0.5 + 0.5 * np.sin(two_pi * 16 * (x + y))
        tex = _mix(base, base * 0.7, 0.5 * weave + 0.5 * tileable_noise(rng, size, 0.5))
    # fine fabric grain on everything
    grain = (tileable_noise(rng, size, 0.3) - 0.5) * rng.uniform(0.0, 0.15)
    return np.clip(tex * (1 + grain[..., None]), 0, 1).astype(np.float32)


@dataclass
class Material:
    """A tileable texture spread over ``tile_m`` metres of surface, shifted by ``offset`` metres
    and multiplied by ``tint`` (so one shared texture can serve many materials)."""
    texture: np.ndarray  # (S, S, 3) float32 BGR; never modified (it may be shared)
    tile_m: float
    tint: np.ndarray = None    # (3,) BGR multipliers, default none
    offset: tuple = (0.0, 0.0)

    def sample(self, uv):
        """(M,3) colours at (M,2) surface coordinates in metres (bilinear, wrapping)."""
        m = uv.shape[0]
        if m == 0:
            return np.zeros((0, 3), np.float32)
        s = self.texture.shape[0]
        px = np.mod((uv + self.offset) * (s / self.tile_m), s).astype(np.float32)
        cols = 1024  # cv2.remap maps must stay below 32767 columns
        rows = -(-m // cols)
        pad = rows * cols - m
        mx = np.pad(px[:, 0], (0, pad)).reshape(rows, cols)
        my = np.pad(px[:, 1], (0, pad)).reshape(rows, cols)
        out = cv2.remap(self.texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        out = out.reshape(-1, 3)[:m]
        return out * self.tint if self.tint is not None else out


class TextureBank:
    """Textures made once and reused: making textures is the costly part of a random world.

    Entry k of a kind is a pure function of (seed, kind, k), so samples stay deterministic
    whatever order they are drawn in. draw() returns a Material around a random entry with a
    random tint, scale and offset, which multiplies the variety at no cost."""

    KINDS = {"cloth": 1, "floor": 2, "wall": 3}

    def __init__(self, seed=0, entries=48, makers=None):
        if entries < 1:
            raise ValueError(f"TextureBank: entries must be >= 1, got {entries}")
        self.seed, self.entries = int(seed), int(entries)
        self.makers = makers or {}
        self._store = {}

    def texture(self, kind, k):
        key = (kind, k)
        if key not in self._store:
            rng = np.random.default_rng([self.seed, self.KINDS[kind], k])
            self._store[key] = self.makers[kind](rng)
        return self._store[key]

    def draw(self, rng, kind, tint=0.15, scale=(0.7, 1.4)):
        tex, tile_m = self.texture(kind, int(rng.integers(self.entries)))
        t = rng.uniform(1 - tint, 1 + tint, 3).astype(np.float32) * rng.uniform(0.8, 1.15)
        return Material(tex, tile_m * rng.uniform(*scale), t, tuple(rng.uniform(0, 10, 2)))


@dataclass
class BodyAppearance:
    """Materials of one person: region -> Material, plus the head details."""
    materials: dict
    skin: np.ndarray
    hair: np.ndarray
    hairline_front: float   # in head-unit coordinates (z of the hair edge at the forehead)
    hairline_back: float
    bald: bool


def _cloth_entry(rng):
    return cloth_texture(rng), rng.uniform(0.15, 0.6)


def sample_body_appearance(rng, bank=None):
    """Clothes, skin and hair of one person; clothes come from ``bank`` if given."""
    skin = random_colour(rng, "skin")
    skin_tex = _mix(skin, skin * 0.9, tileable_noise(rng, 32, 1.5))
    shoes = random_colour(rng) * rng.uniform(0.3, 1.0)
    if bank is not None:
        top, bottom = bank.draw(rng, "cloth"), bank.draw(rng, "cloth")
    else:
        top, bottom = Material(*_cloth_entry(rng)), Material(*_cloth_entry(rng))
    materials = {
        "top": top,
        "bottom": bottom,
        "shoes": Material(cloth_texture(rng, 32, "solid", [shoes] * 3), 0.3),
        "skin": Material(skin_tex.astype(np.float32), 0.2),
    }
    return BodyAppearance(materials, skin, random_colour(rng, "hair"),
                          rng.uniform(0.2, 0.5), rng.uniform(-0.7, 0.0), bool(rng.random() < 0.1))


def head_colour(look, p):
    """Colours of the head solid at unit-sphere points p (x lateral, y front, z up): skin face,
    hair above a hairline, eyes and a mouth, so the face shows which way the head turns."""
    col = look.materials["skin"].sample(p[:, [0, 2]] * 0.1)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    if not look.bald:
        w = np.clip((y + 0.2) / 0.7, 0, 1)
        hairline = look.hairline_back + (look.hairline_front - look.hairline_back) * w
        hair = z > hairline
        col[hair] = look.hair * (0.9 + 0.2 * np.sin(40 * x[hair] + 25 * z[hair]))[:, None]
    front = y > 0.55
    eye = front & ((np.abs(np.abs(x) - 0.36) / 0.14) ** 2 + ((z - 0.12) / 0.09) ** 2 < 1)
    col[eye] = np.array([0.12, 0.1, 0.1], np.float32)
    mouth = front & (np.abs(x) < 0.22) & (np.abs(z + 0.45) < 0.05)
    col[mouth] = look.skin * np.array([0.55, 0.5, 0.8], np.float32)
    return col


# --- per-view camera effects -----------------------------------------------------------------
@dataclass
class ViewJitter:
    gain: float
    white_balance: np.ndarray  # (3,) BGR multipliers
    gamma: float
    vignette: float            # darkening at the image corners, 0..0.4
    blur_sigma: float          # pixels of the ORIGINAL image
    noise_sigma: float         # in [0, 1] intensity units
    jpeg_quality: int          # 0 = no JPEG round trip


def sample_view_jitter(rng):
    return ViewJitter(gain=float(rng.uniform(0.65, 1.35)),
                      white_balance=rng.uniform(0.88, 1.12, 3).astype(np.float32),
                      gamma=float(rng.uniform(0.8, 1.25)), vignette=float(rng.uniform(0, 0.4)),
                      blur_sigma=float(rng.uniform(0, 1.2)),
                      noise_sigma=float(rng.uniform(0.002, 0.03)),
                      jpeg_quality=int(rng.integers(45, 96)) if rng.random() < 0.5 else 0)


_NOISE = {}


def sensor_noise(rng, shape):
    """Unit Gaussian noise of ``shape``: a random window into a fixed 4M-sample buffer, which
    costs a slice instead of drawing millions of normals per full frame."""
    n = int(np.prod(shape))
    if "buffer" not in _NOISE:
        _NOISE["buffer"] = np.random.default_rng(20211021).standard_normal(1 << 22,
                                                                           dtype=np.float32)
    buf = _NOISE["buffer"]
    if n > buf.size // 2:
        return rng.standard_normal(shape, dtype=np.float32)
    start = int(rng.integers(0, buf.size - n))
    return buf[start:start + n].reshape(shape)


def finish_image(colour, jitter, rng, radius=None, scale=1.0):
    """uint8 BGR image from an (H,W,3) display-space float image.

    radius: optional (H,W) distance from the principal point over the half diagonal (for
    vignetting); scale: image pixels per original pixel (crops are smaller, so blur shrinks)."""
    img = colour * (jitter.gain * jitter.white_balance)
    if radius is not None and jitter.vignette > 0:
        img = img * (1 - jitter.vignette * np.clip(radius, 0, 1.5) ** 2)[..., None]
    img = np.power(np.clip(img, 0, 1), jitter.gamma, dtype=np.float32)
    sigma = jitter.blur_sigma * scale
    if sigma > 0.3:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    img = img + sensor_noise(rng, img.shape) * jitter.noise_sigma
    out = np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)
    if jitter.jpeg_quality:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, jitter.jpeg_quality])
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return out


def no_jitter():
    """ViewJitter that leaves the image as rendered (for tests and masks)."""
    return ViewJitter(1.0, np.ones(3, np.float32), 1.0, 0.0, 0.0, 0.0, 0)
