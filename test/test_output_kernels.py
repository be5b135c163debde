"""The single-pass output kernels against their numpy / torch references (emotive_core.output_kernels)."""

from __future__ import annotations

import numpy as np
import pytest

from emotive_core import output_kernels
from emotive_core.scene_flow import backproject, depth_normalised_scene_flow
from msg_adapters import images

pytestmark = pytest.mark.skipif(not output_kernels.available(), reason="numba unavailable")

H, W = 48, 64
K = np.array([[50.0, 0.5, 31.0], [0.0, 55.0, 23.5], [0.0, 0.0, 1.0]])


def _inputs(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    flow = (rng.standard_normal((2, H, W)) * 5).astype(np.float32)
    mid = np.exp(rng.standard_normal((H, W)) * 0.3).astype(np.float32)
    flow[0, 3, 4] = np.nan
    mid[5, 6] = np.nan
    mid[7, 8] = -1.0
    return flow, mid


@pytest.mark.parametrize("with_depth", [False, True])
def test_scene_flow_block_equals_the_torch_rule(with_depth: bool) -> None:
    flow, mid = _inputs()
    depth = None
    if with_depth:
        depth = np.random.default_rng(1).uniform(1, 20, (H, W)).astype(np.float32)
        depth[10, 11] = np.nan
    block = output_kernels.scene_flow_block(flow, mid, K, depth)
    sf = depth_normalised_scene_flow(flow, mid, K).numpy()
    z = np.ones((H, W), np.float32) if depth is None else depth
    pos = backproject(z, K).numpy()
    ref = np.concatenate([np.moveaxis(pos, 0, -1), np.moveaxis(sf * z[None], 0, -1)], axis=-1)
    np.testing.assert_allclose(block, ref, rtol=2e-5, atol=2e-6, equal_nan=True)
    assert np.isnan(block[3, 4, 3:]).all() and not np.isnan(block[3, 4, :3]).any()


@pytest.mark.parametrize("with_depth", [False, True])
def test_strided_scene_flow_block_is_the_full_block_strided_bit_for_bit(with_depth: bool) -> None:
    """`stride` computes only pixels (s i, s j), with the same arithmetic as the full block."""
    flow, mid = _inputs()
    depth = np.random.default_rng(2).uniform(1, 20, (H, W)).astype(np.float32) if with_depth else None
    full = output_kernels.scene_flow_block(flow, mid, K, depth)
    for s in (2, 3, 7, max(H, W) + 1):
        block = output_kernels.scene_flow_block(flow, mid, K, depth, s)
        assert block.shape == (-(-H // s), -(-W // s), 6)
        np.testing.assert_array_equal(block, full[::s, ::s])


@pytest.mark.parametrize("max_flow", [None, 3.0])
def test_flow_wheel_equals_the_numpy_colour_map(
    monkeypatch: pytest.MonkeyPatch, max_flow: float | None
) -> None:
    flow, _ = _inputs()
    fast = images.flow_to_bgr(flow, max_flow)
    monkeypatch.setenv("EMOTIVE_NO_NUMBA", "1")
    ref = images.flow_to_bgr(flow, max_flow)
    assert fast.shape == ref.shape == (H, W, 3) and fast.dtype == np.uint8
    differ = np.any(fast != ref, axis=-1)
    assert differ.sum() <= 3  # float32 rounding at a look-up cell's edge, at most
    assert np.abs(fast.astype(int) - ref.astype(int)).max() <= 8
    assert (fast[3, 4] == 0).all()


def test_motion_in_depth_colours_equal_the_numpy_colour_map(monkeypatch: pytest.MonkeyPatch) -> None:
    _, mid = _inputs()
    fast = images.motion_in_depth_to_bgr(mid)
    monkeypatch.setenv("EMOTIVE_NO_NUMBA", "1")
    ref = images.motion_in_depth_to_bgr(mid)
    assert np.any(fast != ref, axis=-1).sum() <= 3
    assert (fast[5, 6] == 0).all() and (fast[7, 8] == 0).all()
