"""The parameters of `emotive_node`: ONE table of plain data, and the checks it implies.

The table (`PARAMETERS`) is the only place a parameter is declared: the node declares its ROS
parameters from it, `emotive_node --help` prints it, `config/emotive_node.yaml` lists it (a test
keeps the two equal) and other front ends may generate flags from it. No rclpy here.

Topics are relative names (ros-event-camera convention): run the node in the camera's namespace
(`-r __ns:=/event_camera`) and `events` resolves to `/event_camera/events`; remap with
`-r events:=/other/events` or set the parameter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from emotive_core.errors import EmotiveError
from msg_adapters.event_types import EVENT_KINDS

__all__ = [
    "AUTO",
    "PARAMETERS",
    "ParameterError",
    "Param",
    "by_name",
    "check_device",
    "defaults",
    "help_text",
    "validate",
]

#: `input_scale: auto`: the checkpoint's training size (see `emotive_core.model.weights`).
AUTO = "auto"


class ParameterError(EmotiveError):
    """A node parameter with a value it cannot take; the message names it and the allowed values."""


@dataclass(frozen=True)
class Param:
    """One parameter. `kind`: bool, int, float, str, or "scale" (a float or the string "auto").

    `lo` / `hi`: inclusive numeric range; `choices`: the allowed strings (None = any);
    `read_only`: fixed at start-up.
    """

    name: str
    kind: str
    default: Any
    description: str
    read_only: bool = False
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None


#: Event message types the node can subscribe to (ROS 2 names).
EVENT_TYPES: tuple[str, ...] = tuple(sorted(EVENT_KINDS))
#: What detect mode (`event_type: ''`) subscribes to before a publisher appears: ros-event-camera's.
DEFAULT_EVENT_TYPE = "event_camera_msgs/msg/EventPacket"
#: The detect-mode rule in words (the parameter's help; README and docs/design-choices.md say the same).
EVENT_TYPE_RULE = (
    f"'' = detect: subscribe at once as {DEFAULT_EVENT_TYPE} (or as the publishers' type if one is "
    "already there), then follow the publishers: if none has that type and one has another known "
    "type, switch to it (logged; diagnostics event_type_switches)"
)

PARAMETERS: tuple[Param, ...] = (
    Param("event_topic", "str", "events", "event input topic, relative to the node's namespace", True),
    Param(
        "event_type",
        "str",
        "",
        f"event message type; {EVENT_TYPE_RULE}",
        True,
        choices=("", *EVENT_TYPES),
    ),
    Param(
        "camera_info_topic", "str", "camera_info", "CameraInfo topic ('' = none: nominal intrinsics)", True
    ),
    Param("depth_topic", "str", "", "depth Image topic, 32FC1 m or 16UC1 mm ('' = none)", True),
    Param("window_ms", "int", 100, "window length in ms", lo=1, hi=1000),
    Param("hop_ms", "int", 0, "hop between window starts in ms; 0 = window_ms", lo=0, hi=1000),
    Param("checkpoint", "str", "", "model checkpoint (.pt); '' = the embedded default", True),
    Param("device", "str", "auto", "torch device: auto, cpu, cuda, cuda:N", True),
    Param("num_threads", "int", 0, "torch CPU threads; 0 = PyTorch's default (one per core)", True, 0, 256),
    Param(
        "precision",
        "str",
        "fp32",
        "inference precision: fp32, or bf16 (faster on AMX / AVX512-BF16 CPUs)",
        True,
        choices=("fp32", "bf16"),
    ),
    Param("iterations", "int", 0, "GRU refinement iterations; 0 = the model's default", lo=0, hi=64),
    Param(
        "input_scale",
        "scale",
        AUTO,
        "model input size / sensor size, 0.125..1; auto = the checkpoint's training size",
        lo=0.125,
        hi=1.0,
    ),
    Param(
        "max_output_rate_hz",
        "float",
        0.0,
        "outputs per second of sensor time; 0 = every window",
        lo=0,
        hi=1000,
    ),
    Param("frame_id", "str", "", "frame_id of the outputs; '' = the input's"),
    Param(
        "scene_flow_frame_id",
        "str",
        "",
        "frame_id of ~/scene_flow (an optical frame: x right, y down, z forward); '' = frame_id",
    ),
    Param(
        "scene_flow_stride",
        "int",
        1,
        "~/scene_flow keeps every N-th pixel in x and y (organised H/N x W/N cloud); 1 = full",
        lo=1,
        hi=64,
    ),
    Param(
        "flow_vis_max_flow",
        "float",
        0.0,
        "~/flow_vis colour-wheel radius in px (fixed scale); 0 = each frame's own maximum",
        lo=0,
        hi=10000,
    ),
    Param(
        "publish_empty", "bool", False, "windows without events: false = publish nothing, true = zero motion"
    ),
    Param("queue_size", "int", 2, "windows waiting for the model; the oldest is dropped", True, 1, 100),
    Param("sensor_width", "int", 0, "sensor width px; 0 = from the messages (<= 2048)", True, 0, 65535),
    Param("sensor_height", "int", 0, "sensor height px; 0 = from the messages (<= 2048)", True, 0, 65535),
    Param(
        "streaming",
        "bool",
        True,
        "stateful inference over the window stream (previous window's voxel and features reused)",
        read_only=True,
    ),
    Param(
        "sub_steps",
        "int",
        1,
        "K: flow and motion_in_depth K times per window, at t0 + j dt / K (j = 1..K), each stamped so",
        True,
        1,
        16,
    ),
)

_TYPES = {"bool": (bool,), "int": (int,), "float": (float, int), "str": (str,)}


def by_name() -> dict[str, Param]:
    """name -> Param."""
    return {p.name: p for p in PARAMETERS}


def defaults() -> dict[str, Any]:
    """name -> default value."""
    return {p.name: p.default for p in PARAMETERS}


def allowed(p: Param) -> str:
    """The allowed values of `p`, in words."""
    if p.choices is not None:
        return ", ".join(repr(c) for c in p.choices)
    if p.kind == "scale":
        return f"{AUTO!r} or a number in [{p.lo:g}, {p.hi:g}]"
    if p.lo is not None:
        return f"{p.kind} in [{p.lo:g}, {p.hi:g}]"
    if p.name == "device":
        return "'auto', 'cpu', 'cuda', 'cuda:N'"
    return f"any {p.kind}"


def _check_one(p: Param, v: Any) -> bool:
    if p.kind == "scale":
        if isinstance(v, str):
            return v == AUTO
        return isinstance(v, (int, float)) and not isinstance(v, bool) and p.lo <= v <= p.hi  # type: ignore[operator]
    if not isinstance(v, _TYPES[p.kind]) or (p.kind != "bool" and isinstance(v, bool)):
        return False
    if p.lo is not None and not p.lo <= v <= p.hi:  # type: ignore[operator]
        return False
    if p.choices is not None and v not in p.choices:
        return False
    if p.name == "device":
        return v in ("auto", "cpu", "cuda") or (v.startswith("cuda:") and v[5:].isdigit())
    if p.kind == "str" and (v != v.strip() or "\n" in v):
        return False
    return True


def validate(values: dict[str, Any]) -> str:
    """'' when `values` (a subset of the parameters) are acceptable, else ONE line naming the
    first bad parameter and its allowed values."""
    table = by_name()
    for name, v in values.items():
        p = table.get(name)
        if p is None:
            return f"unknown parameter {name!r}; known: {', '.join(table)}"
        if not _check_one(p, v):
            return f"parameter {name!r} = {v!r} is not allowed; allowed: {allowed(p)}"
    if {"sensor_width", "sensor_height"} <= set(values) and (values["sensor_width"] > 0) != (
        values["sensor_height"] > 0
    ):
        return "parameters 'sensor_width' and 'sensor_height': both 0 (from the messages) or both > 0"
    window = values.get("window_ms", 100)
    hop = values.get("hop_ms", 0)
    if hop > 10 * window:
        return f"parameter 'hop_ms' = {hop} is more than 10 x window_ms = {window}; allowed: 0..{10 * window}"
    return ""


def check_device(device: str) -> str:
    """'' when torch can use `device` here, else the reason in one line (e.g. no CUDA)."""
    if not device.startswith("cuda"):
        return ""
    import torch

    if not torch.cuda.is_available():
        return (
            f"parameter 'device' = {device!r}: CUDA is not available here (torch {torch.__version__}, "
            f"CUDA build {torch.version.cuda or 'none'}); allowed here: 'auto', 'cpu'"
        )
    index = int(device[5:]) if device.startswith("cuda:") else 0
    if index >= torch.cuda.device_count():
        return (
            f"parameter 'device' = {device!r}: only {torch.cuda.device_count()} CUDA device(s); "
            f"allowed: 'cuda:0'..'cuda:{torch.cuda.device_count() - 1}', 'cpu', 'auto'"
        )
    return ""


def help_text(prog: str = "emotive_node") -> str:
    """What `emotive_node --help` prints: usage and every parameter with default and range."""
    lines = [
        f"usage: {prog} [--ros-args [-r __ns:=/camera] [-p NAME:=VALUE ...] [--params-file FILE]]",
        "",
        "EMoTive: dense optical flow, motion in depth and scene flow from an event camera.",
        "Run it in the camera's namespace: it reads <ns>/events and <ns>/camera_info and publishes",
        "<ns>/emotive_node/{flow, motion_in_depth, scene_flow, flow_vis, mid_vis} and /diagnostics.",
        "",
        "parameters (* = read-only, fixed at start-up):",
    ]
    width = max(len(p.name) for p in PARAMETERS)
    for p in PARAMETERS:
        star = "*" if p.read_only else " "
        lines.append(f"  {p.name:<{width}} {star} default {p.default!r:<9} {p.description}")
        lines.append(f"  {'':<{width}}   allowed {allowed(p)}")
    return "\n".join(lines)
