"""emotive_stream's parts without ROS: inputs, the output table, stats snapshot, the worker queues
and the live stream's two stages."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
import pytest

from emotive_core.events import EVENT_DTYPE
from emotive_core.predictor import EventWindow
from emotive_stream import inputs, outputs
from emotive_stream.live import PUBLISH_QUEUE_SIZE, LiveStream
from emotive_stream.outputs import OUTPUTS, OutputError, OutputOptions, warm_up
from emotive_stream.pipeline import Job, MotionLike, Pipeline, PipelineConfig, PipelineError, WindowOutput
from emotive_stream.predictors import MeanDisplacementPredictor
from emotive_stream.worker import Stage, Worker, WorkerCounters
from msg_adapters import images, pointcloud

H, W = 6, 8


class _Decoder:
    """Events pass through; ROS time = 1000 x event time (us)."""

    sensor_size = (H, W)

    def decode(self, msg: np.ndarray) -> np.ndarray:
        return msg

    def to_ros_time_ns(self, t_us: int) -> int:
        return 1000 * int(t_us)


def _events(t_from: int, t_to: int, step: int = 1000) -> np.ndarray:
    ev = np.zeros(len(range(t_from, t_to, step)), EVENT_DTYPE)
    ev["t"] = np.arange(t_from, t_to, step)
    ev["x"] = (ev["t"] // 10_000) % W
    ev["y"] = 2
    return ev


def _pipe(**cfg: object) -> Pipeline:
    return Pipeline(MeanDisplacementPredictor(), PipelineConfig(window_us=10_000, **cfg), _Decoder())  # type: ignore[arg-type]


# ------------------------------------------------------------------ inputs
def test_depth_16uc1_is_millimetres_and_zero_is_unknown() -> None:
    mm = np.array([[0, 1500], [250, 65535]], np.uint16)
    d = inputs.depth_image_to_metres(images.image_msg(mm, "16UC1", 0, "cam", "rosbags"))
    assert d.dtype == np.float32 and np.isnan(d[0, 0])
    np.testing.assert_allclose(d[[0, 1, 1], [1, 0, 1]], [1.5, 0.25, 65.535], rtol=1e-6)
    metres = np.array([[2.0, -1.0]], np.float32)
    m = inputs.depth_image_to_metres(images.image_msg(metres, "32FC1", 0, "", "rosbags"))
    assert m[0, 0] == 2.0 and np.isnan(m[0, 1])
    with pytest.raises(inputs.DepthImageError, match="expected 32FC1"):
        inputs.depth_image_to_metres(images.image_msg(np.zeros((2, 2), np.uint8), "mono8", 0, "", "rosbags"))


def test_camera_info_without_intrinsics_is_ignored_and_a_depth_of_another_size_refused() -> None:
    pipe = _pipe()
    K = np.array([[50.0, 0, 3.5], [0, 50.0, 2.5], [0, 0, 1]])
    assert pipe.set_camera_info(images.camera_info_msg(K, (H, W), 0, "cam", "rosbags"))
    assert not pipe.set_camera_info(images.camera_info_msg(np.zeros((3, 3)), (H, W), 0, "cam", "rosbags"))
    pipe.feed(_events(0, 5000))  # the sensor size is known from here on
    with pytest.raises(inputs.DepthImageError, match="depth image is 3x2, events are 8x6"):
        pipe.set_depth_image(images.image_msg(np.ones((2, 3), np.float32), "32FC1", 0, "", "rosbags"))
    pipe.set_depth_image(images.image_msg(np.full((H, W), 4.0, np.float32), "32FC1", 0, "", "rosbags"))
    jobs = pipe.feed(_events(5000, 40_000))
    assert jobs and all(j.K is not None and np.array_equal(j.K, K) for j in jobs)  # zeros did not replace K
    assert all(j.depth is not None and (j.depth == 4.0).all() for j in jobs)


# ------------------------------------------------------------ output table
def test_every_output_builds_its_message_type_for_both_backends() -> None:
    pipe = _pipe()
    outs = [pipe.process(j) for j in pipe.feed(_events(0, 50_000))]
    out = outs[-1]
    for backend in ("rosbags", "rclpy"):
        for name, output in OUTPUTS.items():
            built = output.build(out, OutputOptions(), backend)
            if name == "trajectory":  # the stand-in has no trajectory
                assert built == []
                continue
            assert [stamp for stamp, _ in built] == [out.job.stamp_ns]
            cls = type(built[0][1])
            typename = getattr(cls, "__msgtype__", f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}")
            assert typename == output.msg_type, name
    cloud = OUTPUTS["scene_flow"].build(out, OutputOptions(scene_flow_stride=3), "rosbags")[0][1]
    pts = pointcloud.pointcloud2_to_array(cloud)
    assert pts.shape == (2, 3) and pts.dtype.names[3:] == ("vx_over_z", "vy_over_z", "vz_over_z")
    np.testing.assert_array_equal(pts["x"], out.scene_flow_points()["x"][::3, ::3])
    for bad in (dict(sub_steps=0), dict(scene_flow_stride=0), dict(flow_vis_max_flow=float("nan"))):
        with pytest.raises(OutputError):
            OutputOptions(**bad)  # type: ignore[arg-type]


def test_warm_up_builds_every_output_with_and_without_depth(monkeypatch: pytest.MonkeyPatch) -> None:
    """The node's warm-up runs every builder (the scene flow metric and normalised) to the end."""
    seen: list[tuple[str, bool, int]] = []

    def recording(name: str, build: outputs.Builder) -> outputs.Builder:
        def run(out: WindowOutput, opts: OutputOptions, backend: images.Backend) -> list[outputs.Stamped]:
            built = build(out, opts, backend)
            seen.append((name, out.metric, len(built)))
            return built

        return run

    table = {n: outputs.Output(o.msg_type, recording(n, o.build), o.sub_stepped) for n, o in OUTPUTS.items()}
    monkeypatch.setattr(outputs, "OUTPUTS", table)
    warm_up(OutputOptions(sub_steps=2))
    expected = sorted(  # no trajectory (made-up window): nothing built for it
        (n, metric, 0 if n == "trajectory" else (2 if o.sub_stepped else 1))
        for n, o in OUTPUTS.items()
        for metric in (False, True)
    )
    assert sorted(seen) == expected


# ------------------------------------------------------ stats and resets
def test_stats_snapshot_is_a_copy_and_resets_are_told_once() -> None:
    pipe = _pipe()
    pipe.feed(_events(0, 30_000))
    snap = pipe.stats_snapshot()
    pipe.feed(_events(30_000, 60_000))
    assert snap.windower.events_in == 30 and pipe.stats_snapshot().windower.events_in == 60
    assert snap.pipeline.jobs < pipe.stats.jobs and snap.decoder.packets == 0  # no DecoderStats: zeros
    assert pipe.new_resets() == []
    pipe.feed(_events(0, 20_000))  # back in time: a bag loop
    told = pipe.new_resets()
    assert [r.reason for r in told] == ["backwards"] and pipe.new_resets() == []


# ------------------------------------------------------------------ worker
def _jobs(n: int) -> list[Job]:
    pipe = _pipe()
    jobs = pipe.feed(_events(0, (n + 2) * 10_000))
    assert len(jobs) >= n
    return jobs[:n]


@pytest.mark.parametrize("stage", ["predict", "publish"])
def test_worker_drops_the_oldest_when_full_and_survives_errors(stage: Stage) -> None:
    gate, seen = threading.Event(), []

    def handle(job: Job, received: float) -> bool:
        gate.wait(5.0)
        if job.seq == 3:
            raise RuntimeError("bad window")
        seen.append(job.seq)
        return job.seq != 4  # job 4: nobody subscribed

    failed: list[int] = []
    worker = Worker(handle, 2, lambda job, err: failed.append(job.seq), WorkerCounters(), stage)
    jobs = _jobs(6)
    worker.submit(jobs[:1], time.monotonic())
    deadline = time.monotonic() + 5.0
    while worker.queue and time.monotonic() < deadline:  # job 0 taken: the thread waits in handle
        time.sleep(0.001)
    worker.submit(jobs[1:], time.monotonic())  # 5 more into a queue of 2: jobs 1..3 dropped
    assert [j.seq for j, _ in worker.queue] == [4, 5]
    gate.set()
    while not worker.idle() and time.monotonic() < deadline:
        time.sleep(0.001)
    c = worker.counters
    # the predict stage counts windows in and its drops; the publish stage its drops and what it published
    want = (6, 3, 0, 0) if stage == "predict" else (0, 0, 3, 2)
    assert (c.queued, c.dropped, c.publish_dropped, c.published) == want
    assert (c.no_subscriber, c.errors) == (1, 0)
    assert seen == [0, 4, 5] and failed == []
    worker.submit([jobs[3]], time.monotonic())  # raises in handle: counted, the thread goes on
    worker.submit([jobs[5]], time.monotonic())
    while not worker.idle() and time.monotonic() < deadline:
        time.sleep(0.001)
    assert failed == [3] and worker.counters.errors == 1 and worker.thread.is_alive()
    worker.stop()
    assert not worker.thread.is_alive()
    with pytest.raises(PipelineError, match="queue_size"):
        Worker(handle, 0, lambda job, err: None, WorkerCounters(), stage)


class _LoggingPredictor(MeanDisplacementPredictor):
    """The stand-in, logging ("predict", window start us) into `log` as each prediction starts."""

    def __init__(self, log: list[tuple[str, int | None]]) -> None:
        self.log = log

    def predict_window(
        self,
        window: EventWindow,
        sensor_size: tuple[int, int],
        iters: int | None = None,
        input_scale: float = 1.0,
    ) -> MotionLike:
        self.log.append(("predict", window.t_start_us))
        return super().predict_window(window, sensor_size, iters, input_scale)


def _wait(cond: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.001)
    return cond()


def test_live_stream_publishes_while_predicting_the_next_window_in_order_dropping_the_oldest() -> None:
    """Two stages: window k + 1 is predicted while window k is still being published (a publish
    that waits for a gate: with one thread, prediction k + 1 could not start); windows are published
    in the order predicted; a publish slower than prediction drops the oldest unpublished window
    (counted); idle only when both stages are; an error publishing one window is reported and both
    threads go on."""
    log: list[tuple[str, int | None]] = []
    gate = threading.Event()
    warned: list[tuple[str, str]] = []

    def publish(out: WindowOutput, stopping: Callable[[], bool]) -> None:
        t = out.job.window.t_start_us
        log.append(("publish start", t))
        gate.wait(10.0)
        if out.job.seq == 6:
            raise RuntimeError("bad message")
        log.append(("published", t))

    pipe = Pipeline(_LoggingPredictor(log), PipelineConfig(window_us=10_000), _Decoder())
    stream = LiveStream(
        pipe, 10, publish, lambda: True, lambda t: None, lambda t: None, lambda k, t: warned.append((k, t))
    )
    jobs = pipe.feed(_events(0, 100_000))
    assert len(jobs) >= 8
    t = [j.window.t_start_us for j in jobs]
    c = stream.worker.counters
    assert PUBLISH_QUEUE_SIZE == 2  # the drops below follow from it
    try:
        stream.worker.submit(jobs[:1], time.monotonic())
        assert _wait(lambda: ("publish start", t[0]) in log)  # publishing window 0 waits for the gate
        assert stream.worker.idle() and not stream.idle()  # the publish stage still holds window 0
        stream.worker.submit(jobs[1:2], time.monotonic())
        assert _wait(lambda: ("predict", t[1]) in log)  # predicted while window 0 is being published
        assert ("published", t[0]) not in log
        stream.worker.submit(jobs[2:5], time.monotonic())  # 2, 3, 4 predicted; the publish queue holds 2
        assert _wait(lambda: ("predict", t[4]) in log and stream.worker.idle())
        assert [out.job.seq for out, _ in stream.publisher.queue] == [3, 4]
        gate.set()
        assert _wait(stream.idle)
        assert log == [
            ("predict", t[0]), ("publish start", t[0]), ("predict", t[1]), ("predict", t[2]),
            ("predict", t[3]), ("predict", t[4]), ("published", t[0]),
            ("publish start", t[3]), ("published", t[3]), ("publish start", t[4]), ("published", t[4]),
        ]  # fmt: skip
        # the queue held 1, 2 when 3 came (1 dropped), then 2, 3 when 4 came (2 dropped)
        assert (c.queued, c.dropped, c.publish_dropped, c.published, c.errors) == (5, 0, 2, 3, 0)
        assert c.latency_last_s > 0
        del log[:]
        for job in jobs[6:8]:  # publishing window 6 raises; one at a time: none dropped
            stream.worker.submit([job], time.monotonic())
            assert _wait(stream.idle)
        assert [e for e in log if e[0] == "published"] == [("published", t[7])]
        assert (c.published, c.publish_dropped, c.errors) == (4, 2, 1)
        assert [k for k, _ in warned] == ["work:RuntimeError"] and "window 6" in warned[0][1]
        assert stream.worker.thread.is_alive() and stream.publisher.thread.is_alive()
    finally:
        gate.set()
        stream.stop()
    assert not stream.worker.thread.is_alive() and not stream.publisher.thread.is_alive()


class _WarmingPredictor(_LoggingPredictor):
    """Logs ("warm_up", (H, W, input scale)) on the thread that warms it; the first one fails when asked."""

    def __init__(self, log: list[tuple[str, object]], fail: bool = False) -> None:
        super().__init__(log)  # type: ignore[arg-type]
        self.fail, self.threads = fail, []  # type: ignore[var-annotated]

    def warm_up(
        self, sensor_size: tuple[int, int], window_us: int, iters: int | None = None, input_scale: float = 1.0
    ) -> bool:
        self.threads.append(threading.current_thread().name)
        self.log.append(("warm_up", (*sensor_size, window_us, input_scale)))  # type: ignore[arg-type]
        if self.fail:
            self.fail = False
            raise RuntimeError("no graph")
        return True


@pytest.mark.parametrize("fail", [False, True])
def test_live_stream_warms_the_predictor_up_once_per_size_before_its_first_window(fail: bool) -> None:
    """The first packet tells the sensor size: the predict stage warms the predictor up for it (at the
    pipeline's window and input scale) before predicting any window, once; a failing warm-up is
    said once and the windows go on."""
    log: list[tuple[str, object]] = []
    warned: list[str] = []
    pred = _WarmingPredictor(log, fail)
    pipe = Pipeline(pred, PipelineConfig(window_us=10_000, input_scale=0.5), _Decoder())  # type: ignore[arg-type]
    stream = LiveStream(
        pipe, 10, lambda out, stop: None, lambda: True, lambda t: None, lambda t: None,
        lambda k, t: warned.append(k),
    )  # fmt: skip
    stream.poll_subscribers()
    try:
        for k in range(6):
            stream.on_events(_events(k * 10_000, (k + 1) * 10_000))
        assert _wait(lambda: stream.idle() and len([e for e in log if e[0] == "predict"]) == 4)
    finally:
        stream.stop()
    assert log[0] == ("warm_up", (H, W, 10_000, 0.5)) and [e[0] for e in log].count("warm_up") == 1
    assert pred.threads == ["emotive_inference"]  # the predict stage's thread, not the decode thread
    assert warned == (["warm:RuntimeError"] if fail else [])
