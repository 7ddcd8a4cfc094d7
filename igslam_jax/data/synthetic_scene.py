"""The built-in synthetic room: analytic geometry, photo textures, exact ray casting (numpy).

World frame: metres, z up. The room is the box x in [-X/2, X/2], y in [-Y/2, Y/2], z in [0, Z]
(about 4 m x 3 m x 2.6 m); the camera moves near the y = -Y/2 wall and looks across the room at
the furniture (a table with legs, a shelf, boxes, a sphere and a cylinder) standing in the far
part. Every surface is textured with one of scikit-image's bundled photographs or textures
(planar UV mapping in metres, mirrored tiling) times a finer grayscale detail texture, and a
fixed Lambertian factor of its normal under one distant light: colours are view-independent, so
a 3DGS map can reproduce them. Layout jitter, texture assignment and the camera path all derive
from `numpy.random.default_rng` seeded with the scene seed.

Cameras are pinhole with OpenCV axes (x right, y down, z forward); pixel (u, v) integer
coordinates are pixel centres. `render` casts rays analytically (ray-slab for boxes and the
room, ray-sphere, ray-cylinder; nearest hit), supersamples colour on an S x S sub-pixel grid and
takes the z-depth (distance along the optical axis) of the pixel-centre ray.

Shapes:
    c2w: (4, 4) float64 camera-to-world; intrinsics: (4,) fx, fy, cx, cy (pixels)
    rgb: (H, W, 3) float32 in [0, 1]; depth: (H, W) float32 metres
"""

from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as onp
import skimage.data
from scipy.spatial.transform import Rotation

SUPERSAMPLE = 2  # colour sub-samples per pixel and axis (anti-aliasing)
_RAYS_PER_CHUNK = 1 << 17  # bounds the working memory of `render` at large sizes
_T_MIN = 1e-6  # hits closer than this (m) along the ray are ignored
_LIGHT = onp.array([0.35, -0.55, 0.76])  # direction towards the distant light (unit)
_AMBIENT = 0.62  # shade = _AMBIENT + (1 - _AMBIENT) * max(0, n . light)
_TEXTURE_BLUR = 0.8  # Gaussian sigma (texels) applied once to every texture (band limit)
_DETAIL_GAIN = 0.5  # albedo *= 1 + _DETAIL_GAIN * (detail - 0.5)
_CLEARANCE = 0.75  # minimum horizontal gap (m) between furniture and any camera position

# scikit-image's bundled images (offline): colour photos, grayscale photos, grayscale textures.
_COLOR_PHOTOS = ("astronaut", "coffee", "chelsea", "rocket", "immunohistochemistry")
_GRAY_PHOTOS = ("camera", "coins", "moon", "text", "clock")
_GRAY_TEXTURES = ("brick", "grass", "gravel")


# ---------------------------------------------------------------------------------------------
# Textures


@functools.lru_cache(maxsize=1)
def texture_bank() -> dict[str, onp.ndarray]:
    """The bundled images as band-limited float32 textures (read-only, loaded once).

    Returns:
        name -> (Ht, Wt, 3) float32 RGB or (Ht, Wt) float32 gray, contrast-stretched to [0, 1]
        (1st/99th percentile) and blurred with sigma `_TEXTURE_BLUR` texels.
    """
    bank = {}
    for name in _COLOR_PHOTOS + _GRAY_PHOTOS + _GRAY_TEXTURES:
        img = onp.asarray(getattr(skimage.data, name)(), onp.float32) / 255.0
        lo, hi = onp.percentile(img, [1.0, 99.0])
        img = onp.clip((img - lo) / max(hi - lo, 1e-3), 0.0, 1.0)
        img = cv2.GaussianBlur(img, (0, 0), _TEXTURE_BLUR, borderType=cv2.BORDER_REFLECT)
        img.setflags(write=False)
        bank[name] = img
    return bank


def _fold(x: onp.ndarray, n: int) -> tuple[onp.ndarray, onp.ndarray, onp.ndarray]:
    """Mirrored tiling of a texel coordinate: bilinear neighbours (M,) i0, i1 and weight of i1.

    Folding x into [-0.5, n - 0.5] (reflection about the texture's edges, period 2n) and clamping
    the neighbour indices equals bilinear interpolation of the mirror-repeated texture.
    """
    y = onp.mod(x + 0.5, 2 * n) - 0.5
    y = onp.where(y > n - 0.5, 2 * n - 1 - y, y)
    y0 = onp.floor(y)
    i0 = y0.astype(onp.int64)
    return onp.maximum(i0, 0), onp.minimum(i0 + 1, n - 1), (y - y0).astype(onp.float32)[:, None]


def sample_texture(tex: onp.ndarray, s: onp.ndarray, t: onp.ndarray) -> onp.ndarray:
    """Bilinear lookup with mirrored tiling; texel centres at integer coordinates.

    Args:
        tex: (Ht, Wt, C) or (Ht, Wt) texture.
        s, t: (M,) column and row coordinates in texels (any range).

    Returns:
        (M, C) or (M,) float32 values.
    """
    h, w = tex.shape[:2]
    flat = tex.reshape(h * w, -1)
    c0, c1, a = _fold(s, w)
    r0, r1, b = _fold(t, h)
    r0, r1 = r0 * w, r1 * w
    top = flat[r0 + c0] * (1 - a) + flat[r0 + c1] * a
    bottom = flat[r1 + c0] * (1 - a) + flat[r1 + c1] * a
    out = top * (1 - b) + bottom * b
    return out if tex.ndim == 3 else out[:, 0]


def _pull(values: onp.ndarray, tex: onp.ndarray, contrast: float) -> onp.ndarray:
    """Texture samples (M, C) or (M,) pulled towards the texture's mean: mean + c (v - mean)."""
    mean = tex.reshape(-1, tex.shape[2]).mean(0) if tex.ndim == 3 else tex.mean()
    return (mean + contrast * (values - mean)).astype(onp.float32)


@dataclasses.dataclass(frozen=True)
class Material:
    """A textured surface: albedo(uv) = tint * base(uv) * (1 + gain * (detail(uv) - 0.5)).

    uv are surface coordinates in metres; texel coordinates = uv * scale + offset.
    """

    texture: str  # base texture name in `texture_bank()`
    scale: float  # base texels per metre
    offset: tuple[float, float]  # base texel offset (s, t)
    tint: tuple[float, float, float]  # RGB multiplier (colours gray textures)
    detail: str  # grayscale detail texture name
    detail_scale: float  # detail texels per metre
    detail_offset: tuple[float, float]
    contrast: float = 1.0  # both textures pulled towards their mean: 1 = as they are, 0 = flat

    def albedo(self, uv: onp.ndarray) -> onp.ndarray:
        """(M, 2) surface coordinates (m) -> (M, 3) float32 albedo in [0, 1]."""
        bank = texture_bank()
        base = sample_texture(
            bank[self.texture],
            uv[:, 0] * self.scale + self.offset[0],
            uv[:, 1] * self.scale + self.offset[1],
        )
        if base.ndim == 1:
            base = base[:, None]
        detail = sample_texture(
            bank[self.detail],
            uv[:, 0] * self.detail_scale + self.detail_offset[0],
            uv[:, 1] * self.detail_scale + self.detail_offset[1],
        )
        if self.contrast != 1.0:
            base = _pull(base, bank[self.texture], self.contrast)
            detail = _pull(detail, bank[self.detail], self.contrast)
        col = (0.08 + 0.84 * base) * onp.asarray(self.tint, onp.float32)
        col = col * (1.0 + _DETAIL_GAIN * (detail[:, None] - 0.5))
        return onp.clip(col, 0.0, 1.0).astype(onp.float32)


# ---------------------------------------------------------------------------------------------
# Primitives: intersect(o, d) -> (t, face); surface(p, face) -> (uv, normal)
#
# Rays share the origin o (3,) and have directions d (3, M) (not normalised, component-major
# for speed); t (M,) is the ray parameter of the nearest hit (inf on a miss) and face (M,) the
# int id of the face hit. `bound` is a bounding sphere (centre (3,), radius) used for culling.


def _yaw_matrix(yaw: float) -> onp.ndarray:
    c, s = onp.cos(yaw), onp.sin(yaw)
    return onp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _inverse(d: onp.ndarray) -> onp.ndarray:
    """1 / d, +-inf for (signed) zeros: slab bounds of axis-parallel rays become +-inf."""
    with onp.errstate(divide="ignore"):
        return 1.0 / d


def _extreme3(x: onp.ndarray, better) -> tuple[onp.ndarray, onp.ndarray]:
    """Row-wise extreme of a (3, M) array: values (M,) and row index (M,) (ties: lower row).

    `better` is onp.less_equal (minimum) or onp.greater_equal (maximum); cheaper than
    argmin/argmax along axis 0.
    """
    a, b, c = x
    ab = better(a, b)
    best_ab = onp.where(ab, a, b)
    first = better(best_ab, c)
    axis = onp.where(first, onp.where(ab, 0, 1), 2)
    return onp.where(first, best_ab, c), axis


def _pick3(x: onp.ndarray, axis: onp.ndarray) -> onp.ndarray:
    """x[axis[i], i] for a (3, M) array and (M,) row indices."""
    return onp.where(axis == 0, x[0], onp.where(axis == 1, x[1], x[2]))


@dataclasses.dataclass(frozen=True, eq=False)
class Box:
    """A box with yaw about z; `inside=True` is the room (rays start inside and hit its walls).

    Faces 2k (-axis k) and 2k + 1 (+axis k), k = 0, 1, 2 in the box frame. uv on a face of axis
    k are the two other box coordinates (metres from the centre; -z last on vertical faces).
    """

    center: onp.ndarray  # (3,)
    half: onp.ndarray  # (3,) half extents
    yaw: float
    materials: tuple[Material, ...]  # (6,) per face
    inside: bool = False

    @functools.cached_property
    def rot(self) -> onp.ndarray:  # (3, 3) box -> world
        return _yaw_matrix(self.yaw)

    @property
    def bound(self) -> tuple[onp.ndarray, float] | None:
        return None if self.inside else (self.center, float(onp.linalg.norm(self.half)))

    def intersect(self, o: onp.ndarray, d: onp.ndarray) -> tuple[onp.ndarray, onp.ndarray]:
        ol = self.rot.T @ (o - self.center)
        dl = d if self.yaw == 0.0 else self.rot.T @ d
        inv = _inverse(dl)
        if self.inside:  # exit point: the nearest far slab bound
            pos = dl > 0
            tmax = (onp.where(pos, self.half[:, None], -self.half[:, None]) - ol[:, None]) * inv
            t, axis = _extreme3(tmax, onp.less_equal)
            face = 2 * axis + _pick3(pos, axis)
            return onp.where(t > _T_MIN, t, onp.inf), face
        t1 = (-self.half - ol)[:, None] * inv
        t2 = (self.half - ol)[:, None] * inv
        near, axis = _extreme3(onp.minimum(t1, t2), onp.greater_equal)
        far = _extreme3(onp.maximum(t1, t2), onp.less_equal)[0]
        hit = (near <= far) & (near > _T_MIN)
        face = 2 * axis + (_pick3(dl, axis) < 0)
        return onp.where(hit, near, onp.inf), face

    def surface(self, p: onp.ndarray, face: int) -> tuple[onp.ndarray, onp.ndarray]:
        q = (p - self.center) @ self.rot
        axis, sign = face // 2, 1.0 if face % 2 else -1.0
        # texture rows run downwards: v = -z on vertical faces keeps photos upright
        uv = q[:, [1, 2]] if axis == 0 else q[:, [0, 2]] if axis == 1 else q[:, [0, 1]]
        if axis < 2:
            uv[:, 1] *= -1.0
        normal = self.rot[:, axis] * (-sign if self.inside else sign)
        return uv, onp.broadcast_to(normal, p.shape)


@dataclasses.dataclass(frozen=True, eq=False)
class Sphere:
    """A sphere; uv = (r * longitude, r * colatitude). One face (0)."""

    center: onp.ndarray  # (3,)
    radius: float
    materials: tuple[Material, ...]  # (1,)

    @property
    def bound(self) -> tuple[onp.ndarray, float]:
        return self.center, self.radius

    def intersect(self, o: onp.ndarray, d: onp.ndarray) -> tuple[onp.ndarray, onp.ndarray]:
        oc = o - self.center
        a = (d * d).sum(axis=0)
        b = oc @ d
        c = oc @ oc - self.radius**2
        disc = b * b - a * c
        root = onp.sqrt(onp.maximum(disc, 0.0))
        t0, t1 = (-b - root) / a, (-b + root) / a
        t = onp.where(t0 > _T_MIN, t0, onp.where(t1 > _T_MIN, t1, onp.inf))
        return onp.where(disc >= 0.0, t, onp.inf), onp.zeros(d.shape[1], onp.int64)

    def surface(self, p: onp.ndarray, face: int) -> tuple[onp.ndarray, onp.ndarray]:
        n = (p - self.center) / self.radius
        lon = onp.arctan2(n[:, 1], n[:, 0])
        colat = onp.arccos(onp.clip(n[:, 2], -1.0, 1.0))
        return self.radius * onp.stack([lon, colat], axis=1), n


@dataclasses.dataclass(frozen=True, eq=False)
class Cylinder:
    """An upright capped cylinder. Faces: 0 side (uv = (r * angle, -z)), 1 bottom, 2 top cap."""

    center: onp.ndarray  # (2,) x, y of the axis
    radius: float
    z0: float
    z1: float
    materials: tuple[Material, ...]  # (3,)

    @property
    def bound(self) -> tuple[onp.ndarray, float]:
        half = (self.z1 - self.z0) / 2
        return onp.array([*self.center, self.z0 + half]), float(onp.hypot(self.radius, half))

    def intersect(self, o: onp.ndarray, d: onp.ndarray) -> tuple[onp.ndarray, onp.ndarray]:
        ox, oy = o[0] - self.center[0], o[1] - self.center[1]
        dx, dy, dz = d
        a = onp.maximum(dx * dx + dy * dy, 1e-300)
        b = ox * dx + oy * dy
        c = ox * ox + oy * oy - self.radius**2
        disc = b * b - a * c
        root = onp.sqrt(onp.maximum(disc, 0.0))
        best = onp.full(d.shape[1], onp.inf)
        face = onp.zeros(d.shape[1], onp.int64)
        for ts in ((-b - root) / a, (-b + root) / a):
            z = o[2] + ts * dz
            ok = (disc >= 0.0) & (ts > _T_MIN) & (z >= self.z0) & (z <= self.z1) & (ts < best)
            best = onp.where(ok, ts, best)
        inv_dz = _inverse(dz)
        for k, zc in ((1, self.z0), (2, self.z1)):
            tc = (zc - o[2]) * inv_dz
            x, y = ox + tc * dx, oy + tc * dy
            ok = (tc > _T_MIN) & (x * x + y * y <= self.radius**2) & (tc < best)
            best = onp.where(ok, tc, best)
            face = onp.where(ok, k, face)
        return best, face

    def surface(self, p: onp.ndarray, face: int) -> tuple[onp.ndarray, onp.ndarray]:
        q = p.copy()
        q[:, :2] -= self.center
        if face == 0:
            n = onp.concatenate([q[:, :2] / self.radius, onp.zeros((len(p), 1))], axis=1)
            uv = onp.stack([self.radius * onp.arctan2(q[:, 1], q[:, 0]), -q[:, 2]], axis=1)
            return uv, n
        n = onp.array([0.0, 0.0, -1.0 if face == 1 else 1.0])
        return q[:, :2], onp.broadcast_to(n, p.shape)


# ---------------------------------------------------------------------------------------------
# Camera path


@dataclasses.dataclass(frozen=True)
class CameraRig:
    """Smooth handheld-like motion: sinusoidal translation about `base`, looking at a wandering
    target, plus a small rotational sway (sums of low-frequency sinusoids).

    Position p(t) = base + sum_k amp[k] * sin(2 pi freq[k] t + phase[k]) (per world axis);
    target l(t) = look + look_amp * sin(2 pi look_freq t + look_phase); orientation = look-at
    (z forward towards l, x right, y down, world z up) times exp(sway(t)) in camera axes.
    """

    base: tuple[float, float, float]  # rest position (m)
    amp: tuple[float, float, float]  # translation amplitudes per world axis (m)
    freq: tuple[float, float, float]  # Hz
    phase: tuple[float, float, float]  # radians
    look: tuple[float, float, float]  # rest look-at target (m)
    look_amp: tuple[float, float, float]
    look_freq: tuple[float, float, float]
    look_phase: tuple[float, float, float]
    sway_amp: tuple[tuple[float, float], ...]  # (3, 2) radians per camera axis and harmonic
    sway_freq: tuple[tuple[float, float], ...]  # (3, 2) Hz
    sway_phase: tuple[tuple[float, float], ...]  # (3, 2) radians

    def envelope(self) -> tuple[onp.ndarray, onp.ndarray]:
        """(3,) lower and (3,) upper corner of the box every camera position lies in."""
        base, amp = onp.asarray(self.base), onp.asarray(self.amp)
        return base - amp, base + amp

    def poses(self, t: onp.ndarray) -> onp.ndarray:
        """(N,) seconds -> (N, 4, 4) float64 camera-to-world."""
        t = onp.asarray(t, onp.float64)[:, None]

        def wave(amp, freq, phase):
            return onp.asarray(amp) * onp.sin(2 * onp.pi * onp.asarray(freq) * t + phase)

        pos = onp.asarray(self.base) + wave(self.amp, self.freq, self.phase)
        target = onp.asarray(self.look) + wave(self.look_amp, self.look_freq, self.look_phase)
        z = target - pos
        z /= onp.linalg.norm(z, axis=1, keepdims=True)
        x = onp.cross(z, onp.array([0.0, 0.0, 1.0]))
        x /= onp.linalg.norm(x, axis=1, keepdims=True)
        y = onp.cross(z, x)
        rot = onp.stack([x, y, z], axis=2)  # columns = camera axes in world
        amp, freq, phase = (
            onp.asarray(a) for a in (self.sway_amp, self.sway_freq, self.sway_phase)
        )
        sway = (amp[None] * onp.sin(2 * onp.pi * freq[None] * t[:, :, None] + phase[None])).sum(-1)
        rot = rot @ Rotation.from_rotvec(sway).as_matrix()
        c2w = onp.tile(onp.eye(4), (len(t), 1, 1))
        c2w[:, :3, :3] = rot
        c2w[:, :3, 3] = pos
        return c2w


def _rig(rng: onp.random.Generator, size: onp.ndarray) -> CameraRig:
    X, Y, _ = size
    amp = (rng.uniform(0.55, 0.75), rng.uniform(0.12, 0.22), rng.uniform(0.03, 0.06))
    base = (
        rng.uniform(-0.15, 0.15) * X,
        -Y / 2 + 0.35 + amp[1] + rng.uniform(0.0, 0.1),
        rng.uniform(1.3, 1.55),
    )
    direction = rng.choice([-1.0, 1.0])  # first lateral move to the left or right
    return CameraRig(
        base=base,
        amp=amp,
        freq=(rng.uniform(0.12, 0.16), rng.uniform(0.15, 0.25), rng.uniform(0.3, 0.45)),
        phase=(
            direction * rng.uniform(-0.35, 0.1) * onp.pi,
            rng.uniform(0, 2 * onp.pi),
            rng.uniform(0, 2 * onp.pi),
        ),
        look=(rng.uniform(-0.3, 0.3), rng.uniform(0.15, 0.35) * Y, rng.uniform(0.7, 0.95)),
        look_amp=(rng.uniform(0.2, 0.35), rng.uniform(0.0, 0.2), rng.uniform(0.05, 0.12)),
        look_freq=(rng.uniform(0.08, 0.14), rng.uniform(0.08, 0.14), rng.uniform(0.1, 0.2)),
        look_phase=tuple(rng.uniform(0, 2 * onp.pi, 3)),
        sway_amp=tuple(map(tuple, onp.deg2rad(rng.uniform([0.3, 0.1], [0.8, 0.3], (3, 2))))),
        sway_freq=tuple(map(tuple, rng.uniform([0.4, 1.0], [0.8, 1.6], (3, 2)))),
        sway_phase=tuple(map(tuple, rng.uniform(0, 2 * onp.pi, (3, 2)))),
    )


# ---------------------------------------------------------------------------------------------
# Scene


def _streams(seed: int) -> dict[str, onp.random.Generator]:
    """Independent generators for the room size, camera path, layout and textures."""
    parts = ("room", "path", "layout", "textures")
    return {p: onp.random.default_rng([seed, k]) for k, p in enumerate(parts)}


def _room_size(rng: onp.random.Generator) -> onp.ndarray:
    return onp.array([rng.uniform(3.8, 4.3), rng.uniform(2.85, 3.25), rng.uniform(2.45, 2.75)])


class _MaterialFactory:
    """Random materials: walls get photos, floor/ceiling tinted textures, furniture anything."""

    def __init__(self, rng: onp.random.Generator):
        self.rng = rng

    def make(self, kind: str) -> Material:
        rng = self.rng
        if kind == "wall":
            names = _COLOR_PHOTOS + _GRAY_PHOTOS
        elif kind == "floor":
            names = _GRAY_TEXTURES + ("coins", "moon")
        else:
            names = _COLOR_PHOTOS + _GRAY_PHOTOS + _GRAY_TEXTURES
        name = str(rng.choice(names))
        gray = texture_bank()[name].ndim == 2
        tint = rng.uniform(0.45, 1.0, 3) if gray else rng.uniform(0.85, 1.0, 3)
        return Material(
            texture=name,
            scale=float(rng.uniform(70.0, 110.0)),
            offset=tuple(rng.uniform(0, 1024, 2)),
            tint=tuple(tint / tint.max()),
            detail=str(rng.choice(_GRAY_TEXTURES)),
            detail_scale=float(rng.uniform(110.0, 160.0)),
            detail_offset=tuple(rng.uniform(0, 1024, 2)),
        )

    def faces(self, kind: str, n: int) -> tuple[Material, ...]:
        return tuple(self.make(kind) for _ in range(n))


def _gap(a_lo, a_hi, b_lo, b_hi) -> float:
    """Distance between two axis-aligned 2-D rectangles (0 when they overlap)."""
    d = onp.maximum(0.0, onp.maximum(onp.asarray(b_lo) - a_hi, onp.asarray(a_lo) - b_hi))
    return float(onp.linalg.norm(d))


def _layout(
    rng: onp.random.Generator, mats: _MaterialFactory, size: onp.ndarray, rig: CameraRig
) -> list:
    """Furniture on the floor, each footprint >= `_CLEARANCE` m from every camera position."""
    X, Y, _ = size
    cam_lo, cam_hi = (e[:2] for e in rig.envelope())
    placed: list[tuple[onp.ndarray, onp.ndarray]] = []  # footprint rectangles (lo, hi)
    prims: list = []

    def place(half_xy, yaw, flush=False, tries=300):
        """Centre (2,) of a free footprint (yawed rectangle), or None; flush = at the far wall."""
        c, s = abs(onp.cos(yaw)), abs(onp.sin(yaw))
        ext = onp.array([c * half_xy[0] + s * half_xy[1], s * half_xy[0] + c * half_xy[1]])
        for _ in range(tries):
            x = rng.uniform(-X / 2 + ext[0] + 0.02, X / 2 - ext[0] - 0.02)
            y = (
                Y / 2 - ext[1] - 0.01
                if flush
                else rng.uniform(-Y / 2 + ext[1], Y / 2 - ext[1] - 0.02)
            )
            lo, hi = onp.array([x, y]) - ext, onp.array([x, y]) + ext
            if _gap(lo, hi, cam_lo, cam_hi) < _CLEARANCE:
                continue
            if any(_gap(lo, hi, a, b) < 0.05 for a, b in placed):
                continue
            placed.append((lo, hi))
            return onp.array([x, y])
        return None

    # Shelf against the far wall (no yaw, so it stays flush).
    half = onp.array([rng.uniform(0.4, 0.6), rng.uniform(0.16, 0.22), rng.uniform(0.7, 0.95)])
    xy = place(half[:2], 0.0, flush=True)
    if xy is not None:
        prims.append(Box(onp.array([*xy, half[2]]), half, 0.0, mats.faces("furniture", 6)))
    # Table: top slab on four legs, with a sphere and a small box on it.
    top = onp.array([rng.uniform(0.45, 0.6), rng.uniform(0.28, 0.36), 0.025])
    height = rng.uniform(0.72, 0.78)
    yaw = rng.uniform(-0.25, 0.25)
    xy = place(top[:2], yaw)
    if xy is not None:
        rot = _yaw_matrix(yaw)
        top_mats, leg_mats = mats.faces("furniture", 6), mats.faces("furniture", 6)
        prims.append(Box(onp.array([*xy, height - top[2]]), top, yaw, top_mats))
        leg = onp.array([0.03, 0.03, (height - 2 * top[2]) / 2])
        for sx in (-1, 1):
            for sy in (-1, 1):
                off = rot @ onp.array([sx * (top[0] - 0.06), sy * (top[1] - 0.06), 0.0])
                prims.append(Box(onp.array([*(xy + off[:2]), leg[2]]), leg, yaw, leg_mats))
        radius = rng.uniform(0.1, 0.15)
        side = rng.choice([-1.0, 1.0])
        off = rot @ onp.array([side * 0.45 * top[0], rng.uniform(-0.3, 0.3) * top[1], 0.0])
        prims.append(
            Sphere(
                onp.array([*(xy + off[:2]), height + radius]), radius, mats.faces("furniture", 1)
            )
        )
        small = rng.uniform(0.06, 0.12, 3)
        off = rot @ onp.array([-side * 0.5 * top[0], 0.0, 0.0])
        small_yaw = yaw + rng.uniform(-0.5, 0.5)
        prims.append(
            Box(
                onp.array([*(xy + off[:2]), height + small[2]]),
                small,
                small_yaw,
                mats.faces("furniture", 6),
            )
        )
    # Boxes on the floor.
    for _ in range(int(rng.integers(2, 4))):
        half = rng.uniform([0.15, 0.15, 0.12], [0.35, 0.3, 0.35])
        yaw = rng.uniform(-0.6, 0.6)
        xy = place(half[:2], yaw)
        if xy is not None:
            prims.append(Box(onp.array([*xy, half[2]]), half, yaw, mats.faces("furniture", 6)))
    # A cylinder (bin / stool) on the floor.
    radius = rng.uniform(0.12, 0.2)
    xy = place(onp.array([radius, radius]), 0.0)
    if xy is not None:
        prims.append(Cylinder(xy, radius, 0.0, rng.uniform(0.4, 0.9), mats.faces("furniture", 3)))
    return prims


@dataclasses.dataclass(frozen=True, eq=False)
class SyntheticScene:
    """The room, its furniture and its camera rig, all deterministic from `seed`."""

    seed: int
    size: onp.ndarray  # (3,) room extents X, Y, Z (m)
    primitives: tuple  # Box | Sphere | Cylinder; primitives[0] is the room
    rig: CameraRig

    @classmethod
    def from_seed(cls, seed: int, room_scale: float = 1.0) -> SyntheticScene:
        """The scene of `seed`; `room_scale` multiplies the floor extents X, Y (the rig, the
        furniture layout and the textures follow; room_scale 1 is the seed's own room)."""
        rngs = _streams(seed)
        size = _room_size(rngs["room"]) * onp.array([room_scale, room_scale, 1.0])
        rig = _rig(rngs["path"], size)
        mats = _MaterialFactory(rngs["textures"])
        room_mats = mats.faces("wall", 4) + mats.faces("floor", 2)  # -x +x -y +y walls, floor, ceil
        room = Box(onp.array([0.0, 0.0, size[2] / 2]), size / 2, 0.0, room_mats, inside=True)
        return cls(seed, size, (room, *_layout(rngs["layout"], mats, size, rig)), rig)

    def with_face_contrast(self, face: int, contrast: float) -> SyntheticScene:
        """This scene with the room's face `face` (0 -x, 1 +x, 2 -y, 3 +y wall, 4 floor,
        5 ceiling) textured at `contrast` (see `Material.contrast`)."""
        room = self.primitives[0]
        mats = list(room.materials)
        mats[face] = dataclasses.replace(mats[face], contrast=float(contrast))
        room = dataclasses.replace(room, materials=tuple(mats))
        return dataclasses.replace(self, primitives=(room, *self.primitives[1:]))

    def camera_path(self, num_frames: int, fps: float) -> tuple[onp.ndarray, onp.ndarray]:
        """(N,) timestamps index / fps and (N, 4, 4) camera-to-world poses."""
        t = onp.arange(num_frames, dtype=onp.float64) / fps
        return t, self.rig.poses(t)

    def cast(
        self, o: onp.ndarray, d: onp.ndarray, candidates=None
    ) -> tuple[onp.ndarray, onp.ndarray, onp.ndarray]:
        """Nearest hit of rays from `o` (3,) along `d` (3, M).

        Args:
            candidates: optional `f(k) -> (m,) ray indices or None (all)`, the rays that may hit
                primitive k (screen-space culling); by default a bounding-sphere test per ray.

        Returns:
            t (M,) ray parameter, prim (M,) primitive index, face (M,) face index.
        """
        m = d.shape[1]
        best = onp.full(m, onp.inf)
        prim = onp.zeros(m, onp.int64)
        face = onp.zeros(m, onp.int64)
        for k, p in enumerate(self.primitives):
            idx = None if p.bound is None or candidates is None else candidates(k)
            if idx is None and p.bound is not None:  # rays passing within the bounding sphere
                oc = p.bound[0] - o
                proj = oc @ d
                far = oc @ oc - p.bound[1] ** 2
                idx = onp.flatnonzero(
                    (proj * proj >= far * (d * d).sum(0)) & ((proj > 0) | (far < 0))
                )
            if idx is None:  # every ray
                t, f = p.intersect(o, d)
                closer = t < best
                best = onp.where(closer, t, best)
                prim = onp.where(closer, k, prim)
                face = onp.where(closer, f, face)
                continue
            if len(idx) == 0:
                continue
            t, f = p.intersect(o, d[:, idx])
            closer = t < best[idx]
            sel = idx[closer]
            best[sel] = t[closer]
            prim[sel] = k
            face[sel] = f[closer]
        return best, prim, face

    def shade(self, o, d, t, prim, face) -> onp.ndarray:
        """(M, 3) float32 colour of the hits of rays `d` (3, M) returned by `cast`."""
        p = o + (t * d).T
        out = onp.empty((len(t), 3), onp.float32)
        key = prim * 8 + face
        order = onp.argsort(key, kind="stable")
        keys, starts = onp.unique(key[order], return_index=True)
        for k, sel in zip(keys, onp.split(order, starts[1:]), strict=True):
            primitive = self.primitives[k // 8]
            uv, n = primitive.surface(p[sel], int(k % 8))
            shade = _AMBIENT + (1.0 - _AMBIENT) * onp.maximum(n @ _LIGHT, 0.0)
            out[sel] = primitive.materials[k % 8].albedo(uv) * shade[:, None].astype(onp.float32)
        return out

    def render(
        self,
        c2w: onp.ndarray,
        intrinsics,
        width: int,
        height: int,
        *,
        supersample: int = SUPERSAMPLE,
    ) -> tuple[onp.ndarray, onp.ndarray]:
        """Ray-cast one view.

        Args:
            c2w: (4, 4) camera-to-world, OpenCV axes; the camera must be inside the room.
            intrinsics: (4,) fx, fy, cx, cy in pixels at this width/height.
            width, height: image size.
            supersample: S; colour is the mean of an S x S sub-pixel grid.

        Returns:
            rgb (H, W, 3) float32 in [0, 1] and depth (H, W) float32 z-depth (m) of the
            pixel-centre rays.
        """
        c2w = onp.asarray(c2w, onp.float64)
        fx, fy, cx, cy = (float(v) for v in intrinsics)
        o, rot = c2w[:3, 3], c2w[:3, :3]
        room = self.primitives[0]
        if onp.any(onp.abs(o - room.center) >= room.half):
            raise ValueError(f"camera centre {o} is outside the room")
        sub = (onp.arange(supersample) + 0.5) / supersample - 0.5
        offsets = onp.stack(onp.meshgrid(sub, sub, indexing="xy"), -1).reshape(-1, 2)
        offsets = onp.concatenate([onp.zeros((1, 2)), offsets])  # (R, 2), centre ray first
        n_rays = len(offsets)
        rgb = onp.empty((height, width, 3), onp.float32)
        depth = onp.empty((height, width), onp.float32)
        rows = max(1, _RAYS_PER_CHUNK // (width * n_rays))
        boxes = [self._pixel_box(p, c2w, (fx, fy, cx, cy), width, height) for p in self.primitives]
        u = onp.arange(width, dtype=onp.float64)
        for r0 in range(0, height, rows):
            v = onp.arange(r0, min(r0 + rows, height), dtype=onp.float64)
            h = len(v)
            # rays ordered (R, h, W): the centre rays form the first h * W columns
            uu = onp.broadcast_to(offsets[:, 0, None, None] + u[None, None, :], (n_rays, h, width))
            vv = onp.broadcast_to(offsets[:, 1, None, None] + v[None, :, None], (n_rays, h, width))
            cam = onp.stack([((uu - cx) / fx).ravel(), ((vv - cy) / fy).ravel()])
            d = rot[:, :2] @ cam + rot[:, 2:]  # camera z = 1, so t is the z-depth

            def candidates(k, r0=r0, h=h):
                if boxes[k] is None:
                    return None
                u0, u1, v0, v1 = boxes[k]
                v0, v1 = max(v0 - r0, 0), min(v1 - r0, h)
                if u0 >= u1 or v0 >= v1:
                    return onp.zeros(0, onp.int64)
                ray = onp.arange(n_rays)[:, None, None] * (h * width)
                pix = onp.arange(v0, v1)[None, :, None] * width + onp.arange(u0, u1)[None, None]
                return (ray + pix).ravel()

            t, prim, face = self.cast(o, d, candidates)
            n = h * width
            depth[r0 : r0 + h] = t[:n].reshape(h, width)
            col = self.shade(o, d[:, n:], t[n:], prim[n:], face[n:])
            rgb[r0 : r0 + h] = col.reshape(n_rays - 1, h, width, 3).mean(0)
        return rgb, depth

    @staticmethod
    def _pixel_box(primitive, c2w, intrinsics, width, height) -> tuple[int, ...] | None:
        """Pixel rectangle (u0, u1, v0, v1) (half-open, 1 px margin) holding the primitive's
        bounding sphere, or None when it reaches behind the camera (or has no bound)."""
        if primitive.bound is None:
            return None
        centre, radius = primitive.bound
        corners = centre + radius * onp.array(
            [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], onp.float64
        )
        pc = (corners - c2w[:3, 3]) @ c2w[:3, :3]
        if pc[:, 2].min() < 1e-3:
            return None
        fx, fy, cx, cy = intrinsics
        us, vs = fx * pc[:, 0] / pc[:, 2] + cx, fy * pc[:, 1] / pc[:, 2] + cy
        u0, u1 = max(int(onp.floor(us.min())) - 1, 0), min(int(onp.ceil(us.max())) + 2, width)
        v0, v1 = max(int(onp.floor(vs.min())) - 1, 0), min(int(onp.ceil(vs.max())) + 2, height)
        return u0, u1, v0, v1


@functools.lru_cache(maxsize=4)
def scene_from_seed(seed: int, room_scale: float = 1.0) -> SyntheticScene:
    """Cached `SyntheticScene.from_seed` (scenes are immutable)."""
    return SyntheticScene.from_seed(seed, room_scale)


def camera_path(seed: int, num_frames: int, fps: float) -> tuple[onp.ndarray, onp.ndarray]:
    """(N,) timestamps (index / fps) and (N, 4, 4) camera-to-world poses of scene `seed`."""
    return scene_from_seed(seed).camera_path(num_frames, fps)
