"""`sample_scene`: draw a random driving scene (ego motion, ground, facades, backdrop, objects).

A pinhole camera (z forward, y down) drives along a circular arc (constant speed and yaw rate)
over a textured ground plane, with optional building facades on both sides, a far backdrop
plane, and independently moving textured rectangles (vehicles, pedestrians) facing the camera:
oncoming (M < 1), receding (M > 1), crossing (fast lateral motion) and following.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from emotive_core.data.synthetic.atlas import TextureAtlas
from emotive_core.data.synthetic.conditions import Condition, get_condition
from emotive_core.data.synthetic.config import SceneConfig
from emotive_core.data.synthetic.driving_textures import make_texture
from emotive_core.data.synthetic.geometry import EgoMotion, Surface, X, Y, Z, corners_in_camera, yaw_rotation
from emotive_core.data.synthetic.scene import Scene


def _object_ok(ego: EgoMotion, sf: Surface, duration_s: float, cfg: SceneConfig) -> bool:
    """False when the rectangle comes closer than min_object_depth_m while it overlaps the view cone."""
    t = np.arange(0.0, duration_s + 1e-9, 0.005)
    xc, _, zc = corners_in_camera(ego, sf, t)  # [T, 4]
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
    rot = yaw_rotation(float(psi[0]))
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
