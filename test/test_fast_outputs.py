"""The look-up-table visualisations and the block-built point clouds against the libraries' own output."""

from __future__ import annotations

import flow_vis
import numpy as np
import pytest
from matplotlib import colormaps

from msg_adapters.images import flow_msg, flow_to_bgr, image_to_flow, motion_in_depth_to_bgr
from msg_adapters.pointcloud import make_scene_flow_points, pointcloud2_to_array, scene_flow_msg


def test_flow_colours_match_flow_vis() -> None:
    rng = np.random.default_rng(0)
    flow = rng.normal(0, 6, (2, 40, 50))
    want = flow_vis.flow_to_color(np.moveaxis(flow, 0, -1), convert_to_bgr=True).astype(int)
    got = flow_to_bgr(flow).astype(int)
    assert np.abs(got - want).max() <= 6 and np.abs(got - want).mean() < 1.0
    # fixed radius: saturated beyond it exactly as flow_vis on the clipped unit vectors
    uv = np.moveaxis(flow, 0, -1) / 4.0
    rad = np.hypot(uv[..., 0], uv[..., 1])
    uv[rad > 1] /= rad[rad > 1, None] * (1 + 1e-9)  # strictly inside: flow_vis darkens rad > 1 by rounding
    want = flow_vis.flow_uv_to_colors(uv[..., 0], uv[..., 1], convert_to_bgr=True).astype(int)
    got = flow_to_bgr(flow, max_flow=4.0).astype(int)
    assert np.abs(got - want).max() <= 6 and np.abs(got - want).mean() < 1.0


def test_motion_in_depth_colours_match_matplotlib() -> None:
    rng = np.random.default_rng(1)
    mid = np.exp(rng.normal(0, 0.5, (30, 40)))
    level = np.clip(0.5 + np.log(mid) / (2 * np.log(2.0)), 0, 1)
    want = colormaps["RdBu_r"](level, bytes=True)[..., 2::-1].astype(int)
    got = motion_in_depth_to_bgr(mid).astype(int)
    # float32 log vs float64: a level on a colour boundary may fall into the neighbouring colour
    assert (np.abs(got - want).max(-1) > 0).mean() < 0.01 and np.abs(got - want).max() <= 8


@pytest.mark.parametrize("backend", ["rclpy", "rosbags"])
def test_block_built_cloud_round_trips(backend: str) -> None:
    rng = np.random.default_rng(2)
    xyz = rng.normal(size=(5, 6, 3)).astype(np.float32)
    vel = rng.normal(size=(5, 6, 3)).astype(np.float32)
    pts = make_scene_flow_points(xyz, vel)
    back = pointcloud2_to_array(scene_flow_msg(pts, 7, "c", backend))  # type: ignore[arg-type]
    for i, n in enumerate("xyz"):
        np.testing.assert_array_equal(back[n], xyz[..., i])
        np.testing.assert_array_equal(back["v" + n], vel[..., i])
    xyz[1, 2, 0] = np.nan
    assert not scene_flow_msg(make_scene_flow_points(xyz, vel), 7, "c", backend).is_dense  # type: ignore[arg-type]
    flow = rng.normal(size=(2, 3, 4)).astype(np.float32)
    np.testing.assert_array_equal(image_to_flow(flow_msg(flow, 1, "c", backend)), flow)  # type: ignore[arg-type]
