"""`emotive_node`: events in, optical flow / motion in depth / scene flow out (rclpy).

Executor thread: decode + window (`Pipeline.feed`, cheap). Worker thread: the model
(`Pipeline.process`) and publishing. Between them a bounded queue that drops the OLDEST
window when full (the newest is kept; drops are counted), so memory stays bounded at any
event rate. Outputs are published only to topics that have subscribers.

Topics: the node runs in the camera's namespace (`-r __ns:=/event_camera`, ros-event-camera
convention); inputs are relative names, outputs private (`~/flow` is `/event_camera/emotive_node/flow`):
    in  `event_topic` (events)   any supported event message type, BEST_EFFORT, depth 1000
    in  `camera_info_topic` (camera_info)  sensor_msgs/CameraInfo (optional; intrinsics for scene flow)
    in  `depth_topic`        sensor_msgs/Image 32FC1 (m) or 16UC1 (mm) (optional; metric scene flow)
    out `~/flow` 32FC2, `~/motion_in_depth` 32FC1, `~/scene_flow` PointCloud2 (depth-normalised
        without depth: velocity fields `vx_over_z` ...), `~/flow_vis` and `~/mid_vis` bgr8,
        `~/trajectory` 32FC<C> (docs/interfaces-trajectory.md), `/diagnostics` DiagnosticArray
        (~1 Hz); with `sub_steps` K, `~/flow` and `~/motion_in_depth` carry K messages per window
Parameters: the node's settings of `emotive_stream/settings.py` (the one schema; `emotive_node --help`).
"""

from __future__ import annotations

import importlib
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.callback_groups import CallbackGroup
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, PointCloud2

from emotive_core.errors import EmotiveError
from emotive_stream import settings
from emotive_stream.pipeline import (
    Job,
    LoadedModel,
    Pipeline,
    PipelineConfig,
    Predictor,
    WindowOutput,
    load_predictor,
)
from msg_adapters.events import SensorSizeError

#: Event input: what the drivers publish (best effort, volatile, deep).
EVENT_QOS = QoSProfile(
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
)
#: Outputs: reliable, shallow (images are large).
OUTPUT_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=2)
#: CameraInfo / depth inputs: accept reliable and best-effort publishers alike.
AUX_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=5)

#: The diagnostics WARN level reflects drops / errors / bad packets of this many recent seconds.
RECENT_S = 10.0

#: The decode thread takes event packets from the subscription itself, every this many seconds
#: (and at once after decoding): rclpy's executor cost ~0.3 ms per 1 ms packet alone, ~0.6 ms beside
#: the node's timers and services (51 of the node's 92 ms of CPU per window, bench/node.py), a take
#: loop ~0.08 ms. The packets wait in the subscription's DDS queue (EVENT_QOS.depth) meanwhile.
INTAKE_PERIOD_S = 0.002


class _TakenByTheDecodeThread(CallbackGroup):
    """The event subscription's group: no executor waits on it or takes from it (`can_execute` is
    False); the node's decode thread takes its messages (`EmotiveNode._take_events`)."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        return None


#: Graph poll period while the event type is unknown (s).
DETECT_PERIOD_S = 0.02
PARAMETERS = settings.for_front_end("node")  # the node's settings (emotive_stream/settings.py)
OUTPUT_TOPICS = ("flow", "motion_in_depth", "scene_flow", "flow_vis", "mid_vis", "trajectory")


#: rcl parameter type per `settings.Setting.kind` ("scale": a double or the string "auto").
_ROS_TYPES = {
    "bool": ParameterType.PARAMETER_BOOL,
    "int": ParameterType.PARAMETER_INTEGER,
    "float": ParameterType.PARAMETER_DOUBLE,
    "str": ParameterType.PARAMETER_STRING,
    "scale": ParameterType.PARAMETER_NOT_SET,
}


def _descriptor(s: settings.Setting) -> ParameterDescriptor:
    """The rcl descriptor of a setting (`settings.descriptor`; ranges shown by `ros2 param describe`)."""
    data = settings.descriptor(s)
    d = ParameterDescriptor(
        name=data.name,
        type=_ROS_TYPES[data.kind],
        description=data.description,
        additional_constraints=data.additional_constraints,
        read_only=data.read_only,
        dynamic_typing=data.dynamic_typing,
    )
    if data.integer_range is not None:
        lo, hi = data.integer_range
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    if data.floating_point_range is not None:
        flo, fhi = data.floating_point_range
        d.floating_point_range = [FloatingPointRange(from_value=flo, to_value=fhi, step=0.0)]
    return d


@dataclass
class _Counters:
    queued: int = 0
    dropped: int = 0  # windows dropped from the full queue
    no_subscriber: int = 0  # windows not processed: nobody subscribed to any output
    packets_not_decoded: int = 0  # event messages skipped: nobody subscribed to any output
    published: int = 0
    errors: int = 0
    bad_packets: int = 0  # event messages dropped because they failed to decode or window
    last_error: str = ""
    inbox_dropped: int = 0  # packets dropped before decoding: the decode thread fell a queue depth behind
    latency_last_s: float = 0.0  # last window event received -> outputs published
    latency_total_s: float = 0.0


class EmotiveNode(Node):
    """The EMoTive ROS 2 node. `predictor` / `decoder` may be injected (tests, benchmarks).

    Bad parameters raise `settings.SettingError` with one line naming the parameter and
    its allowed values (`main` prints it and exits 2).
    """

    def __init__(
        self,
        *,
        predictor: Predictor | None = None,
        decoder: Any = None,
        node_name: str = "emotive_node",
        **node_kwargs: Any,
    ) -> None:
        super().__init__(node_name, **node_kwargs)
        self._declare_parameters()
        self._warned: set[str] = set()

        self.model_input_size: tuple[int, int] | None = None  # (H, W) the checkpoint was trained at
        if predictor is None:
            margs = settings.model_args(self._values())  # the device checked against this machine
            if margs.num_threads > 0:
                import torch

                torch.set_num_threads(margs.num_threads)
            model: LoadedModel = load_predictor(
                margs.checkpoint, margs.device, margs.precision, margs.streaming
            )
            predictor = model.predictor
            self.model_source = model.source
            self.random_init = model.random_init
            self.model_input_size = model.input_size
            if model.random_init:
                self.get_logger().error(
                    "NO TRAINED WEIGHTS: running a RANDOMLY INITIALISED EMoTive model; its outputs are "
                    "meaningless. Set the 'checkpoint' parameter to a trained checkpoint."
                )
            else:
                self.get_logger().info(f"model weights: {model.source} on {model.device}")
        else:
            self.model_source = type(predictor).__name__
            self.random_init = False

        self.pipeline = Pipeline(predictor, self._config(), decoder)
        self.queue_size = int(self._p("queue_size"))  # read-only
        self.counters = _Counters()
        self._feed_lock = threading.Lock()
        self._queue: deque[tuple[Job, float]] = deque()
        self._cond = threading.Condition()
        self._stop = False
        self._busy = False
        self._diag_prev = (time.monotonic(), 0)
        # (monotonic s, windows dropped, errors) at each diagnostics tick: WARN looks at the recent past
        self._diag_history: deque[tuple[float, int, int, int]] = deque()
        self._inbox: deque[tuple[Any, float]] = deque(maxlen=EVENT_QOS.depth)  # packets waiting for decode
        self._inbox_cond = threading.Condition()
        self._decoding = False
        self._sub_lock = threading.Lock()  # the event subscription: taken from vs created / destroyed
        self._intake_group = _TakenByTheDecodeThread()
        self._scale_logged: tuple[int, int] | None = None

        self._pubs = {name: self._make_output(name) for name in OUTPUT_TOPICS}
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._active = False  # somebody subscribes to an output: decode events
        self._poll_subscribers()
        self.create_timer(0.1, self._poll_subscribers)
        self._event_sub: Any = None
        self.event_type: str = ""
        self.event_type_switches = 0  # detect mode: subscriptions switched to a publisher's type
        self._detect_timer = None
        if self._p("event_type"):
            self._subscribe_events(self._p("event_type"))
        else:  # detect: subscribe at once to the publishers' type, else DEFAULT_EVENT_TYPE; keep watching
            self._detect_event_type()
            if self._event_sub is None:
                self._try_subscribe_events(settings.DEFAULT_EVENT_TYPE)
            self._detect_timer = self.create_timer(DETECT_PERIOD_S, self._detect_event_type)
        if self._p("camera_info_topic"):
            self.create_subscription(CameraInfo, self._p("camera_info_topic"), self._on_camera_info, AUX_QOS)
        if self._p("depth_topic"):
            self.create_subscription(Image, self._p("depth_topic"), self._on_depth, AUX_QOS)
        else:
            self.get_logger().info(
                "no depth_topic: ~/scene_flow is DEPTH-NORMALISED (positions on the plane Z = 1, "
                "velocity fields vx_over_z, vy_over_z, vz_over_z = S / Z0 per window)"
            )
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self.create_timer(1.0, self._publish_diagnostics)

        self._worker = threading.Thread(target=self._work, name="emotive_inference", daemon=True)
        self._worker.start()
        self._decoder_thread = threading.Thread(target=self._decode_loop, name="emotive_decode", daemon=True)
        self._decoder_thread.start()

    # ------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        """Declare every node setting (`PARAMETERS`) as a parameter; one-line SettingError if bad."""
        from rclpy.exceptions import ParameterException

        table = {p.name: p for p in PARAMETERS}
        builtin = {"use_sim_time", "start_type_description_service"}  # declared by rclpy itself
        unknown = sorted(set(self._parameter_overrides) - set(table) - builtin)
        if unknown:  # a shared params file (`/**:`) may carry other nodes' parameters: warn only
            self.get_logger().warning(
                f"ignored unknown parameter(s) {', '.join(unknown)}; known: {', '.join(table)}"
            )
        for p in PARAMETERS:
            given = self._parameter_overrides.get(p.name)
            settings.check(p.name, given.value if given is not None else p.default)
            try:
                self.declare_parameter(p.name, p.default, _descriptor(p))
            except ParameterException as err:  # rclpy's own checks (types, ranges)
                raise settings.SettingError(
                    p.name, f"setting {p.name!r}: {err}; allowed: {settings.allowed(p)}"
                ) from None
        settings.validate(self._values())

    def _p(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _values(self) -> dict[str, Any]:
        """name -> current value of every parameter."""
        return {p.name: self._p(p.name) for p in PARAMETERS}

    def _config(self) -> PipelineConfig:
        return settings.pipeline_config(self._values(), self.model_input_size)

    @staticmethod
    def _validate(values: dict[str, Any]) -> str:
        """'' when the values are acceptable, else one line naming the parameter and allowed values."""
        return settings.problem(values)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        values = self._values()
        values.update({p.name: p.value for p in params})
        reason = self._validate(values)
        return SetParametersResult(successful=not reason, reason=reason)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        with self._feed_lock:
            old = self.pipeline.config
            self.pipeline.reconfigure(self._config())
        if (old.window_us, old.hop_us) != (self.pipeline.config.window_us, self.pipeline.config.hop_us):
            self.get_logger().info(
                f"windowing changed to window {self.pipeline.config.window_us} us, hop "
                f"{self.pipeline.config.hop_us or self.pipeline.config.window_us} us: windows restart"
            )
        if any(p.name == "input_scale" for p in params):
            self._scale_logged = None

    # ---------------------------------------------------------------- inputs
    def _detect_event_type(self) -> None:
        """Detect mode: follow the event topic's publishers' type (settings.EVENT_TYPE_RULE).

        Polled every `DETECT_PERIOD_S`. Subscribed to a type that no publisher has while a
        publisher has another known type: switch to that type (logged, counted in diagnostics
        `event_type_switches`); packets of the new type published before the new subscription
        matches are lost. DDS cannot hold subscriptions of two types on one topic in one
        participant, so the old subscription goes first."""
        topic = self.resolve_topic_name(self._p("event_topic"))
        types = sorted({info.topic_type for info in self.get_publishers_info_by_topic(topic)})
        if not types or self.event_type in types:
            return
        usable = [t for t in types if t in settings.EVENT_TYPES]
        if not usable:
            self._warn_once(
                f"type:{types}",
                f"{topic} carries {types}, none of them an event type ({', '.join(settings.EVENT_TYPES)})",
            )
            return
        if self._event_sub is not None:
            self.get_logger().info(
                f"{topic}: the publisher's type is {usable[0]}, not {self.event_type}: switching"
            )
            with self._sub_lock:
                self.destroy_subscription(self._event_sub)
                self._event_sub = None
            self.event_type_switches += 1
            self._restart_stream_for_new_type()
        self._try_subscribe_events(usable[0])

    def _restart_stream_for_new_type(self) -> None:
        """After the old-type subscription is gone (executor thread: no packet arrives meanwhile):
        drop the old type's packets still waiting, wait for the one being decoded, and start a
        fresh decoder and window epoch, so that the new type's packets do not meet a decoder
        fixed to the old encoding."""
        with self._inbox_cond:
            self._inbox.clear()
            while self._decoding:
                self._inbox_cond.wait(0.005)
            with self._feed_lock:
                self.pipeline.restart_stream()

    def _try_subscribe_events(self, type_name: str) -> None:
        """Detect mode: `_subscribe_events`, a refusal by the middleware logged once (the next
        poll tries again), e.g. another type's publisher on the topic in this very process."""
        try:
            self._subscribe_events(type_name)
        except _rclpy.RCLError as err:  # what rclpy raises for an rcl / rmw failure
            self._warn_once(f"sub:{type_name}", f"cannot subscribe to the event topic as {type_name}: {err}")

    def _subscribe_events(self, type_name: str) -> None:
        """Subscribe to the event topic as `type_name`; `event_type` is '' if that fails."""
        pkg, _, cls = type_name.split("/")
        self.event_type = ""
        try:
            msg_cls = getattr(importlib.import_module(f"{pkg}.msg"), cls)
        except (ImportError, AttributeError) as err:  # said once: detect mode asks again every poll
            if f"import:{type_name}" not in self._warned:
                self._warned.add(f"import:{type_name}")
                self.get_logger().error(f"cannot import {type_name} for rclpy ({err}); was it built?")
            return
        with self._sub_lock:
            self._event_sub = self.create_subscription(
                msg_cls, self._p("event_topic"), self._queue_events, EVENT_QOS,
                callback_group=self._intake_group,
            )
        self.event_type = type_name
        self.get_logger().info(f"subscribed to {self._event_sub.topic_name} ({type_name}, best effort)")

    def _queue_events(self, msg: Any) -> None:
        """Hand a packet to the decode loop (`_inbox`); the oldest goes when it is full (counted)."""
        with self._inbox_cond:
            if len(self._inbox) == self._inbox.maxlen:
                self.counters.inbox_dropped += 1  # the deque drops the oldest packet itself
            self._inbox.append((msg, time.monotonic()))
            self._inbox_cond.notify()

    def _take_events(self) -> int:
        """Take every packet waiting in the event subscription into `_inbox`; how many."""
        n = 0
        with self._sub_lock:
            sub = self._event_sub
            while sub is not None and not self._stop:
                try:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                except Exception as err:  # noqa: BLE001 - a bad serialised message is one bad packet
                    self._bad_packet(err)
                    break
                if taken is None:
                    break
                self._queue_events(taken[0])
                n += 1
        return n

    def _decode_loop(self) -> None:
        """Decode thread: take packets from the subscription, decode and window them (numba decodes
        without the GIL, so the executor keeps serving timers and parameters meanwhile)."""
        while True:
            if not self._take_events():
                with self._inbox_cond:
                    if not self._inbox and not self._stop:
                        self._inbox_cond.wait(INTAKE_PERIOD_S)
            with self._inbox_cond:
                if self._stop:
                    return
                if not self._inbox:
                    continue
                msg, received = self._inbox.popleft()
                self._decoding = True
            try:
                self._on_events(msg, received)
            except Exception as err:  # never let one message end the decode thread
                self._bad_packet(err)
            finally:
                with self._inbox_cond:
                    self._decoding = False

    def _poll_subscribers(self) -> None:
        """Decode events only while somebody subscribes to an output (ros-event-camera's renderer
        does the same); decoding restarts cleanly (new decoder, new window epoch) when one returns."""
        active = self._any_subscriber()
        if active and not self._active and hasattr(self, "pipeline"):
            with self._feed_lock:
                self.pipeline.restart_stream()
        self._active = active

    def _on_events(self, msg: Any, received: float | None = None) -> None:
        """Decode and window one event message (decode thread); `received`: its arrival, monotonic s."""
        if received is None:
            received = time.monotonic()
        if not self._active:
            self._poll_subscribers()  # a subscriber may have just arrived
            if not self._active:
                self.counters.packets_not_decoded += 1
                return
        resets = self.pipeline.windower.stats.resets
        try:
            with self._feed_lock:
                jobs = self.pipeline.feed(msg)
        except Exception as err:  # any failure of one message drops that message, never the node
            self._bad_packet(err)
            return
        if self.pipeline.windower.stats.resets != resets:
            for r in list(self.pipeline.windower.resets)[-(self.pipeline.windower.stats.resets - resets) :]:
                what = (
                    "jumped backwards (bag loop?)"
                    if r.reason == "backwards"
                    else "jumped forward past max gap"
                )
                self.get_logger().warning(
                    f"event time {what}: {r.last_t_us} us -> {r.new_t_us} us; "
                    f"windows restart (epoch {r.epoch})"
                )
        if not jobs:
            return
        with self._cond:
            for job in jobs:
                if len(self._queue) >= self.queue_size:
                    self._queue.popleft()
                    self.counters.dropped += 1
                self._queue.append((job, received))
                self.counters.queued += 1
            self._cond.notify()

    def _bad_packet(self, err: Exception) -> None:
        """Count a dropped event message and remember why (diagnostics `bad_packets`, `last_error`)."""
        self.counters.bad_packets += 1
        self.counters.last_error = f"{type(err).__name__}: {err}"
        if isinstance(err, SensorSizeError) and "changed" in str(err):
            self.get_logger().warning(
                f"event sensor size changed, packet dropped: {err}", throttle_duration_sec=10.0
            )
            return
        self._warn_once(f"feed:{type(err).__name__}", f"bad event message skipped: {err}")

    def _on_camera_info(self, msg: CameraInfo) -> None:
        K = np.asarray(msg.k, dtype=np.float64).reshape(3, 3)
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            self._warn_once("k0", "CameraInfo has no intrinsics (fx or fy is 0): ignored")
            return
        with self._feed_lock:
            self.pipeline.set_intrinsics(K)

    def _on_depth(self, msg: Image) -> None:
        try:
            depth = depth_image_to_metres(msg)
            size = self.pipeline.sensor_size
            if size is not None and depth.shape != size:
                raise EmotiveError(
                    f"depth image is {depth.shape[1]}x{depth.shape[0]}, events are {size[1]}x{size[0]}"
                )
        except EmotiveError as err:
            self._warn_once("depth", f"depth image ignored: {err}")
            return
        with self._feed_lock:
            self.pipeline.set_depth(depth)

    # ---------------------------------------------------------------- worker
    def _any_subscriber(self) -> bool:
        return any(pub.get_subscription_count() > 0 for pub in self._pubs.values())

    def _work(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._stop:
                    self._cond.wait(0.5)
                if self._stop:
                    return
                job, received = self._queue.popleft()
                self._busy = True
            try:
                self._run_job(job, received)
            finally:
                with self._cond:
                    self._busy = False

    def _run_job(self, job: Job, received: float) -> None:
        if not self._any_subscriber():
            self.counters.no_subscriber += 1
            return
        self._log_input_scale(job.sensor_size)
        try:
            out = self.pipeline.process(job)
            if self._stop:  # shutting down: the context may already be gone
                return
            self._publish(out)
        except Exception as err:  # the worker must survive a bad window
            if self._stop:
                return
            self.counters.errors += 1
            self._warn_once(f"work:{type(err).__name__}", f"window {job.seq} failed: {err!r}")
            return
        c = self.counters
        c.published += 1
        c.latency_last_s = time.monotonic() - received
        c.latency_total_s += c.latency_last_s

    def idle(self) -> bool:
        """True when no packet waits (in the subscription or the inbox) and no window is queued or
        being processed."""
        self._take_events()
        with self._inbox_cond:
            if self._inbox or self._decoding:
                return False
        with self._cond:
            return not self._queue and not self._busy

    def _make_output(self, name: str) -> Any:
        cls = PointCloud2 if name == "scene_flow" else Image
        qos = OUTPUT_QOS
        if name in ("flow", "motion_in_depth") and self._p("sub_steps") > 1:  # K messages per window
            qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, depth=2 * int(self._p("sub_steps")))
        return self.create_publisher(cls, f"~/{name}", qos)

    def _publish(self, out: WindowOutput) -> None:
        from msg_adapters import images, pointcloud

        stamp, frame = out.job.stamp_ns, out.job.frame_id
        pubs = self._pubs
        want_flow = pubs["flow"].get_subscription_count()
        want_mid = pubs["motion_in_depth"].get_subscription_count()
        if want_flow or want_mid:
            steps = out.sub_steps(int(self._p("sub_steps")))
            for t_ns, flow, mid in steps:
                if want_flow:
                    pubs["flow"].publish(images.flow_msg(flow, t_ns, frame))
                if want_mid:
                    pubs["motion_in_depth"].publish(images.motion_in_depth_msg(mid, t_ns, frame))
        m = out.motion
        if pubs["trajectory"].get_subscription_count() and getattr(m, "control_points", None) is not None:
            from msg_adapters.trajectory import trajectory_msg

            dt_us = out.job.window.window_us
            t0_ns = stamp - dt_us * 1000
            traj = trajectory_msg(m.control_points, m.knots, m.weights, m.degree, dt_us, t0_ns, frame)
            pubs["trajectory"].publish(traj)
        if pubs["flow_vis"].get_subscription_count():
            max_flow = float(self._p("flow_vis_max_flow")) or None  # 0: each frame's own maximum
            pubs["flow_vis"].publish(images.flow_bgr8_msg(out.flow, stamp, frame, max_flow=max_flow))
        if pubs["mid_vis"].get_subscription_count():
            pubs["mid_vis"].publish(images.motion_in_depth_bgr8_msg(out.motion_in_depth, stamp, frame))
        if pubs["scene_flow"].get_subscription_count():
            if out.job.K is None:
                self._warn_once("nominalK", "no CameraInfo: scene flow uses nominal intrinsics f = max(H, W)")
            stride = int(self._p("scene_flow_stride"))
            points = np.ascontiguousarray(out.scene_flow_points[::stride, ::stride])
            cloud = pointcloud.scene_flow_msg(points, stamp, str(self._p("scene_flow_frame_id")) or frame)
            if not out.metric:
                self._warn_once(
                    "normalised",
                    "~/scene_flow is DEPTH-NORMALISED (no depth image: positions on Z = 1, velocity "
                    "fields vx_over_z, vy_over_z, vz_over_z); set depth_topic for metres",
                )
                mark_depth_normalised(cloud)
            pubs["scene_flow"].publish(cloud)

    def _log_input_scale(self, sensor_size: tuple[int, int]) -> None:
        """Say once per sensor size / setting which model input size was chosen."""
        if self._scale_logged == sensor_size:
            return
        self._scale_logged = sensor_size
        scale = self.pipeline.input_scale_for(sensor_size)
        H, W = sensor_size
        how = (
            f"auto from the checkpoint's training size {self.model_input_size[0]}x{self.model_input_size[1]}"
            if self.pipeline.config.input_scale == settings.AUTO and self.model_input_size
            else "auto, but the checkpoint records no training size: full resolution"
            if self.pipeline.config.input_scale == settings.AUTO
            else "set by the input_scale parameter"
        )
        self.get_logger().info(
            f"input_scale {scale:.3f} ({how}): sensor {H}x{W} -> model input "
            f"{round(H * scale)}x{round(W * scale)}"
        )

    # ----------------------------------------------------------- diagnostics
    def diagnostics(self) -> DiagnosticStatus:
        """The node's status: rates, counters and latencies."""
        now = time.monotonic()
        events = self.pipeline.windower.stats.events_in
        t_prev, e_prev = self._diag_prev
        rate = (events - e_prev) / max(now - t_prev, 1e-6)
        self._diag_prev = (now, events)
        c, ps, ws = self.counters, self.pipeline.stats, self.pipeline.windower.stats
        dstats = getattr(self.pipeline.decoder, "stats", None)
        seq_gaps = int(getattr(dstats, "seq_gaps", 0))
        dec_dropped = int(getattr(dstats, "dropped", 0))
        e2e_mean_ms = c.latency_total_s / c.published * 1e3 if c.published else 0.0
        values = {
            "event_topic": self._p("event_topic"),
            "event_type": self.event_type or "(waiting for the topic)",
            "event_type_switches": str(self.event_type_switches),
            "model": self.model_source + (" (RANDOM INIT)" if self.random_init else ""),
            "input_event_rate_hz": f"{rate:.0f}",
            "events_received": str(events),
            "windows_queued": str(c.queued),
            "windows_processed": str(ps.processed),
            "windows_published": str(c.published),
            "windows_dropped": str(c.dropped),
            "windows_no_subscriber": str(c.no_subscriber),
            "packets_not_decoded": str(c.packets_not_decoded),
            "windows_empty_skipped": str(ws.empty_skipped),
            "windows_rate_limited": str(ps.rate_limited),
            "time_resets": str(ws.resets),
            "inference_latency_last_ms": f"{ps.inference_last_s * 1e3:.1f}",
            "inference_latency_mean_ms": f"{ps.inference_mean_s * 1e3:.1f}",
            "end_to_end_latency_last_ms": f"{c.latency_last_s * 1e3:.1f}",
            "end_to_end_latency_mean_ms": f"{e2e_mean_ms:.1f}",
            "seq_gaps": str(seq_gaps),
            "decoder_dropped": str(dec_dropped),
            "late_events_dropped": str(ws.late_dropped),
            "overflow_events_dropped": str(ws.overflow_dropped),
            "errors": str(c.errors),
            "bad_packets": str(c.bad_packets + int(getattr(dstats, "bad_packets", 0))),
            "seq_resets": str(int(getattr(dstats, "seq_resets", 0))),
            # sensor-time resets seen by the evt3 decoder (0 until the decoder counts them)
            "sensor_time_resets": str(int(getattr(dstats, "time_resets", 0))),
            "last_error": c.last_error or str(getattr(dstats, "last_error", None) or ""),
        }
        level, message = DiagnosticStatus.OK, "running"
        recent = self._recent(now, int(values["bad_packets"]))
        if self._event_sub is None or (
            self._detect_timer is not None and not self._event_sub.get_publisher_count()
        ):
            level, message = DiagnosticStatus.WARN, "waiting for the event topic"
        elif self.random_init:
            level, message = DiagnosticStatus.WARN, "randomly initialised model"
        elif any(recent):
            level = DiagnosticStatus.WARN
            message = (
                f"in the last {RECENT_S:.0f} s: {recent[0]} windows dropped, {recent[1]} errors, "
                f"{recent[2]} bad packets"
            )
        return DiagnosticStatus(
            level=level,
            name=f"{self.get_name()}: pipeline",
            message=message,
            hardware_id=self._p("event_topic"),
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )

    def _recent(self, now: float, bad_packets: int) -> tuple[int, int, int]:
        """(windows dropped, errors, bad packets) over the last RECENT_S seconds (monotonic `now`).

        The baseline is the newest snapshot at least RECENT_S old (zeros while the node is younger).
        """
        c = self.counters
        hist = self._diag_history
        while len(hist) > 1 and hist[1][0] <= now - RECENT_S:
            hist.popleft()
        base = hist[0][1:] if hist and hist[0][0] <= now - RECENT_S else (0, 0, 0)
        hist.append((now, c.dropped, c.errors, bad_packets))
        return c.dropped - base[0], c.errors - base[1], bad_packets - base[2]

    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray(status=[self.diagnostics()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    # -------------------------------------------------------------- shutdown
    def destroy_node(self) -> None:
        """Stop and join the worker thread, then destroy the node."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        with self._inbox_cond:
            self._inbox_cond.notify_all()
        if self._decoder_thread.is_alive():
            self._decoder_thread.join(timeout=30.0)
        if self._worker.is_alive():
            self._worker.join(timeout=30.0)
        super().destroy_node()


#: PointField names of a depth-normalised cloud (no depth image): positions X/Z0, Y/Z0, 1 keep
#: x, y, z (RViz draws them); the velocity fields say that they are divided by the depth Z0.
DEPTH_NORMALISED_FIELDS = {"vx": "vx_over_z", "vy": "vy_over_z", "vz": "vz_over_z"}


def mark_depth_normalised(cloud: PointCloud2) -> None:
    """Rename the velocity PointFields of a scene-flow cloud to `DEPTH_NORMALISED_FIELDS`."""
    for f in cloud.fields:
        f.name = DEPTH_NORMALISED_FIELDS.get(f.name, f.name)


def depth_image_to_metres(msg: Image) -> np.ndarray:
    """float32 [H, W] metres from a 32FC1 (m) or 16UC1 (mm) Image; 0 and NaN mean unknown (NaN)."""
    from msg_adapters import images

    if msg.encoding not in ("32FC1", "16UC1"):
        raise EmotiveError(f"depth Image.encoding {msg.encoding!r}: expected 32FC1 (m) or 16UC1 (mm)")
    depth = images.image_to_numpy(msg).astype(np.float32)
    if msg.encoding == "16UC1":
        depth *= np.float32(1e-3)
    depth[~(depth > 0)] = np.nan
    return depth


def run(args: list[str] | None = None) -> int:
    """Spin the node until Ctrl-C; 0 on a clean stop, 2 (one line on stderr) on bad parameters."""
    import sys

    rclpy.init(args=args)
    node = None
    try:
        node = EmotiveNode()
        rclpy.spin(node)
    except settings.SettingError as err:
        print(f"emotive_node: {err}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(args: list[str] | None = None) -> int:
    """Console entry point (see `emotive_ros.node_cli.main`)."""
    from emotive_ros.node_cli import main as cli_main

    return cli_main(args)


if __name__ == "__main__":
    raise SystemExit(main())
