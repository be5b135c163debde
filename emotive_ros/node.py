"""`emotive_node`: events in, optical flow / motion in depth / scene flow out (rclpy glue).

The stream itself is `emotive_stream.live.LiveStream` (decode thread: `event_intake`; worker: the
model and the output table, behind a bounded queue that drops the oldest window). Topics, in the
camera's namespace (`-r __ns:=/event_camera`): in `event_topic` (any supported event type, best
effort), `camera_info_topic` (CameraInfo, optional), `depth_topic` (Image 32FC1 m / 16UC1 mm,
optional); out `~/<name>` for each output of `emotive_stream.outputs.OUTPUTS` (published only
while subscribed) and `/diagnostics` (~1 Hz). Parameters: `emotive_ros/node_params.py`.
"""

from __future__ import annotations

from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image

from emotive_ros import node_params
from emotive_ros.diagnostics import NodeDiagnostics, NodeState
from emotive_ros.event_intake import EventIntake
from emotive_ros.event_type_watch import EventTypeWatch
from emotive_ros.output_publishers import OutputPublishers
from emotive_stream.live import LiveStream
from emotive_stream.outputs import OutputOptions
from emotive_stream.pipeline import EventDecoder, Pipeline, PipelineConfig, Predictor, sensor_size_override
from emotive_stream.predictors import load_predictor

#: Event input: what the drivers publish (best effort, volatile, deep).
EVENT_QOS = QoSProfile(
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
)
#: CameraInfo / depth inputs: accept reliable and best-effort publishers alike.
AUX_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=5)
PARAMETERS = node_params.PARAMETERS  # the one table (emotive_ros/node_params.py)


#: rcl parameter type per `node_params.Param.kind` ("scale": a double or the string "auto").
_ROS_TYPES = {
    "bool": ParameterType.PARAMETER_BOOL,
    "int": ParameterType.PARAMETER_INTEGER,
    "float": ParameterType.PARAMETER_DOUBLE,
    "str": ParameterType.PARAMETER_STRING,
    "scale": ParameterType.PARAMETER_NOT_SET,
}


def _descriptor(p: node_params.Param) -> ParameterDescriptor:
    """The rcl descriptor of a table entry (ranges shown by `ros2 param describe`)."""
    d = ParameterDescriptor(
        name=p.name,
        type=_ROS_TYPES[p.kind],
        description=p.description,
        additional_constraints=f"allowed: {node_params.allowed(p)}",
        read_only=p.read_only,
        dynamic_typing=p.kind == "scale",
    )
    if p.kind == "int" and p.lo is not None:
        d.integer_range = [IntegerRange(from_value=int(p.lo), to_value=int(p.hi), step=1)]
    elif p.kind == "float" and p.lo is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(p.lo), to_value=float(p.hi), step=0.0)]
    return d


class EmotiveNode(Node):
    """The EMoTive ROS 2 node. `predictor` / `decoder` may be injected (tests, benchmarks).

    Bad parameters raise `node_params.ParameterError` with one line naming the parameter and
    its allowed values (`main` prints it and exits 2).
    """

    def __init__(
        self,
        *,
        predictor: Predictor | None = None,
        decoder: EventDecoder | None = None,
        node_name: str = "emotive_node",
        **node_kwargs: Any,
    ) -> None:
        super().__init__(node_name, **node_kwargs)
        self._declare_parameters()
        self._warned: set[str] = set()
        self.model_input_size: tuple[int, int] | None = None  # (H, W) the checkpoint was trained at
        self.model_source, self.random_init = type(predictor).__name__, False
        if predictor is None:
            predictor = self._load_model()
        self.pipeline = Pipeline(predictor, self._config(), decoder)
        options = OutputOptions(
            sub_steps=int(self._p("sub_steps")),
            scene_flow_stride=int(self._p("scene_flow_stride")),
            scene_flow_frame_id=str(self._p("scene_flow_frame_id")),
            flow_vis_max_flow=float(self._p("flow_vis_max_flow")),
        )
        self.outputs = OutputPublishers(self, options, self._warn_once)
        self._pubs = self.outputs.pubs
        log = self.get_logger()
        self.stream = LiveStream(
            self.pipeline, int(self._p("queue_size")), self.outputs.publish, lambda: self._any_subscriber(),
            log.info, log.warning, self._warn_once,
        )
        self._feed_lock, self.worker = self.stream.lock, self.stream.worker
        self.counters = self.worker.counters
        self._on_events, self._poll_subscribers = self.stream.on_events, self.stream.poll_subscribers
        stream = self.stream
        self.intake = EventIntake(EVENT_QOS.depth, stream.on_events, stream.bad_packet, stream.counters)
        self._poll_subscribers()
        self.create_timer(0.1, self._poll_subscribers)
        self.event_watch = EventTypeWatch(
            self, self._p("event_topic"), self._p("event_type"), EVENT_QOS, self.intake, self.stream.restart,
            self._warn_once,
        )
        for topic, msg_type, take in (
            (self._p("camera_info_topic"), CameraInfo, self.stream.camera_info),
            (self._p("depth_topic"), Image, self.stream.depth_image),
        ):
            if topic:
                self.create_subscription(msg_type, topic, take, AUX_QOS)
        if not self._p("depth_topic"):
            log.info(
                "no depth_topic: ~/scene_flow is DEPTH-NORMALISED (positions on the plane Z = 1, "
                "velocity fields vx_over_z, vy_over_z, vz_over_z = S / Z0 per window)"
            )
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._diag = NodeDiagnostics()
        self.create_timer(1.0, self._publish_diagnostics)

    def _load_model(self) -> Predictor:
        reason = node_params.check_device(self._p("device"))
        if reason:
            raise node_params.ParameterError(reason)
        if self._p("num_threads") > 0:
            import torch

            torch.set_num_threads(self._p("num_threads"))
        model = load_predictor(
            self._p("checkpoint"), self._p("device"), self._p("precision"), bool(self._p("streaming"))
        )
        self.model_source, self.random_init = model.source, model.random_init
        self.model_input_size = model.input_size
        if model.random_init:
            self.get_logger().error(
                "NO TRAINED WEIGHTS: running a RANDOMLY INITIALISED EMoTive model; its outputs are "
                "meaningless. Set the 'checkpoint' parameter to a trained checkpoint."
            )
        else:
            self.get_logger().info(f"model weights: {model.source} on {model.device}")
        return model.predictor

    # ------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        """Declare every parameter of `node_params.PARAMETERS`; one-line ParameterError if bad."""
        from rclpy.exceptions import ParameterException

        table = node_params.by_name()
        builtin = {"use_sim_time", "start_type_description_service"}  # declared by rclpy itself
        unknown = sorted(set(self._parameter_overrides) - set(table) - builtin)
        if unknown:  # a shared params file (`/**:`) may carry other nodes' parameters: warn only
            self.get_logger().warning(
                f"ignored unknown parameter(s) {', '.join(unknown)}; known: {', '.join(table)}"
            )
        for p in node_params.PARAMETERS:
            given = self._parameter_overrides.get(p.name)
            value = given.value if given is not None else p.default
            reason = node_params.validate({p.name: value})
            if reason:
                raise node_params.ParameterError(reason)
            try:
                self.declare_parameter(p.name, p.default, _descriptor(p))
            except ParameterException as err:  # rclpy's own checks (types, ranges)
                raise node_params.ParameterError(
                    f"parameter {p.name!r}: {err}; allowed: {node_params.allowed(p)}"
                ) from None
        problem = self._validate({p.name: self._p(p.name) for p in node_params.PARAMETERS})
        if problem:
            raise node_params.ParameterError(problem)

    def _p(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _config(self) -> PipelineConfig:
        window_us = int(self._p("window_ms")) * 1000
        hop_ms = int(self._p("hop_ms"))
        scale = self._p("input_scale")
        return PipelineConfig(
            window_us=window_us,
            hop_us=hop_ms * 1000 if hop_ms else None,
            publish_empty=bool(self._p("publish_empty")),
            iterations=int(self._p("iterations")) or None,
            input_scale=scale if scale == node_params.AUTO else float(scale),
            model_input_size=self.model_input_size,
            max_output_rate_hz=float(self._p("max_output_rate_hz")),
            frame_id=str(self._p("frame_id")),
            sensor_size=sensor_size_override(int(self._p("sensor_height")), int(self._p("sensor_width"))),
        )

    @staticmethod
    def _validate(values: dict[str, Any]) -> str:
        """'' when the values are acceptable, else one line naming the parameter and allowed values."""
        return node_params.validate(values)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        values = {p.name: self.get_parameter(p.name).value for p in node_params.PARAMETERS}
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

    @property
    def _scale_logged(self) -> tuple[int, int] | None:
        """The sensor size whose input scale was last logged (None: log at the next window)."""
        return self.stream.scale_logged

    @_scale_logged.setter
    def _scale_logged(self, size: tuple[int, int] | None) -> None:
        self.stream.scale_logged = size

    @property
    def event_type(self) -> str:
        """The subscribed event message type ('' while none)."""
        return self.event_watch.event_type

    def _any_subscriber(self) -> bool:
        return self.outputs.any_subscriber()

    def idle(self) -> bool:
        """True when no packet waits (in the subscription or the inbox) and no window is queued or
        being processed."""
        return self.intake.idle() and self.worker.idle()

    def diagnostics(self) -> DiagnosticStatus:
        """The node's status: rates, counters and latencies (`emotive_ros.diagnostics`)."""
        w = self.event_watch
        state = NodeState(
            self.get_name(), self._p("event_topic"), w.event_type, w.switches, self.model_source,
            self.random_init, w.waiting,
        )
        return self._diag.status(state, self.pipeline.stats_snapshot(), self.counters, self.stream.counters)

    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray(status=[self.diagnostics()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    def destroy_node(self) -> None:
        """Stop and join the worker and decode threads, then destroy the node."""
        self.worker.stop()
        self.intake.stop()
        super().destroy_node()


def run(args: list[str] | None = None) -> int:
    """Spin the node until Ctrl-C; 0 on a clean stop, 2 (one line on stderr) on bad parameters."""
    import sys

    rclpy.init(args=args)
    node = None
    try:
        node = EmotiveNode()
        rclpy.spin(node)
    except node_params.ParameterError as err:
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
