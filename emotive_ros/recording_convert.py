"""Event recording files (`emotive_core.recordings`) for `emotive-bag`: `convert events FILE OUT`,
`export-events FILE OUT`, `info FILE`.

`convert events` writes the same mcap bag as `convert carla` / `convert dsec`
(`bag_convert.write_bag`): evt3 `EventPacket`s of `packet_us` of sensor time, stamp (ns) =
event time (us) x 1000, no ground truth, and no CameraInfo (a recording file carries no
intrinsics: the node then uses its nominal pinhole). The file is read twice, in chunks: once
for its time span, once to write (bounded memory).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, TypedDict

import numpy as np

from emotive_core.events import EVENT_DTYPE
from emotive_core.recordings import Recording, open_recording, parse_sensor_size

if TYPE_CHECKING:  # bag_convert imports this module lazily (no cycle at run time)
    from emotive_ros.bag_convert import ConvertOptions, ConvertSummary, GroundTruth, SourceSequence

__all__ = [
    "BAG_SUFFIXES",
    "convert_events",
    "export_recording",
    "is_recording",
    "recording_info",
    "recording_source",
    "run_info_recording",
]

#: what `emotive-bag` takes for a bag (anything else that is a file is a recording)
BAG_SUFFIXES = (".bag", ".mcap", ".db3")


def is_recording(path: Path) -> bool:
    """True for an event recording file (not a ROS bag file or rosbag2 folder)."""
    return path.is_file() and path.suffix.lower() not in BAG_SUFFIXES


def sensor_size_arg(text: str | None) -> tuple[int, int] | None:
    """`--sensor-size HxW` -> (H, W), or None."""
    return None if text is None else parse_sensor_size(text)


class RecordingStats(TypedDict):
    """Event statistics of a recording file; the times are None when it holds no events."""

    events: int
    on: int
    t_first_us: int | None
    t_last_us: int | None


class RecordingInfo(RecordingStats):
    """`recording_info`: the statistics, the file and its format and sensor size (H, W)."""

    path: str
    format: str
    sensor_size: tuple[int, int]


class ExportSummary(RecordingStats):
    """`export_recording`: the statistics, format, sensor size (H, W) and the file written."""

    format: str
    sensor_size: tuple[int, int]
    out: str


def scan(rec: Recording, progress: bool = False) -> RecordingStats:
    """One pass over the recording: events, ON events, first / last time (us)."""
    from tqdm import tqdm

    n = on = 0
    t_first: int | None = None
    t_last: int | None = None
    with tqdm(
        unit="ev", unit_scale=True, desc=f"scan {rec.path.name}", disable=not progress, file=sys.stderr
    ) as bar:
        for c in rec.chunks():
            if t_first is None:
                t_first = int(c["t"][0])
            t_last = int(c["t"][-1])
            n += c.size
            on += int(np.count_nonzero(c["p"]))
            bar.update(c.size)
    return {"events": n, "on": on, "t_first_us": t_first, "t_last_us": t_last}


class _SequentialSlicer:
    """`(t0, t1) -> events in [t0, t1)` over a recording's chunks, for ascending, adjacent calls."""

    def __init__(self, rec: Recording) -> None:
        self._chunks: Iterator[np.ndarray] = rec.chunks()
        self._buf = np.empty(0, dtype=EVENT_DTYPE)
        self._done = False

    def __call__(self, t0: int, t1: int) -> np.ndarray:
        while not self._done and (self._buf.size == 0 or int(self._buf["t"][-1]) < t1):
            nxt = next(self._chunks, None)
            if nxt is None:
                self._done = True
            else:
                self._buf = np.concatenate((self._buf, nxt))
        t = self._buf["t"]
        a = int(np.searchsorted(t, t0, side="left"))
        b = int(np.searchsorted(t, t1, side="left"))
        out, self._buf = self._buf[a:b], self._buf[b:]
        return out


def _no_ground_truth(i: int) -> GroundTruth:
    """`load_gt` of a recording source: it lists no GT windows, so this is never called."""
    from emotive_ros.bag_convert import ConvertError

    raise ConvertError(f"a recording file has no ground truth (window {i} asked for)")


def recording_source(
    path: Path, sensor_size: tuple[int, int] | None = None, *, progress: bool = False
) -> SourceSequence:
    """A `bag_convert.SourceSequence` over a recording file (no GT windows, no intrinsics)."""
    from emotive_ros.bag_convert import ConvertError, SourceSequence

    rec = open_recording(path, sensor_size)
    s = scan(rec, progress)
    t_first, t_last = s["t_first_us"], s["t_last_us"]
    if not s["events"] or t_first is None or t_last is None:
        raise ConvertError(f"{path}: the recording holds no events")
    return SourceSequence(
        name=path.name,
        sensor_size=rec.sensor_size,
        K=None,
        t_begin_us=t_first,
        t_end_us=t_last + 1,
        events=_SequentialSlicer(rec),
        windows=[],
        load_gt=_no_ground_truth,
    )


def convert_events(
    path: Path,
    out: Path,
    options: ConvertOptions | None = None,
    *,
    sensor_size: tuple[int, int] | None = None,
    force: bool = False,
    progress: bool = True,
) -> ConvertSummary:
    """`convert events FILE OUT`: a recording file -> mcap bag of EventPackets."""
    from emotive_ros.bag_convert import write_bag

    return write_bag(
        recording_source(Path(path), sensor_size, progress=progress),
        out,
        options,
        force=force,
        progress=progress,
    )


def recording_info(
    path: Path, sensor_size: tuple[int, int] | None = None, progress: bool = False
) -> RecordingInfo:
    """Format, sensor size and event statistics of a recording file."""
    rec = open_recording(path, sensor_size)
    s = scan(rec, progress)
    return {"path": str(path), "format": rec.format, "sensor_size": rec.sensor_size, **s}


def run_info_recording(path: Path, sensor_size: tuple[int, int] | None) -> int:
    """`emotive-bag info FILE` for a recording file."""
    s = recording_info(path, sensor_size, progress=True)
    h, w = s["sensor_size"]
    n = s["events"]
    print(f"file       {s['path']}")
    print(f"format     {s['format']}")
    print(f"sensor     {w}x{h} (width x height)")
    t_first, t_last = s["t_first_us"], s["t_last_us"]
    if n and t_first is not None and t_last is not None:
        span = (t_last - t_first) / 1e6
        on = s["on"]
        print(f"events     {n} ({on} ON, {n - on} OFF, {100 * on / n:.1f} % ON)")
        print(f"time       {s['t_first_us']} .. {s['t_last_us']} us ({span:.6f} s)")
    else:
        print("events     0")
    return 0


def export_recording(
    path: Path,
    out: Path,
    *,
    sensor_size: tuple[int, int] | None = None,
    force: bool = False,
    progress: bool = True,
) -> ExportSummary:
    """`export-events FILE OUT` for a recording file (.npz / .h5, as for a bag, streamed through
    `emotive_core.event_writer`); returns a summary."""
    from tqdm import tqdm

    from emotive_core.event_writer import EventFileWriter
    from emotive_ros.bag_tool import EXPORT_SUFFIXES, ExportError

    if out.suffix.lower() not in EXPORT_SUFFIXES:
        raise ExportError(f"output {out}: unknown suffix {out.suffix!r} (use {', '.join(EXPORT_SUFFIXES)})")
    if out.exists() and not force:
        raise ExportError(f"output {out} exists; refusing to overwrite it (pass --force)")
    rec = open_recording(path, sensor_size)
    on = 0
    first_t: int | None = None
    last_t: int | None = None
    bar = tqdm(
        unit="ev", unit_scale=True, desc=f"export {rec.path.name}", disable=not progress, file=sys.stderr
    )
    with bar, EventFileWriter(out, overwrite=force) as writer:
        for chunk in rec.chunks():
            first_t = int(chunk["t"][0]) if first_t is None else first_t
            last_t = int(chunk["t"][-1])
            on += int(np.count_nonzero(chunk["p"]))
            writer.append(chunk)
            bar.update(chunk.size)
        writer.sensor_size = rec.sensor_size
    return {
        "format": rec.format,
        "sensor_size": rec.sensor_size,
        "events": writer.count,
        "on": on,
        "t_first_us": first_t,
        "t_last_us": last_t,
        "out": str(out),
    }


def run_export_recording(args: argparse.Namespace) -> int:
    """`emotive-bag export-events FILE OUT` for a recording file."""
    s = export_recording(
        args.bag,
        args.out,
        sensor_size=sensor_size_arg(args.sensor_size),
        force=args.force,
        progress=not args.no_progress,
    )
    h, w = s["sensor_size"]
    print(f"file       {args.bag} [{s['format']}]")
    print(f"sensor     {w}x{h} (width x height)")
    print(f"events     {s['events']} ({s['on']} ON)")
    print(f"wrote      {s['out']}")
    return 0
