"""The package's own flow colour wheel against the reference implementation (`flow_vis`, the
Middlebury code's Python port; a test-only dependency)."""

from __future__ import annotations

import flow_vis
import numpy as np
import pytest

from emotive_core.colour_wheel import ColourWheelError, colour_wheel, flow_to_rgb, uv_to_rgb
from emotive_core.viz import flow_to_rgb as viz_flow_to_rgb
from msg_adapters.images import flow_to_bgr


def test_wheel_and_colours_inside_the_rim_equal_flow_vis() -> None:
    assert np.array_equal(colour_wheel(), flow_vis.make_colorwheel())
    rng = np.random.default_rng(1)
    r = rng.uniform(0, 0.999, (40, 50))
    a = rng.uniform(-np.pi, np.pi, (40, 50))
    u, v = r * np.cos(a), r * np.sin(a)
    assert np.array_equal(uv_to_rgb(u, v), flow_vis.flow_uv_to_colors(u, v))
    flow = np.stack([u, v]) * 7.0
    assert np.array_equal(flow_to_rgb(flow, max_magnitude=7.0), flow_vis.flow_uv_to_colors(u, v))
    # ~/flow_vis: a 513 x 513 look-up table of the same wheel (bench/node_cost.py), within a few levels
    # except on the wheel's own seam (direction +x: hue 54 next to hue 0, a 43-level step), where a
    # cell centre can lie on the other side of v = 0 than the pixel
    diff = flow_to_bgr(flow, max_flow=7.0).astype(int) - flow_vis.flow_uv_to_colors(u, v, True).astype(int)
    off = np.abs(diff).max(axis=-1) > 6
    assert off.sum() <= 3 and np.all((np.abs(v[off]) < 2 / 512) & (u[off] > 0))
    assert viz_flow_to_rgb is flow_to_rgb  # one colour map


def test_clipped_vectors_take_the_rim_colour_not_a_darker_one() -> None:
    a = np.linspace(-np.pi, np.pi, 37)
    rim = uv_to_rgb(np.cos(a), np.sin(a))
    for factor in (1.0 + 1e-9, 1.5, 10.0):  # equal up to one level (arctan2's last bit can floor apart)
        clipped = uv_to_rgb(factor * np.cos(a), factor * np.sin(a))
        assert np.abs(clipped.astype(int) - rim.astype(int)).max() <= 1
    # flow_vis darkens them (x 0.75): the rim pixels of a saturated picture turned dark
    dark = flow_vis.flow_uv_to_colors(1.5 * np.cos(a)[None], 1.5 * np.sin(a)[None])[0]
    assert (dark.astype(int) < rim.astype(int) - 40).any()
    flow = np.zeros((2, 1, 3))
    flow[0, 0] = [4.0, 8.0, 80.0]  # radius 8: the last two are on / beyond the rim
    rgb = flow_to_rgb(flow, max_magnitude=8.0)
    assert np.array_equal(rgb[0, 1], rgb[0, 2]) and rgb[0, 0].min() > rgb[0, 1].min()


def test_masks_non_finite_and_bad_scale() -> None:
    flow = np.ones((2, 2, 2))
    flow[0, 0, 0] = np.nan
    rgb = flow_to_rgb(flow, valid=np.array([[True, True], [False, True]]))
    assert rgb[0, 0].tolist() == [0, 0, 0] and rgb[1, 0].tolist() == [0, 0, 0] and rgb[0, 1].max() > 0
    assert flow_to_rgb(np.zeros((2, 3, 3)))[1, 1].tolist() == [255, 255, 255]  # zero flow: white
    with pytest.raises(ColourWheelError, match="max_magnitude"):
        flow_to_rgb(flow, max_magnitude=0.0)
    with pytest.raises(ColourWheelError, match="shape"):
        flow_to_rgb(np.zeros((3, 4, 5)))
