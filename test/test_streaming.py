"""Streaming inference (emotive_core.model.streaming) against the cold path `Emotive.predict`."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from emotive_core.events import make_events
from emotive_core.model.inference import Emotive, default_checkpoint
from emotive_core.model.streaming import StreamingEmotive, forward_splat, warm_start

SIZE = (48, 64)
DT = 50_000


def moving_dots(t_end_us: int, seed: int = 0, n: int = 150, v=(30.0, -12.0)) -> np.ndarray:
    """Events of `n` dots translating at `v` px per window DT, one event per dot every 1 ms."""
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(0, SIZE[1], n)
    y0 = rng.uniform(0, SIZE[0], n)
    ts = np.arange(0, t_end_us, 1000)
    t = np.repeat(ts, n)
    x = (np.tile(x0, ts.size) + v[0] * t / DT) % SIZE[1]
    y = (np.tile(y0, ts.size) + v[1] * t / DT) % SIZE[0]
    return make_events(x.astype(int), y.astype(int), t, rng.integers(0, 2, t.size))


def window(ev: np.ndarray, t0: int) -> tuple[np.ndarray, np.ndarray]:
    t = ev["t"]
    return ev[(t >= t0 - DT) & (t < t0)], ev[(t >= t0) & (t < t0 + DT)]


@pytest.fixture(scope="module")
def model() -> Emotive:
    torch.set_num_threads(1)
    return Emotive.from_checkpoint(default_checkpoint())


def run(pred, ev, t0, iters=2):
    prev, curr = window(ev, t0)
    return pred.predict(prev, curr, SIZE, t_start_us=t0, window_us=DT, iters=iters)


def test_first_window_and_after_reset_equal_cold(model: Emotive) -> None:
    ev = moving_dots(6 * DT)
    stream = StreamingEmotive(model, warm=True)
    for t0 in (DT, 2 * DT):
        got = run(stream, ev, t0)
    # a jump backwards resets: the window equals the cold path bit for bit
    for t0 in (DT, 4 * DT):  # then a gap (4 DT - DT > DT): cold again
        got, want = run(stream, ev, t0), run(model, ev, t0)
        np.testing.assert_array_equal(got.flow, want.flow)
        np.testing.assert_array_equal(got.motion_in_depth, want.motion_in_depth)
        np.testing.assert_array_equal(got.control_points, want.control_points)
    assert stream.stats.cold == 3 and stream.stats.warm == 1 and stream.stats.resets == 2
    stream.reset()
    got, want = run(stream, ev, 5 * DT), run(model, ev, 5 * DT)
    np.testing.assert_array_equal(got.flow, want.flow)


def test_feature_reuse_equals_cold_path(model: Emotive) -> None:
    """Without warm start the reused voxel / feature map change nothing but rounding."""
    ev = moving_dots(5 * DT, seed=1)
    stream = StreamingEmotive(model, warm=False)
    for t0 in (DT, 2 * DT, 3 * DT):
        got, want = run(stream, ev, t0), run(model, ev, t0)
        np.testing.assert_allclose(got.flow, want.flow, atol=1e-3)
        np.testing.assert_allclose(got.motion_in_depth, want.motion_in_depth, atol=1e-4)
    assert stream.stats.features_reused == 2


def test_overlapping_windows_reuse_features_and_warm_start(model: Emotive) -> None:
    ev = moving_dots(5 * DT, seed=2)
    hop = DT // 2
    stream = StreamingEmotive(model, warm=False)
    for k in range(5):
        t0 = DT + k * hop
        got, want = run(stream, ev, t0), run(model, ev, t0)
        np.testing.assert_allclose(got.flow, want.flow, atol=1e-3)
    # windows 2.. start DT after an earlier window: its features are reused
    assert stream.stats.features_reused == 3
    warm = StreamingEmotive(model, warm=True)
    outs = [run(warm, ev, DT + k * hop) for k in range(3)]
    assert warm.stats.warm == 2 and all(np.isfinite(o.flow).all() for o in outs)
    cold = run(model, ev, DT + 2 * hop)
    assert not np.array_equal(outs[-1].flow, cold.flow)  # the warm start did change the refinement


def test_reset_on_sensor_size_and_input_scale(model: Emotive) -> None:
    ev = moving_dots(3 * DT, seed=3)
    stream = StreamingEmotive(model, warm=True)
    run(stream, ev, DT)
    prev, curr = window(ev, 2 * DT)
    got = stream.predict(prev, curr, SIZE, 2 * DT, DT, 2, input_scale=0.5)
    want = model.predict(prev, curr, SIZE, 2 * DT, DT, 2, input_scale=0.5)
    np.testing.assert_array_equal(got.flow, want.flow)
    big = (SIZE[0] + 8, SIZE[1])
    got = stream.predict(prev, curr, big, 3 * DT, DT, 2)  # contiguous in time, another sensor size
    want = model.predict(prev, curr, big, 3 * DT, DT, 2)
    np.testing.assert_array_equal(got.flow, want.flow)


def test_forward_splat_moves_values_and_fills_holes() -> None:
    vals = torch.zeros(1, 1, 4, 5)
    vals[0, 0, 1, 1] = 7.0
    vals[0, 0, 2, 3] = 3.0
    disp = torch.zeros(1, 2, 4, 5)
    disp[0, 0, 1, 1], disp[0, 1, 1, 1] = 2.0, 1.0  # (1, 1) -> (row 2, col 3): averaged with the 3
    out = forward_splat(vals, disp)
    assert out[0, 0, 2, 3] == pytest.approx(5.0)
    assert out[0, 0, 1, 1] == 0.0  # the hole left behind takes its nearest landed value (a zero)
    moved = torch.zeros(1, 2, 4, 5)
    moved[:, 0] = 10.0  # everything leaves the image: nothing lands, zeros
    assert float(forward_splat(vals, moved).abs().sum()) == 0.0


def test_warm_start_of_a_uniform_translation_is_the_previous_curve() -> None:
    """A uniform motion splats onto itself: every initial control point equals the previous one."""
    from emotive_core.model.emotive import CoarseState
    from emotive_core.nurbs import uniform_knots_and_weights

    h8, w8, n = 6, 8, 5
    free = torch.zeros(1, n - 1, 2, h8, w8)
    for j in range(n - 1):
        free[:, j, 0] = 0.5 * (j + 1)  # 1/8-res px; end point 2 px right
    knots, weights, _ = uniform_knots_and_weights((1, h8, w8), n, 3, 6)
    init = warm_start(CoarseState(torch.zeros(1, 1, h8, w8), free, knots, weights), 1.0, 3)
    # columns the motion leaves empty (the first two) take their nearest neighbour: the same values
    torch.testing.assert_close(init, free)


def test_warm_up_leaves_no_state_behind(model: Emotive) -> None:
    """The node's warm-up predicts two made-up windows at DT and 2 DT; a real stream that then starts
    at 3 DT (which would reuse a cached window 2 DT) equals a fresh stream bit for bit, and the
    made-up windows are not counted."""
    ev = moving_dots(6 * DT, seed=3)
    warmed, fresh = StreamingEmotive(model, warm=True), StreamingEmotive(model, warm=True)
    warmed.warm_up(SIZE, DT, iters=2)
    assert warmed.stats.cold == warmed.stats.warm == warmed.stats.resets == 0
    for t0 in (3 * DT, 4 * DT):
        got, want = run(warmed, ev, t0), run(fresh, ev, t0)
        np.testing.assert_array_equal(got.flow, want.flow)
        np.testing.assert_array_equal(got.control_points, want.control_points)
    assert (warmed.stats.cold, warmed.stats.warm) == (fresh.stats.cold, fresh.stats.warm) == (1, 1)
