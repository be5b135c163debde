"""`Scene`: one driving sequence's surfaces, ray cast for log intensity and for exact labels.

Log intensity is ray cast analytically per pixel (float32; procedural mip-mapped textures,
trilinear lookup, condition-dependent lighting and fog). Ground truth comes from the geometry
(float64): the surface point seen at a pixel at t0 is moved with its surface and projected at
t0 + tau * dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from emotive_core.data.sample import WindowLabels
from emotive_core.data.synthetic.atlas import TextureAtlas
from emotive_core.data.synthetic.camera import NEAR_M, PixelRays
from emotive_core.data.synthetic.conditions import Condition
from emotive_core.data.synthetic.config import SceneConfig
from emotive_core.data.synthetic.geometry import EgoMotion, Surface, X, Y, Z, corners_in_camera
from emotive_core.data.synthetic.ground_truth import window_labels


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
        self.rays = PixelRays.of(self.config)
        s = self.surfaces
        self._origin = np.array([sf.origin for sf in s], dtype=np.float64)
        self._vel = np.array([sf.velocity for sf in s], dtype=np.float64)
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
        rays = self.rays
        c, psi = self.ego.pose(t)
        cs, sn = np.cos(psi)[:, None], np.sin(psi)[:, None]
        d = np.empty((3, t.size, rays.px.size))
        d[X] = cs * rays.ray_x + sn
        d[Y] = rays.ray_y
        d[Z] = -sn * rays.ray_x + cs
        best = np.full((t.size, rays.px.size), np.inf)
        sid = np.full(best.shape, -1, dtype=np.int64)
        with np.errstate(divide="ignore", invalid="ignore"):
            for k, sf in enumerate(self.surfaces):
                a = sf.normal_axis
                org = self._origin[k][:, None] + self._vel[k][:, None] * t[None, :]  # [3, T]
                lam = (org[a] - c[:, a])[:, None] / d[a]
                hit = (lam > NEAR_M) & (lam < best)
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
        if not all(math.isfinite(b) for b in sf.bounds):
            return 0, h, 0, w
        xc, yc, zc = corners_in_camera(self.ego, sf, t)
        if (zc <= NEAR_M).all():
            return None
        if (zc <= NEAR_M).any():
            return 0, h, 0, w
        xp, yp = self.rays.project(xc, yc, zc)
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
        rx = self.rays.ray_x.reshape(h, w).astype(f32)
        ry = self.rays.ray_y.reshape(h, w).astype(f32)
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
                hit = (lam > NEAR_M) & (lam < best[sl])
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
            norm2 = self.rays.norm2.reshape(h, w).astype(f32)
            # mip level = log2(pixel footprint on the surface / texel size)
            level = np.log2(
                lam * (norm2 / f32(self.rays.f)) / (np.maximum(dn, f32(1e-6)) * self._texel32[sid])
            )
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

    def ground_truth(self, t0_us: int) -> WindowLabels:
        """Exact labels for the window [t0, t0 + window) (see Sample for names, shapes, units)."""
        t0, dt = t0_us * 1e-6, self.config.window_us * 1e-6
        sid, lam, p, _ = self.intersect(np.array([t0]))
        sid, lam, p = sid[0], lam[0], p[:, 0]
        hit = sid >= 0
        s = np.where(hit, sid, 0)
        vel = self._vel[s].T  # [3, N]

        def flow_at(tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            pc = self.camera_coords(p + vel * (tau * dt), t0 + tau * dt)
            return (*self.rays.flow_to(pc[X], pc[Y], pc[Z], hit), pc[Z])

        sid_end = self.intersect(np.array([t0 + dt]))[0][0]
        return window_labels(self.config, flow_at, lam, sid, sid_end, self._inst[s])
