"""The settings of the stream: ONE schema (plain data) for `emotive_node` and `emotive-bag process`.

`SETTINGS` is the only place a setting is declared: its name, kind, default, range or choices,
description, whether it is fixed at start-up, and which front ends have it (`node`, `process`
or `both`). From it come
- the node's ROS parameters (`descriptor`: the plain data of a `ParameterDescriptor`; the node
  maps `kind` to the rcl type), `emotive_node --help` (`help_text`) and `config/emotive_node.yaml`
  (a test keeps the two equal);
- the argparse flags of `emotive-bag process` (`add_flags`: `--` + name with `_` -> `-`);
- the pipeline's config (`pipeline_config`) and the model-loading arguments (`model_args`).
Validation (`validate`) lives here once and raises `SettingError` naming the setting and its
allowed values. No rclpy, no argparse at import, no torch (`check_device` imports
it only when asked about a CUDA device).

One name and one sentinel per concept: `iterations` 0 = the model's default (`Emotive`'s
`iters=None`, converted where the pipeline calls the predictor); `input_scale` 0.125..1 or
`auto`; a sensor size of 0 x 0 = from the messages.

Topics (node-only) are relative names (ros-event-camera convention): run the node in the
camera's namespace (`-r __ns:=/event_camera`) and `events` resolves to `/event_camera/events`;
`emotive-bag process` names bag topics (absolute) with its own `--topic`, `--camera-info-topic`
and `--depth-topic`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from emotive_core.errors import EmotiveError
from msg_adapters.event_types import EVENT_KINDS

if TYPE_CHECKING:
    import argparse

    from emotive_stream.outputs import OutputOptions
    from emotive_stream.pipeline import PipelineConfig

__all__ = [
    "AUTO",
    "DEFAULT_EVENT_TYPE",
    "EVENT_TYPES",
    "EVENT_TYPE_RULE",
    "MIN_INPUT_SCALE",
    "SETTINGS",
    "Descriptor",
    "ModelArgs",
    "Setting",
    "SettingError",
    "add_flags",
    "allowed",
    "by_name",
    "check",
    "check_device",
    "defaults",
    "descriptor",
    "flag",
    "for_front_end",
    "help_text",
    "model_args",
    "pipeline_config",
    "problem",
    "validate",
    "values_from_args",
]

Kind = Literal["bool", "int", "float", "str", "scale"]
FrontEnd = Literal["node", "process", "both"]

#: `input_scale: auto`: the checkpoint's training size (see `emotive_core.model.weights`).
AUTO = "auto"
#: The smallest input scale (`emotive_core.model.weights.MIN_INPUT_SCALE`, where `auto` clips;
#: a test keeps the two equal: that module imports torch, this one must not).
MIN_INPUT_SCALE = 0.125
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
#: What `device` accepts, in words (`auto`: cuda when available, else cpu).
DEVICE_WORDS = "'auto', 'cpu', 'cuda', 'cuda:N'"


class SettingError(EmotiveError):
    """A setting with a value it cannot take; the message names it and the allowed values."""

    def __init__(self, name: str, message: str) -> None:
        super().__init__(message)
        self.name = name  # the setting (the first one, for a rule over several)


@dataclass(frozen=True)
class Setting:
    """One setting. `kind`: bool, int, float, str, or "scale" (a float or the string "auto").

    `lo` / `hi`: inclusive numeric range; `choices`: the allowed strings (None = any);
    `read_only`: fixed at start-up (node); `front_end`: node, process or both;
    `aliases`: older flag spellings kept working (process).
    """

    name: str
    kind: Kind
    default: Any
    description: str
    read_only: bool = False
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    front_end: FrontEnd = "both"
    aliases: tuple[str, ...] = ()


SETTINGS: tuple[Setting, ...] = (
    Setting(
        "event_topic",
        "str",
        "events",
        "event input topic, relative to the node's namespace",
        True,
        front_end="node",
    ),
    Setting(
        "event_type",
        "str",
        "",
        f"event message type; {EVENT_TYPE_RULE}",
        True,
        choices=("", *EVENT_TYPES),
        front_end="node",
    ),
    Setting(
        "camera_info_topic",
        "str",
        "camera_info",
        "CameraInfo topic ('' = none: nominal intrinsics)",
        True,
        front_end="node",
    ),
    Setting(
        "depth_topic", "str", "", "depth Image topic, 32FC1 m or 16UC1 mm ('' = none)", True, front_end="node"
    ),
    Setting("window_ms", "int", 100, "window length in ms (paper: 100)", lo=1, hi=1000),
    Setting(
        "hop_ms",
        "int",
        0,
        "hop between window starts in ms, at most 10 x window_ms; 0 = window_ms",
        lo=0,
        hi=1000,
    ),
    Setting("checkpoint", "str", "", "model checkpoint (.pt); '' = the embedded default", True),
    Setting("device", "str", "auto", "torch device; auto = cuda when available, else cpu", True),
    Setting(
        "num_threads",
        "int",
        0,
        "torch CPU threads; 0 = PyTorch's default (one per core)",
        True,
        0,
        256,
        aliases=("--threads",),
    ),
    Setting(
        "precision",
        "str",
        "fp32",
        "inference precision: fp32, or bf16 (faster on AMX / AVX512-BF16 CPUs)",
        True,
        choices=("fp32", "bf16"),
    ),
    Setting(
        "backend",
        "str",
        "torch",
        "inference backend: torch, or onnxruntime (the network in ONNX Runtime: CPU, fp32, streaming)",
        True,
        choices=("torch", "onnxruntime"),
    ),
    Setting("iterations", "int", 0, "GRU refinement iterations; 0 = the model's default", lo=0, hi=64),
    Setting(
        "input_scale",
        "scale",
        AUTO,
        "model input size / sensor size; auto = the checkpoint's training size",
        lo=MIN_INPUT_SCALE,
        hi=1.0,
    ),
    Setting(
        "max_output_rate_hz",
        "float",
        0.0,
        "outputs per second of sensor time; 0 = every window",
        lo=0,
        hi=1000,
    ),
    Setting("frame_id", "str", "", "frame_id of the outputs; '' = the input's"),
    Setting(
        "scene_flow_frame_id",
        "str",
        "",
        "frame_id of ~/scene_flow (an optical frame: x right, y down, z forward); '' = frame_id",
    ),
    Setting(
        "scene_flow_stride",
        "int",
        1,
        "~/scene_flow keeps every N-th pixel in x and y (organised H/N x W/N cloud); 1 = full",
        lo=1,
        hi=64,
    ),
    Setting(
        "flow_vis_max_flow",
        "float",
        0.0,
        "~/flow_vis colour-wheel radius in px (fixed scale); 0 = each frame's own maximum",
        lo=0,
        hi=10000,
    ),
    Setting("publish_empty", "bool", False, "windows without events: false = no output, true = zero motion"),
    Setting(
        "queue_size",
        "int",
        2,
        "windows waiting for the model; the oldest is dropped",
        True,
        1,
        100,
        front_end="node",
    ),
    Setting("sensor_width", "int", 0, "sensor width px; 0 = from the messages (<= 2048)", True, 0, 65535),
    Setting("sensor_height", "int", 0, "sensor height px; 0 = from the messages (<= 2048)", True, 0, 65535),
    Setting(
        "streaming",
        "bool",
        True,
        "stateful inference over the window stream (previous window's voxel and features reused)",
        True,
    ),
    Setting(
        "sub_steps",
        "int",
        1,
        "K: flow and motion_in_depth K times per window, at t0 + j dt / K (j = 1..K), each stamped so",
        True,
        1,
        16,
    ),
)


def for_front_end(front_end: Literal["node", "process"]) -> tuple[Setting, ...]:
    """The settings `front_end` has, in table order."""
    return tuple(s for s in SETTINGS if s.front_end in (front_end, "both"))


def by_name() -> dict[str, Setting]:
    """name -> Setting."""
    return {s.name: s for s in SETTINGS}


def defaults(front_end: Literal["node", "process"] = "node") -> dict[str, Any]:
    """name -> default value, for the settings `front_end` has."""
    return {s.name: s.default for s in for_front_end(front_end)}


def _all_defaults() -> dict[str, Any]:
    """name -> default of every setting (the rules over several settings read the missing ones)."""
    return {s.name: s.default for s in SETTINGS}


def flag(s: Setting) -> str:
    """The command-line flag of `s`: `--` + name with `_` -> `-`."""
    return "--" + s.name.replace("_", "-")


def allowed(s: Setting) -> str:
    """The allowed values of `s`, in words."""
    if s.choices is not None:
        return ", ".join(repr(c) for c in s.choices)
    if s.kind == "scale":
        return f"{AUTO!r} or a number in [{s.lo:g}, {s.hi:g}]"
    if s.lo is not None:
        return f"{s.kind} in [{s.lo:g}, {s.hi:g}]"
    if s.name == "device":
        return DEVICE_WORDS
    if s.kind == "bool":
        return "true, false"
    return f"any {s.kind} (no surrounding spaces)"


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _ok(s: Setting, v: Any) -> bool:
    if s.kind == "scale":
        if isinstance(v, str):
            return v == AUTO
        return _is_number(v) and s.lo <= v <= s.hi
    if s.kind == "bool":
        return isinstance(v, bool)
    if s.kind == "int" and not (isinstance(v, int) and not isinstance(v, bool)):
        return False
    if s.kind == "float" and not _is_number(v):
        return False
    if s.kind == "str" and (not isinstance(v, str) or v != v.strip() or "\n" in v):
        return False
    if s.lo is not None and s.hi is not None and not s.lo <= v <= s.hi:
        return False
    if s.choices is not None and v not in s.choices:
        return False
    if s.name == "device":
        return v in ("auto", "cpu", "cuda") or (v.startswith("cuda:") and v[5:].isdigit())
    return True


def check(name: str, value: Any) -> None:
    """SettingError unless setting `name` may take `value` (one setting alone)."""
    s = by_name()[name]
    if not _ok(s, value):
        raise SettingError(name, f"setting {name!r} = {value!r} is not allowed; allowed: {allowed(s)}")


def problem(values: Mapping[str, Any]) -> str:
    """'' when `values` (a subset of the settings) are acceptable, else ONE line naming the first
    bad setting and its allowed values (what `validate` raises)."""
    try:
        validate(values)
    except SettingError as err:
        return str(err)
    return ""


def validate(values: Mapping[str, Any]) -> None:
    """Check `values` (a subset of the settings; the rules over several settings take the
    defaults for the others); SettingError naming the first bad one and its allowed values.

    Each value alone (`check`), then: sensor_width and sensor_height both 0 or both > 0;
    hop_ms at most 10 x window_ms."""
    table = by_name()
    for name, v in values.items():
        s = table.get(name)
        if s is None:
            raise SettingError(name, f"unknown setting {name!r}; known: {', '.join(table)}")
        check(name, v)
    full = {**_all_defaults(), **values}
    if (full["sensor_width"] > 0) != (full["sensor_height"] > 0):
        raise SettingError(
            "sensor_width",
            "settings 'sensor_width' and 'sensor_height' = "
            f"{full['sensor_width']}, {full['sensor_height']}: both 0 (from the messages) or both > 0",
        )
    window, hop = full["window_ms"], full["hop_ms"]
    if hop > 10 * window:
        raise SettingError(
            "hop_ms",
            f"setting 'hop_ms' = {hop} is more than 10 x window_ms = {window}; allowed: 0..{10 * window}",
        )


def check_device(device: str) -> None:
    """SettingError when torch cannot use `device` here (no CUDA, no such CUDA device)."""
    if not device.startswith("cuda"):
        return
    import torch

    if not torch.cuda.is_available():
        raise SettingError(
            "device",
            f"setting 'device' = {device!r}: CUDA is not available here (torch {torch.__version__}, "
            f"CUDA build {torch.version.cuda or 'none'}); allowed here: 'auto', 'cpu'",
        )
    index = int(device[5:]) if device.startswith("cuda:") else 0
    count = torch.cuda.device_count()
    if index >= count:
        raise SettingError(
            "device",
            f"setting 'device' = {device!r}: only {count} CUDA device(s); "
            f"allowed: 'cuda:0'..'cuda:{count - 1}', 'cpu', 'auto'",
        )


# ------------------------------------------------------------------- front ends
@dataclass(frozen=True)
class Descriptor:
    """The plain data of a ROS `ParameterDescriptor` (`ros2 param describe` shows it)."""

    name: str
    kind: Kind  # the node maps it to the rcl type ("scale": dynamic typing, a double or "auto")
    description: str
    additional_constraints: str
    read_only: bool
    dynamic_typing: bool
    integer_range: tuple[int, int] | None  # inclusive, step 1
    floating_point_range: tuple[float, float] | None  # inclusive, step 0 (continuous)


def descriptor(s: Setting) -> Descriptor:
    """The ROS parameter descriptor data of `s`."""
    ranged = s.lo is not None and s.hi is not None
    return Descriptor(
        name=s.name,
        kind=s.kind,
        description=s.description,
        additional_constraints=f"allowed: {allowed(s)}",
        read_only=s.read_only,
        dynamic_typing=s.kind == "scale",
        integer_range=(int(s.lo), int(s.hi)) if ranged and s.kind == "int" else None,  # type: ignore[arg-type]
        floating_point_range=(float(s.lo), float(s.hi)) if ranged and s.kind == "float" else None,  # type: ignore[arg-type]
    )


def help_text(prog: str = "emotive_node") -> str:
    """What `emotive_node --help` prints: usage and every node parameter with default and range."""
    node = for_front_end("node")
    lines = [
        f"usage: {prog} [--ros-args [-r __ns:=/camera] [-p NAME:=VALUE ...] [--params-file FILE]]",
        "",
        "EMoTive: dense optical flow, motion in depth and scene flow from an event camera.",
        "Run it in the camera's namespace: it reads <ns>/events and <ns>/camera_info and publishes",
        "<ns>/emotive_node/{flow, motion_in_depth, scene_flow, flow_vis, mid_vis} and /diagnostics.",
        "",
        "parameters (* = read-only, fixed at start-up):",
    ]
    width = max(len(s.name) for s in node)
    for s in node:
        star = "*" if s.read_only else " "
        lines.append(f"  {s.name:<{width}} {star} default {s.default!r:<9} {s.description}")
        lines.append(f"  {'':<{width}}   allowed {allowed(s)}")
    return "\n".join(lines)


def _scale(text: str) -> float | str:
    """argparse type of a "scale" setting: `auto` or a number (the range is checked by `validate`)."""
    import argparse

    if text == AUTO:
        return AUTO
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is neither {AUTO!r} nor a number") from None


_ARG_TYPES: dict[str, Any] = {"int": int, "float": float, "str": str, "scale": _scale}
_METAVARS = {"int": "N", "float": "X", "str": "TEXT", "scale": "auto|X"}


def add_flags(parser: argparse.ArgumentParser, front_end: Literal["node", "process"] = "process") -> None:
    """One flag per setting of `front_end` (`flag`; bools as `--x / --no-x`); each `--help` line
    shows the default and the allowed values. `values_from_args` reads them back."""
    import argparse

    group = parser.add_argument_group("settings (shared with emotive_node's parameters)")
    for s in for_front_end(front_end):
        text = f"{s.description} (default {s.default!r}; allowed: {allowed(s)})".replace("%", "%%")
        if s.kind == "bool":
            group.add_argument(
                flag(s),
                *s.aliases,
                dest=s.name,
                action=argparse.BooleanOptionalAction,
                default=s.default,
                help=text,
            )
        else:
            group.add_argument(
                flag(s),
                *s.aliases,
                dest=s.name,
                type=_ARG_TYPES[s.kind],
                default=s.default,
                help=text,
                metavar=_METAVARS[s.kind],
            )


def values_from_args(
    args: argparse.Namespace, front_end: Literal["node", "process"] = "process"
) -> dict[str, Any]:
    """name -> value of the flags `add_flags` made, validated (SettingError naming a bad one)."""
    values = {s.name: getattr(args, s.name) for s in for_front_end(front_end)}
    validate(values)
    return values


def pipeline_config(
    values: Mapping[str, Any], model_input_size: tuple[int, int] | None = None
) -> PipelineConfig:
    """The pipeline's config from setting values (missing ones take their defaults), validated.

    `model_input_size`: (H, W) the checkpoint was trained at, for `input_scale: auto`.
    """
    from emotive_stream.pipeline import PipelineConfig

    validate(values)
    v = {**_all_defaults(), **values}
    hop_ms = int(v["hop_ms"])
    width, height = int(v["sensor_width"]), int(v["sensor_height"])
    scale = v["input_scale"]
    return PipelineConfig(
        window_us=int(v["window_ms"]) * 1000,
        hop_us=hop_ms * 1000 if hop_ms else None,
        publish_empty=bool(v["publish_empty"]),
        iterations=int(v["iterations"]),
        input_scale=AUTO if scale == AUTO else float(scale),
        model_input_size=model_input_size,
        max_output_rate_hz=float(v["max_output_rate_hz"]),
        frame_id=str(v["frame_id"]),
        sensor_size=(height, width) if width > 0 else None,
    )


@dataclass(frozen=True)
class ModelArgs:
    """What loads the model (`emotive_stream` `load_predictor`) and sizes torch."""

    checkpoint: str  # '' = the embedded default
    device: str  # auto, cpu, cuda, cuda:N
    precision: str  # fp32, bf16
    num_threads: int  # torch CPU threads; 0 = PyTorch's default
    streaming: bool  # StreamingEmotive over the window stream
    backend: str  # torch, onnxruntime


def model_args(values: Mapping[str, Any]) -> ModelArgs:
    """The model-loading arguments from setting values (missing ones take their defaults), validated;
    the device is checked against this machine (`check_device`)."""
    validate(values)
    v = {**_all_defaults(), **values}
    check_device(str(v["device"]))
    return ModelArgs(
        checkpoint=str(v["checkpoint"]),
        device=str(v["device"]),
        precision=str(v["precision"]),
        num_threads=int(v["num_threads"]),
        streaming=bool(v["streaming"]),
        backend=str(v["backend"]),
    )


def output_options(values: Mapping[str, Any]) -> OutputOptions:
    """How the outputs are built (`emotive_stream.outputs.OutputOptions`) from setting values (missing
    ones take their defaults), validated."""
    from emotive_stream.outputs import OutputOptions

    validate(values)
    v = {**_all_defaults(), **values}
    return OutputOptions(
        sub_steps=int(v["sub_steps"]),
        scene_flow_stride=int(v["scene_flow_stride"]),
        scene_flow_frame_id=str(v["scene_flow_frame_id"]),
        flow_vis_max_flow=float(v["flow_vis_max_flow"]),
    )
