"""Layered synthetic scenes: textured planes in 3D, each with its own rigid motion, over a moving
camera (AutoFlow / FlyingChairs-style layered motion, with depth), with exact ground truth.

A `LayeredScene` is a camera and a list of bounded textured `Plane`s, each carried by a
`RigidMotion` (world pose at any time t). The camera follows a hand-held (sum of sinusoids about
all three axes + small translation), robot-like (constant angular and linear velocity) or still
profile. Planes are fronto-parallel or tilted, approach or recede, translate and rotate;
nearer planes occlude farther ones. Log intensity is ray cast per pixel (textures from
`textures.py`, mip-mapped lookup of `synthetic.TextureAtlas`); events come from
`esim.EventSimulator` (`synthetic.simulate_scene_events`). Ground truth comes from the geometry:
the plane point seen at a pixel at t0 is moved with its plane and projected at t0 + tau * dt
(`synthetic.camera`, `synthetic.ground_truth`, shared with the driving family); M = Z1 / Z0
(camera z-depths).

Camera frame: x right, y down, z forward (m, s); the world frame is fixed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from emotive_core.data.esim import EsimConfig
from emotive_core.data.sample import WindowLabels
from emotive_core.data.synthetic import (
    NEAR_M,
    Condition,
    PixelRays,
    SceneConfig,
    SyntheticError,
    SyntheticSequence,
    TextureAtlas,
    labelled_sequence,
    sequence_duration_us,
    simulate_scene_events,
    window_labels,
)
from emotive_core.data.textures import make_natural_texture

LAYERED_CONDITION = "layered"  # condition label of layered sequences (condition.txt)
CAMERA_PROFILES: tuple[str, ...] = ("still", "handheld", "robot")


def _vec(v: object = (0.0, 0.0, 0.0)) -> np.ndarray:
    return np.asarray(v, dtype=np.float64).reshape(3)


@dataclass(frozen=True, eq=False)  # array fields: compared by identity
class RigidMotion:
    """World pose of a body at time t (s): X_world = R(t) X_body + p(t), with
    R(t) = exp([r(t)]_x) R_base (R_base = exp([rot_base]_x)), and
    r(t) = omega t + sum_k rot_amp[k] sin(2 pi freq[k] t + phase[k]) (rad),
    p(t) = pos0 + vel t + sum_k pos_amp[k] sin(2 pi freq[k] t + phase[k]) (m).
    K = len(freq) sinusoids (0 = constant world-frame angular and linear velocity)."""

    rot_base: np.ndarray = field(default_factory=_vec)
    omega: np.ndarray = field(default_factory=_vec)
    pos0: np.ndarray = field(default_factory=_vec)
    vel: np.ndarray = field(default_factory=_vec)
    rot_amp: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    pos_amp: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    freq: np.ndarray = field(default_factory=lambda: np.zeros(0))
    phase: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        for name in ("rot_base", "omega", "pos0", "vel"):
            object.__setattr__(self, name, _vec(getattr(self, name)))
        k = np.asarray(self.freq, dtype=np.float64).reshape(-1)
        object.__setattr__(self, "freq", k)
        object.__setattr__(self, "phase", np.asarray(self.phase, dtype=np.float64).reshape(k.size))
        for name in ("rot_amp", "pos_amp"):
            object.__setattr__(
                self, name, np.asarray(getattr(self, name), dtype=np.float64).reshape(k.size, 3)
            )

    def pose(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R float64 [T, 3, 3], p float64 [T, 3]) at times t_s [T] (s)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        wave = np.sin(2.0 * math.pi * self.freq[None, :] * t[:, None] + self.phase[None, :])  # [T, K]
        r = self.omega[None, :] * t[:, None] + wave @ self.rot_amp
        p = self.pos0[None, :] + self.vel[None, :] * t[:, None] + wave @ self.pos_amp
        rot = (Rotation.from_rotvec(r) * Rotation.from_rotvec(self.rot_base)).as_matrix()
        return rot.reshape(t.size, 3, 3), p


@dataclass(frozen=True)
class Plane:
    """A textured rectangle |x_b| <= half_size[0], |y_b| <= half_size[1] in the plane z_b = 0 of
    its body frame (m; inf = unbounded), carried by `motion`; texture coordinates (x_b, y_b) /
    texel_m. `instance` labels it (0 = static background)."""

    motion: RigidMotion
    half_size: tuple[float, float]
    texture: int = 0
    texel_m: float = 0.01
    brightness: float = 1.0
    instance: int = 0


@dataclass(frozen=True)
class LayeredRanges:
    """What `sample_layered_scene` draws from (uniform unless noted; ranges are (low, high)).

    speed_px: peak image speed of the camera motion and of each layer, px per window
    (log-uniform, capped at max_speed_frac x width); still_prob: chance that a layer does not move.
    """

    layers: tuple[int, int] = (2, 6)
    camera_profile_p: tuple[float, float, float] = (0.1, 0.45, 0.45)  # still, handheld, robot
    still_prob: float = 0.25  # per layer
    still_scene_prob: float = 0.05  # camera and every layer still (no signal events, noise only)
    speed_px: tuple[float, float] = (0.3, 200.0)
    max_speed_frac: float = 0.6  # speeds are capped at this fraction of the image width per window
    max_camera_speed_mps: tuple[float, float] = (1.5, 5.0)  # hand-held, robot
    background_depth_m: tuple[float, float] = (6.0, 40.0)
    layer_depth_m: tuple[float, float] = (0.8, 12.0)
    layer_size_frac: tuple[float, float] = (0.08, 0.45)  # projected half-width / image width
    tilt_prob: float = 0.5
    tilt_deg: tuple[float, float] = (15.0, 70.0)
    depth_motion_prob: float = 0.5
    mid_per_window: tuple[float, float] = (0.7, 1.4)  # M over one window of approaching / receding layers
    min_depth_m: float = 0.3
    illumination: tuple[float, float] = (0.05, 1.0)  # log-uniform
    texture_contrast: tuple[float, float] = (0.5, 0.95)

    def __post_init__(self) -> None:
        if not 0 <= self.layers[0] <= self.layers[1]:
            raise SyntheticError(f"LayeredRanges.layers: need 0 <= low <= high, got {self.layers}")
        p = self.camera_profile_p
        if len(p) != 3 or min(p) < 0 or not math.isclose(sum(p), 1.0):
            raise SyntheticError(f"LayeredRanges.camera_profile_p: 3 probabilities summing to 1, got {p}")
        if not 0 < self.speed_px[0] <= self.speed_px[1]:
            raise SyntheticError(f"LayeredRanges.speed_px: need 0 < low <= high, got {self.speed_px}")


@dataclass
class LayeredScene:
    """Camera, planes and lighting of one layered sequence; renders log intensity and labels."""

    config: SceneConfig
    camera: RigidMotion
    planes: list[Plane]
    atlas: TextureAtlas
    duration_us: int
    illumination: float = 1.0
    texture_contrast: float = 0.7
    dark_level: float = 0.01
    profile: str = "robot"

    def __post_init__(self) -> None:
        self.rays = PixelRays.of(self.config)
        # a surrogate Condition: simulate_scene_events reads noise and contrast from it
        self.condition = Condition(
            LAYERED_CONDITION,
            self.illumination,
            self.texture_contrast,
            self.dark_level,
            0.0,
            noise_rate_hz=0.0,
        )

    # -- geometry
    def hits(self, t_s: np.ndarray, dtype: type[np.floating[Any]] = np.float64) -> dict[str, np.ndarray]:
        """Nearest plane per pixel at times t_s [T] (s): `sid` int64 [T, N] (-1 = none), `depth`
        [T, N] camera z (m; inf where none), `qx`, `qy` [T, N] hit point in the plane's body frame
        (m), `cos` [T, N] |plane normal . ray (x', y', 1)| (camera ray, unnormalised)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        rc, cc = self.camera.pose(t)
        rx, ry = self.rays.ray_x.astype(dtype), self.rays.ray_y.astype(dtype)
        shape = (t.size, rx.size)
        best = np.full(shape, np.inf, dtype)
        sid = np.full(shape, -1, np.int64)
        qx, qy, cos = np.zeros(shape, dtype), np.zeros(shape, dtype), np.ones(shape, dtype)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for k, pl in enumerate(self.planes):
                rk, pk = pl.motion.pose(t)
                a = np.einsum("tji,tjk->tik", rk, rc).astype(dtype)  # R_k^T R_c: camera ray -> body
                o = np.einsum("tji,tj->ti", rk, cc - pk).astype(dtype)  # camera centre in the body frame

                def comp(j: int, a: np.ndarray = a) -> np.ndarray:
                    return a[:, j, 0, None] * rx + a[:, j, 1, None] * ry + a[:, j, 2, None]

                dz = comp(2)
                lam = -o[:, 2, None] / dz
                hit = (lam > NEAR_M) & (lam < best)
                ux = o[:, 0, None] + lam * comp(0)
                uy = o[:, 1, None] + lam * comp(1)
                hx, hy = pl.half_size
                if math.isfinite(hx):
                    hit &= np.abs(ux) <= hx
                if math.isfinite(hy):
                    hit &= np.abs(uy) <= hy
                np.copyto(best, lam, where=hit)
                sid[hit] = k
                np.copyto(qx, ux, where=hit)
                np.copyto(qy, uy, where=hit)
                np.copyto(cos, np.abs(dz), where=hit)
        return {"sid": sid, "depth": best, "qx": qx, "qy": qy, "cos": cos}

    def render_log(self, t_s: np.ndarray) -> np.ndarray:
        """float32 [T, H, W] log intensity at times t_s [T] (s)."""
        h, w = self.config.height, self.config.width
        f32 = np.float32
        hh = self.hits(t_s, np.float32)
        sid, lam = hh["sid"], hh["depth"]
        hit = sid >= 0
        s = np.where(hit, sid, 0)
        tex_id = np.array([p.texture for p in self.planes] or [0], np.int32)[s]
        inv_texel = np.array([1.0 / p.texel_m for p in self.planes] or [1.0], f32)[s]
        bright = np.array([p.brightness for p in self.planes] or [1.0], f32)[s]
        norm2 = self.rays.norm2.astype(f32)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            # mip level = log2(pixel footprint on the plane / texel), as synthetic.Scene.render_log
            level = np.log2(
                np.where(hit, lam, f32(1.0))
                * norm2
                * inv_texel
                / (f32(self.rays.f) * np.maximum(hh["cos"], f32(1e-6)))
            )
        tex = self.atlas.sample(
            tex_id.ravel(), (hh["qx"] * inv_texel).ravel(), (hh["qy"] * inv_texel).ravel(), level.ravel()
        ).reshape(sid.shape)
        radiance = f32(self.illumination) * bright * (f32(0.5) + f32(0.5 * self.texture_contrast) * tex)
        radiance = np.where(hit, radiance, f32(0.5 * self.illumination))
        return np.log(radiance + f32(self.dark_level)).reshape(-1, h, w)

    # -- ground truth
    def camera_points(
        self, sid: np.ndarray, qx: np.ndarray, qy: np.ndarray, t: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Camera-frame (x, y, z) [N] (m) at time t (s) of the body-frame points (qx, qy, 0) [N] of
        planes `sid` [N] (each >= 0)."""
        rc, cc = self.camera.pose(np.array([t]))
        poses = [pl.motion.pose(np.array([t])) for pl in self.planes]
        rk = np.stack([r[0] for r, _ in poses])[sid]  # [N, 3, 3]
        pk = np.stack([p[0] for _, p in poses])[sid]  # [N, 3]
        xw = rk[:, :, 0] * qx[:, None] + rk[:, :, 1] * qy[:, None] + pk
        xc = (xw - cc[0]) @ rc[0]  # R_c^T (X - C), row form
        return xc[:, 0], xc[:, 1], xc[:, 2]

    def ground_truth(self, t0_us: int) -> WindowLabels:
        """Exact labels for the window [t0, t0 + window) (see Sample for names, shapes, units)."""
        cfg = self.config
        t0, dt = t0_us * 1e-6, cfg.window_us * 1e-6
        hh = self.hits(np.array([t0]))
        sid, lam = hh["sid"][0], hh["depth"][0]
        hit = sid >= 0
        s = np.where(hit, sid, 0)

        def flow_at(tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            if not self.planes:
                h, w = cfg.height, cfg.width
                return np.zeros((2, h, w), np.float32), np.zeros((h, w), bool), np.ones(h * w)
            x1, y1, z1 = self.camera_points(s, hh["qx"][0], hh["qy"][0], t0 + tau * dt)
            return (*self.rays.flow_to(x1, y1, z1, hit), z1)

        sid_end = self.hits(np.array([t0 + dt]))["sid"][0]
        inst = np.array([p.instance for p in self.planes] or [0], np.int32)[s]
        return window_labels(cfg, flow_at, lam, sid, sid_end, inst)


# ----------------------------------------------------------------------------- sampling
def _log_uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(math.exp(rng.uniform(math.log(lo_hi[0]), math.log(lo_hi[1]))))


def _speed_px(rng: np.random.Generator, cfg: SceneConfig, ranges: LayeredRanges) -> float:
    return min(_log_uniform(rng, ranges.speed_px), ranges.max_speed_frac * cfg.width)


def _unit(rng: np.random.Generator, scale: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> np.ndarray:
    v = rng.standard_normal(3) * np.asarray(scale)
    return v / (np.linalg.norm(v) + 1e-12)


def sample_camera(
    rng: np.random.Generator, cfg: SceneConfig, ranges: LayeredRanges, depth_ref_m: float
) -> tuple[str, RigidMotion]:
    """(profile, motion) of the camera: peak image speed log-uniform in ranges.speed_px per window;
    rotation about all three axes (roll weighted 0.5) plus translation at depth `depth_ref_m`."""
    profile = str(rng.choice(CAMERA_PROFILES, p=ranges.camera_profile_p))
    if profile == "still":
        return profile, RigidMotion()
    win = cfg.window_us * 1e-6
    rate = _speed_px(rng, cfg, ranges) / win / cfg.focal_px  # rad / s (px / s over f)
    share = rng.uniform(0.2, 1.0)  # the rest of the image speed comes from translation
    cap = ranges.max_camera_speed_mps[0 if profile == "handheld" else 1]
    trans = min((1.0 - share) * rate * depth_ref_m, cap)  # m / s giving that image speed at depth_ref_m
    if profile == "robot":
        return profile, RigidMotion(
            omega=share * rate * _unit(rng, (1.0, 1.0, 0.5)), vel=trans * _unit(rng, (1.0, 0.5, 1.5))
        )
    k = 3
    freq = np.exp(rng.uniform(math.log(0.5), math.log(12.0), k))
    weights = rng.dirichlet(np.ones(k))
    dirs = np.stack([_unit(rng, (1.0, 1.0, 0.5)) for _ in range(k)])
    rot_amp = (share * rate * weights / (2.0 * math.pi * freq))[:, None] * dirs  # peak rate ~ share * rate
    pos_dirs = np.stack([_unit(rng) for _ in range(k)])
    pos_amp = (trans * weights / (2.0 * math.pi * freq))[:, None] * pos_dirs
    return profile, RigidMotion(
        vel=0.2 * trans * _unit(rng),
        rot_amp=rot_amp,
        pos_amp=pos_amp,
        freq=freq,
        phase=rng.uniform(0.0, 2.0 * math.pi, k),
    )


def _corners_depth_ok(scene_cam: RigidMotion, pl: Plane, t: np.ndarray, min_depth: float) -> bool:
    rc, cc = scene_cam.pose(t)
    rk, pk = pl.motion.pose(t)
    hx, hy = pl.half_size
    corners = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [-hx, hy, 0.0], [hx, hy, 0.0]])
    xw = np.einsum("tij,cj->tci", rk, corners) + pk[:, None, :]
    z = np.einsum("ti,tci->tc", rc[:, :, 2], xw - cc[:, None, :])
    return bool(np.all(z > min_depth))


def _sample_layer(
    rng: np.random.Generator,
    cfg: SceneConfig,
    ranges: LayeredRanges,
    camera: RigidMotion,
    duration_s: float,
    z_max: float,
    texture: int,
    instance: int,
) -> Plane:
    f, win = cfg.focal_px, cfg.window_us * 1e-6
    z = _log_uniform(rng, (ranges.layer_depth_m[0], min(ranges.layer_depth_m[1], z_max)))
    hx = rng.uniform(*ranges.layer_size_frac) * cfg.width / f * z
    hy = hx * _log_uniform(rng, (0.5, 2.0))
    t_c = rng.uniform(0.0, duration_s)
    x_img, y_img = rng.uniform(0, cfg.width), rng.uniform(0, cfg.height)
    p_cam = np.array([(x_img - cfg.width / 2) / f * z, (y_img - cfg.height / 2) / f * z, z])
    rc, cc = camera.pose(np.array([t_c]))
    orient = Rotation.from_rotvec([0.0, 0.0, rng.uniform(0.0, 2.0 * math.pi)])
    if rng.random() < ranges.tilt_prob:
        axis = np.array([*_unit(rng)[:2], 0.0])
        axis /= np.linalg.norm(axis) + 1e-12
        orient = Rotation.from_rotvec(axis * math.radians(rng.uniform(*ranges.tilt_deg))) * orient
    r_target = Rotation.from_matrix(rc[0]) * orient  # facing the camera at t_c, then tilted
    omega, vel = np.zeros(3), np.zeros(3)
    if rng.random() >= ranges.still_prob:
        speed = _speed_px(rng, cfg, ranges) / win  # px / s
        share = rng.uniform(0.0, 1.0)  # image speed from translation vs rotation about the centre
        vel = share * speed / f * z * rc[0] @ np.array([*_unit(rng)[:2], 0.0])
        if rng.random() < ranges.depth_motion_prob:  # approaching (M < 1) or receding (M > 1)
            m = _log_uniform(rng, ranges.mid_per_window)
            vel = vel + rc[0] @ np.array([0.0, 0.0, z * (m - 1.0) / win])
        omega = min((1.0 - share) * speed / f * z / max(hx, hy), 6.0) * _unit(rng)
    rot_base = (Rotation.from_rotvec(-omega * t_c) * r_target).as_rotvec()
    pos0 = cc[0] + rc[0] @ p_cam - vel * t_c
    motion = RigidMotion(rot_base=rot_base, omega=omega, pos0=pos0, vel=vel)
    texel = z / f * rng.uniform(0.7, 3.0)
    return Plane(
        motion, (float(hx), float(hy)), texture, float(texel), float(rng.uniform(0.3, 1.0)), instance
    )


def sample_layered_scene(
    config: SceneConfig, duration_us: int, rng: np.random.Generator, ranges: LayeredRanges | None = None
) -> LayeredScene:
    """Draw a random layered scene lasting `duration_us`: camera profile, a far background plane
    and `ranges.layers` moving planes (layers whose corners come nearer than min_depth_m are
    redrawn, up to 10 times, then dropped)."""
    r = ranges or LayeredRanges()
    if rng.random() < r.still_scene_prob:
        r = replace(r, camera_profile_p=(1.0, 0.0, 0.0), still_prob=1.0)
    duration_s = duration_us * 1e-6
    zb = _log_uniform(rng, r.background_depth_m)
    profile, camera = sample_camera(rng, config, r, depth_ref_m=math.sqrt(zb * r.layer_depth_m[0]))
    size = config.texture_size
    textures = [make_natural_texture(rng, size)]
    tilt = Rotation.from_rotvec(_unit(rng, (1.0, 1.0, 0.0)) * math.radians(rng.uniform(0.0, 25.0)))
    big = 4.0 * zb  # covers the view for any rotation under ~75 degrees
    planes = [
        Plane(
            RigidMotion(rot_base=tilt.as_rotvec(), pos0=_vec((0.0, 0.0, zb))),
            (big, big),
            0,
            zb / config.focal_px * float(rng.uniform(1.0, 4.0)),
            float(rng.uniform(0.4, 1.0)),
            0,
        )
    ]
    t_check = np.linspace(0.0, duration_s, max(2, int(duration_s / 0.005) + 1))
    normal = tilt.as_matrix()[:, 2]
    for _ in range(20):  # keep the camera in front of the background: slow its translation down
        if np.all((np.array([0.0, 0.0, zb]) - camera.pose(t_check)[1]) @ normal > 2.0 * r.min_depth_m + 1.0):
            break
        camera = RigidMotion(
            camera.rot_base,
            camera.omega,
            camera.pos0,
            0.5 * camera.vel,
            camera.rot_amp,
            0.5 * camera.pos_amp,
            camera.freq,
            camera.phase,
        )
    n_layers = int(rng.integers(r.layers[0], r.layers[1] + 1))
    for i in range(n_layers):
        for _ in range(10):
            pl = _sample_layer(rng, config, r, camera, duration_s, 0.8 * zb, len(textures), i + 1)
            if _corners_depth_ok(camera, pl, t_check, r.min_depth_m):
                textures.append(make_natural_texture(rng, size))
                planes.append(pl)
                break
    # later (nearer-drawn) layers first would not matter: the nearest hit wins per pixel
    return LayeredScene(
        config,
        camera,
        planes,
        TextureAtlas(np.stack(textures)),
        int(duration_us),
        illumination=_log_uniform(rng, r.illumination),
        texture_contrast=float(rng.uniform(*r.texture_contrast)),
        profile=profile,
    )


def generate_layered_sequence(
    config: SceneConfig,
    n_samples: int,
    seed: int | np.random.SeedSequence,
    name: str = "seq",
    *,
    esim: EsimConfig | None = None,
    ranges: LayeredRanges | None = None,
    scene: LayeredScene | None = None,
) -> SyntheticSequence:
    """One layered sequence of `n_samples` consecutive windows (sample i starts at
    (i + 1) * window_us), events by ESIM with `esim` (default EsimConfig()). Deterministic per seed."""
    duration = sequence_duration_us(config, n_samples, "generate_layered_sequence")
    rng = np.random.default_rng(seed)
    if scene is None:
        scene = sample_layered_scene(config, duration, rng, ranges)
    esim = esim or EsimConfig(refractory_us=config.esim_refractory_us)
    events = simulate_scene_events(scene, rng, esim=esim)
    meta: dict[str, object] = {
        "family": "layered",
        "camera_profile": scene.profile,
        "layers": [
            {
                "instance": p.instance,
                "half_size_m": list(p.half_size),
                "velocity_mps": p.motion.vel.tolist(),
                "omega_rps": p.motion.omega.tolist(),
            }
            for p in scene.planes
            if p.instance > 0
        ],
    }
    return labelled_sequence(scene, events, n_samples, duration, name, LAYERED_CONDITION, meta)
