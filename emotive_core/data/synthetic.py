"""Synthetic driving-like event sequences with exact ground truth (CarlaEvent3D stand-in).

Scene: a pinhole camera (z forward, y down) driving along a circular arc (constant speed
and yaw rate), a textured ground plane, optional building facades on both sides, a far
backdrop plane, and independently moving textured rectangles (vehicles, pedestrians)
facing the camera: oncoming (M < 1), receding (M > 1), crossing (fast lateral motion) and
following. Log intensity is ray cast analytically per pixel at a high internal frame rate
(procedural mip-mapped textures, trilinear lookup, condition-dependent lighting and fog);
events come from `esim.EventSimulator`. Ground truth comes from the geometry: the surface
point seen at a pixel at t0 is moved with its surface and projected at t0 + tau * dt.

World frame = camera frame at t = 0 (metres, seconds; x right, y down, z forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import ndimage

from emotive_core.data.esim import EsimConfig, EventSimulator
from emotive_core.data.labels import occluded_at_end, surface_edges
from emotive_core.data.sample import Sample
from emotive_core.errors import EmotiveError
from emotive_core.events import EVENT_DTYPE, slice_time

X, Y, Z = 0, 1, 2


class SyntheticError(EmotiveError):
    """Bad generator configuration."""


# ----------------------------------------------------------------------------- conditions
@dataclass(frozen=True)
class Condition:
    """Lighting / weather / sensor parameter set of one scene condition.

    illumination: radiance scale (linear, 1 = bright day). texture_contrast: albedo
    modulation in (0, 1). dark_level: additive sensor floor (linear; a high floor relative
    to the illumination flattens log contrast). shading: spread of the per-surface brightness
    (0 = flat lighting). noise_rate_hz: background events per pixel per second.
    contrast / threshold_sigma: ESIM threshold and its mismatch. fog_beta (1/m), fog_level
    (fraction of illumination): radiance -> R exp(-beta d) + fog (1 - exp(-beta d)).
    rain_streaks_hz: rain streaks per second per 10^4 pixels.
    """

    name: str
    illumination: float
    texture_contrast: float
    dark_level: float
    shading: float
    noise_rate_hz: float
    contrast: float = 0.2
    threshold_sigma: float = 0.03
    fog_beta: float = 0.0
    fog_level: float = 0.0
    rain_streaks_hz: float = 0.0


CONDITIONS: dict[str, Condition] = {
    c.name: c
    for c in (
        Condition(
            "day", illumination=1.0, texture_contrast=0.7, dark_level=0.01, shading=0.8, noise_rate_hz=0.05
        ),
        Condition(
            "night",
            illumination=0.04,
            texture_contrast=0.6,
            dark_level=0.012,
            shading=0.5,
            noise_rate_hz=5.0,
            threshold_sigma=0.05,
        ),
        Condition(
            "sunset",
            illumination=0.25,
            texture_contrast=0.55,
            dark_level=0.03,
            shading=0.6,
            noise_rate_hz=0.5,
        ),
        Condition(
            "cloudy", illumination=0.6, texture_contrast=0.5, dark_level=0.01, shading=0.1, noise_rate_hz=0.1
        ),
        Condition(
            "fog",
            illumination=0.8,
            texture_contrast=0.6,
            dark_level=0.01,
            shading=0.4,
            noise_rate_hz=0.05,
            fog_beta=0.06,
            fog_level=0.75,
        ),
        Condition(
            "rain",
            illumination=0.45,
            texture_contrast=0.55,
            dark_level=0.02,
            shading=0.3,
            noise_rate_hz=0.3,
            rain_streaks_hz=150.0,
        ),
    )
}
CONDITION_NAMES: tuple[str, ...] = tuple(CONDITIONS)


def get_condition(name: str) -> Condition:
    """The named condition or SyntheticError listing the known names."""
    try:
        return CONDITIONS[name]
    except KeyError:
        raise SyntheticError(f"condition {name!r} unknown; known: {', '.join(CONDITION_NAMES)}") from None


# ----------------------------------------------------------------------------- config
@dataclass(frozen=True)
class SceneConfig:
    """Generator parameters. Paper resolution is 320 x 960 (CarlaEvent3D); pixel speeds scale
    with the width. Ranges are (low, high) and are sampled uniformly per sequence / object."""

    height: int = 320
    width: int = 960
    hfov_deg: float = 90.0  # CARLA's default camera field of view
    window_us: int = 100_000  # paper: 100 ms per estimate
    render_hz: float = 1000.0
    taus: tuple[float, ...] = (0.25, 0.5, 0.75)
    boundary_px: int = 2  # paper (supp., motion in depth): boundaries masked; width is our choice
    # Flow labels only where the point is still in the image at t0 + dt (KITTI "noc"-like; DSEC
    # has no labels there either). Without it the near road at the bottom edge gives flows of
    # several image widths that no 1/8-resolution cost volume can match (choice, see docs).
    flow_in_frame_only: bool = True
    ego_speed_mps: tuple[float, float] = (0.0, 20.0)
    max_yaw_rad: float = 0.35  # total heading change over a sequence is kept below this
    camera_height_m: tuple[float, float] = (1.2, 1.8)
    wall_prob: float = 0.7
    wall_distance_m: tuple[float, float] = (5.0, 12.0)
    wall_height_m: tuple[float, float] = (4.0, 15.0)
    objects_per_second: float = 3.0
    min_objects: int = 2
    max_objects: int = 12
    min_object_depth_m: float = 1.5
    texture_size: int = 256
    esim_refractory_us: float = 100.0

    def __post_init__(self) -> None:
        if self.height < 8 or self.width < 8:
            raise SyntheticError(
                f"SceneConfig: height and width must be >= 8, got {self.height} x {self.width}"
            )
        if not 10.0 <= self.hfov_deg <= 150.0:
            raise SyntheticError(f"SceneConfig.hfov_deg: must be in [10, 150], got {self.hfov_deg}")
        if self.window_us <= 0:
            raise SyntheticError(f"SceneConfig.window_us: must be positive, got {self.window_us}")
        step = 1e6 / self.render_hz if self.render_hz > 0 else 0.0
        if not (self.render_hz > 0 and step >= 1 and self.window_us % round(step) == 0):
            raise SyntheticError(
                f"SceneConfig.render_hz: {self.render_hz} Hz must give an integer step (us) dividing "
                f"window_us {self.window_us}"
            )
        if any(not 0.0 < t < 1.0 for t in self.taus):
            raise SyntheticError(f"SceneConfig.taus: every tau must be in (0, 1), got {self.taus}")
        if self.texture_size < 16 or self.texture_size & (self.texture_size - 1):
            raise SyntheticError(
                f"SceneConfig.texture_size: must be a power of two >= 16, got {self.texture_size}"
            )

    @property
    def step_us(self) -> int:
        return round(1e6 / self.render_hz)

    @property
    def focal_px(self) -> float:
        return self.width / 2.0 / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def intrinsics(self) -> np.ndarray:
        """float64 [3, 3] K; principal point at the image centre ((W - 1) / 2, (H - 1) / 2)."""
        f = self.focal_px
        return np.array(
            [[f, 0.0, (self.width - 1) / 2.0], [0.0, f, (self.height - 1) / 2.0], [0.0, 0.0, 1.0]]
        )


# ----------------------------------------------------------------------------- textures
class TextureAtlas:
    """Square power-of-two textures [n, S, S] with box-filtered mip levels, wrap addressing and
    trilinear lookup (mip level from the pixel footprint, so distant texture does not alias)."""

    def __init__(self, textures: np.ndarray) -> None:
        tex = np.asarray(textures, dtype=np.float32)
        if tex.ndim != 3 or tex.shape[1] != tex.shape[2] or tex.shape[1] & (tex.shape[1] - 1):
            raise SyntheticError(f"TextureAtlas: expected [n, S, S] with S a power of two, got {tex.shape}")
        self.n_tex, self.size = tex.shape[0], tex.shape[1]
        levels = [tex]
        while levels[-1].shape[1] > 4:
            t = levels[-1]
            n, s = t.shape[0], t.shape[1] // 2
            levels.append(t.reshape(n, s, 2, s, 2).mean(axis=(2, 4)))
        self.n_levels = len(levels)
        self.level_offset = np.cumsum([0] + [lv.size for lv in levels[:-1]]).astype(np.int64)
        self.flat = np.concatenate([lv.ravel() for lv in levels])
        if self.flat.size >= 2**31:
            raise SyntheticError(f"TextureAtlas: {self.flat.size} texels is too many (int32 indices)")
        self._level_offset32 = self.level_offset.astype(np.int32)
        # each texel stored with its right, lower and lower-right neighbours (wrapped), so a
        # bilinear lookup is a single gather of 16 bytes
        quads = [
            np.stack(
                [lv, np.roll(lv, -1, 2), np.roll(lv, -1, 1), np.roll(lv, (-1, -1), (1, 2))], axis=-1
            ).reshape(-1, 4)
            for lv in levels
        ]
        self._quads = np.ascontiguousarray(np.concatenate(quads)).view(np.complex128).ravel()

    def _bilinear(self, tid: np.ndarray, u: np.ndarray, v: np.ndarray, lev: np.ndarray) -> np.ndarray:
        size = np.right_shift(np.int32(self.size), lev)
        scale = np.ldexp(np.float32(1.0), -lev)
        uu = u * scale - np.float32(0.5)
        vv = v * scale - np.float32(0.5)
        iu = np.floor(uu)
        iv = np.floor(vv)
        fu = uu - iu
        fv = vv - iv
        mask = size - 1
        idx = self._level_offset32[lev] + tid * (size * size) + (iv.astype(np.int32) & mask) * size
        idx += iu.astype(np.int32) & mask
        q = self._quads[idx].view(np.float32).reshape(-1, 4)  # one 16-byte gather: the 2 x 2 texels
        top = q[:, 0] + fu * (q[:, 1] - q[:, 0])
        bot = q[:, 2] + fu * (q[:, 3] - q[:, 2])
        return top + fv * (bot - top)

    def sample(self, tid: np.ndarray, u: np.ndarray, v: np.ndarray, level: np.ndarray) -> np.ndarray:
        """float32 values [M] at level-0 texel coordinates (u, v) [M] of textures `tid` [M] (int32),
        trilinear between mip levels `level` [M] (0 = full resolution, clipped to the range)."""
        u = np.asarray(u, dtype=np.float32)
        v = np.asarray(v, dtype=np.float32)
        tid = np.asarray(tid, dtype=np.int32)
        lev = np.clip(np.asarray(level, dtype=np.float32), 0.0, self.n_levels - 1.0)
        if self.n_levels == 1:
            return self._bilinear(tid, u, v, np.zeros(u.shape, np.int32))
        l0 = np.minimum(lev.astype(np.int32), self.n_levels - 2)
        w = lev - l0
        a = self._bilinear(tid, u, v, l0)
        b = self._bilinear(tid, u, v, l0 + 1)
        return a + w * (b - a)


def _noise(
    rng: np.random.Generator, size: int, sigmas: tuple[float, ...], weights: tuple[float, ...]
) -> np.ndarray:
    out = np.zeros((size, size))
    for s, w in zip(sigmas, weights, strict=True):
        layer = ndimage.gaussian_filter(rng.standard_normal((size, size)), s, mode="wrap")
        out += w * layer / (layer.std() + 1e-12)
    return out


def _blocks(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    grid = rng.uniform(-1.0, 1.0, (cells, cells))
    return np.kron(grid, np.ones((size // cells, size // cells)))


def make_texture(rng: np.random.Generator, size: int, kind: str) -> np.ndarray:
    """A tileable texture [size, size] in [-1, 1]: kind in ground, facade, object, far."""
    if kind == "ground":
        t = _noise(rng, size, (1.0, 3.0, 10.0), (0.6, 0.5, 0.5))
        dash = (np.arange(size) % (size // 2)) < size // 4  # dashed lane line along v (the z axis)
        col = size // 2 + rng.integers(-size // 8, size // 8)
        t[:, col - 2 : col + 2] += np.where(dash[:, None], 3.0, 0.0)
    elif kind == "facade":
        t = 1.2 * _blocks(rng, size, int(rng.choice([8, 16]))) + 0.5 * _noise(
            rng, size, (1.0, 4.0), (0.5, 0.5)
        )
        t = ndimage.gaussian_filter(t, 0.7, mode="wrap")
    elif kind == "object":
        t = 1.0 * _blocks(rng, size, int(rng.choice([4, 8, 16]))) + 0.7 * _noise(
            rng, size, (1.0, 3.0), (0.6, 0.4)
        )
        t = ndimage.gaussian_filter(t, 0.7, mode="wrap")
    elif kind == "far":
        t = _noise(rng, size, (2.0, 8.0, 24.0), (0.3, 0.5, 0.6))
    else:
        raise SyntheticError(f"make_texture: unknown kind {kind!r} (ground, facade, object, far)")
    t = t / (np.abs(t).max() + 1e-12)
    return np.tanh(2.0 * t).astype(np.float32) / np.float32(np.tanh(2.0))


# ----------------------------------------------------------------------------- scene
@dataclass(frozen=True)
class EgoMotion:
    """Camera motion: constant forward speed (m/s) along the heading, constant yaw rate (rad/s,
    positive turns right, towards +x). Pose at t: centre C(t) [3] and yaw psi(t)."""

    speed_mps: float = 0.0
    yaw_rate_rps: float = 0.0

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(C [T, 3] metres, psi [T] radians) at times t [T] (seconds)."""
        t = np.asarray(t, dtype=np.float64)
        w, v = self.yaw_rate_rps, self.speed_mps
        psi = w * t
        c = np.zeros(t.shape + (3,))
        if abs(w) < 1e-9:
            c[..., Z] = v * t
        else:
            c[..., X] = v / w * (1.0 - np.cos(psi))
            c[..., Z] = v / w * np.sin(psi)
        return c, psi

    def velocity(self, t: float) -> np.ndarray:
        """World velocity [3] of the camera centre at time t (m/s)."""
        psi = self.yaw_rate_rps * t
        return self.speed_mps * np.array([math.sin(psi), 0.0, math.cos(psi)])


@dataclass(frozen=True)
class Surface:
    """A textured plane `P[normal_axis] = origin[normal_axis] + velocity[normal_axis] t` (world, m),
    optionally bounded: local (u, v) = (P - origin(t)) along (u_axis, v_axis) must lie in
    bounds = (u_min, u_max, v_min, v_max) (m; +-inf = unbounded). Its texture moves with it."""

    normal_axis: int
    u_axis: int
    v_axis: int
    origin: tuple[float, float, float]
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bounds: tuple[float, float, float, float] = (-math.inf, math.inf, -math.inf, math.inf)
    texture: int = 0
    texel_m: float = 0.05
    brightness: float = 1.0
    instance: int = 0
    kind: str = "static"


@dataclass
class Scene:
    """Everything needed to render and label one sequence."""

    config: SceneConfig
    condition: Condition
    ego: EgoMotion
    surfaces: list[Surface]
    atlas: TextureAtlas
    duration_us: int

    def __post_init__(self) -> None:
        cfg = self.config
        k = cfg.intrinsics
        self.f, self.cx, self.cy = float(k[0, 0]), float(k[0, 2]), float(k[1, 2])
        xs, ys = np.meshgrid(np.arange(cfg.width, dtype=np.float64), np.arange(cfg.height, dtype=np.float64))
        self.px, self.py = xs.ravel(), ys.ravel()
        self.ray_x = (self.px - self.cx) / self.f
        self.ray_y = (self.py - self.cy) / self.f
        self.ray_norm2 = self.ray_x**2 + self.ray_y**2 + 1.0
        s = self.surfaces
        self._origin = np.array([sf.origin for sf in s], dtype=np.float64)
        self._vel = np.array([sf.velocity for sf in s], dtype=np.float64)
        self._axes = np.array([[sf.normal_axis, sf.u_axis, sf.v_axis] for sf in s], dtype=np.int64)
        self._tex = np.array([sf.texture for sf in s], dtype=np.int64)
        self._texel = np.array([sf.texel_m for sf in s], dtype=np.float64)
        self._bright = np.array([sf.brightness for sf in s], dtype=np.float32)
        self._inst = np.array([sf.instance for sf in s], dtype=np.int32)
        # float32 lookup tables for the renderer; the extra last entry serves sid = -1 (no hit)
        self._tex32 = np.append(self._tex, 0).astype(np.int32)
        self._texel32 = np.append(self._texel, 1.0).astype(np.float32)
        shade = 1.0 - self.condition.shading * (1.0 - np.append(self._bright, 1.0))
        self._shade32 = shade.astype(np.float32)

    # -- geometry
    def intersect(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Nearest surface per pixel at times t_s [T] (s).

        Returns sid int64 [T, N] (surface index, -1 = none), lam float64 [T, N] (camera z-depth,
        m; inf where none), P float64 [3, T, N] world hit points, d float64 [3, T, N] world ray
        directions (camera-frame ray (x', y', 1) rotated by the yaw).
        """
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        c, psi = self.ego.pose(t)
        cs, sn = np.cos(psi)[:, None], np.sin(psi)[:, None]
        d = np.empty((3, t.size, self.px.size))
        d[X] = cs * self.ray_x + sn
        d[Y] = self.ray_y
        d[Z] = -sn * self.ray_x + cs
        best = np.full((t.size, self.px.size), np.inf)
        sid = np.full(best.shape, -1, dtype=np.int64)
        near = 0.05
        with np.errstate(divide="ignore", invalid="ignore"):
            for k, sf in enumerate(self.surfaces):
                a = sf.normal_axis
                org = self._origin[k][:, None] + self._vel[k][:, None] * t[None, :]  # [3, T]
                lam = (org[a] - c[:, a])[:, None] / d[a]
                hit = (lam > near) & (lam < best)
                lo_u, hi_u, lo_v, hi_v = sf.bounds
                if math.isfinite(lo_u) or math.isfinite(hi_u):
                    pu = c[:, sf.u_axis][:, None] + lam * d[sf.u_axis] - org[sf.u_axis][:, None]
                    hit &= (pu >= lo_u) & (pu < hi_u)
                if math.isfinite(lo_v) or math.isfinite(hi_v):
                    pv = c[:, sf.v_axis][:, None] + lam * d[sf.v_axis] - org[sf.v_axis][:, None]
                    hit &= (pv >= lo_v) & (pv < hi_v)
                best = np.where(hit, lam, best)
                sid = np.where(hit, k, sid)
        p = c.T[:, :, None] + best[None] * d
        return sid, best, p, d

    # -- rendering
    def _surface_box(self, k: int, t: np.ndarray) -> tuple[int, int, int, int] | None:
        """Pixel rows/cols (r0, r1, c0, c1) that bounded surface k can cover at times t [T] (s):
        the box of its projected corners; the whole image when it straddles the camera plane;
        None when it is behind the camera or out of view."""
        sf = self.surfaces[k]
        h, w = self.config.height, self.config.width
        u0, u1, v0, v1 = sf.bounds
        if not all(math.isfinite(b) for b in sf.bounds):
            return 0, h, 0, w
        c, psi = self.ego.pose(t)
        org = self._origin[k][None, :] + self._vel[k][None, :] * t[:, None]  # [T, 3]
        pw = np.repeat(org[:, None, :], 4, axis=1)  # [T, 4, 3]
        pw[:, :, sf.u_axis] += np.array([u0, u0, u1, u1])
        pw[:, :, sf.v_axis] += np.array([v0, v1, v0, v1])
        rel = pw - c[:, None, :]
        cs, sn = np.cos(psi)[:, None], np.sin(psi)[:, None]
        zc = sn * rel[..., X] + cs * rel[..., Z]
        if (zc <= 0.05).all():
            return None
        if (zc <= 0.05).any():
            return 0, h, 0, w
        xp = self.f * (cs * rel[..., X] - sn * rel[..., Z]) / zc + self.cx
        yp = self.f * rel[..., Y] / zc + self.cy
        c0, c1 = max(0, math.floor(xp.min()) - 1), min(w, math.ceil(xp.max()) + 2)
        r0, r1 = max(0, math.floor(yp.min()) - 1), min(h, math.ceil(yp.max()) + 2)
        if c0 >= c1 or r0 >= r1:
            return None
        return r0, r1, c0, c1

    def render_log(self, t_s: np.ndarray) -> np.ndarray:
        """float32 [T, H, W] log intensity at times t_s [T] (s) (float32 ray casting)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        cfg, cond = self.config, self.condition
        h, w, n_t = cfg.height, cfg.width, t.size
        f32 = np.float32
        c, psi = self.ego.pose(t)
        cs = np.cos(psi).astype(f32)[:, None, None]
        sn = np.sin(psi).astype(f32)[:, None, None]
        rx = self.ray_x.reshape(h, w).astype(f32)
        ry = self.ray_y.reshape(h, w).astype(f32)
        dirs = (cs * rx + sn, np.broadcast_to(ry, (n_t, h, w)), -sn * rx + cs)
        best = np.full((n_t, h, w), np.inf, f32)
        sid = np.full((n_t, h, w), -1, np.int16)
        tu = np.zeros((n_t, h, w), f32)
        tv = np.zeros((n_t, h, w), f32)
        dn = np.ones((n_t, h, w), f32)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for k, sf in enumerate(self.surfaces):
                box = self._surface_box(k, t)
                if box is None:
                    continue
                r0, r1, c0, c1 = box
                sl = (slice(None), slice(r0, r1), slice(c0, c1))
                org = self._origin[k][None, :] + self._vel[k][None, :] * t[:, None]  # [T, 3]
                off = (c - org).astype(f32)[:, :, None, None]  # camera centre minus surface origin
                da = dirs[sf.normal_axis][sl]
                lam = -off[:, sf.normal_axis] / da
                hit = (lam > 0.05) & (lam < best[sl])
                pu = off[:, sf.u_axis] + lam * dirs[sf.u_axis][sl]
                pv = off[:, sf.v_axis] + lam * dirs[sf.v_axis][sl]
                lo_u, hi_u, lo_v, hi_v = sf.bounds
                if math.isfinite(lo_u) or math.isfinite(hi_u):
                    hit &= (pu >= lo_u) & (pu < hi_u)
                if math.isfinite(lo_v) or math.isfinite(hi_v):
                    hit &= (pv >= lo_v) & (pv < hi_v)
                inv = f32(1.0 / sf.texel_m)
                np.copyto(best[sl], lam, where=hit)
                np.copyto(sid[sl], k, where=hit)
                np.copyto(tu[sl], pu * inv, where=hit)
                np.copyto(tv[sl], pv * inv, where=hit)
                np.copyto(dn[sl], np.abs(da), where=hit)
            hit = sid >= 0
            lam = np.where(hit, best, f32(1e6))
            norm2 = self.ray_norm2.reshape(h, w).astype(f32)
            # mip level = log2(pixel footprint on the surface / texel size)
            level = np.log2(lam * (norm2 / f32(self.f)) / (np.maximum(dn, f32(1e-6)) * self._texel32[sid]))
        tex = self.atlas.sample(self._tex32[sid].ravel(), tu.ravel(), tv.ravel(), level.ravel()).reshape(
            n_t, h, w
        )
        radiance = (f32(cond.illumination) * self._shade32[sid]) * (
            f32(0.5) + f32(0.5 * cond.texture_contrast) * tex
        )
        if cond.fog_beta > 0:
            trans = np.exp(f32(-cond.fog_beta) * lam * np.sqrt(norm2))
            radiance = radiance * trans + f32(cond.fog_level * cond.illumination) * (f32(1.0) - trans)
        radiance = np.where(hit, radiance, f32(cond.illumination * 0.9))
        return np.log(radiance + f32(cond.dark_level))

    # -- ground truth
    def camera_coords(self, p_world: np.ndarray, t: float) -> np.ndarray:
        """Camera-frame coordinates [3, ...] at time t (s) of world points [3, ...]."""
        c, psi = self.ego.pose(np.array([t]))
        cs, sn = math.cos(psi[0]), math.sin(psi[0])
        rel = p_world - c[0].reshape((3,) + (1,) * (p_world.ndim - 1))
        return np.stack([cs * rel[X] - sn * rel[Z], rel[Y], sn * rel[X] + cs * rel[Z]])

    def ground_truth(self, t0_us: int) -> dict[str, object]:
        """Exact labels for the window [t0, t0 + window) (see Sample for names, shapes, units)."""
        cfg = self.config
        h, w = cfg.height, cfg.width
        t0 = t0_us * 1e-6
        dt = cfg.window_us * 1e-6
        sid, lam, p, _ = self.intersect(np.array([t0]))
        sid, lam, p = sid[0], lam[0], p[:, 0]
        hit = sid >= 0
        s = np.where(hit, sid, 0)
        vel = self._vel[s].T  # [3, N]

        def flow_at(tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            pc = self.camera_coords(p + vel * (tau * dt), t0 + tau * dt)
            ok = hit & (pc[Z] > 0.05)
            with np.errstate(divide="ignore", invalid="ignore"):
                u = self.f * pc[X] / pc[Z] + self.cx - self.px
                v = self.f * pc[Y] / pc[Z] + self.cy - self.py
            flow = np.stack([np.where(ok, u, 0.0), np.where(ok, v, 0.0)]).astype(np.float32).reshape(2, h, w)
            return flow, ok.reshape(h, w), pc[Z]

        flow, valid, z1 = flow_at(1.0)
        flow_at_taus = {float(tau): flow_at(tau)[:2] for tau in cfg.taus}
        with np.errstate(divide="ignore", invalid="ignore"):
            mid = np.where(valid.ravel(), z1 / lam, 1.0).astype(np.float32).reshape(h, w)
        sid_map = np.where(hit, sid, -1).reshape(h, w)
        edge = surface_edges(sid_map, cfg.boundary_px)  # labels.py: the paper's boundary masking
        sid1 = self.intersect(np.array([t0 + dt]))[0][0].reshape(h, w)
        occluded = occluded_at_end(sid_map, sid1, flow, valid)
        if cfg.flow_in_frame_only:
            valid = inside_frame(flow, valid)
        mid_valid = valid & ~edge & ~occluded & np.isfinite(mid) & (mid > 0)
        depth = np.where(hit, lam, 0.0).astype(np.float32).reshape(h, w)
        instance = np.where(hit, self._inst[s], 0).astype(np.int32).reshape(h, w)
        return {
            "flow": flow,
            "flow_valid": valid,
            "flow_at": flow_at_taus,
            "mid": mid,
            "mid_valid": mid_valid,
            "depth": depth,
            "instance": instance,
        }


def inside_frame(flow: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """`valid` [H, W] restricted to pixels whose flow [2, H, W] (px) lands inside the image."""
    h, w = valid.shape
    xs = np.arange(w, dtype=np.float32)[None, :] + flow[0]
    ys = np.arange(h, dtype=np.float32)[:, None] + flow[1]
    return valid & (xs >= 0) & (xs <= w - 1) & (ys >= 0) & (ys <= h - 1)


def _rot(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _object_ok(ego: EgoMotion, sf: Surface, duration_s: float, cfg: SceneConfig) -> bool:
    """False when the rectangle comes closer than min_object_depth_m while it overlaps the view cone."""
    t = np.arange(0.0, duration_s + 1e-9, 0.005)
    c, psi = ego.pose(t)
    u0, u1, v0, v1 = sf.bounds
    pw = np.repeat(
        (np.asarray(sf.origin)[None, :] + np.asarray(sf.velocity)[None, :] * t[:, None])[:, None, :], 4, 1
    )
    pw[:, :, sf.u_axis] += np.array([u0, u0, u1, u1])
    pw[:, :, sf.v_axis] += np.array([v0, v1, v0, v1])
    rel = pw - c[:, None, :]
    cs, sn = np.cos(psi)[:, None], np.sin(psi)[:, None]
    zc = sn * rel[..., X] + cs * rel[..., Z]  # [T, 4]
    xc = cs * rel[..., X] - sn * rel[..., Z]
    half = np.maximum(zc.max(axis=1), 0.0) * math.tan(math.radians(cfg.hfov_deg) / 2.0) * 1.1 + 0.3
    overlaps = (xc.max(axis=1) > -half) & (xc.min(axis=1) < half)
    return not bool(np.any((zc.min(axis=1) < cfg.min_object_depth_m) & overlaps))


def _sample_object(
    rng: np.random.Generator,
    ego: EgoMotion,
    cfg: SceneConfig,
    duration_s: float,
    road_half: tuple[float, float],
    index: int,
    texture: int,
) -> Surface | None:
    kind = str(rng.choice(["oncoming", "receding", "crossing", "following"], p=[0.3, 0.25, 0.25, 0.2]))
    tan_h = math.tan(math.radians(cfg.hfov_deg) / 2.0)
    if kind == "crossing" and rng.random() < 0.35:
        half_w, half_h = rng.uniform(0.25, 0.4), rng.uniform(0.8, 0.95)  # pedestrian / cyclist
    else:
        half_w, half_h = rng.uniform(0.8, 2.2), rng.uniform(0.6, 1.6)  # car / van / truck front
    if kind == "oncoming":
        z, x = rng.uniform(6.0, 35.0), rng.choice([-1.0, 1.0]) * rng.uniform(2.5, 6.0)
        vrel = np.array([0.0, 0.0, -rng.uniform(8.0, 35.0)])
    elif kind == "receding":
        z, x = rng.uniform(3.0, 12.0), rng.choice([-1.0, 1.0]) * rng.uniform(2.5, 5.0)  # overtaking
        vrel = np.array([0.0, 0.0, rng.uniform(3.0, min(6.0 * z, 30.0))])  # M over 100 ms up to 1.6
    elif kind == "crossing":
        z, x = rng.uniform(5.0, 30.0), rng.uniform(-1.0, 1.0) * 6.0
        vrel = np.array([rng.choice([-1.0, 1.0]) * rng.uniform(2.0, 22.0), 0.0, rng.uniform(-3.0, 3.0)])
    else:
        z, x = rng.uniform(5.0, 40.0), rng.uniform(-3.5, 3.5)
        vrel = np.array([rng.uniform(-1.0, 1.0), 0.0, rng.uniform(-4.0, 4.0)])
    x = float(np.clip(x, -0.9 * z * tan_h, 0.9 * z * tan_h))
    x = float(np.clip(x, -road_half[0] + half_w + 0.2, road_half[1] - half_w - 0.2))
    t_c = rng.uniform(0.0, duration_s)
    cam_h = 0.0  # filled by the caller through the y of the origin
    c, psi = ego.pose(np.array([t_c]))
    rot = _rot(float(psi[0]))
    p_cam = np.array([x, cam_h, z])
    p_w = c[0] + rot @ p_cam
    v_w = rot @ vrel + ego.velocity(t_c)
    origin = p_w - v_w * t_c  # position at t = 0
    return Surface(
        normal_axis=Z,
        u_axis=X,
        v_axis=Y,
        origin=(float(origin[X]), 0.0, float(origin[Z])),
        velocity=(float(v_w[X]), 0.0, float(v_w[Z])),
        bounds=(-half_w, half_w, -half_h, half_h),
        texture=texture,
        texel_m=0.02,
        brightness=float(rng.uniform(0.3, 1.0)),
        instance=index,
        kind=kind,
    )


def sample_scene(
    config: SceneConfig,
    condition: Condition | str,
    duration_us: int,
    rng: np.random.Generator,
    *,
    ego: EgoMotion | None = None,
) -> Scene:
    """Draw a random driving scene lasting `duration_us` (ego motion, facades, objects, textures)."""
    cond = get_condition(condition) if isinstance(condition, str) else condition
    duration_s = duration_us * 1e-6
    if ego is None:
        speed = rng.uniform(*config.ego_speed_mps)
        max_rate = config.max_yaw_rad / max(duration_s, 1e-6)
        ego = EgoMotion(
            speed_mps=float(speed), yaw_rate_rps=float(rng.uniform(-1.0, 1.0) * min(max_rate, 0.3))
        )
    cam_h = float(rng.uniform(*config.camera_height_m))
    c_end, _ = ego.pose(np.linspace(0.0, duration_s, 64))
    drift_l, drift_r = max(0.0, -c_end[:, X].min()), max(0.0, c_end[:, X].max())
    size = config.texture_size
    textures = [make_texture(rng, size, "far"), make_texture(rng, size, "ground")]
    far_z = float(c_end[:, Z].max() + rng.uniform(150.0, 300.0))
    surfaces = [
        Surface(
            normal_axis=Z,
            u_axis=X,
            v_axis=Y,
            origin=(0.0, 0.0, far_z),
            texture=0,
            texel_m=1.0,
            brightness=float(rng.uniform(0.8, 1.0)),
            kind="far",
        ),
        Surface(
            normal_axis=Y,
            u_axis=X,
            v_axis=Z,
            origin=(0.0, cam_h, 0.0),
            texture=1,
            texel_m=0.04,
            brightness=float(rng.uniform(0.4, 0.7)),
            kind="ground",
        ),
    ]
    road_half = [8.0, 8.0]
    for side, drift in ((-1.0, drift_l), (1.0, drift_r)):
        if rng.random() < config.wall_prob:
            dist = max(float(rng.uniform(*config.wall_distance_m)), drift + 3.0)
            height = float(rng.uniform(*config.wall_height_m))
            textures.append(make_texture(rng, size, "facade"))
            surfaces.append(
                Surface(
                    normal_axis=X,
                    u_axis=Z,
                    v_axis=Y,
                    origin=(side * dist, cam_h, 0.0),
                    bounds=(-math.inf, math.inf, -height, 0.0),
                    texture=len(textures) - 1,
                    texel_m=0.05,
                    brightness=float(rng.uniform(0.3, 1.0)),
                    kind="facade",
                )
            )
            road_half[0 if side < 0 else 1] = dist
    n_obj = int(
        np.clip(rng.poisson(config.objects_per_second * duration_s), config.min_objects, config.max_objects)
    )
    placed = 0
    for _ in range(n_obj * 8):
        if placed == n_obj:
            break
        obj = _sample_object(
            rng, ego, config, duration_s, (road_half[0], road_half[1]), placed + 1, len(textures)
        )
        if obj is None:
            continue
        half_h = obj.bounds[3]
        obj = replace(obj, origin=(obj.origin[X], cam_h - half_h, obj.origin[Z]))  # standing on the ground
        if not _object_ok(ego, obj, duration_s, config):
            continue
        textures.append(make_texture(rng, size, "object"))
        surfaces.append(obj)
        placed += 1
    return Scene(config, cond, ego, surfaces, TextureAtlas(np.stack(textures)), int(duration_us))


# ----------------------------------------------------------------------------- sequences
def rain_streaks(
    sensor_size: tuple[int, int],
    t_start_us: int,
    t_end_us: int,
    rate_per_1e4_px_hz: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Rain streak noise: short, fast, nearly vertical bright streaks; each crossed pixel fires ON
    then, about 1 ms later, OFF. Sorted EVENT_DTYPE."""
    h, w = sensor_size
    mean = rate_per_1e4_px_hz * h * w / 1e4 * (t_end_us - t_start_us) * 1e-6
    n = int(rng.poisson(mean)) if mean > 0 else 0
    scale = w / 960.0
    xs, ys, ts, ps = [], [], [], []
    for _ in range(n):
        length = max(3, int(rng.uniform(8.0, 30.0) * scale))
        ang = math.pi / 2 + rng.normal(0.0, 0.15)
        speed = rng.uniform(3.0, 8.0) * max(scale, 0.1)  # px per ms
        x0, y0 = rng.uniform(0, w), rng.uniform(-0.2 * h, h)
        t_s = rng.uniform(t_start_us, t_end_us)
        k = np.arange(length)
        x = np.rint(x0 + k * math.cos(ang)).astype(np.int64)
        y = np.rint(y0 + k * math.sin(ang)).astype(np.int64)
        t_on = t_s + k / speed * 1000.0
        dur = rng.uniform(500.0, 1500.0)
        ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
        for tt, pol in ((t_on, 1), (t_on + dur, 0)):
            keep = ok & (tt < t_end_us)
            xs.append(x[keep])
            ys.append(y[keep])
            ts.append(np.floor(tt[keep]).astype(np.int64))
            ps.append(np.full(int(keep.sum()), pol, dtype=np.int8))
    out = np.empty(sum(a.size for a in xs), dtype=EVENT_DTYPE)
    if out.size:
        out["x"], out["y"] = np.concatenate(xs), np.concatenate(ys)
        out["t"], out["p"] = np.concatenate(ts), np.concatenate(ps)
        out = out[np.argsort(out["t"], kind="stable")]
    return out


@dataclass
class SampleLabels:
    """Ground truth of one sample (see Sample for names, shapes and units)."""

    t_start_us: int
    flow: np.ndarray
    flow_valid: np.ndarray
    flow_at: dict[float, tuple[np.ndarray, np.ndarray]]
    mid: np.ndarray
    mid_valid: np.ndarray
    depth: np.ndarray
    instance: np.ndarray


@dataclass
class SyntheticSequence:
    """One generated sequence: all events over [0, duration_us) and the per-sample labels."""

    name: str
    condition: str
    sensor_size: tuple[int, int]
    K: np.ndarray
    window_us: int
    duration_us: int
    events: np.ndarray
    labels: list[SampleLabels]
    metadata: dict[str, object] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.labels)

    def sample(self, index: int) -> Sample:
        """Sample `index` with its two event windows cut from the sequence's events."""
        lab = self.labels[index]
        t0, dt = lab.t_start_us, self.window_us
        return Sample(
            events_prev=slice_time(self.events, t0 - dt, t0, assume_sorted=True).copy(),
            events_curr=slice_time(self.events, t0, t0 + dt, assume_sorted=True).copy(),
            sensor_size=self.sensor_size,
            t_start_us=t0,
            window_us=dt,
            flow=lab.flow,
            flow_valid=lab.flow_valid,
            flow_at=lab.flow_at,
            mid=lab.mid,
            mid_valid=lab.mid_valid,
            depth=lab.depth,
            K=self.K.copy(),
            instance=lab.instance,
            condition=self.condition,
            sequence=self.name,
            index=index,
        )


def simulate_scene_events(
    scene: Scene, rng: np.random.Generator, *, chunk_pixels: int = 200_000, esim: EsimConfig | None = None
) -> np.ndarray:
    """Render `scene` at config.render_hz over [0, duration_us] and run ESIM (`esim`, default: the
    condition's); add its noise and the rain streaks. Sorted EVENT_DTYPE events in [0, duration_us)."""
    cfg, cond = scene.config, scene.condition
    esim = esim or EsimConfig(
        contrast_pos=cond.contrast,
        contrast_neg=cond.contrast,
        threshold_sigma=cond.threshold_sigma,
        refractory_us=cfg.esim_refractory_us,
        noise_rate_hz=cond.noise_rate_hz,
    )
    sim = EventSimulator((cfg.height, cfg.width), esim, rng)
    times_us = np.arange(0, scene.duration_us + 1, cfg.step_us, dtype=np.int64)
    per_chunk = max(1, chunk_pixels // (cfg.height * cfg.width))
    parts = []
    first = True
    for start in range(0, times_us.size, per_chunk):
        tc = times_us[start : start + per_chunk]
        frames = scene.render_log(tc * 1e-6)
        for i, t in enumerate(tc):
            if first:
                sim.reset(frames[i], float(t))
                first = False
            else:
                parts.append(sim.step(frames[i], float(t)))
    parts.append(sim.noise(0, scene.duration_us))
    if cond.rain_streaks_hz > 0:
        parts.append(rain_streaks((cfg.height, cfg.width), 0, scene.duration_us, cond.rain_streaks_hz, rng))
    events = np.concatenate(parts)
    events = events[np.argsort(events["t"], kind="stable")]
    return events[events["t"] < scene.duration_us]


def generate_sequence(
    config: SceneConfig,
    condition: str,
    n_samples: int,
    seed: int | np.random.SeedSequence,
    name: str = "seq",
    *,
    scene: Scene | None = None,
    esim: EsimConfig | None = None,
) -> SyntheticSequence:
    """Generate one sequence of `n_samples` consecutive windows (sample i starts at (i + 1) * window_us,
    so its previous window is [i * window_us, (i + 1) * window_us)). Deterministic per seed."""
    if n_samples < 1:
        raise SyntheticError(f"generate_sequence: n_samples must be >= 1, got {n_samples}")
    cond = get_condition(condition)
    rng = np.random.default_rng(seed)
    duration = (n_samples + 1) * config.window_us
    if scene is None:
        scene = sample_scene(config, cond, duration, rng)
    events = simulate_scene_events(scene, rng, esim=esim)
    labels = []
    for i in range(n_samples):
        t0 = (i + 1) * config.window_us
        gt = scene.ground_truth(t0)
        labels.append(SampleLabels(t_start_us=t0, **gt))  # type: ignore[arg-type]
    meta: dict[str, object] = {
        "ego_speed_mps": scene.ego.speed_mps,
        "ego_yaw_rate_rps": scene.ego.yaw_rate_rps,
        "objects": [
            {
                "kind": s.kind,
                "instance": s.instance,
                "velocity_mps": list(s.velocity),
                "half_size_m": [s.bounds[1], s.bounds[3]],
            }
            for s in scene.surfaces
            if s.instance > 0
        ],
        "render_hz": config.render_hz,
        "focal_px": config.focal_px,
    }
    return SyntheticSequence(
        name=name,
        condition=cond.name,
        sensor_size=(config.height, config.width),
        K=config.intrinsics,
        window_us=config.window_us,
        duration_us=duration,
        events=events,
        labels=labels,
        metadata=meta,
    )
