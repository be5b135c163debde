"""`emotive-bag`: bag tools. Subcommands: `info BAG`, `export-events BAG OUT`, `convert {dsec,carla}
SEQ_DIR OUT`, `process IN OUT`, `play BAG`.

Adding a subcommand: write `add_<name>(subparsers)` that creates its parser and sets
`func=<run function taking the argparse Namespace, returning an exit code>`, then append
it to `SUBCOMMANDS`. Typed errors (EmotiveError) print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from datetime import UTC
from pathlib import Path
from typing import TypedDict

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_ros import interrupts

__all__ = ["SUBCOMMANDS", "build_parser", "export_events", "main", "write_events_h5", "write_events_npz"]

EXPORT_SUFFIXES = (".npz", ".h5", ".hdf5")


class ExportError(EmotiveError):
    """An export target that cannot be written (suffix, existing file)."""


class EventExport(TypedDict):
    """`export_events`: what was decoded from the event topic and written to `out`.

    `sensor_size` (H, W) and `encoding` are None, the times (us) None, when no message decoded."""

    topic: str
    msgtype: str
    encoding: str | None
    sensor_size: tuple[int, int] | None
    messages: int
    events: int
    on: int
    off: int
    t_first_us: int | None
    t_last_us: int | None
    time_sorted: bool
    stats: str
    out: str


# ---------------------------------------------------------------- info
def add_info(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "info", help="a bag's duration, start, end and topics (type, message count), or sum up an event file"
    )
    p.add_argument("bag", type=Path, help="ROS 1 .bag, rosbag2 folder (sqlite3 / mcap) or event file")
    p.add_argument("--sensor-size", default=None, metavar="HxW", help="event file without a sensor size")
    p.set_defaults(func=run_info)


def run_info(args: argparse.Namespace) -> int:
    from emotive_ros.recording_convert import is_recording, run_info_recording, sensor_size_arg
    from msg_adapters.bags import list_topics

    if is_recording(args.bag):
        return run_info_recording(args.bag, sensor_size_arg(args.sensor_size))

    topics = list_topics(args.bag)
    print_time_span(args.bag)
    width = max([len(t.name) for t in topics] + [5])
    print(f"{'topic':<{width}}  {'messages':>8}  type")
    for t in topics:
        mark = "  (events)" if t.is_event_topic else ""
        print(f"{t.name:<{width}}  {t.count:>8}  {t.msgtype}{mark}")
    return 0


def print_time_span(bag: Path) -> None:
    """Print the bag's duration and first / last message times (UTC and ns since the epoch)."""
    from datetime import datetime, timedelta

    from msg_adapters.bags import open_bag

    with open_bag(bag) as reader:
        start, end = int(reader.start_time), int(reader.end_time) - 1  # rosbags: end_time is exclusive
    if end < start:  # an empty bag
        print("duration   0 s (no messages)")
        return

    def when(t_ns: int) -> str:
        sec, ns = divmod(t_ns, 1_000_000_000)
        utc = (datetime.fromtimestamp(sec, tz=UTC) + timedelta(microseconds=ns // 1000)).isoformat(
            timespec="milliseconds"
        )
        return f"{utc} ({t_ns} ns)"

    print(f"duration   {(end - start) / 1e9:.3f} s")
    print(f"start      {when(start)}")
    print(f"end        {when(end)}")


# ---------------------------------------------------------------- export-events
def add_export_events(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export-events",
        help="decode every packet of an event topic and write x, y, t, p to .npz or .h5 (DSEC layout)",
    )
    p.add_argument("bag", type=Path, help="ROS 1 .bag, rosbag2 folder (sqlite3 / mcap) or event file")
    p.add_argument("out", type=Path, help="output file: .npz (x, y, t, p) or .h5 (DSEC events.h5 layout)")
    p.add_argument("--topic", default=None, help="event topic (default: the only event topic in the bag)")
    p.add_argument("--sensor-size", default=None, metavar="HxW", help="event file without a sensor size")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_export_events)


def write_events_npz(
    path: Path, events: np.ndarray, sensor_size: tuple[int, int] | None, *, overwrite: bool
) -> None:
    """npz with arrays x, y (uint16), t (int64 us), p (int8 0/1) and sensor_size [height, width]."""
    _write_events(path, events, sensor_size, overwrite=overwrite)


def write_events_h5(
    path: Path, events: np.ndarray, sensor_size: tuple[int, int] | None, *, overwrite: bool
) -> None:
    """DSEC `events.h5` layout (see `emotive_core.event_writer`). Blosc: import hdf5plugin to read."""
    _write_events(path, events, sensor_size, overwrite=overwrite)


def _write_events(
    path: Path, events: np.ndarray, sensor_size: tuple[int, int] | None, *, overwrite: bool
) -> None:
    from emotive_core.event_writer import EventFileWriter

    with EventFileWriter(path, overwrite=overwrite) as w:
        w.append(events)
        w.sensor_size = sensor_size


def export_events(
    bag: Path, out: Path, *, topic: str | None = None, force: bool = False, progress: bool = True
) -> EventExport:
    """Decode the event topic of `bag` and write `out` (.npz / .h5); returns a summary."""
    from tqdm import tqdm

    from emotive_core.event_writer import EventFileWriter
    from emotive_ros.process_options import MAX_BAD_FRACTION
    from msg_adapters.bags import BagError, find_event_topic, iter_messages, list_topics, open_bag
    from msg_adapters.events import PacketDecoder

    if out.suffix.lower() not in EXPORT_SUFFIXES:
        raise ExportError(f"output {out}: unknown suffix {out.suffix!r} (use {', '.join(EXPORT_SUFFIXES)})")
    if out.exists() and not force:
        raise ExportError(f"output {out} exists; refusing to overwrite it (pass --force)")
    info = find_event_topic(list_topics(bag), topic)
    decoder = PacketDecoder(errors="drop")
    first_t: int | None = None
    last_t: int | None = None
    sorted_ok = True
    on = 0
    with EventFileWriter(out, overwrite=force) as writer, open_bag(bag) as reader:
        for item in tqdm(
            iter_messages(reader, info.name),
            total=info.count,
            unit="msg",
            disable=not progress,
            file=sys.stderr,
        ):
            events = decoder.decode(item.msg)
            if not events.size:
                continue
            t = events["t"]
            sorted_ok = sorted_ok and bool((t[1:] >= t[:-1]).all()) and (last_t is None or t[0] >= last_t)
            first_t = int(t[0]) if first_t is None else first_t
            last_t = int(t[-1])
            on += int(np.count_nonzero(events["p"] == 1))
            writer.append(events)
        stats = decoder.stats
        if stats.packets and stats.bad_packets > MAX_BAD_FRACTION * stats.packets:
            raise BagError(
                f"{stats.bad_packets} of {stats.packets} event messages on {info.name} could "
                f"not be decoded ({stats.last_error}); nothing written"
            )
        writer.sensor_size = decoder.sensor_size
    n = writer.count
    return {
        "topic": info.name,
        "msgtype": info.msgtype,
        "encoding": decoder.encoding,
        "sensor_size": decoder.sensor_size,
        "messages": decoder.stats.packets,
        "events": n,
        "on": on,
        "off": n - on,
        "t_first_us": first_t,
        "t_last_us": last_t,
        "time_sorted": sorted_ok,
        "stats": decoder.stats.summary(),
        "out": str(out),
    }


def run_export_events(args: argparse.Namespace) -> int:
    from emotive_ros.recording_convert import is_recording, run_export_recording

    if is_recording(args.bag):
        return run_export_recording(args)
    s = export_events(args.bag, args.out, topic=args.topic, force=args.force, progress=not args.no_progress)
    t_first, t_last = s["t_first_us"], s["t_last_us"]
    span = (t_last - t_first) / 1e6 if s["events"] and t_first is not None and t_last is not None else 0.0
    size = s["sensor_size"]
    print(f"topic      {s['topic']} [{s['msgtype']}], encoding {s['encoding']}")
    print(f"sensor     {size[1]}x{size[0]} (width x height)" if size else "sensor     unknown (no messages)")
    print(f"messages   {s['messages']}")
    print(f"events     {s['events']} ({s['on']} ON, {s['off']} OFF), {span:.6f} s of sensor time")
    print(f"decoder    {s['stats']}")
    if not s["time_sorted"]:
        print("warning    event times are not non-decreasing across packets")
    print(f"wrote      {s['out']}")
    return 0


# ---------------------------------------------------------------- convert / process / play
def add_convert(sub: argparse._SubParsersAction) -> None:
    from emotive_ros.bag_convert import add_convert as add

    add(sub)


def add_process(sub: argparse._SubParsersAction) -> None:
    from emotive_ros.bag_process import add_process as add

    add(sub)


def add_play(sub: argparse._SubParsersAction) -> None:
    from emotive_ros.bag_play import add_play as add

    add(sub)


#: Subcommand builders, in help order. Append `add_<name>` functions here.
SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    add_info,
    add_export_events,
    add_convert,
    add_process,
    add_play,
]


def build_parser() -> argparse.ArgumentParser:
    """The `emotive-bag` parser with every subcommand of SUBCOMMANDS."""
    parser = argparse.ArgumentParser(
        prog="emotive-bag", description="EMoTive bag tools (ROS 1 / rosbag2 bags)."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point `emotive-bag`.

    Typed errors and FileExistsError: one line, exit 2. Other OSError (disk full, read-only,
    permissions): one line, exit 1. Ctrl-C / SIGTERM / SIGHUP: partial outputs removed, one
    line, exit 128 + signal number.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    interrupts.install()
    try:
        return int(args.func(args))
    except (EmotiveError, FileExistsError) as err:
        print(f"emotive-bag {args.command}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"emotive-bag {args.command}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as err:
        status = interrupts.handling(err)
        name = interrupts.signal_name(err)
        print(f"emotive-bag {args.command}: interrupted ({name}); partial outputs removed", file=sys.stderr)
        return status
    finally:
        interrupts.uninstall()


if __name__ == "__main__":
    sys.exit(main())
