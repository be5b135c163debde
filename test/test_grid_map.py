"""The input-scale grid map: the representations built through it (numba, without a scaled copy of the
events) equal those of events scaled by hand with float maths, on both backends."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba_paths import numpy_path

from emotive_core.events import EVENT_DTYPE
from emotive_core.representations import event_voxel, event_voxel_and_kymograph, grid_map
from emotive_core.representations.grid_map import GridMapError
from emotive_core.representations.jit import accumulate

SENSOR = (180, 241)  # odd width: ceil(241 * s) is not a multiple of anything


def _events(n: int, seed: int, past_sensor: bool = False) -> np.ndarray:
    rng = np.random.default_rng(seed)
    ev = np.zeros(n, EVENT_DTYPE)
    ev["x"] = rng.integers(0, SENSOR[1] + (40 if past_sensor else 0), n)
    ev["y"] = rng.integers(0, SENSOR[0], n)
    ev["t"] = rng.integers(1_000, 101_000, n)
    ev["p"] = rng.integers(0, 2, n)
    return ev


def _scaled_by_hand(events: np.ndarray, scale: float) -> tuple[np.ndarray, tuple[int, int]]:
    """floor(c * s) per event in float64, clamped to the ceil(n * s) grid (the rule, written directly)."""
    size = (math.ceil(SENSOR[0] * scale), math.ceil(SENSOR[1] * scale))
    out = events.copy()
    for name, n_out in (("x", size[1]), ("y", size[0])):
        out[name] = [min(math.floor(float(c) * scale), n_out - 1) for c in events[name]]
    return out, size


@pytest.mark.parametrize("scale", [0.2, 0.31, 0.5, 0.999])
def test_fused_representations_equal_hand_scaled_events(scale: float) -> None:
    ev = _events(20_000, seed=int(scale * 1000))
    by_hand, size = _scaled_by_hand(ev, scale)
    g = grid_map(SENSOR, scale)
    assert g.size == size
    want_v, want_k = event_voxel_and_kymograph(by_hand, size, 1_000, 101_000, num_subblocks=6)
    got_v, got_k = event_voxel_and_kymograph(ev, size, 1_000, 101_000, num_subblocks=6, grid=g)
    np.testing.assert_array_equal(got_v, want_v)
    np.testing.assert_array_equal(got_k.kx, want_k.kx)
    np.testing.assert_array_equal(got_k.ky, want_k.ky)
    assert got_k.counts_x is not None and want_k.counts_x is not None
    np.testing.assert_array_equal(got_k.counts_x, want_k.counts_x)
    with numpy_path():  # the fallback applies the same tables to a copy
        np_v, np_k = event_voxel_and_kymograph(ev, size, 1_000, 101_000, num_subblocks=6, grid=g)
    np.testing.assert_allclose(np_v, want_v, atol=1e-5)
    np.testing.assert_allclose(np_k.kx, want_k.kx, atol=1e-9)


def test_coordinates_past_the_sensor_land_on_the_last_pixel() -> None:
    ev = _events(5_000, seed=3, past_sensor=True)
    assert (ev["x"] >= SENSOR[1]).any()
    by_hand, size = _scaled_by_hand(ev, 0.25)
    assert by_hand["x"].max() == size[1] - 1
    g = grid_map(SENSOR, 0.25)
    np.testing.assert_array_equal(g.apply(ev), by_hand)
    got = event_voxel(ev, size, 1_000, 101_000, grid=g)
    np.testing.assert_array_equal(got, event_voxel(by_hand, size, 1_000, 101_000))


def test_bad_maps_are_named() -> None:
    with pytest.raises(GridMapError, match="scale"):
        grid_map(SENSOR, 0.0)
    with pytest.raises(GridMapError, match="positive"):
        grid_map((0, 10), 0.5)
    g = grid_map(SENSOR, 0.5)
    ev = _events(100, seed=4)
    with pytest.raises(GridMapError, match="grid map"):  # not the grid's size
        event_voxel(ev, (10, 10), 1_000, 101_000, grid=g)
    with pytest.raises(GridMapError, match="exclusive"):
        accumulate(ev, g.size, 1_000, 101_000, np.zeros((100, 2)), grid=g, voxel_bins=5)
