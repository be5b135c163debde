"""`emotive-bag process` options and results: the outputs and topics to use, what a run did, the checks."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from emotive_core.errors import EmotiveError
from emotive_ros.bag_convert import DEFAULT_GT_PREFIX
from emotive_ros.topic_names import check_namespace
from emotive_stream.outputs import OUTPUT_NAMES, OUTPUTS

__all__ = [
    "DEFAULT_OUTPUTS",
    "MAX_BAD_FRACTION",
    "ProcessError",
    "ProcessOptions",
    "ProcessSummary",
    "check_bad_fraction",
    "check_output_apart",
]

#: What `process` writes unless `--outputs` / `--vis` say otherwise.
DEFAULT_OUTPUTS = ("flow", "motion_in_depth", "scene_flow")
#: More than this fraction of undecodable event messages makes a run fail (a stream that is
#: mostly garbage gives no usable output, a few bad packets are normal).
MAX_BAD_FRACTION = 0.5


class ProcessError(EmotiveError):
    """Bad process options (outputs, topics) or report targets that exist."""


@dataclass(frozen=True)
class ProcessOptions:
    """Topics and outputs. `camera_info_topic` is used when present in the bag (like the node,
    which subscribes whether or not anyone publishes); an explicit `depth_topic` must exist.
    `namespace` is the live node's: outputs `<namespace>/<node_name>/flow` etc., CameraInfo by
    default `<namespace>/camera_info` (the node's relative `camera_info`)."""

    event_topic: str | None = None  # None: the only event topic in the bag
    camera_info_topic: str | None = None  # None: `<namespace>/camera_info`; '' = none
    depth_topic: str = ""
    gt_prefix: str = DEFAULT_GT_PREFIX
    node_name: str = "emotive_node"
    namespace: str | None = None  # the node's namespace; None: the event topic's (`topic_namespace`)
    outputs: tuple[str, ...] = DEFAULT_OUTPUTS
    # the node's window grid starts at the first event, a few ms after the GT grid at low event rates
    match_tolerance_us: int = 10_000  # prediction and GT stamps closer than this are one window

    def __post_init__(self) -> None:
        unknown = [o for o in self.outputs if o not in OUTPUTS]
        if unknown or not self.outputs:
            raise ProcessError(f"outputs {list(self.outputs)}: pick one or more of {', '.join(OUTPUT_NAMES)}")
        if self.match_tolerance_us < 0:
            raise ProcessError(f"match tolerance must be >= 0 us, got {self.match_tolerance_us}")
        if self.namespace is not None:
            check_namespace(self.namespace)


@dataclass
class ProcessSummary:
    """What `process_bag` did."""

    out: Path
    event_topic: str
    event_type: str
    model: str
    random_init: bool
    windows: int = 0
    messages: int = 0
    bad_messages: int = 0
    outputs: dict[str, int] = field(default_factory=dict)  # topic -> messages written
    stamps_ns: list[int] = field(default_factory=list)
    decoder: str = ""
    time_resets: int = 0
    report: dict[str, Any] | None = None
    report_json: Path | None = None
    report_md: Path | None = None


def check_bad_fraction(messages: int, bad: int, topic: str) -> None:
    """ProcessError when more than MAX_BAD_FRACTION of the event messages failed."""
    if messages and bad > MAX_BAD_FRACTION * messages:
        raise ProcessError(
            f"{bad} of {messages} event messages on {topic} could not be deserialised or decoded; "
            "the bag's message definitions or payloads do not match its event type"
        )


def check_output_apart(inp: str | Path, out: str | Path) -> None:
    """ProcessError when `out` is `inp`, inside it, or contains it (--force would delete the input)."""
    a, b = Path(inp).resolve(), Path(out).resolve()
    if a == b or a in b.parents or b in a.parents:
        raise ProcessError(f"output {out} is the input {inp} or overlaps it; pick another output path")
