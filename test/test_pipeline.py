"""Pipeline: windows reach the predictor intact, empty / rate-limit policies, scene flow, stamps."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from emotive_core.events import EVENT_DTYPE
from emotive_core.predictor import WindowPredictor
from emotive_stream.pipeline import (
    SCENE_FLOW_DTYPE,
    Pipeline,
    PipelineConfig,
    PipelineError,
    nominal_intrinsics,
)
from emotive_stream.predictors import MeanDisplacementPredictor, load_predictor
from emotive_stream.settings import SettingError

H, W = 24, 32


class StubDecoder:
    """Events pass through; event time t (us) maps to ROS time 1e9 + 1000 t (ns)."""

    sensor_size = (H, W)

    def decode(self, msg: np.ndarray) -> np.ndarray:
        return msg

    def to_ros_time_ns(self, t_us: int) -> int:
        return 1_000_000_000 + 1000 * int(t_us)


@dataclass
class _Motion:
    flow: np.ndarray
    motion_in_depth: np.ndarray


class Recorder(WindowPredictor):
    """Records every predict call; returns a fixed flow / motion in depth."""

    def __init__(self, flow: np.ndarray | None = None, mid: np.ndarray | None = None) -> None:
        self.calls: list[dict] = []
        self.flow = np.zeros((2, H, W), np.float32) if flow is None else flow
        self.mid = np.ones((H, W), np.float32) if mid is None else mid

    def predict_window(self, window, sensor_size, iters=None, input_scale=1.0):
        self.calls.append(
            dict(
                prev=window.events_prev["t"].tolist(),
                curr=window.events_curr["t"].tolist(),
                size=sensor_size,
                t_start=window.t_start_us,
                window=window.window_us,
                iters=iters,
                scale=input_scale,
            )
        )
        return _Motion(self.flow, self.mid)


def moving_bar(t_from: int, t_to: int, step_us: int, vx_px_per_ms: float, y: int = 5) -> np.ndarray:
    """One event per `step_us` at a bar moving right at `vx` px/ms."""
    t = np.arange(t_from, t_to, step_us, dtype=np.int64)
    out = np.zeros(len(t), EVENT_DTYPE)
    out["t"] = t
    out["x"] = np.round(2 + vx_px_per_ms * (t - t_from) / 1000).astype(np.uint16)
    out["y"] = y
    out["p"] = 1
    return out


def test_predictor_gets_hand_computed_windows_and_settings() -> None:
    rec = Recorder()
    cfg = PipelineConfig(window_us=100, hop_us=50, iterations=3, input_scale=0.5, frame_id="cam")
    pipe = Pipeline(rec, cfg, StubDecoder())
    jobs = pipe.feed(np.sort(np.array([(1, 1, t, 1) for t in range(0, 280, 20)], EVENT_DTYPE), order="t"))
    outs = [pipe.process(j) for j in jobs]
    assert [c["t_start"] for c in rec.calls] == [100, 150]  # first window needs a full previous one
    assert rec.calls[0]["prev"] == [0, 20, 40, 60, 80] and rec.calls[0]["curr"] == [100, 120, 140, 160, 180]
    assert rec.calls[1]["prev"] == [60, 80, 100, 120, 140] and rec.calls[1]["curr"] == [
        160,
        180,
        200,
        220,
        240,
    ]
    assert {(c["window"], c["iters"], c["scale"], c["size"]) for c in rec.calls} == {(100, 3, 0.5, (H, W))}
    assert [o.job.stamp_ns for o in outs] == [1_000_000_000 + 1000 * 200, 1_000_000_000 + 1000 * 250]
    assert {o.job.frame_id for o in outs} == {"cam"}
    assert all(o.flow.shape == (2, H, W) and o.flow.dtype == np.float32 for o in outs)


def test_mean_displacement_gives_the_bar_speed() -> None:
    pipe = Pipeline(MeanDisplacementPredictor(), PipelineConfig(window_us=10_000), StubDecoder())
    outs = list(pipe.run([moving_bar(0, 35_000, 50, vx_px_per_ms=0.5)]))
    assert len(outs) == 2
    for o in outs:  # 0.5 px/ms over a 10 ms window: 5 px right, none down
        np.testing.assert_allclose(o.flow[0], 5.0, atol=0.05)
        np.testing.assert_allclose(o.flow[1], 0.0, atol=1e-6)


@pytest.mark.parametrize("publish_empty", [False, True])
def test_empty_windows_publish_nothing_or_zero_motion(publish_empty: bool) -> None:
    rec = Recorder(flow=np.full((2, H, W), 7.0, np.float32))
    pipe = Pipeline(rec, PipelineConfig(window_us=100, publish_empty=publish_empty), StubDecoder())
    events = np.array([(1, 1, t, 0) for t in (0, 50, 120, 180, 450)], EVENT_DTYPE)
    outs = list(pipe.run([events]))
    # windows [100, 200) has events; [200, 300) and [300, 400) are empty
    assert [(o.job.window.t_start_us, o.empty) for o in outs] == (
        [(100, False), (200, True), (300, True)] if publish_empty else [(100, False)]
    )
    assert len(rec.calls) == 1  # the model never sees an empty window
    for o in outs[1:]:
        assert not o.flow.any() and np.all(o.motion_in_depth == 1.0) and o.inference_s == 0.0
    assert pipe.windower.stats.empty_skipped == (0 if publish_empty else 2)


def test_rate_limit_in_sensor_time() -> None:
    rec = Recorder()
    pipe = Pipeline(rec, PipelineConfig(window_us=100, hop_us=50, max_output_rate_hz=5_000.0), StubDecoder())
    ends = [
        o.job.window.t_end_us
        for o in pipe.run([np.array([(0, 0, t, 1) for t in range(0, 1000, 10)], EVENT_DTYPE)])
    ]
    # 5 kHz = one output per 200 us of sensor time; windows end every 50 us from 200
    assert ends == [200, 400, 600, 800]
    assert pipe.stats.rate_limited == 12


def test_bad_predictor_output_is_a_typed_error() -> None:
    pipe = Pipeline(
        Recorder(flow=np.zeros((2, H, W + 1), np.float32)), PipelineConfig(window_us=100), StubDecoder()
    )
    (job,) = pipe.feed(np.array([(0, 0, t, 1) for t in (0, 100, 200)], EVENT_DTYPE))
    with pytest.raises(PipelineError, match=r"flow of shape \(2, 24, 33\), expected \(2, 24, 32\)"):
        pipe.process(job)


def test_bad_config_is_rejected() -> None:
    with pytest.raises(SettingError, match=r"'input_scale' = 0.0 .* 'auto' or a number in \[0.125, 1\]"):
        PipelineConfig(input_scale=0.0)
    with pytest.raises(SettingError, match="'iterations' = None"):
        PipelineConfig(iterations=None)  # type: ignore[arg-type]
    with pytest.raises(PipelineError, match="max_output_rate_hz"):
        PipelineConfig(max_output_rate_hz=-1.0)
    with pytest.raises(PipelineError, match="does not exist"):
        load_predictor("/nonexistent/model.pt", "cpu")


def _project(P: np.ndarray, K: np.ndarray) -> np.ndarray:
    uvw = K @ P
    return uvw[:2] / uvw[2]


def test_scene_flow_recovers_constant_velocity_points() -> None:
    """Points moving in 3D, projected at t0 and t1: flow and M = Z1/Z0 must give back S = P1 - P0."""
    K = np.array([[40.0, 0.0, 15.5], [0.0, 38.0, 11.0], [0.0, 0.0, 1.0]])
    rng = np.random.default_rng(3)
    depth = rng.uniform(2.0, 6.0, (H, W)).astype(np.float32)
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    P0 = np.linalg.inv(K) @ np.stack([u.ravel(), v.ravel(), np.ones(H * W)]) * depth.ravel()
    S = np.stack([np.full(H * W, 0.3), np.full(H * W, -0.2), rng.uniform(-0.5, 0.5, H * W)])
    P1 = P0 + S
    flow = (_project(P1, K) - _project(P0, K)).reshape(2, H, W).astype(np.float32)
    mid = (P1[2] / P0[2]).reshape(H, W).astype(np.float32)

    pipe = Pipeline(Recorder(flow, mid), PipelineConfig(window_us=100), StubDecoder())
    pipe.set_intrinsics(K)
    pipe.set_depth(depth)
    (job,) = pipe.feed(np.array([(0, 0, t, 1) for t in (0, 100, 200)], EVENT_DTYPE))
    out = pipe.process(job)
    pts = out.scene_flow_points()
    assert out.metric and pts.dtype == SCENE_FLOW_DTYPE and pts.shape == (H, W)
    np.testing.assert_allclose(np.stack([pts[n].ravel() for n in ("x", "y", "z")]), P0, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(
        np.stack([pts[n].ravel() for n in ("vx", "vy", "vz")]), S, rtol=1e-3, atol=2e-4
    )


def test_scene_flow_without_depth_is_depth_normalised_with_nominal_k() -> None:
    flow = np.zeros((2, H, W), np.float32)
    flow[0] = 2.0
    mid = np.full((H, W), 1.1, np.float32)
    pipe = Pipeline(Recorder(flow, mid), PipelineConfig(window_us=100), StubDecoder())
    (job,) = pipe.feed(np.array([(0, 0, t, 1) for t in (0, 100, 200)], EVENT_DTYPE))
    out = pipe.process(job)
    pts = out.scene_flow_points()
    assert not out.metric
    K = nominal_intrinsics((H, W))
    assert K[0, 0] == max(H, W) and K[0, 2] == (W - 1) / 2
    y, x = 4, 9  # by hand: S / Z0 = K^-1 ((M - 1) (u, v, 1) + M (O, 0))
    rhs = 0.1 * np.array([x, y, 1.0]) + 1.1 * np.array([2.0, 0.0, 0.0])
    want = np.linalg.solve(K, rhs)
    np.testing.assert_allclose([pts["vx"][y, x], pts["vy"][y, x], pts["vz"][y, x]], want, rtol=1e-5)
    assert pts["z"][y, x] == pytest.approx(1.0)


def test_depth_zero_means_unknown_and_wrong_size_is_not_used() -> None:
    pipe = Pipeline(Recorder(), PipelineConfig(window_us=100), StubDecoder())
    d = np.full((H, W), 3.0, np.float32)
    d[0, 0] = 0.0
    pipe.set_depth(d)
    pipe.set_intrinsics(nominal_intrinsics((H, W)))
    (job,) = pipe.feed(np.array([(0, 0, t, 1) for t in (0, 100, 200)], EVENT_DTYPE))
    pts = pipe.process(job).scene_flow_points()
    assert np.isnan(pts["z"][0, 0]) and pts["z"][1, 1] == pytest.approx(3.0)
    pipe.set_depth(np.ones((H + 1, W), np.float32))
    (job,) = pipe.feed(np.array([(0, 0, 300, 1)], EVENT_DTYPE))
    assert job.depth is None
    with pytest.raises(PipelineError, match="intrinsics"):
        pipe.set_intrinsics(np.zeros((3, 3)))


def test_reconfigure_restarts_windows_in_a_new_epoch() -> None:
    rec = Recorder()
    pipe = Pipeline(rec, PipelineConfig(window_us=100), StubDecoder())
    pipe.feed(np.array([(0, 0, t, 1) for t in (0, 100, 200)], EVENT_DTYPE))
    pipe.reconfigure(PipelineConfig(window_us=50))
    jobs = pipe.feed(np.array([(0, 0, t, 1) for t in (300, 350, 400)], EVENT_DTYPE))
    assert [(j.window.epoch, j.window.t_start_us, j.window.t_end_us) for j in jobs] == [(1, 350, 400)]
