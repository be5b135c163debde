"""`emotive-bag convert {dsec,carla,events} SEQ_DIR OUT`: a dataset sequence -> rosbag2 mcap bag
(`events FILE`: an event recording file, see `recording_convert`).

The bag holds what a driver would record plus the ground truth:

- `/event_camera/events` `event_camera_msgs/msg/EventPacket`, encoding `evt3` or `mono`, one
  packet per `packet_us` of sensor time (default 1 ms, like the drivers; empty packets are not
  written). `header.stamp` = time of the packet's first event, `mono` `time_base` = the same in
  ns, `seq` counts packets; bag time = end of the packet's time slot (when a driver sends it).
- `/event_camera/camera_info` `sensor_msgs/msg/CameraInfo` every `camera_info_period_us`.
- `/gt/flow` (`32FC2`, px over the window, NaN where invalid) and `/gt/motion_in_depth`
  (`32FC1`, Z1 / Z0, NaN where invalid) stamped at the GT window END (the stamp the node gives
  its output for that window); `/gt/depth` (`32FC1`, metres, 0 = unknown) stamped at the
  window START (the time the depth describes).

ROS time = sensor time: stamp (ns) = event time (us) x 1000. The event stream starts one window
before the first GT window, so the node's window grid (anchored at the first event) lines up
with the GT windows.
"""

from __future__ import annotations

import argparse
import heapq
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from emotive_core.errors import EmotiveError

__all__ = [
    "DEFAULT_CAMERA_INFO_TOPIC",
    "DEFAULT_EVENT_TOPIC",
    "DEFAULT_GT_PREFIX",
    "PACKET_ENCODINGS",
    "ConvertError",
    "ConvertOptions",
    "ConvertSummary",
    "GroundTruth",
    "SourceSequence",
    "add_convert",
    "carla_source",
    "convert_carla",
    "convert_dsec",
    "dsec_source",
    "gt_topics",
    "iter_packets",
    "run_convert",
    "write_bag",
]

DEFAULT_EVENT_TOPIC = "/event_camera/events"
DEFAULT_CAMERA_INFO_TOPIC = "/event_camera/camera_info"
DEFAULT_GT_PREFIX = "/gt"
PACKET_ENCODINGS = ("evt3", "mono")
EVENT_PACKET_TYPE = "event_camera_msgs/msg/EventPacket"
IMAGE_TYPE = "sensor_msgs/msg/Image"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
#: sensor time read per step (us); a multiple of every packet length is used
_CHUNK_US = 100_000


class ConvertError(EmotiveError):
    """A conversion that cannot be done: options, sequence folder, split, encoding limits."""


def gt_topics(prefix: str = DEFAULT_GT_PREFIX) -> dict[str, str]:
    """GT topic names under `prefix`: keys `flow`, `motion_in_depth`, `depth`."""
    p = prefix.rstrip("/")
    return {name: f"{p}/{name}" for name in ("flow", "motion_in_depth", "depth")}


@dataclass(frozen=True)
class ConvertOptions:
    """Bag layout settings (times in microseconds)."""

    encoding: str = "evt3"
    packet_us: int = 1_000  # drivers publish a packet every ~1 ms
    event_topic: str = DEFAULT_EVENT_TOPIC
    camera_info_topic: str = DEFAULT_CAMERA_INFO_TOPIC
    gt_prefix: str = DEFAULT_GT_PREFIX
    frame_id: str = "event_camera"
    camera_info_period_us: int = 100_000

    def __post_init__(self) -> None:
        if self.encoding not in PACKET_ENCODINGS:
            raise ConvertError(
                f"encoding {self.encoding!r} is not supported (use {', '.join(PACKET_ENCODINGS)})"
            )
        if not 1 <= int(self.packet_us) <= 1_000_000:
            raise ConvertError(f"packet length {self.packet_us} us is outside [1, 1000000] us")
        if self.camera_info_period_us < 1:
            raise ConvertError(f"camera_info_period_us must be >= 1, got {self.camera_info_period_us}")
        for name in ("event_topic", "camera_info_topic", "gt_prefix"):
            v = getattr(self, name)
            if not v.startswith("/") or " " in v:
                raise ConvertError(f"{name} {v!r} must be an absolute topic name without spaces")


@dataclass(frozen=True)
class GroundTruth:
    """Labels of one window `[t_start_us, t_start_us + window_us)`."""

    t_start_us: int
    window_us: int
    flow: np.ndarray  # float32 [2, H, W] px
    flow_valid: np.ndarray  # bool [H, W]
    mid: np.ndarray | None = None  # float32 [H, W] Z1 / Z0
    mid_valid: np.ndarray | None = None  # bool [H, W]
    depth: np.ndarray | None = None  # float32 [H, W] m at t_start_us, 0 = unknown


@dataclass
class SourceSequence:
    """A sequence to convert: an event reader over `[t_begin_us, t_end_us)` and lazily loaded GT."""

    name: str
    sensor_size: tuple[int, int]  # (H, W)
    K: np.ndarray | None  # float64 [3, 3]; None: no CameraInfo written (recording files)
    t_begin_us: int
    t_end_us: int
    events: Callable[[int, int], np.ndarray]  # (t0, t1) -> sorted EVENT_DTYPE in [t0, t1)
    windows: list[tuple[int, int]]  # GT windows (t_start_us, window_us)
    load_gt: Callable[[int], GroundTruth]  # index into `windows`


@dataclass
class ConvertSummary:
    """What was written."""

    out: Path
    encoding: str
    packets: int = 0
    events: int = 0
    gt_windows: int = 0
    t_begin_us: int = 0
    t_end_us: int = 0
    topics: dict[str, int] = field(default_factory=dict)  # topic -> messages


# ------------------------------------------------------------------------- sources
def carla_source(seq_dir: str | Path) -> SourceSequence:
    """A CarlaEvent3D-layout sequence folder `ROOT/<seq>` (ROOT holds splits.yaml)."""
    import yaml

    from emotive_core.data.carla import CarlaEvent3D

    folder = Path(seq_dir)
    if not folder.is_dir():
        raise ConvertError(f"carla sequence {folder}: no such folder")
    root, name = folder.resolve().parent, folder.resolve().name
    splits_path = root / "splits.yaml"
    if not splits_path.is_file():
        raise ConvertError(f"carla sequence {folder}: {splits_path} not found (the dataset root needs it)")
    splits = yaml.safe_load(splits_path.read_text()) or {}
    split = next((s for s in ("train", "val", "test") if name in (splits.get(s) or [])), None)
    if split is None:
        raise ConvertError(f"carla sequence {name!r} is in no split of {splits_path}")
    ds = CarlaEvent3D(root, split, sequences=[name], load_events=False)
    seq = ds.sequences[name]
    ts = seq.timestamps
    if ts.shape[0] == 0:
        raise ConvertError(f"carla sequence {folder}: timestamps.txt has no windows")
    h5 = seq.events()
    windows = [(int(a), int(b - a)) for a, b in ts]
    t_begin = max(int(ts[0, 0]) - seq.window_us, h5.t_offset)
    t_end = min(int(ts[-1, 1]) + seq.window_us, h5.t_final_us + 1)

    def load(i: int) -> GroundTruth:
        s = ds[i]
        return GroundTruth(s.t_start_us, s.window_us, s.flow, s.flow_valid, s.mid, s.mid_valid, s.depth)

    return SourceSequence(
        name,
        seq.sensor_size,
        seq.K,
        t_begin,
        t_end,
        h5.slice,
        windows,
        load,
    )


def dsec_source(seq_dir: str | Path, rectify: str = "round") -> SourceSequence:
    """A DSEC sequence folder; `rectify` = "round" (rectified, rounded to pixels: the frame the GT
    flow is in) or "none" (raw sensor coordinates)."""
    from emotive_core.data.dsec import DSEC

    if rectify not in ("round", "none"):
        raise ConvertError(f"DSEC rectify must be 'round' or 'none', got {rectify!r}")
    folder = Path(seq_dir)
    if not folder.is_dir():
        raise ConvertError(f"DSEC sequence {folder}: no such folder")
    ds = DSEC(folder.resolve().parent, sequences=[folder.resolve().name], rectify=rectify)
    seq = ds.sequences[0]
    ts = seq.flow_ts
    if ts.shape[0] == 0:
        raise ConvertError(f"DSEC sequence {folder}: no optical-flow timestamps")
    h5 = seq.events()
    windows = [(int(a), int(b - a)) for a, b in ts]
    dt = int(ts[0, 1] - ts[0, 0])
    t_begin = max(int(ts[0, 0]) - dt, h5.t_offset)
    t_end = min(int(ts[-1, 1]) + dt, h5.t_final_us + 1)

    def events(t0: int, t1: int) -> np.ndarray:
        return ds._window(seq, t0, t1)[0]  # the loader's own rectification

    def load(i: int) -> GroundTruth:
        s = ds[i]
        return GroundTruth(s.t_start_us, s.window_us, s.flow, s.flow_valid, s.mid, s.mid_valid, s.depth)

    return SourceSequence(seq.name, seq.sensor_size, seq.calib["K"], t_begin, t_end, events, windows, load)


# ------------------------------------------------------------------------- packets
def iter_packets(events: np.ndarray, t_grid_us: int, packet_us: int) -> Iterator[tuple[int, np.ndarray]]:
    """Split sorted events into packets of the grid `t_grid_us + k packet_us`: yields (k, events)."""
    if events.size == 0:
        return
    k = (events["t"] - t_grid_us) // packet_us
    cuts = np.flatnonzero(np.diff(k)) + 1
    starts = np.concatenate(([0], cuts))
    ends = np.concatenate((cuts, [events.size]))
    for a, b in zip(starts, ends, strict=True):
        yield int(k[a]), events[a:b]


class _PacketEncoder:
    """EventPacket (rosbags) builder with the evt3 state and `seq` carried across packets."""

    def __init__(self, options: ConvertOptions, sensor_size: tuple[int, int]) -> None:
        from emotive_core.recordings.evt3_words import Evt3EncoderState
        from msg_adapters.typestore import get_typestore

        self.options = options
        self.height, self.width = sensor_size
        if options.encoding == "evt3" and max(self.height, self.width) > 2048:
            raise ConvertError(
                f"evt3 carries 11-bit coordinates; sensor {self.width}x{self.height} is too big"
            )
        self.cls = get_typestore().types[EVENT_PACKET_TYPE]
        self.state = Evt3EncoderState()
        self.seq = 0

    def encode(self, events: np.ndarray) -> Any:
        from emotive_core.recordings.evt3_words import encode_evt3
        from msg_adapters.images import header
        from msg_adapters.mono import encode_mono

        stamp_ns = int(events["t"][0]) * 1000
        if self.options.encoding == "evt3":
            # every packet starts with TIME_HIGH, TIME_LOW and ADDR_Y, so a packet lost on a best-effort
            # link does not shift the times of the next one (the wrap count is carried)
            start = replace(self.state, time_valid=False, y=-1)
            payload, self.state = encode_evt3(events, start)
            time_base = 0  # evt3: unused
        else:
            payload, time_base = encode_mono(events, stamp_ns)
        msg = self.cls(
            header=header(stamp_ns, self.options.frame_id, "rosbags"),
            height=self.height,
            width=self.width,
            seq=self.seq,
            time_base=time_base,
            encoding=self.options.encoding,
            is_bigendian=False,
            events=np.ascontiguousarray(payload, dtype=np.uint8),
        )
        self.seq += 1
        return msg


def _nan_where(arr: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    out = np.array(arr, dtype=np.float32, copy=True)
    if valid is not None:
        out[..., ~np.asarray(valid, dtype=bool)] = np.nan
    return out


# ------------------------------------------------------------------------- writer
def write_bag(
    source: SourceSequence,
    out: str | Path,
    options: ConvertOptions | None = None,
    *,
    force: bool = False,
    progress: bool = True,
) -> ConvertSummary:
    """Write `source` as an mcap rosbag2 at `out` (atomically; refused if it exists unless `force`)."""
    from tqdm import tqdm

    from msg_adapters import images
    from msg_adapters.bags import write_mcap

    opts = options or ConvertOptions()
    out = Path(out)
    if out.exists() and not force:
        raise ConvertError(f"{out} exists; refusing to overwrite it (pass --force)")
    h, w = source.sensor_size
    enc = _PacketEncoder(opts, (h, w))
    gt = gt_topics(opts.gt_prefix)
    summary = ConvertSummary(
        out=out, encoding=opts.encoding, t_begin_us=source.t_begin_us, t_end_us=source.t_end_us
    )
    get_gt = lru_cache(maxsize=2)(source.load_gt)

    # aux messages (camera info, GT), written in bag-time order between the packets
    aux: list[tuple[int, int, str, int]] = []  # (bag time ns, tie, kind, index)
    for i, (t0, dt) in enumerate(source.windows):
        if t0 >= source.t_begin_us:  # GT of every window the stream covers the start of
            aux.append((t0 * 1000, 3 * i, "depth", i))
            aux.append(((t0 + dt) * 1000, 3 * i + 1, "flow", i))
            aux.append(((t0 + dt) * 1000, 3 * i + 2, "motion_in_depth", i))
    n_info = (source.t_end_us - source.t_begin_us - 1) // opts.camera_info_period_us + 1
    for j in range(max(n_info, 1) if source.K is not None else 0):
        aux.append(((source.t_begin_us + j * opts.camera_info_period_us) * 1000, -1 - j, "camera_info", j))
    heapq.heapify(aux)
    counted: set[int] = set()

    with write_mcap(out, overwrite=force) as writer:
        declared: set[str] = set()

        def put(topic: str, msgtype: str, t_ns: int, msg: Any) -> None:
            if topic not in declared:
                writer.add_topic(topic, msgtype)
                declared.add(topic)
            writer.write(topic, t_ns, msg)
            summary.topics[topic] = summary.topics.get(topic, 0) + 1

        def flush_aux(until_ns: int | None) -> None:
            while aux and (until_ns is None or aux[0][0] <= until_ns):
                t_ns, _, kind, i = heapq.heappop(aux)
                if kind == "camera_info":
                    assert source.K is not None  # camera_info entries are queued only with a K
                    msg = images.camera_info_msg(source.K, (h, w), t_ns, opts.frame_id, "rosbags")
                    put(opts.camera_info_topic, CAMERA_INFO_TYPE, t_ns, msg)
                    continue
                g = get_gt(i)
                if g.flow.shape != (2, h, w):
                    raise ConvertError(
                        f"GT window {i}: flow has shape {g.flow.shape}, expected (2, {h}, {w})"
                    )
                if i not in counted:
                    counted.add(i)
                    summary.gt_windows += 1
                if kind == "flow":
                    msg = images.flow_msg(_nan_where(g.flow, g.flow_valid), t_ns, opts.frame_id, "rosbags")
                elif kind == "motion_in_depth":
                    if g.mid is None:
                        continue
                    msg = images.motion_in_depth_msg(
                        _nan_where(g.mid, g.mid_valid), t_ns, opts.frame_id, "rosbags"
                    )
                else:
                    if g.depth is None:
                        continue
                    depth = np.where(np.isfinite(g.depth) & (g.depth > 0), g.depth, 0).astype(np.float32)
                    msg = images.image_msg(depth, "32FC1", t_ns, opts.frame_id, "rosbags")
                put(gt[kind], IMAGE_TYPE, t_ns, msg)

        chunk = max(_CHUNK_US // opts.packet_us, 1) * opts.packet_us
        span = source.t_end_us - source.t_begin_us
        with tqdm(
            total=max(span, 0) // 1000,
            unit="ms",
            desc=f"convert {source.name}",
            disable=not progress,
            file=sys.stderr,
        ) as bar:
            for c0 in range(source.t_begin_us, source.t_end_us, chunk):
                c1 = min(c0 + chunk, source.t_end_us)
                ev = source.events(c0, c1)
                for k, pkt in iter_packets(ev, source.t_begin_us, opts.packet_us):
                    bag_ns = min(source.t_begin_us + (k + 1) * opts.packet_us, source.t_end_us) * 1000
                    flush_aux(bag_ns)
                    put(opts.event_topic, EVENT_PACKET_TYPE, bag_ns, enc.encode(pkt))
                    summary.packets += 1
                    summary.events += int(pkt.size)
                bar.update((c1 - c0) // 1000)
            flush_aux(None)
    return summary


def convert_carla(
    seq_dir: str | Path,
    out: str | Path,
    options: ConvertOptions | None = None,
    *,
    force: bool = False,
    progress: bool = True,
) -> ConvertSummary:
    """`convert carla SEQ_DIR OUT`."""
    return write_bag(carla_source(seq_dir), out, options, force=force, progress=progress)


def convert_dsec(
    seq_dir: str | Path,
    out: str | Path,
    options: ConvertOptions | None = None,
    *,
    rectify: str = "round",
    force: bool = False,
    progress: bool = True,
) -> ConvertSummary:
    """`convert dsec SEQ_DIR OUT` (`rectify`: "round" or "none")."""
    return write_bag(dsec_source(seq_dir, rectify), out, options, force=force, progress=progress)


# ------------------------------------------------------------------------- CLI
def add_convert(sub: argparse._SubParsersAction) -> None:
    """The `convert` subcommand of `emotive-bag`."""
    p = sub.add_parser(
        "convert",
        help="convert a DSEC or CarlaEvent3D sequence (events + GT), or an event recording file "
        "(events), to an mcap rosbag2",
    )
    p.add_argument("dataset", choices=("dsec", "carla", "events"), help="layout of SEQ_DIR")
    p.add_argument(
        "seq_dir",
        type=Path,
        help="sequence folder (DSEC sequence, or ROOT/<seq> of CarlaEvent3D), or the recording FILE "
        "(events: Prophesee RAW / DAT, AEDAT 4 / 2, .es, .txt, .h5 / .npz / .npy, .mat)",
    )
    p.add_argument("out", type=Path, help="output rosbag2 folder (mcap)")
    p.add_argument(
        "--encoding", choices=PACKET_ENCODINGS, default="evt3", help="EventPacket encoding (default evt3)"
    )
    p.add_argument("--packet-us", type=int, default=1000, help="sensor time per packet in us (default 1000)")
    p.add_argument(
        "--rectify",
        choices=("round", "none"),
        default="round",
        help="DSEC: rectified (rounded to pixels, the GT frame; default) or raw coordinates",
    )
    p.add_argument("--event-topic", default=DEFAULT_EVENT_TOPIC)
    p.add_argument("--camera-info-topic", default=DEFAULT_CAMERA_INFO_TOPIC)
    p.add_argument(
        "--gt-prefix", default=DEFAULT_GT_PREFIX, help="GT topics: PREFIX/flow, /motion_in_depth, /depth"
    )
    p.add_argument("--frame-id", default="event_camera")
    p.add_argument(
        "--sensor-size", default=None, metavar="HxW", help="events: sensor size where the file has none"
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing output bag")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_convert)


def run_convert(args: argparse.Namespace) -> int:
    opts = ConvertOptions(
        encoding=args.encoding,
        packet_us=args.packet_us,
        event_topic=args.event_topic,
        camera_info_topic=args.camera_info_topic,
        gt_prefix=args.gt_prefix,
        frame_id=args.frame_id,
    )
    if args.dataset == "dsec":
        s = convert_dsec(
            args.seq_dir,
            args.out,
            opts,
            rectify=args.rectify,
            force=args.force,
            progress=not args.no_progress,
        )
    elif args.dataset == "events":
        from emotive_ros.recording_convert import convert_events, sensor_size_arg

        s = convert_events(
            args.seq_dir,
            args.out,
            opts,
            sensor_size=sensor_size_arg(args.sensor_size),
            force=args.force,
            progress=not args.no_progress,
        )
    else:
        s = convert_carla(args.seq_dir, args.out, opts, force=args.force, progress=not args.no_progress)
    span = (s.t_end_us - s.t_begin_us) / 1e6
    print(f"events     {s.events} in {s.packets} {s.encoding} packets, {span:.3f} s of sensor time")
    print(f"gt         {s.gt_windows} windows")
    for topic, n in sorted(s.topics.items()):
        print(f"topic      {topic}: {n} messages")
    print(f"wrote      {s.out}")
    return 0
