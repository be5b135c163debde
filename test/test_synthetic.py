"""Synthetic generator: ground truth against analytic pinhole geometry, event placement,
conditions and determinism."""

from __future__ import annotations

import numpy as np
import pytest

from emotive_core.data.synthetic import (
    CONDITION_NAMES,
    NEAR_M,
    EgoMotion,
    PixelRays,
    Scene,
    SceneConfig,
    Surface,
    SyntheticError,
    TextureAtlas,
    generate_sequence,
    get_condition,
    make_texture,
    simulate_scene_events,
)

H, W = 40, 64
Z_, X_, Y_ = 2, 0, 1


def _scene(
    obj_velocity: tuple[float, float, float],
    *,
    obj_z: float = 4.0,
    ego: EgoMotion | None = None,
    condition: str = "day",
    duration_us: int = 300_000,
    cam_h: float = 1.5,
    half: float = 1.2,
    ground: bool = True,
) -> Scene:
    """A camera at the origin, a far backdrop, the ground, one (2 half)-metre square object at x = y = 0."""
    cfg = SceneConfig(height=H, width=W, render_hz=1000.0)
    rng = np.random.default_rng(0)
    tex = np.stack([make_texture(rng, 64, k) for k in ("far", "ground", "object")])
    surfaces = [
        Surface(
            normal_axis=Z_, u_axis=X_, v_axis=Y_, origin=(0.0, 0.0, 200.0), texture=0, texel_m=1.0, kind="far"
        ),
        Surface(
            normal_axis=Y_,
            u_axis=X_,
            v_axis=Z_,
            origin=(0.0, cam_h, 0.0),
            texture=1,
            texel_m=0.04,
            kind="ground",
        ),
        Surface(
            normal_axis=Z_,
            u_axis=X_,
            v_axis=Y_,
            origin=(0.0, 0.0, obj_z),
            velocity=obj_velocity,
            bounds=(-half, half, -half, half),
            texture=2,
            texel_m=0.02,
            instance=1,
            kind="object",
        ),
    ]
    if not ground:
        del surfaces[1]
    return Scene(
        cfg, get_condition(condition), ego or EgoMotion(0.0, 0.0), surfaces, TextureAtlas(tex), duration_us
    )


def _object_interior(scene: Scene, z: float, margin: float = 2.0, half_m: float = 1.2) -> np.ndarray:
    """Pixels whose centre projects inside the object square at depth z, `margin` px from its edge."""
    f, cx, cy = scene.rays.f, scene.rays.cx, scene.rays.cy
    xs, ys = np.meshgrid(np.arange(W), np.arange(H))
    half = f * half_m / z
    return (np.abs(xs - cx) < half - margin) & (np.abs(ys - cy) < half - margin)


def test_translating_object_flow_is_analytic_displacement() -> None:
    vx, z = 8.0, 4.0
    scene = _scene((vx, 0.0, 0.0), obj_z=z)
    gt = scene.ground_truth(0)
    inside = _object_interior(scene, z)
    expected_u = scene.rays.f * vx * 0.1 / z  # pinhole: du = f dX / Z over 100 ms
    assert inside.sum() > 50
    np.testing.assert_allclose(gt["flow"][0][inside], expected_u, atol=1e-4)
    np.testing.assert_allclose(gt["flow"][1][inside], 0.0, atol=1e-4)
    for tau, (flow_tau, valid_tau) in gt["flow_at"].items():
        np.testing.assert_allclose(flow_tau[0][inside], tau * expected_u, atol=1e-4)
        assert valid_tau[inside].all()
    np.testing.assert_allclose(gt["mid"][inside & gt["mid_valid"]], 1.0, atol=1e-6)
    assert (gt["instance"][inside] == 1).all()
    # static camera: the ground and the backdrop do not move
    static = gt["instance"] == 0
    np.testing.assert_allclose(gt["flow"][:, static], 0.0, atol=1e-5)
    np.testing.assert_allclose(gt["depth"][inside], z, rtol=1e-6)


def test_object_moving_in_depth_mid_is_z1_over_z0() -> None:
    z0, vz = 6.0, -10.0  # approaching: 5 m at t0, 4 m 100 ms later
    scene = _scene((0.0, 0.0, vz), obj_z=z0)
    t0 = 100_000
    gt = scene.ground_truth(t0)
    z_at_t0 = z0 + vz * 0.1  # origin is the position at t = 0
    z1 = z_at_t0 + vz * 0.1
    inside = _object_interior(scene, z_at_t0)
    valid = inside & gt["mid_valid"]
    assert valid.sum() > 30
    np.testing.assert_allclose(gt["mid"][valid], z1 / z_at_t0, rtol=1e-5)
    # image motion is a pure expansion about the principal point: x1 - c = (x0 - c) Z0 / Z1
    xs, ys = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    exp_u = (xs - scene.rays.cx) * (z_at_t0 / z1 - 1.0)
    exp_v = (ys - scene.rays.cy) * (z_at_t0 / z1 - 1.0)
    np.testing.assert_allclose(gt["flow"][0][inside], exp_u[inside], atol=1e-4)
    np.testing.assert_allclose(gt["flow"][1][inside], exp_v[inside], atol=1e-4)
    # boundary pixels are masked for motion in depth
    edge_ring = _object_interior(scene, z_at_t0, margin=-0.5) & ~_object_interior(scene, z_at_t0, margin=1.5)
    assert not gt["mid_valid"][edge_ring].any()


def test_ground_depth_and_forward_ego_motion() -> None:
    cam_h, speed = 1.5, 10.0
    scene = _scene((0.0, 0.0, 0.0), obj_z=1e4, ego=EgoMotion(speed, 0.0), cam_h=cam_h)
    gt = scene.ground_truth(100_000)
    xs, ys = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    ground = (ys > scene.rays.cy + 2) & (ys < H - 3)
    z_expected = cam_h * scene.rays.f / (ys - scene.rays.cy)  # ray y' = (y - cy) / f hits Y = h at Z = h / y'
    np.testing.assert_allclose(gt["depth"][ground], z_expected[ground], rtol=1e-5)
    z1 = z_expected - speed * 0.1
    np.testing.assert_allclose(
        gt["mid"][ground & gt["mid_valid"]], (z1 / z_expected)[ground & gt["mid_valid"]], rtol=1e-5
    )
    exp_v = cam_h * scene.rays.f / z1 + scene.rays.cy - ys
    np.testing.assert_allclose(gt["flow"][1][ground], exp_v[ground], rtol=1e-4, atol=1e-4)


def test_events_concentrate_on_moving_texture_for_static_camera() -> None:
    vx, z = 6.0, 4.0
    scene = _scene((vx, 0.0, 0.0), obj_z=z, duration_us=200_000)
    ev = simulate_scene_events(scene, np.random.default_rng(1))
    counts = np.zeros((H, W))
    np.add.at(counts, (ev["y"], ev["x"]), 1)
    # the square sweeps x in [cx - f/z - 0, cx + f (1 + vx * 0.2) / z]; rows within its height
    half = scene.rays.f * 1.2 / z
    xs, ys = np.meshgrid(np.arange(W), np.arange(H))
    swept = (
        (np.abs(ys - scene.rays.cy) < half - 1)
        & (xs > scene.rays.cx - half + 1)
        & (xs < scene.rays.cx + half + scene.rays.f * vx * 0.2 / z - 1)
    )
    far = (
        (np.abs(ys - scene.rays.cy) > half + 3)
        | (xs < scene.rays.cx - half - 3)
        | (xs > scene.rays.cx + half + scene.rays.f * vx * 0.2 / z + 3)
    )
    assert swept.sum() > 50 and far.sum() > 500
    assert counts[swept].mean() > 20 * max(counts[far].mean(), 0.05)


def test_fog_lowers_contrast_with_depth() -> None:
    # the same object texture filling the same image area at 5 m and at 40 m, no ground
    def contrast(cond: str, z: float) -> float:
        scene = _scene((0.0, 0.0, 0.0), obj_z=z, half=0.4 * z, condition=cond, ground=False)
        log_i = scene.render_log(np.array([0.0]))[0]
        return float(log_i[_object_interior(scene, z, half_m=0.4 * z)].std())

    near = contrast("fog", 5.0) / contrast("day", 5.0)
    far = contrast("fog", 40.0) / contrast("day", 40.0)
    assert far < 0.5 * near


def test_conditions_and_config_errors() -> None:
    assert CONDITION_NAMES == ("day", "night", "sunset", "cloudy", "fog", "rain")
    assert get_condition("night").noise_rate_hz > get_condition("day").noise_rate_hz
    assert get_condition("rain").rain_streaks_hz > 0 and get_condition("fog").fog_beta > 0
    with pytest.raises(SyntheticError, match="unknown"):
        get_condition("snow")
    with pytest.raises(SyntheticError, match="render_hz"):
        SceneConfig(render_hz=3000.0)
    with pytest.raises(SyntheticError, match="taus"):
        SceneConfig(taus=(0.5, 1.0))


def test_generation_is_deterministic_per_seed() -> None:
    cfg = SceneConfig(height=24, width=32)
    a = generate_sequence(cfg, "rain", 2, seed=11)
    b = generate_sequence(cfg, "rain", 2, seed=11)
    c = generate_sequence(cfg, "rain", 2, seed=12)
    assert a.events.tobytes() == b.events.tobytes()
    for la, lb in zip(a.labels, b.labels, strict=True):
        for name in ("flow", "flow_valid", "mid", "mid_valid", "depth", "instance"):
            assert getattr(la, name).tobytes() == getattr(lb, name).tobytes()
    assert a.events.tobytes() != c.events.tobytes()
    s = a.sample(1).check()
    assert (
        s.t_start_us == 200_000 and s.events_prev["t"].min() >= 100_000 and s.events_curr["t"].max() < 300_000
    )
    assert s.condition == "rain" and s.K is not None and s.K[0, 0] == pytest.approx(16.0)


def test_pixel_rays_project_back_and_give_the_flow_to_moved_points() -> None:
    """The one camera of both scene families: a point on pixel p's ray projects to p; moved by dX
    at depth Z it gives the flow f dX / Z; points nearer than NEAR_M (or not hit) get no flow."""
    rays = PixelRays.of(SceneConfig(height=H, width=W, hfov_deg=70.0))
    z = np.linspace(1.0, 9.0, rays.px.size)
    x, y = rays.project(rays.ray_x * z, rays.ray_y * z, z)
    np.testing.assert_allclose(x, rays.px, atol=1e-9)
    np.testing.assert_allclose(y, rays.py, atol=1e-9)
    hit = np.arange(rays.px.size) % 3 > 0
    z[:5] = NEAR_M / 2
    flow, ok = rays.flow_to(rays.ray_x * z + 0.3, rays.ray_y * z, z, hit)
    want = hit & (z > NEAR_M)
    np.testing.assert_array_equal(ok.ravel(), want)
    np.testing.assert_allclose(flow[0].ravel()[want], rays.f * 0.3 / z[want], rtol=1e-5)
    assert not flow[:, ~want.reshape(H, W)].any()
    np.testing.assert_allclose(flow[1], 0.0, atol=1e-4)
