"""The one output table: name -> (message type, builder) of every output the stream gives.

The live node publishes through it (`~/<name>`, only outputs with subscribers), `emotive-bag
process` writes through it (`<ns>/<node_name>/<name>`), the demo records its topics:

    for stamp_ns, msg in OUTPUTS["flow"].build(out, OutputOptions(), "rclpy"):
        publisher.publish(msg)

A builder turns one `WindowOutput` into zero or more `(stamp_ns, message)` (the stamp is the
header stamp: the window end, except the trajectory's window start and the sub-steps of
`sub_steps` > 1), made by the `msg_adapters` builders for `backend` "rclpy" or "rosbags".
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_core.events import EVENT_DTYPE
from emotive_stream.pipeline import Job, TrajectoryLike, WindowOutput
from emotive_stream.windows import Window
from msg_adapters import images, pointcloud
from msg_adapters.images import Backend

__all__ = [
    "DEPTH_NORMALISED_FIELDS",
    "OUTPUTS",
    "OUTPUT_NAMES",
    "Output",
    "OutputError",
    "OutputOptions",
    "Stamped",
    "mark_depth_normalised",
    "warm_up",
]

#: One message and its header stamp (ROS ns).
Stamped = tuple[int, Any]


class OutputError(EmotiveError):
    """Output options out of range."""


@dataclass(frozen=True)
class OutputOptions:
    """How the outputs are built (the node's parameters of the same names)."""

    sub_steps: int = 1  # flow / motion in depth messages per window (at t0 + j dt / K, j = 1..K)
    scene_flow_stride: int = 1  # keep pixels (N i, N j) of the scene-flow cloud
    scene_flow_frame_id: str = ""  # "" = the window's frame_id
    flow_vis_max_flow: float = 0.0  # px at the colour wheel's rim; 0 = each frame's own maximum

    def __post_init__(self) -> None:
        if self.sub_steps < 1:
            raise OutputError(f"sub_steps must be >= 1, got {self.sub_steps}")
        if self.scene_flow_stride < 1:
            raise OutputError(f"scene_flow_stride must be >= 1, got {self.scene_flow_stride}")
        if not (self.flow_vis_max_flow >= 0.0 and math.isfinite(self.flow_vis_max_flow)):
            raise OutputError(f"flow_vis_max_flow must be finite and >= 0, got {self.flow_vis_max_flow}")


Builder = Callable[[WindowOutput, OutputOptions, Backend], list[Stamped]]


@dataclass(frozen=True)
class Output:
    """One output: its message type (`pkg/msg/Name`) and its builder; `sub_stepped` outputs carry
    `sub_steps` messages per window."""

    msg_type: str
    build: Builder
    sub_stepped: bool = False


#: PointField names of a depth-normalised cloud (no depth image): positions X/Z0, Y/Z0, 1 keep
#: x, y, z (RViz draws them); the velocity fields say that they are divided by the depth Z0.
DEPTH_NORMALISED_FIELDS = {"vx": "vx_over_z", "vy": "vy_over_z", "vz": "vz_over_z"}


def mark_depth_normalised(cloud: Any) -> None:
    """Rename the velocity PointFields of a scene-flow cloud to `DEPTH_NORMALISED_FIELDS`."""
    for f in cloud.fields:
        f.name = DEPTH_NORMALISED_FIELDS.get(f.name, f.name)


def _flow(out: WindowOutput, opts: OutputOptions, backend: Backend) -> list[Stamped]:
    frame = out.job.frame_id
    return [(t, images.flow_msg(flow, t, frame, backend)) for t, flow, _ in out.sub_steps(opts.sub_steps)]


def _motion_in_depth(out: WindowOutput, opts: OutputOptions, backend: Backend) -> list[Stamped]:
    frame = out.job.frame_id
    return [
        (t, images.motion_in_depth_msg(mid, t, frame, backend)) for t, _, mid in out.sub_steps(opts.sub_steps)
    ]


def _scene_flow(out: WindowOutput, opts: OutputOptions, backend: Backend) -> list[Stamped]:
    points = out.scene_flow_points(opts.scene_flow_stride)
    stamp = out.job.stamp_ns
    cloud = pointcloud.scene_flow_msg(points, stamp, opts.scene_flow_frame_id or out.job.frame_id, backend)
    if not out.metric:
        mark_depth_normalised(cloud)
    return [(stamp, cloud)]


def _flow_vis(out: WindowOutput, opts: OutputOptions, backend: Backend) -> list[Stamped]:
    stamp = out.job.stamp_ns
    max_flow = opts.flow_vis_max_flow or None  # 0: each frame's own maximum
    return [(stamp, images.flow_bgr8_msg(out.flow, stamp, out.job.frame_id, backend, max_flow=max_flow))]


def _mid_vis(out: WindowOutput, opts: OutputOptions, backend: Backend) -> list[Stamped]:
    stamp = out.job.stamp_ns
    return [(stamp, images.motion_in_depth_bgr8_msg(out.motion_in_depth, stamp, out.job.frame_id, backend))]


def _trajectory(out: WindowOutput, opts: OutputOptions, backend: Backend) -> list[Stamped]:
    """The window's per-pixel NURBS on the model's grid (docs/interfaces-trajectory.md; no upsampling
    to the sensor size here: the reader's helper does it), stamped at the window START; none for a
    predictor without a trajectory (the stand-in) or an empty window."""
    from msg_adapters.trajectory import trajectory_msg

    m = out.motion
    if not isinstance(m, TrajectoryLike):
        return []
    dt_us = out.job.window.window_us
    t0_ns = out.job.stamp_ns - dt_us * 1000
    msg = trajectory_msg(m.native_trajectory, dt_us, t0_ns, out.job.frame_id, backend)
    return [(t0_ns, msg)]


_IMAGE = "sensor_msgs/msg/Image"

#: Every output, in the node's order.
OUTPUTS: dict[str, Output] = {
    "flow": Output(_IMAGE, _flow, sub_stepped=True),  # 32FC2 px over the window
    "motion_in_depth": Output(_IMAGE, _motion_in_depth, sub_stepped=True),  # 32FC1 Z1 / Z0
    "scene_flow": Output("sensor_msgs/msg/PointCloud2", _scene_flow),
    "flow_vis": Output(_IMAGE, _flow_vis),  # bgr8 colour wheel
    "mid_vis": Output(_IMAGE, _mid_vis),  # bgr8
    "trajectory": Output(_IMAGE, _trajectory),  # 32FC<C>
}
OUTPUT_NAMES = tuple(OUTPUTS)


#: Size (H, W) of the made-up window that `warm_up` builds.
_WARM_SIZE = (8, 8)


def warm_up(options: OutputOptions, backend: Backend = "rclpy") -> None:
    """Build every output once for a small made-up window, with and without depth, and drop the messages.

    The first build pays one-time costs: imports, colour-map tables and numba compilation, about 0.35 s
    (mid_vis 0.22, flow_vis 0.06, scene_flow 0.05 s at 640x480 here; bench/node.py). The live node
    calls this at start, so that its first window is published as quickly as the next ones.
    """
    H, W = _WARM_SIZE
    none = np.zeros(0, EVENT_DTYPE)
    window = Window(index=0, epoch=0, t_start_us=0, t_end_us=1000, events_prev=none, events_curr=none)
    flow = np.linspace(-1.0, 1.0, 2 * H * W, dtype=np.float32).reshape(2, H, W)
    mid = np.full((H, W), 1.1, np.float32)
    for depth in (None, np.ones((H, W), np.float32)):
        job = Job(window, 1_000_000, "warm_up", (H, W), None if depth is None else np.eye(3), depth, 0)
        out = WindowOutput(job, flow, mid, empty=False, inference_s=0.0)
        for output in OUTPUTS.values():
            output.build(out, options, backend)
