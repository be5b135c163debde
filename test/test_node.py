"""EmotiveNode in-process: EventPackets (evt3, mono) and dvs arrays in, outputs out, over loopback DDS.

Tiny sensor (64 x 80), 10 ms windows of 1 ms packets, a bar moving 0.5 px/ms to the right, and
the `MeanDisplacementPredictor` stand-in model: every window's flow must be +5 px in x.
Stamps are checked against the time mapping the messages were built with.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from emotive_core.events import EVENT_DTYPE
from emotive_stream.predictors import MeanDisplacementPredictor

H, W = 64, 80
WINDOW_MS = 10
T_FIRST_US = 5_000_000  # sensor time of the first event
T0_NS = 1_700_000_000 * 1_000_000_000  # ROS time of the first packet
FRAME = "event_cam"
NAMESPACE = "/event_camera"  # the camera's namespace: the node reads <ns>/events, <ns>/camera_info


def packet_events(k: int) -> np.ndarray:
    """Events of 1 ms packet k: one per row, bar at x = 10 + k // 2, times spread over the ms."""
    ev = np.zeros(H, EVENT_DTYPE)
    ev["t"] = T_FIRST_US + k * 1000 + np.arange(H) * (1000 // H)
    ev["x"] = 10 + k // 2
    ev["y"] = np.arange(H)
    ev["p"] = np.arange(H) % 2
    return ev


class Source:
    """Builds event messages of one kind; `expected_stamp_ns(t_us)` is the ROS time of sensor time t."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.seq = 0
        self._evt3_state = None

    @property
    def msg_type(self) -> Any:
        if self.kind == "dvs":
            from dvs_msgs.msg import EventArray

            return EventArray
        from event_camera_msgs.msg import EventPacket

        return EventPacket

    def expected_stamp_ns(self, t_us: int) -> int:
        # packets: the first packet's header stamp T0 is the ROS time of its first event T_FIRST_US;
        # dvs: every event's ts is built as that same ROS time
        return T0_NS + (t_us - T_FIRST_US) * 1000

    def message(self, k: int, events: np.ndarray | None = None) -> Any:
        from msg_adapters.images import header

        ev = packet_events(k) if events is None else events
        t_pkt = int(ev["t"][0])
        stamp = T0_NS + (t_pkt - T_FIRST_US) * 1000
        if self.kind == "dvs":
            from builtin_interfaces.msg import Time
            from dvs_msgs.msg import Event, EventArray

            evs = []
            for e in ev:
                ros_ns = T0_NS + (int(e["t"]) - T_FIRST_US) * 1000
                evs.append(
                    Event(
                        x=int(e["x"]),
                        y=int(e["y"]),
                        polarity=bool(e["p"]),
                        ts=Time(sec=ros_ns // 10**9, nanosec=ros_ns % 10**9),
                    )
                )
            return EventArray(header=header(stamp, FRAME), height=H, width=W, events=evs)
        from event_camera_msgs.msg import EventPacket

        if self.kind == "evt3":
            from emotive_core.recordings.evt3_words import encode_evt3

            data, self._evt3_state = encode_evt3(ev, self._evt3_state)
            time_base = 0
        else:
            from msg_adapters.mono import encode_mono

            data, time_base = encode_mono(ev, t_pkt * 1000)
        self.seq += 1
        return EventPacket(
            header=header(stamp, FRAME),
            height=H,
            width=W,
            seq=self.seq,
            time_base=time_base,
            encoding=self.kind,
            is_bigendian=False,
            events=np.asarray(data, np.uint8).tobytes(),
        )


class Harness:
    """The node plus a helper node publishing events and collecting outputs, one executor."""

    def __init__(
        self, ctx: Any, source: Source, predictor: Any = None, subscribe: tuple[str, ...] = (), **params: Any
    ) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        from emotive_ros.node import EVENT_QOS, EmotiveNode
        from emotive_ros.output_publishers import OUTPUT_QOS

        self.source = source
        overrides = [Parameter("window_ms", value=WINDOW_MS)] + [
            Parameter(k, value=v) for k, v in params.items()
        ]
        if predictor == "model":  # the node loads the real model itself
            predictor = None
        elif predictor is None:
            predictor = MeanDisplacementPredictor()
        self.node = EmotiveNode(
            predictor=predictor, context=ctx, parameter_overrides=overrides, namespace=NAMESPACE
        )
        self.helper = rclpy.create_node("test_helper", context=ctx)
        self.pub = self.helper.create_publisher(source.msg_type, "/event_camera/events", EVENT_QOS)
        self.got: dict[str, list[tuple[float, Any]]] = {}
        for name in subscribe:
            from sensor_msgs.msg import Image, PointCloud2

            cls = PointCloud2 if name == "scene_flow" else Image
            self.got[name] = []
            self.helper.create_subscription(
                cls,
                f"{NAMESPACE}/emotive_node/{name}",
                lambda m, n=name: self.got[n].append((time.monotonic(), m)),
                OUTPUT_QOS,
            )
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.helper)

    def spin_until(self, cond: Callable[[], bool], timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if cond():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return cond()

    def connect(self) -> None:
        outs = [self.node._pubs[n] for n in self.got]
        assert self.spin_until(
            lambda: (
                self.pub.get_subscription_count() > 0 and all(p.get_subscription_count() > 0 for p in outs)
            )
        ), "event subscription / output subscribers not matched within 10 s"

    def publish(self, ks: range | list[int], pace_s: float = 0.0) -> None:
        for k in ks:
            self.pub.publish(self.source.message(k))
            self.executor.spin_once(timeout_sec=pace_s or 0.0)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.helper.destroy_node()


@pytest.fixture
def make_harness(ros_context: Any) -> Iterator[Callable[..., Harness]]:
    made: list[Harness] = []

    def make(*args: Any, **kwargs: Any) -> Harness:
        h = Harness(ros_context, *args, **kwargs)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def window_end_us(k: int) -> int:
    """End of the k-th emitted window (k = 0: the first, [t0 + 10 ms, t0 + 20 ms))."""
    return T_FIRST_US + (k + 2) * WINDOW_MS * 1000


@pytest.mark.parametrize("kind", ["evt3", "mono", "dvs"])
def test_packets_in_flow_mid_and_cloud_out(make_harness: Callable[..., Harness], kind: str) -> None:
    from msg_adapters.images import image_to_flow, image_to_motion_in_depth
    from msg_adapters.pointcloud import pointcloud2_to_array

    detect = kind == "evt3"  # the evt3 case detects the type from the graph
    params = (
        {}
        if detect
        else {
            "event_type": "dvs_msgs/msg/EventArray" if kind == "dvs" else "event_camera_msgs/msg/EventPacket"
        }
    )
    # a queue deep enough that no window is dropped: this test is about the messages, not drops
    h = make_harness(
        Source(kind), subscribe=("flow", "motion_in_depth", "scene_flow"), queue_size=10, **params
    )
    h.connect()
    assert h.spin_until(lambda: h.node.event_type != "", 5.0)
    # 41 ms: windows ending at +20, +30, +40 ms, each completed by the packet at its end. One window
    # at a time: the outputs are RELIABLE with depth 2, so three clouds published back to back to a
    # slow subscriber (a loaded 2-core machine) may overwrite one before it is delivered.
    for n, ks in enumerate((range(21), range(21, 31), range(31, 41)), start=1):
        h.publish(ks, pace_s=0.002)
        # generous: returns as soon as all arrive; a loaded machine can take over 10 s for the clouds
        assert h.spin_until(lambda n=n: all(len(v) >= n for v in h.got.values()), 40.0), {
            k: len(v) for k, v in h.got.items()
        }

    want_stamps = [h.source.expected_stamp_ns(window_end_us(i)) for i in range(3)]
    for name, msgs in h.got.items():
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in msgs]
        assert stamps == want_stamps, name
        assert {m.header.frame_id for _, m in msgs} == {FRAME}
    for _, m in h.got["flow"]:
        assert (m.encoding, m.height, m.width, m.step) == ("32FC2", H, W, W * 8)
        flow = image_to_flow(m)
        np.testing.assert_allclose(flow[0], 5.0, atol=1e-4)  # 0.5 px/ms over 10 ms
        np.testing.assert_allclose(flow[1], 0.0, atol=1e-4)
    for _, m in h.got["motion_in_depth"]:
        assert (m.encoding, m.height, m.width, m.step) == ("32FC1", H, W, W * 4)
        np.testing.assert_allclose(image_to_motion_in_depth(m), 1.0)
    for _, m in h.got["scene_flow"]:
        # no depth image: depth-normalised, and the field names say so (S / Z0)
        assert [f.name for f in m.fields] == ["x", "y", "z", "vx_over_z", "vy_over_z", "vz_over_z"]
        assert {f.datatype for f in m.fields} == {7} and m.point_step == 24 and (m.height, m.width) == (H, W)
        pts = pointcloud2_to_array(m)
        np.testing.assert_allclose(pts["z"], 1.0)  # no depth: depth-normalised, Z0 = 1
        f = float(max(H, W))  # nominal K; M = 1 so S / Z0 = K^-1 (0, [5, 0, 0]) = (5 / f, 0, 0)
        np.testing.assert_allclose(pts["vx_over_z"], 5.0 / f, rtol=1e-4)
        np.testing.assert_allclose(pts["vz_over_z"], 0.0, atol=1e-6)
    assert h.node.pipeline.decoder.stats.seq_gaps == 0


def test_metric_scene_flow_with_camera_info_and_16uc1_depth(make_harness: Callable[..., Harness]) -> None:
    from sensor_msgs.msg import CameraInfo, Image

    from msg_adapters.images import camera_info_msg, image_msg
    from msg_adapters.pointcloud import pointcloud2_to_array

    h = make_harness(
        Source("mono"),
        subscribe=("scene_flow",),
        event_type="event_camera_msgs/msg/EventPacket",
        depth_topic="/depth",
        frame_id="override",
    )
    K = np.array([[50.0, 0, 40.0], [0, 50.0, 32.0], [0, 0, 1.0]])
    depth_mm = np.full((H, W), 2500, np.uint16)
    info_pub = h.helper.create_publisher(CameraInfo, "/event_camera/camera_info", 5)
    depth_pub = h.helper.create_publisher(Image, "/depth", 5)
    h.connect()
    assert h.spin_until(
        lambda: info_pub.get_subscription_count() > 0 and depth_pub.get_subscription_count() > 0
    )
    info_pub.publish(camera_info_msg(K, (H, W), T0_NS, FRAME))
    depth_pub.publish(image_msg(depth_mm, "16UC1", T0_NS, FRAME))
    assert h.spin_until(lambda: h.node.pipeline._K is not None and h.node.pipeline._depth is not None)
    h.publish(range(31), pace_s=0.002)
    assert h.spin_until(lambda: len(h.got["scene_flow"]) >= 2)
    m = h.got["scene_flow"][0][1]
    assert m.header.frame_id == "override"
    pts = pointcloud2_to_array(m)
    np.testing.assert_allclose(pts["z"], 2.5, rtol=1e-6)  # metres from millimetres
    v, u = 10, 70  # X = Z (u - cx) / fx; S = Z K^-1 (M [O, 0]) with M = 1, O = (5, 0)
    assert pts["x"][v, u] == pytest.approx(2.5 * (u - 40.0) / 50.0, rel=1e-5)
    np.testing.assert_allclose(pts["vx"], 2.5 * 5.0 / 50.0, rtol=1e-4)


def test_parameters_validated_with_reasons(make_harness: Callable[..., Harness]) -> None:
    from rclpy.parameter import Parameter

    h = make_harness(Source("mono"), event_type="event_camera_msgs/msg/EventPacket")
    node = h.node
    (res,) = node.set_parameters([Parameter("window_ms", value=5000)])
    assert not res.successful and "window_ms" in res.reason
    res = node.set_parameters_atomically([Parameter("hop_ms", value=5), Parameter("window_ms", value=0)])
    assert not res.successful and "window_ms" in res.reason
    assert node.get_parameter("hop_ms").value == 0  # atomically: nothing changed
    (res,) = node.set_parameters([Parameter("event_topic", value="/other")])
    assert not res.successful and "read-only" in res.reason
    (res,) = node.set_parameters([Parameter("queue_size", value=5)])
    assert not res.successful and "read-only" in res.reason
    (res,) = node.set_parameters([Parameter("frame_id", value=" padded ")])
    assert not res.successful and "frame_id" in res.reason
    assert node.get_parameter("window_ms").value == WINDOW_MS
    desc = node.describe_parameter("window_ms")
    assert (desc.integer_range[0].from_value, desc.integer_range[0].to_value) == (1, 1000)
    (res,) = node.set_parameters([Parameter("window_ms", value=20)])
    assert res.successful
    assert node.pipeline.config.window_us == 20_000 and node.pipeline.windower.window_us == 20_000
    (res,) = node.set_parameters([Parameter("hop_ms", value=300)])
    assert not res.successful and "10 x window_ms" in res.reason


def test_bag_loop_resets_reports_and_keeps_working(make_harness: Callable[..., Harness]) -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    h = make_harness(Source("mono"), subscribe=("flow",), event_type="event_camera_msgs/msg/EventPacket")
    diags: list[DiagnosticArray] = []
    h.helper.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    h.connect()
    h.publish(range(31), pace_s=0.002)  # windows ending +20, +30 ms
    assert h.spin_until(lambda: len(h.got["flow"]) >= 2)
    h.publish(range(31), pace_s=0.002)  # the bag starts again: time jumps back by 30 ms
    assert h.spin_until(lambda: len(h.got["flow"]) >= 4)
    assert h.node.pipeline.windower.stats.resets == 1
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in h.got["flow"]]
    first_two = [h.source.expected_stamp_ns(window_end_us(i)) for i in range(2)]
    assert stamps == first_two + first_two
    for _, m in h.got["flow"][2:]:
        from msg_adapters.images import image_to_flow

        np.testing.assert_allclose(image_to_flow(m)[0], 5.0, atol=1e-4)
    assert h.spin_until(
        lambda: any(
            kv.key == "time_resets" and kv.value == "1" for d in diags for s in d.status for kv in s.values
        ),
        3.0,
    )
    status = diags[-1].status[0]
    keys = {kv.key for kv in status.values}
    assert {
        "input_event_rate_hz",
        "windows_processed",
        "windows_dropped",
        "inference_latency_last_ms",
        "inference_latency_mean_ms",
        "seq_gaps",
        "decoder_dropped",
    } <= keys
    assert status.name == "emotive_node: pipeline"


class SlowPredictor(MeanDisplacementPredictor):
    """Takes `delay` s per window, like a model slower than real time."""

    def __init__(self, delay: float) -> None:
        self.delay = delay
        self.starts: list[int] = []

    def predict_window(self, window, sensor_size, iters=None, input_scale=1.0):  # type: ignore[override]
        self.starts.append(int(window.t_start_us))
        time.sleep(self.delay)
        return super().predict_window(window, sensor_size, iters, input_scale)


def test_burst_larger_than_queue_drops_oldest_and_node_survives(make_harness: Callable[..., Harness]) -> None:
    slow = SlowPredictor(0.25)
    h = make_harness(
        Source("mono"),
        predictor=slow,
        subscribe=("flow",),
        event_type="event_camera_msgs/msg/EventPacket",
        queue_size=1,
    )
    h.connect()
    h.publish(range(121))  # 12 ms of wall time for 11 windows: a burst far faster than the model
    assert h.spin_until(lambda: h.node.counters.queued == 11)
    assert h.spin_until(lambda: not h.node.worker.queue and len(h.got["flow"]) == len(slow.starts), 5.0)
    dropped = h.node.counters.dropped
    assert dropped >= 7 and dropped + len(slow.starts) == 11
    last_start = T_FIRST_US + 11 * WINDOW_MS * 1000  # the newest window was kept
    assert slow.starts[-1] == last_start
    n_before = len(h.got["flow"])
    h.publish(range(121, 141), pace_s=0.002)  # later windows are still processed
    assert h.spin_until(lambda: len(h.got["flow"]) > n_before, 5.0)
    assert h.node.worker.thread.is_alive()
    status = {kv.key: kv.value for kv in h.node.diagnostics().values}
    assert status["windows_dropped"] == str(h.node.counters.dropped)
    assert status["windows_publish_dropped"] == "0"  # the model, not publishing, fell behind


def test_no_subscriber_no_decoding_no_inference_and_clean_shutdown(
    make_harness: Callable[..., Harness],
) -> None:
    """Nobody subscribes to an output: the packets are not even decoded (like ros-event-camera's
    renderer); a subscriber arriving later gets outputs from a clean restart."""
    rec = SlowPredictor(0.0)
    h = make_harness(Source("mono"), predictor=rec, event_type="event_camera_msgs/msg/EventPacket")
    assert h.spin_until(lambda: h.pub.get_subscription_count() > 0)
    h.publish(range(31), pace_s=0.002)
    assert h.spin_until(lambda: h.node.stream.counters.packets_not_decoded == 31)
    assert h.node.pipeline.windower.stats.events_in == 0 and h.node.pipeline.decoder.stats.packets == 0
    assert rec.starts == [] and h.node.pipeline.stats.processed == 0
    from sensor_msgs.msg import Image

    from emotive_ros.output_publishers import OUTPUT_QOS

    got: list[Any] = []
    h.helper.create_subscription(Image, f"{NAMESPACE}/emotive_node/flow", got.append, OUTPUT_QOS)
    assert h.spin_until(lambda: h.node._pubs["flow"].get_subscription_count() > 0)
    h.publish(range(31, 62), pace_s=0.002)
    assert h.spin_until(lambda: len(got) >= 1)
    assert h.node.stream.counters.packets_not_decoded == 31
    threads = (h.node.worker.thread, h.node.stream.publisher.thread)
    h.executor.shutdown()
    h.node.destroy_node()
    assert not any(t.is_alive() for t in threads)
    h.node.destroy_node = lambda: None  # already destroyed


def test_real_model_random_init_runs_and_says_so(make_harness: Callable[..., Harness]) -> None:
    """The node's own model loading: no embedded weights yet -> random init, flagged in diagnostics."""
    from msg_adapters.images import image_to_flow, image_to_motion_in_depth

    h = make_harness(
        Source("evt3"),
        predictor="model",
        subscribe=("flow", "motion_in_depth"),
        event_type="event_camera_msgs/msg/EventPacket",
        device="cpu",
        iterations=1,
    )
    h.connect()
    h.publish(range(21), pace_s=0.002)
    assert h.spin_until(lambda: len(h.got["flow"]) >= 1 and len(h.got["motion_in_depth"]) >= 1, 20.0)
    flow = image_to_flow(h.got["flow"][0][1])
    mid = image_to_motion_in_depth(h.got["motion_in_depth"][0][1])
    assert flow.shape == (2, H, W) and np.isfinite(flow).all()
    assert mid.shape == (H, W) and np.isfinite(mid).all()
    status = h.node.diagnostics()
    values = {kv.key: kv.value for kv in status.values}
    if h.node.random_init:
        assert "RANDOM INIT" in values["model"] and status.message == "randomly initialised model"
    assert float(values["inference_latency_last_ms"]) > 0


def test_console_node_starts_and_stops_on_ctrl_c(tmp_path: Any) -> None:
    """`python -m emotive_ros.node` (the `emotive_node` entry point): starts, SIGINT -> exit 0."""
    import os
    import signal
    import subprocess
    import sys

    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    log = tmp_path / "node.log"
    with open(log, "w") as out:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "emotive_ros.node",
                "--ros-args",
                "-p",
                "device:=cpu",
                "-p",
                "window_ms:=50",
            ],
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
        )
        try:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and "model" not in log.read_text().lower():
                assert proc.poll() is None, log.read_text()
                time.sleep(0.1)
            time.sleep(0.5)
            proc.send_signal(signal.SIGINT)
            rc = proc.wait(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
    text = log.read_text()
    assert rc == 0, text
    assert "Traceback" not in text, text


def test_params_file_lists_every_parameter_with_its_default() -> None:
    from pathlib import Path

    import yaml

    from emotive_ros.node import PARAMETERS
    from emotive_stream import settings

    path = Path(__file__).resolve().parents[1] / "config" / "emotive_node.yaml"
    values = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    assert values == {p.name: p.default for p in PARAMETERS}
    reason = settings.problem({"precision": "fp16"})  # what the node's set-parameters callback answers
    assert "'precision'" in reason and "'fp32', 'bf16'" in reason and "\n" not in reason
    assert settings.problem({"precision": "bf16"}) == ""


def test_flow_vis_fixed_scale_and_decimated_optical_frame_cloud(make_harness: Callable[..., Harness]) -> None:
    from msg_adapters.images import flow_to_bgr, image_to_numpy
    from msg_adapters.pointcloud import pointcloud2_to_array

    h = make_harness(
        Source("mono"),
        subscribe=("flow_vis", "scene_flow"),
        event_type="event_camera_msgs/msg/EventPacket",
        flow_vis_max_flow=10.0,
        scene_flow_stride=4,
        scene_flow_frame_id="event_cam_optical",
    )
    h.connect()
    h.publish(range(31), pace_s=0.002)
    assert h.spin_until(lambda: len(h.got["flow_vis"]) >= 1 and len(h.got["scene_flow"]) >= 1, 40.0)
    flow = np.zeros((2, H, W), np.float32)
    flow[0] = 5.0  # the stand-in model's flow: +5 px in x everywhere
    vis = image_to_numpy(h.got["flow_vis"][0][1])
    assert np.array_equal(vis, flow_to_bgr(flow, max_flow=10.0))  # half the wheel's radius
    assert not np.array_equal(vis, flow_to_bgr(flow))  # not scaled to the frame's own maximum
    m = h.got["scene_flow"][0][1]
    assert m.header.frame_id == "event_cam_optical" and (m.height, m.width) == (H // 4, W // 4)
    pts = pointcloud2_to_array(m)
    f, cx = float(max(H, W)), (W - 1) / 2.0  # nominal intrinsics
    u = np.arange(0, W, 4)
    np.testing.assert_allclose(pts["x"][0], (u - cx) / f, rtol=1e-5, atol=1e-7)  # every 4th pixel
    np.testing.assert_allclose(pts["vx_over_z"], 5.0 / f, rtol=1e-4)


def test_relative_topics_are_remappable(ros_context: Any) -> None:
    from rclpy.parameter import Parameter

    from emotive_ros.node import EmotiveNode

    node = EmotiveNode(
        predictor=MeanDisplacementPredictor(),
        context=ros_context,
        namespace="/cam2",
        cli_args=["--ros-args", "-r", "events:=/elsewhere/events"],
        parameter_overrides=[Parameter("event_type", value="event_camera_msgs/msg/EventPacket")],
    )
    try:
        assert node.intake.sub.topic_name == "/elsewhere/events"
        assert node.resolve_topic_name(node._p("camera_info_topic")) == "/cam2/camera_info"
        assert node._pubs["flow"].topic_name == "/cam2/emotive_node/flow"
    finally:
        node.destroy_node()
