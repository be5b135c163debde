"""Layered scenes: flow and motion-in-depth labels against an independent ray / plane reference
(a point's projection at t0 and t0 + tau dt), occlusion masks, the motion ranges the sampler
covers, textures, and the event sequences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from emotive_core.data.layered import (
    LayeredScene,
    Plane,
    RigidMotion,
    generate_layered_sequence,
    sample_layered_scene,
)
from emotive_core.data.synthetic import SceneConfig, TextureAtlas
from emotive_core.data.textures import TEXTURE_KINDS, TextureError, fractal_noise, make_natural_texture

H, W = 36, 48


def _atlas(n: int) -> TextureAtlas:
    rng = np.random.default_rng(0)
    return TextureAtlas(np.stack([make_natural_texture(rng, 32, "fractal") for _ in range(n)]))


def _pose_ref(m: RigidMotion, t: float) -> tuple[np.ndarray, np.ndarray]:
    """World pose written out from the RigidMotion definition (not via RigidMotion.pose)."""
    wave = np.sin(2 * math.pi * m.freq * t + m.phase)
    r = m.omega * t + (wave[:, None] * m.rot_amp).sum(0)
    p = m.pos0 + m.vel * t + (wave[:, None] * m.pos_amp).sum(0)
    rot = Rotation.from_rotvec(r).as_matrix() @ Rotation.from_rotvec(m.rot_base).as_matrix()
    return rot, p


def _reference(scene: LayeredScene, plane: Plane, x: float, y: float, t0: float, t1: float):
    """(flow u, v, M) of pixel (x, y) on `plane`: ray / plane intersection at t0, body point moved
    with the plane, projected at t1."""
    k = scene.config.intrinsics
    rc0, c0 = _pose_ref(scene.camera, t0)
    r0, p0 = _pose_ref(plane.motion, t0)
    ray = rc0 @ np.linalg.solve(k, [x, y, 1.0])
    n = r0[:, 2]
    s = n @ (p0 - c0) / (n @ ray)
    x_world = c0 + s * ray
    z0 = (rc0.T @ (x_world - c0))[2]
    q = r0.T @ (x_world - p0)
    assert abs(q[2]) < 1e-9
    rc1, c1 = _pose_ref(scene.camera, t1)
    r1, p1 = _pose_ref(plane.motion, t1)
    x_cam = rc1.T @ (r1 @ q + p1 - c1)
    pix = k @ (x_cam / x_cam[2])
    return pix[0] - x, pix[1] - y, x_cam[2] / z0


def _moving_scene() -> LayeredScene:
    """Hand-held camera (rotation about all axes + translation) and a tilted plane that rotates,
    translates and approaches, in front of a static background."""
    cfg = SceneConfig(height=H, width=W, hfov_deg=70.0, render_hz=1000.0)
    camera = RigidMotion(
        omega=(0.05, -0.1, 0.08),
        vel=(0.1, 0.0, 0.2),
        rot_amp=[[0.01, 0.02, -0.01], [0.0, -0.015, 0.02]],
        pos_amp=[[0.01, 0.0, 0.02], [0.0, 0.01, 0.0]],
        freq=[2.0, 7.0],
        phase=[0.3, 1.1],
    )
    tilt = Rotation.from_rotvec([0.5, -0.3, 0.2]).as_rotvec()
    plane = Plane(
        RigidMotion(rot_base=tilt, omega=(0.3, 0.2, -0.4), pos0=(0.1, 0.0, 3.0), vel=(0.4, -0.2, -2.0)),
        (1.2, 0.9),
        texture=1,
        texel_m=0.01,
        instance=1,
    )
    background = Plane(RigidMotion(pos0=(0.0, 0.0, 30.0)), (200.0, 200.0), texture=0, texel_m=0.2)
    return LayeredScene(cfg, camera, [background, plane], _atlas(2), 400_000)


def test_flow_and_mid_match_the_projected_point_at_every_tau() -> None:
    scene = _moving_scene()
    t0_us = 150_000
    gt = scene.ground_truth(t0_us)
    inst = gt["instance"]
    assert (inst == 1).sum() > 100 and (inst == 0).sum() > 100  # both planes in view
    t0, dt = t0_us * 1e-6, scene.config.window_us * 1e-6
    rng = np.random.default_rng(1)
    ys, xs = np.nonzero(gt["flow_valid"])
    picks = rng.choice(ys.size, 40, replace=False)
    n_mid = 0
    for i in picks:
        y, x = int(ys[i]), int(xs[i])
        plane = scene.planes[1] if inst[y, x] == 1 else scene.planes[0]
        u, v, m = _reference(scene, plane, x, y, t0, t0 + dt)
        assert gt["flow"][:, y, x] == pytest.approx([u, v], abs=2e-3)
        if gt["mid_valid"][y, x]:
            assert gt["mid"][y, x] == pytest.approx(m, rel=1e-5)
            n_mid += 1
        for tau, (f_tau, ok_tau) in gt["flow_at"].items():
            u, v, _ = _reference(scene, plane, x, y, t0, t0 + tau * dt)
            assert ok_tau[y, x]
            assert f_tau[:, y, x] == pytest.approx([u, v], abs=2e-3)
    assert n_mid > 20
    # depth label = camera z of the hit point; the approaching plane has M < 1
    assert np.median(gt["mid"][(inst == 1) & gt["mid_valid"]]) < 0.95


def test_fronto_parallel_plane_approaching_a_still_camera_is_a_pure_expansion() -> None:
    cfg = SceneConfig(height=H, width=W, hfov_deg=60.0)
    z0, vz = 4.0, -5.0  # 0.5 m closer per 100 ms window: M = 3.5 / 4
    plane = Plane(RigidMotion(pos0=(0.0, 0.0, z0), vel=(0.0, 0.0, vz)), (100.0, 100.0), instance=1)
    scene = LayeredScene(cfg, RigidMotion(), [plane], _atlas(1), 300_000)
    gt = scene.ground_truth(0)
    m = (z0 + vz * 0.1) / z0
    assert np.allclose(gt["mid"][gt["mid_valid"]], m, rtol=1e-6)
    assert np.allclose(gt["depth"], z0, rtol=1e-6)
    k = cfg.intrinsics
    xs, ys = np.meshgrid(np.arange(W) - k[0, 2], np.arange(H) - k[1, 2])
    expect = np.stack([xs, ys]) * (1.0 / m - 1.0)  # x' = x / M about the principal point
    ok = gt["flow_valid"]
    assert ok.sum() > 0.5 * H * W
    assert np.allclose(gt["flow"][:, ok], expect[:, ok], atol=1e-3)


def test_occluded_and_boundary_pixels_have_no_mid_label() -> None:
    cfg = SceneConfig(height=H, width=W, hfov_deg=60.0)
    # a near plane sweeping right over the background at ~20 px per window
    near = Plane(RigidMotion(pos0=(-0.6, 0.0, 2.0), vel=(1.5, 0.0, 0.0)), (0.4, 0.4), instance=1)
    bg = Plane(RigidMotion(pos0=(0.0, 0.0, 10.0)), (100.0, 100.0))
    scene = LayeredScene(cfg, RigidMotion(), [bg, near], _atlas(1), 300_000)
    gt = scene.ground_truth(0)
    inst, mv = gt["instance"], gt["mid_valid"]
    end = scene.hits(np.array([0.1]))["sid"][0].reshape(H, W)
    covered_later = (inst == 0) & (end == 1)  # background that the plane covers at t0 + dt
    assert covered_later.sum() > 20
    assert not mv[covered_later].any()
    assert mv[(inst == 0) & (end == 0)].mean() > 0.8
    # flow of the near plane: exact lateral speed f * vx * dt / z
    f = cfg.focal_px
    centre = (inst == 1) & mv
    assert np.allclose(gt["flow"][0][centre], f * 1.5 * 0.1 / 2.0, atol=1e-3)


def test_sampler_covers_still_to_fast_motion_profiles_and_depth_motion() -> None:
    cfg = SceneConfig(height=180, width=240, hfov_deg=70.0, texture_size=16)
    peaks, profiles, mids, tilted = [], set(), [], 0
    for seed in range(40):
        scene = sample_layered_scene(cfg, 300_000, np.random.default_rng(seed))
        profiles.add(scene.profile)
        tilted += sum(
            abs(Rotation.from_rotvec(p.motion.rot_base).as_matrix()[2, 2]) < 0.95 for p in scene.planes[1:]
        )
        gt = scene.ground_truth(100_000)
        fl = np.hypot(*gt["flow"])[gt["flow_valid"]]
        peaks.append(float(fl.max()) if fl.size else 0.0)
        if gt["mid_valid"].any():
            mids += [float(gt["mid"][gt["mid_valid"]].min()), float(gt["mid"][gt["mid_valid"]].max())]
    assert profiles == {"still", "handheld", "robot"}
    assert min(peaks) < 0.5 and max(peaks) > 100.0  # still to over 100 px per 100 ms
    assert min(mids) < 0.85 and max(mids) > 1.15  # approaching and receding layers
    assert tilted > 10


def test_textures_are_tileable_natural_and_checked() -> None:
    rng = np.random.default_rng(3)
    for kind in TEXTURE_KINDS:
        t = make_natural_texture(rng, 64, kind)
        assert t.shape == (64, 64) and t.dtype == np.float32
        assert t.min() >= -1.0 and t.max() <= 1.0 and t.std() > 0.1
    # fractal noise: the power spectrum falls as f^-2 beta
    t = fractal_noise(np.random.default_rng(4), 128, beta=1.0).astype(np.float64)
    p = np.abs(np.fft.fft2(t)) ** 2
    f = np.hypot(*np.meshgrid(np.fft.fftfreq(128) * 128, np.fft.fftfreq(128) * 128))
    band = (f >= 4) & (f <= 40)
    slope = np.polyfit(np.log(f[band]), np.log(p[band]), 1)[0]
    assert slope == pytest.approx(-2.0, abs=0.2)
    with pytest.raises(TextureError, match="kind"):
        make_natural_texture(rng, 64, "marble")
    with pytest.raises(TextureError, match="power of two"):
        make_natural_texture(rng, 48, "fractal")


def test_layered_sequence_events_labels_and_determinism() -> None:
    cfg = SceneConfig(height=H, width=W, hfov_deg=70.0, texture_size=32)
    a = generate_layered_sequence(cfg, 2, 22)
    b = generate_layered_sequence(cfg, 2, 22)
    assert np.array_equal(a.events, b.events)
    assert a.condition == "layered" and len(a) == 2
    s = a.sample(1).check()
    assert s.mid is not None and s.flow_at and s.K is not None
    still = np.hypot(*s.flow) < 0.05
    assert 0.1 < still.mean() < 0.9  # this seed: a still camera, still background, moving layers
    ev = s.events_curr
    assert ev.size > 100
    assert still[ev["y"], ev["x"]].mean() < 0.5 * still.mean()  # events come from what moves
