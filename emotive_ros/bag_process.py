"""`emotive-bag process IN OUT`: run EMoTive over a bag offline and write the node's outputs.

Reads ROS 1 bags and rosbag2 (sqlite3 / mcap) with any supported event message type. The
messages go, in bag order, through the same `emotive_stream.pipeline.Pipeline` as the live node
(event packets -> `feed`, CameraInfo -> `set_intrinsics`, depth -> `set_depth`), and every
window is processed (offline nothing is dropped for being late), so the outputs equal the live
node's when it keeps up. Outputs go to the live node's topics, `<ns>/<node_name>/flow` 32FC2,
`.../motion_in_depth` 32FC1, `.../scene_flow` PointCloud2, optional `.../flow_vis`, `.../mid_vis`
bgr8, where `<ns>` is the namespace the node would run in: by default the event topic's
(`/event_camera/events` -> `/event_camera/emotive_node/flow`), with the node's stamps (window end
in ROS time) as header stamps and bag times.

If the input has ground truth topics (`<gt_prefix>/flow`, `/motion_in_depth`, `/depth`, as
written by `convert`), predictions are matched to GT by stamp and a metrics report is written
next to the output bag: `OUT.metrics.json` and `OUT.metrics.md`.
"""

from __future__ import annotations

import argparse
import bisect
import dataclasses
import json
import math
import sys
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_ros.bag_convert import DEFAULT_GT_PREFIX, gt_topics
from emotive_stream import settings

__all__ = [
    "OUTPUT_NAMES",
    "GtEvaluator",
    "ProcessError",
    "ProcessOptions",
    "ProcessSummary",
    "add_process",
    "check_namespace",
    "output_topics",
    "topic_namespace",
    "process_bag",
    "report_paths",
    "run_process",
    "write_report",
]

#: The node's output topics (relative to the node), in the node's order.
OUTPUT_NAMES = ("flow", "motion_in_depth", "scene_flow", "flow_vis", "mid_vis")
DEFAULT_OUTPUTS = ("flow", "motion_in_depth", "scene_flow")
_TYPES = {
    "flow": "sensor_msgs/msg/Image",
    "motion_in_depth": "sensor_msgs/msg/Image",
    "scene_flow": "sensor_msgs/msg/PointCloud2",
    "flow_vis": "sensor_msgs/msg/Image",
    "mid_vis": "sensor_msgs/msg/Image",
}


class ProcessError(EmotiveError):
    """Bad process options (outputs, topics) or report targets that exist."""


def topic_namespace(topic: str) -> str:
    """The namespace of a topic name: `/event_camera/events` -> `/event_camera`, `/events` -> `/`."""
    return "/" + topic.strip("/").rpartition("/")[0]


def check_namespace(namespace: str) -> str:
    """`namespace` as ROS writes it (absolute, no trailing slash except `/`), else ProcessError."""
    ns = namespace.rstrip("/") or namespace[:1]  # "/" stays, "" stays empty (refused)
    parts = ns.split("/")[1:] if ns != "/" else []
    ok = ns.startswith("/") and all(
        p and (p[0].isalpha() or p[0] == "_") and all(c.isalnum() or c == "_" for c in p) for p in parts
    )
    if not ok:
        raise ProcessError(
            f"namespace {namespace!r}: expected an absolute ROS namespace like /event_camera or / "
            "(letters, digits and _, each part starting with a letter or _); emotive-bag process "
            "--namespace NS sets it"
        )
    return ns


def output_topics(
    node_name: str = "emotive_node", outputs: Iterable[str] = OUTPUT_NAMES, namespace: str = "/"
) -> dict[str, str]:
    """Output name -> topic, as the live node in `namespace` names them (`~/flow` of `emotive_node`
    in `/event_camera`: `/event_camera/emotive_node/flow`; in `/`: `/emotive_node/flow`)."""
    ns = check_namespace(namespace).rstrip("/")
    return {name: f"{ns}/{node_name.strip('/')}/{name}" for name in outputs}


def report_paths(out: str | Path) -> tuple[Path, Path]:
    """(`OUT.metrics.json`, `OUT.metrics.md`) next to the output bag folder."""
    out = Path(out)
    return out.parent / f"{out.name}.metrics.json", out.parent / f"{out.name}.metrics.md"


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
        unknown = [o for o in self.outputs if o not in OUTPUT_NAMES]
        if unknown or not self.outputs:
            raise ProcessError(f"outputs {list(self.outputs)}: pick one or more of {', '.join(OUTPUT_NAMES)}")
        if self.match_tolerance_us < 0:
            raise ProcessError(f"match tolerance must be >= 0 us, got {self.match_tolerance_us}")
        if self.namespace is not None:
            check_namespace(self.namespace)


# ------------------------------------------------------------------------- metrics
def _nearest(keys: list[int], value: int, tol: int) -> int | None:
    i = bisect.bisect_left(keys, value)
    best = None
    for j in (i - 1, i):
        if (
            0 <= j < len(keys)
            and abs(keys[j] - value) <= tol
            and (best is None or abs(keys[j] - value) < abs(best - value))
        ):
            best = keys[j]
    return best


#: At most this many predictions wait for GT, and GT images per kind for a prediction (memory:
#: one window's arrays each, ~11 MB at 640x480 with events); the oldest go first.
MAX_UNMATCHED = 32


@dataclass
class _Pending:
    stamp_ns: int
    window_us: int
    flow: np.ndarray
    mid: np.ndarray
    events: np.ndarray | None
    K: np.ndarray | None


class GtEvaluator:
    """Match predictions to ground truth by stamp and accumulate the metrics of section 4.1.

    GT flow / motion in depth are stamped at the window end (= the prediction's stamp), GT depth
    at the window start. Invalid GT is NaN (flow, M) or 0 (depth). Each matched window is scored
    by `emotive_core.scoring.score_window` (the metrics and masks of `emotive-eval`), dense and,
    when the window's events are given, event-masked (`s_` prefix). `keep_pairs` keeps the last
    matched (pred, GT) arrays for figures.
    """

    def __init__(self, tolerance_us: int = 10_000, keep_pairs: int = 0) -> None:
        from emotive_core.metrics import MetricAccumulator

        self.tolerance_ns = int(tolerance_us) * 1000
        self.acc = MetricAccumulator()
        self.gt: dict[str, dict[int, np.ndarray]] = {"flow": {}, "motion_in_depth": {}, "depth": {}}
        self.gt_count = {k: 0 for k in self.gt}
        self.pending: list[_Pending] = []
        self.rows: list[dict[str, Any]] = []
        self.predictions = 0
        self.keep_pairs = keep_pairs
        self.pairs: list[dict[str, Any]] = []
        self.dropped_unmatched = 0  # predictions given up on (no GT within the horizon)
        self._horizon_ns = 10 * max(self.tolerance_ns, 100_000_000)

    @property
    def has_gt(self) -> bool:
        """True once any GT flow arrived."""
        return self.gt_count["flow"] > 0

    def add_gt(self, kind: str, stamp_ns: int, array: np.ndarray) -> None:
        """GT `kind` (flow [2, H, W] / motion_in_depth [H, W] / depth [H, W]) at `stamp_ns`."""
        if kind not in self.gt:
            raise ProcessError(f"GT kind {kind!r}: expected one of {', '.join(self.gt)}")
        self.gt[kind][int(stamp_ns)] = array
        self.gt_count[kind] += 1
        self._retry()
        # predictions far older than this GT will never match (stamps grow in a bag)
        old = [p for p in self.pending if p.stamp_ns < int(stamp_ns) - self._horizon_ns]
        if old:
            self.dropped_unmatched += len(old)
            self.pending = [p for p in self.pending if p.stamp_ns >= int(stamp_ns) - self._horizon_ns]
        if len(self.gt[kind]) > MAX_UNMATCHED:
            del self.gt[kind][min(self.gt[kind])]

    def add_prediction(
        self,
        stamp_ns: int,
        window_us: int,
        flow: np.ndarray,
        mid: np.ndarray,
        events: np.ndarray | None = None,
        K: np.ndarray | None = None,
    ) -> None:
        """A prediction of the window ending at `stamp_ns` (flow [2, H, W] px, M [H, W])."""
        self.predictions += 1
        p = _Pending(int(stamp_ns), int(window_us), flow, mid, events, K)
        if not self._try(p):
            self.pending.append(p)
            if len(self.pending) > MAX_UNMATCHED:
                del self.pending[0]
                self.dropped_unmatched += 1
            self._prune(p.stamp_ns)  # GT far older than this prediction will never match either

    def _retry(self) -> None:
        if self.pending:
            self.pending = [p for p in self.pending if not self._try(p)]

    def _take(self, kind: str, stamp_ns: int) -> tuple[int, np.ndarray] | None:
        pool = self.gt[kind]
        key = _nearest(sorted(pool), stamp_ns, self.tolerance_ns)
        return None if key is None else (key, pool[key])

    def _try(self, p: _Pending) -> bool:
        from emotive_core.scoring import WindowTruth, score_window

        hit = self._take("flow", p.stamp_ns)
        if hit is None:
            return False
        gt_stamp, gt_flow = hit
        del self.gt["flow"][gt_stamp]
        if p.flow.shape != gt_flow.shape:
            raise ProcessError(f"prediction {p.flow.shape} and GT flow {gt_flow.shape} differ in size")
        gmid = depth = None
        mid_hit = self._take("motion_in_depth", gt_stamp)
        if mid_hit is not None:
            del self.gt["motion_in_depth"][mid_hit[0]]
            gmid = mid_hit[1]
            depth_hit = self._take("depth", gt_stamp - p.window_us * 1000)
            if depth_hit is not None and p.K is not None:
                del self.gt["depth"][depth_hit[0]]
                depth = depth_hit[1]
        score = score_window(p.flow, p.mid, WindowTruth(gt_flow, None, gmid, None, depth, p.K), p.events)
        self.acc.add_score(score)
        row: dict[str, Any] = {"stamp_ns": p.stamp_ns, "gt_offset_us": (p.stamp_ns - gt_stamp) / 1000.0}
        row.update({k: score.values[k] for k in ("epe", "log_mid", "epe3d") if k in score.values})
        self.rows.append(row)
        if self.keep_pairs:
            self.pairs.append(
                {
                    "stamp_ns": p.stamp_ns,
                    "flow": p.flow,
                    "gt_flow": gt_flow,
                    "mid": p.mid,
                    "gt_mid": gmid,
                    "mid_valid": score.mid_valid,
                    "K": p.K,
                    "depth": depth,
                    "scene_flow": score.scene_flow,
                    "scene_valid": score.scene_valid,
                }
            )
            del self.pairs[: -self.keep_pairs]
        self._prune(gt_stamp)
        return True

    def _prune(self, stamp_ns: int) -> None:
        """Drop GT far older than the last match (windows the predictor never produced)."""
        horizon = stamp_ns - self._horizon_ns
        for pool in self.gt.values():
            for k in [k for k in pool if k < horizon]:
                del pool[k]

    def report(self) -> dict[str, Any]:
        """Means (per image, and pooled over pixels), counts and one row per matched window."""
        means = self.acc.means("image")
        pooled = self.acc.means("pixel")
        return {
            "predictions": self.predictions,
            "gt_windows": self.gt_count["flow"],
            "matched": len(self.rows),
            "unmatched_predictions": len(self.pending) + self.dropped_unmatched,
            "match_tolerance_us": self.tolerance_ns / 1000.0,
            "metrics": {k: _finite(v) for k, v in sorted(means.items())},
            "metrics_pixel_pooled": {k: _finite(v) for k, v in sorted(pooled.items())},
            "images_per_metric": self.acc.num_images(),
            "windows": [
                {k: _finite(v) if isinstance(v, float) else v for k, v in r.items()} for r in self.rows
            ],
        }


def _finite(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)


_METRIC_ROWS = (
    ("epe", "EPE (px)"),
    ("fl", "Fl (%)"),
    ("1pe", "1PE (%)"),
    ("3pe", "3PE (%)"),
    ("log_mid", "log-mid (1e4 x mean abs ln-ratio)"),
    ("epe3d", "EPE3D (m)"),
    ("acc3d", "ACC@0.05 (%)"),
)


def metrics_markdown(report: dict[str, Any], title: str = "EMoTive metrics") -> str:
    """A markdown table (dense and event-masked) of `GtEvaluator.report()`."""
    from emotive_core.scoring import EVENT_MASKED

    m = report["metrics"]
    has_ev = any(k.startswith(EVENT_MASKED) for k in m)

    def fmt(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.3f}"

    lines = [f"# {title}", ""]
    for key in ("model", "input", "output", "event_topic"):
        if key in report:
            lines.append(f"- {key}: {report[key]}")
    if report.get("output_topics"):
        lines.append(f"- output topics: {', '.join(report['output_topics'].values())}")
    lines.append(
        f"- windows: {report['predictions']} predicted, {report['gt_windows']} with GT, "
        f"{report['matched']} matched (stamps within {report['match_tolerance_us']:.0f} us)"
    )
    if report.get("random_init"):
        lines.append(
            "- **the model is RANDOMLY INITIALISED (no trained weights): these numbers are meaningless**"
        )
    lines += [
        "",
        "| metric | dense | event-masked |" if has_ev else "| metric | dense |",
        "|---|---:|---:|" if has_ev else "|---|---:|",
    ]
    for key, label in _METRIC_ROWS:
        if key not in m:
            continue
        cells = [label, fmt(m[key])] + ([fmt(m.get(EVENT_MASKED + key))] if has_ev else [])
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def write_report(report: dict[str, Any], json_path: Path, md_path: Path, *, overwrite: bool = True) -> None:
    """Write the report as JSON and markdown, each atomically."""
    from emotive_core.io_utils import atomic_write

    with atomic_write(json_path, overwrite=overwrite) as tmp:
        tmp.write_text(json.dumps(report, indent=2, default=_json_default) + "\n")
    with atomic_write(md_path, overwrite=overwrite) as tmp:
        tmp.write_text(metrics_markdown(report))


def _json_default(obj: object) -> object:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


# ------------------------------------------------------------------------- processing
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


def _depth_metres(msg: Any) -> np.ndarray:
    """float32 [H, W] m from a 32FC1 (m) / 16UC1 (mm) Image (the node's rule)."""
    from msg_adapters import images

    if msg.encoding not in ("32FC1", "16UC1"):
        raise ProcessError(f"depth Image.encoding {msg.encoding!r}: expected 32FC1 (m) or 16UC1 (mm)")
    depth = images.image_to_numpy(msg).astype(np.float32)
    if msg.encoding == "16UC1":
        depth *= np.float32(1e-3)
    depth[~(depth > 0)] = np.nan
    return depth


def process_bag(
    inp: str | Path,
    out: str | Path,
    config: Any = None,
    options: ProcessOptions | None = None,
    *,
    predictor: Any = None,
    checkpoint: str = "",
    device: str = "auto",
    force: bool = False,
    progress: bool = True,
    report: bool = True,
    precision: str = "fp32",
) -> ProcessSummary:
    """Run the pipeline over bag `inp` and write the outputs to the mcap bag `out` (atomically).

    `config` is a `PipelineConfig` (default: the node's defaults); `predictor` overrides the model
    (else `load_predictor(checkpoint, device, precision)`: the embedded default or a random initialisation).
    """
    from tqdm import tqdm

    from emotive_stream.pipeline import Pipeline, PipelineConfig, load_predictor
    from msg_adapters import images, pointcloud
    from msg_adapters.bags import (
        BagError,
        deserialize_message,
        find_event_topic,
        list_topics,
        open_bag,
        read_raw,
        write_mcap,
    )

    opts = options or ProcessOptions()
    cfg = config or PipelineConfig()
    out = Path(out)
    check_output_apart(inp, out)
    if out.exists() and not force:
        raise ProcessError(f"{out} exists; refusing to overwrite it (pass --force)")
    json_path, md_path = report_paths(out)
    topics = list_topics(inp)
    names = {t.name: t for t in topics}
    ev = find_event_topic(topics, opts.event_topic)
    if opts.depth_topic and opts.depth_topic not in names:
        raise BagError(f"depth topic {opts.depth_topic} is not in the bag (topics: {', '.join(names)})")
    gt = {k: v for k, v in gt_topics(opts.gt_prefix).items() if v in names}
    want_report = report and "flow" in gt
    if want_report and not force:
        for p in (json_path, md_path):
            if p.exists():
                raise ProcessError(f"{p} exists; refusing to overwrite it (pass --force)")
    if predictor is None:
        model = load_predictor(checkpoint, device, precision)
        predictor, source, random_init = model.predictor, model.source, model.random_init
        if cfg.model_input_size is None:  # input_scale auto: the checkpoint's training size, as the node
            cfg = dataclasses.replace(cfg, model_input_size=model.input_size)
    else:
        source, random_init = type(predictor).__name__, False
    if random_init:
        print(
            "emotive-bag process: NO TRAINED WEIGHTS: a RANDOMLY INITIALISED model is used; outputs are "
            "meaningless (pass --checkpoint)",
            file=sys.stderr,
        )
    pipe = Pipeline(predictor, cfg)
    evaluator = GtEvaluator(opts.match_tolerance_us)
    summary = ProcessSummary(
        out=out, event_topic=ev.name, event_type=ev.msgtype, model=source, random_init=random_init
    )
    ns = check_namespace(topic_namespace(ev.name) if opts.namespace is None else opts.namespace)
    out_topics = output_topics(opts.node_name, opts.outputs, ns)
    cam = f"{ns.rstrip('/')}/camera_info" if opts.camera_info_topic is None else opts.camera_info_topic
    cam = cam if cam in names else ""
    wanted = {
        ev.name,
        *([cam] if cam else []),
        *([opts.depth_topic] if opts.depth_topic else []),
        *gt.values(),
    }
    gt_kind = {v: k for k, v in gt.items()}
    warned: set[str] = set()

    def warn_once(key: str, text: str) -> None:
        if key not in warned:
            warned.add(key)
            print(f"emotive-bag process: warning: {text}", file=sys.stderr)

    with write_mcap(out, overwrite=force) as writer, open_bag(inp) as reader:
        for name in opts.outputs:
            writer.add_topic(out_topics[name], _TYPES[name])
        conns = [c for c in reader.connections if c.topic in wanted]
        total = sum(int(c.msgcount) for c in conns)
        bar = tqdm(total=total, unit="msg", desc="process", disable=not progress, file=sys.stderr)
        for k, (conn, _t, raw) in enumerate(read_raw(reader, conns)):
            bar.update(1)
            topic = conn.topic
            try:
                msg = deserialize_message(reader, raw, conn)
            except BagError as err:
                if topic != ev.name:
                    raise
                summary.messages += 1
                summary.bad_messages += 1
                warn_once("deserialise", f"event message {k} skipped: {err}")
                continue
            if topic in gt_kind:
                kind = gt_kind[topic]
                arr = images.image_to_flow(msg) if kind == "flow" else images.image_to_numpy(msg)
                evaluator.add_gt(kind, images_stamp(msg), arr)
                continue
            if topic == cam:
                K = np.asarray(msg.k, dtype=np.float64).reshape(3, 3)
                if K[0, 0] > 0 and K[1, 1] > 0:  # the node ignores CameraInfo without intrinsics
                    pipe.set_intrinsics(K)
                continue
            if topic == opts.depth_topic:
                try:
                    depth = _depth_metres(msg)
                    size = pipe.sensor_size
                    if size is not None and depth.shape != size:
                        raise ProcessError(f"depth image {depth.shape} does not match the events {size}")
                except EmotiveError as err:
                    warn_once("depth", f"depth image ignored: {err}")
                    continue
                pipe.set_depth(depth)
                continue
            summary.messages += 1
            try:
                jobs = pipe.feed(msg)
            except Exception as err:  # any failure of one message drops it, as in the node
                summary.bad_messages += 1
                name = type(err).__name__
                warn_once(f"feed:{name}", f"bad event message skipped: {name}: {err}")
                continue
            for job in jobs:
                res = pipe.process(job)
                _write_outputs(writer, out_topics, res, images, pointcloud)
                summary.windows += 1
                summary.stamps_ns.append(job.stamp_ns)
                if want_report:
                    evaluator.add_prediction(
                        job.stamp_ns,
                        job.window.window_us,
                        res.flow,
                        res.motion_in_depth,
                        job.window.events_curr,
                        job.K,
                    )
        bar.close()
        check_bad_fraction(summary.messages, summary.bad_messages + _decoder_bad(pipe), ev.name)
    summary.outputs = {t: summary.windows for t in out_topics.values()}
    summary.decoder = pipe.decoder.stats.summary() if hasattr(pipe.decoder, "stats") else ""
    summary.time_resets = pipe.windower.stats.resets
    if want_report:
        rep = evaluator.report()
        rep.update(
            {
                "input": str(inp),
                "output": str(out),
                "model": source,
                "random_init": random_init,
                "event_topic": ev.name,
                "output_topics": out_topics,
                "pipeline": asdict(cfg),
            }
        )
        write_report(rep, json_path, md_path, overwrite=True)
        summary.report, summary.report_json, summary.report_md = rep, json_path, md_path
    return summary


#: More than this fraction of undecodable event messages makes a run fail (section: none; a
#: stream that is mostly garbage gives no usable output, a few bad packets are normal).
MAX_BAD_FRACTION = 0.5


def _decoder_bad(pipe: Any) -> int:
    return int(getattr(getattr(pipe.decoder, "stats", None), "bad_packets", 0))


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


def images_stamp(msg: Any) -> int:
    """header.stamp of a message in int ns."""
    from msg_adapters.events import stamp_to_ns

    return stamp_to_ns(msg.header.stamp)


def _write_outputs(writer: Any, topics: dict[str, str], res: Any, images: Any, pointcloud: Any) -> None:
    stamp, frame = res.job.stamp_ns, res.job.frame_id
    for name, topic in topics.items():
        if name == "flow":
            msg = images.flow_msg(res.flow, stamp, frame, "rosbags")
        elif name == "motion_in_depth":
            msg = images.motion_in_depth_msg(res.motion_in_depth, stamp, frame, "rosbags")
        elif name == "scene_flow":
            msg = pointcloud.scene_flow_msg(res.scene_flow_points, stamp, frame, "rosbags")
        elif name == "flow_vis":
            msg = images.flow_bgr8_msg(res.flow, stamp, frame, "rosbags")
        else:
            msg = images.motion_in_depth_bgr8_msg(res.motion_in_depth, stamp, frame, "rosbags")
        writer.write(topic, stamp, msg)


# ------------------------------------------------------------------------- CLI
def add_process(sub: argparse._SubParsersAction) -> None:
    """The `process` subcommand of `emotive-bag`."""
    p = sub.add_parser(
        "process", help="run EMoTive over a bag offline; write the node's outputs (+ metrics vs GT)"
    )
    p.add_argument("inp", type=Path, help="input bag: ROS 1 .bag or rosbag2 folder (sqlite3 / mcap)")
    p.add_argument("out", type=Path, help="output rosbag2 folder (mcap)")
    p.add_argument("--topic", default=None, help="event topic (default: the only event topic)")
    p.add_argument(
        "--camera-info-topic",
        default=None,
        help="used when present; '' = none (default: NS/camera_info, as the live node reads it)",
    )
    p.add_argument("--depth-topic", default="", help="depth Image (32FC1 m / 16UC1 mm) for metric scene flow")
    p.add_argument(
        "--gt-prefix", default=DEFAULT_GT_PREFIX, help="GT topics PREFIX/flow, /motion_in_depth, /depth"
    )
    p.add_argument(
        "--namespace",
        default=None,
        metavar="NS",
        help="the live node's namespace: outputs go to NS/NODE_NAME/flow etc. (default: the event "
        "topic's namespace, /event_camera/events -> /event_camera; a topic at the root -> /)",
    )
    p.add_argument("--node-name", default="emotive_node", help="output topics are NS/NODE_NAME/flow etc.")
    p.add_argument(
        "--outputs",
        default=",".join(DEFAULT_OUTPUTS),
        help=f"comma-separated subset of {','.join(OUTPUT_NAMES)} (default {','.join(DEFAULT_OUTPUTS)})",
    )
    p.add_argument("--vis", action="store_true", help="also write flow_vis and mid_vis (bgr8)")
    p.add_argument("--match-tolerance-ms", type=float, default=10.0, help="GT matching tolerance on stamps")
    p.add_argument("--force", action="store_true", help="overwrite the output bag and report")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--unlabelled-summary",
        action="store_true",
        help="also score the motion without labels as `emotive-eval --unlabelled` does "
        "(report in OUT.unlabelled/)",
    )
    settings.add_flags(p, "process")  # the settings shared with the node, from the one schema
    p.set_defaults(func=run_process)


def run_process(args: argparse.Namespace) -> int:
    values = settings.values_from_args(args, "process")  # validated: SettingError names a bad one
    margs = settings.model_args(values)
    if margs.num_threads:
        import torch

        torch.set_num_threads(margs.num_threads)
    outputs = [o.strip() for o in args.outputs.split(",") if o.strip()]
    if args.vis:
        outputs += [o for o in ("flow_vis", "mid_vis") if o not in outputs]
    cfg = settings.pipeline_config(values)  # the model's training size is added once it is loaded
    opts = ProcessOptions(
        event_topic=args.topic,
        camera_info_topic=args.camera_info_topic,
        depth_topic=args.depth_topic,
        gt_prefix=args.gt_prefix,
        node_name=args.node_name,
        namespace=args.namespace,
        outputs=tuple(outputs),
        match_tolerance_us=round(args.match_tolerance_ms * 1000),
    )
    s = process_bag(
        args.inp,
        args.out,
        cfg,
        opts,
        checkpoint=margs.checkpoint,
        device=margs.device,
        force=args.force,
        progress=not args.no_progress,
        precision=margs.precision,
    )
    print(f"input      {args.inp}: {s.messages} messages on {s.event_topic} [{s.event_type}]")
    print(f"model      {s.model}" + ("  (RANDOM INIT: outputs are meaningless)" if s.random_init else ""))
    print(f"decoder    {s.decoder}")
    print(f"windows    {s.windows}" + (f", {s.time_resets} time resets" if s.time_resets else ""))
    for topic, n in s.outputs.items():
        print(f"topic      {topic}: {n} messages")
    print(f"wrote      {s.out}")
    if s.report is not None:
        m = s.report["metrics"]
        print(
            f"metrics    {s.report['matched']} windows matched to GT; EPE {m.get('epe')} px, "
            f"log-mid {m.get('log_mid')}"
        )
        print(f"report     {s.report_json}, {s.report_md}")
    if args.unlabelled_summary:
        _unlabelled_summary(args)
    return 0


def _unlabelled_summary(args: argparse.Namespace) -> None:
    """Flow-warp loss of the model, zero flow and the global-translation baseline on the bag's events."""
    import tempfile

    from emotive_core.model.inference import Emotive, default_checkpoint
    from emotive_core.unsupervised.report import evaluate_unlabelled, summary_lines
    from emotive_ros.bag_tool import export_events

    ckpt = args.checkpoint or default_checkpoint()
    if ckpt is None:
        raise ProcessError("--unlabelled-summary needs a model: pass --checkpoint (this build ships none)")
    with tempfile.TemporaryDirectory() as tmp:
        npz = Path(tmp) / f"{Path(args.inp).name}.npz"
        export_events(Path(args.inp), npz, topic=args.topic, progress=False)
        out = Path(f"{args.out}.unlabelled")
        model = Emotive.from_checkpoint(ckpt)
        report = evaluate_unlabelled(model, Path(ckpt).stem, [npz], out, progress=False)
    for line in summary_lines(report):
        print(f"unlabelled {line}")
    print(f"unlabelled report in {out}/unlabelled.md")
