"""The node's output publishers: one `~/<name>` per entry of the output table, fed only when subscribed."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from emotive_stream.outputs import OUTPUTS, OutputOptions, warm_up
from emotive_stream.pipeline import WindowOutput

__all__ = ["OUTPUT_QOS", "OutputPublishers", "message_class"]

#: Outputs: reliable, shallow (images are large); sub-stepped outputs get 2 K (K messages per window).
OUTPUT_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=2)


def message_class(msg_type: str) -> Any:
    """The rclpy class of `pkg/msg/Name` (no rosbags needed)."""
    pkg, _, name = msg_type.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


class OutputPublishers:
    """A publisher per output of `emotive_stream.outputs.OUTPUTS` on `node` (`~/<name>`); `publish`
    builds and sends only the outputs somebody subscribes to (every builder runs once at construction,
    `emotive_stream.outputs.warm_up`). `warn_once(key, text)` logs once."""

    def __init__(self, node: Node, options: OutputOptions, warn_once: Callable[[str, str], None]) -> None:
        self.options, self._warn_once = options, warn_once
        self.pubs: dict[str, Publisher] = {}
        k = options.sub_steps
        for name, output in OUTPUTS.items():
            qos = OUTPUT_QOS
            if output.sub_stepped and k > 1:  # K messages per window
                qos = QoSProfile(
                    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=2 * k
                )
            self.pubs[name] = node.create_publisher(message_class(output.msg_type), f"~/{name}", qos)
        warm_up(options)  # the one-time costs of the builders now, not on the first window

    def any_subscriber(self) -> bool:
        """True when some output has a subscriber."""
        return any(pub.get_subscription_count() > 0 for pub in self.pubs.values())

    def publish(self, out: WindowOutput, stopping: Callable[[], bool]) -> None:
        """Build and publish the subscribed outputs of one window (none once `stopping()`)."""
        wanted = [(name, pub) for name, pub in self.pubs.items() if pub.get_subscription_count()]
        if "scene_flow" in dict(wanted):
            if out.job.K is None:
                self._warn_once("nominalK", "no CameraInfo: scene flow uses nominal intrinsics f = max(H, W)")
            if not out.metric:
                self._warn_once(
                    "normalised",
                    "~/scene_flow is DEPTH-NORMALISED (no depth image: positions on Z = 1, velocity "
                    "fields vx_over_z, vy_over_z, vz_over_z); set depth_topic for metres",
                )
        for name, pub in wanted:
            for _stamp, msg in OUTPUTS[name].build(out, self.options, "rclpy"):
                if stopping():  # shutting down: the context may already be gone
                    return
                pub.publish(msg)
