"""The stream driven offline: messages of one recording, in order, by role -> output messages.

`emotive-bag process` reads a bag and hands each message here by its role (events, CameraInfo,
depth, GT); every window is processed at once (offline nothing is late) and built into the
output table's messages for the caller to write. No rosbags and no rclpy here: the messages are
whatever `msg_adapters` reads, the outputs are built for `backend`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from emotive_core.errors import EmotiveError
from emotive_stream.gt_matching import GtEvaluator
from emotive_stream.outputs import OUTPUTS, OutputOptions
from emotive_stream.pipeline import Pipeline
from msg_adapters import images
from msg_adapters.events import stamp_to_ns
from msg_adapters.images import Backend

__all__ = ["OfflineCounts", "OfflineRun"]

#: One message to write: (topic, header stamp in ROS ns, message).
TopicMessage = tuple[str, int, Any]


@dataclass
class OfflineCounts:
    """What an `OfflineRun` saw and built."""

    messages: int = 0  # event messages, bad ones included
    bad_messages: int = 0  # event messages that failed to deserialise, decode or window
    windows: int = 0
    stamps_ns: list[int] = field(default_factory=list)  # one per window: its end, ROS ns
    outputs: dict[str, int] = field(default_factory=dict)  # topic -> messages built


class OfflineRun:
    """`pipe` over one recording, the outputs `topics` (output name -> topic) built with `options`.

    `evaluator` (optional) gets every prediction and the GT; `warn(key, text)` is told once per
    key of each message skipped (bad event messages, CameraInfo without intrinsics, bad depth).
    """

    def __init__(
        self,
        pipe: Pipeline,
        topics: dict[str, str],
        options: OutputOptions,
        warn: Callable[[str, str], None],
        evaluator: GtEvaluator | None = None,
        backend: Backend = "rosbags",
    ) -> None:
        self.pipe, self.topics, self.options = pipe, topics, options
        self.evaluator, self.backend, self._warn = evaluator, backend, warn
        self.counts = OfflineCounts(outputs=dict.fromkeys(topics.values(), 0))

    def bad_event_message(self, key: str, text: str) -> None:
        """An event message that could not even be read (counted, `warn`ed once per `key`)."""
        self.counts.messages += 1
        self.counts.bad_messages += 1
        self._warn(key, text)

    def camera_info(self, msg: Any) -> None:
        """A CameraInfo message: the intrinsics, as the node takes them."""
        try:
            self.pipe.set_camera_info(msg)
        except EmotiveError as err:
            self._warn("camera_info", f"CameraInfo ignored: {err}")

    def depth_image(self, msg: Any) -> None:
        """A depth Image (32FC1 m / 16UC1 mm), as the node takes it."""
        try:
            self.pipe.set_depth_image(msg)
        except EmotiveError as err:
            self._warn("depth", f"depth image ignored: {err}")

    def ground_truth(self, kind: str, msg: Any) -> None:
        """A GT Image of `kind` (flow 32FC2 / motion_in_depth / depth), given to the evaluator."""
        if self.evaluator is not None:
            arr = images.image_to_flow(msg) if kind == "flow" else images.image_to_numpy(msg)
            self.evaluator.add_gt(kind, stamp_to_ns(msg.header.stamp), arr)

    def events(self, msg: Any) -> list[TopicMessage]:
        """An event message: the output messages of the windows it completed, in order."""
        try:
            jobs = self.pipe.feed(msg)
        except Exception as err:  # any failure of one message drops it, as in the node
            name = type(err).__name__
            self.bad_event_message(f"feed:{name}", f"bad event message skipped: {name}: {err}")
            return []
        self.counts.messages += 1
        built: list[TopicMessage] = []
        for job in jobs:
            res = self.pipe.process(job)
            for name, topic in self.topics.items():
                for stamp, out_msg in OUTPUTS[name].build(res, self.options, self.backend):
                    built.append((topic, stamp, out_msg))
                    self.counts.outputs[topic] += 1
            self.counts.windows += 1
            self.counts.stamps_ns.append(job.stamp_ns)
            if self.evaluator is not None:
                w = job.window
                self.evaluator.add_prediction(
                    job.stamp_ns, w.window_us, res.flow, res.motion_in_depth, w.events_curr, job.K
                )
        return built
