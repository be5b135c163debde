"""`emotive_node`: events in, optical flow / motion in depth / scene flow out (rclpy glue).

The stream itself is `emotive_stream.live.LiveStream` (decode thread: `event_intake`; predict
thread: the model; publish thread: the output table; each behind a bounded queue that drops the
oldest window). Topics, in the camera's namespace (`-r __ns:=/event_camera`): in `event_topic`
(any supported event type, best effort), `camera_info_topic` (CameraInfo, optional),
`depth_topic` (Image 32FC1 m / 16UC1 mm, optional); out `~/<name>` for each output of
`emotive_stream.outputs.OUTPUTS` (published only while subscribed) and `/diagnostics` (~1 Hz).
Parameters: the node's settings of `emotive_stream/settings.py` (the one schema; `emotive_node
--help`).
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

from emotive_ros.diagnostics import NodeDiagnostics, NodeState
from emotive_ros.event_intake import EventIntake
from emotive_ros.event_type_watch import EventTypeWatch
from emotive_ros.output_publishers import OutputPublishers
from emotive_stream import settings
from emotive_stream.live import LiveStream
from emotive_stream.pipeline import EventDecoder, Pipeline, PipelineConfig, Predictor
from emotive_stream.predictors import load_model

#: Event input: what the drivers publish (best effort, volatile, deep).
EVENT_QOS = QoSProfile(
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
)
#: CameraInfo / depth inputs: accept reliable and best-effort publishers alike.
AUX_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=5)
PARAMETERS = settings.for_front_end("node")  # the node's settings (emotive_stream/settings.py)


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
        ilo, ihi = data.integer_range
        d.integer_range = [IntegerRange(from_value=ilo, to_value=ihi, step=1)]
    if data.floating_point_range is not None:
        lo, hi = data.floating_point_range
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    return d


class EmotiveNode(Node):
    """The EMoTive ROS 2 node. `predictor` / `decoder` may be injected (tests, benchmarks).

    Bad parameters raise `settings.SettingError` with one line naming the parameter and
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
        self.outputs = OutputPublishers(self, settings.output_options(self._values()), self._warn_once)
        self._pubs = self.outputs.pubs
        log = self.get_logger()
        self.stream = LiveStream(
            self.pipeline, int(self._p("queue_size")), self.outputs.publish, lambda: self._any_subscriber(),
            log.info, log.warning, self._warn_once,
        )
        self.worker = self.stream.worker
        self.counters = self.worker.counters
        self._on_events = self.stream.on_events  # tests feed packets here, as the decode thread does
        self.intake = EventIntake(
            EVENT_QOS.depth, self.stream.on_packets, self.stream.bad_packet, self.stream.counters
        )
        if self.pipeline.sensor_size is not None:  # set by the parameters: warm the model up now
            self.stream.warm_up(self.pipeline.sensor_size)
        self.stream.poll_subscribers()
        self.create_timer(0.1, self.stream.poll_subscribers)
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
        model = load_model(settings.model_args(self._values()))  # the device checked against this machine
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

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        values = self._values()
        values.update({p.name: p.value for p in params})
        reason = settings.problem(values)
        return SetParametersResult(successful=not reason, reason=reason)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        with self.stream.lock:
            old = self.pipeline.config
            self.pipeline.reconfigure(self._config())
        if (old.window_us, old.hop_us) != (self.pipeline.config.window_us, self.pipeline.config.hop_us):
            self.get_logger().info(
                f"windowing changed to window {self.pipeline.config.window_us} us, hop "
                f"{self.pipeline.config.hop_us or self.pipeline.config.window_us} us: windows restart"
            )
        if any(p.name == "input_scale" for p in params):
            self.stream.scale_logged = None  # log the new scale at the next window

    @property
    def event_type(self) -> str:
        """The subscribed event message type ('' while none)."""
        return self.event_watch.event_type

    def _any_subscriber(self) -> bool:
        return self.outputs.any_subscriber()

    def idle(self) -> bool:
        """True when no packet waits (in the subscription or the inbox) and no window is queued,
        being processed or being published."""
        return self.intake.idle() and self.stream.idle()  # upstream first: a hand-off is seen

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
        """Stop and join the predict, publish and decode threads, then destroy the node."""
        self.stream.stop()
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
    except settings.SettingError as err:
        print(f"emotive_node: {err}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:  # rclpy's RCLError: Ctrl-C shut the context down while spin made a wait set
        if rclpy.ok():  # (a known rclpy race, ros2/rclpy#1166); anything else is a real error
            raise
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
