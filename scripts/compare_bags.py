"""Compare two processed bags (and their metric reports) message by message, byte for byte.

    python scripts/compare_bags.py OLD_BAG NEW_BAG [--ignore-key KEY ...]

For every topic of either bag: message counts, how many serialised messages are identical
(same log time, same bytes) and, for the first message that differs, the numeric largest
absolute difference of its array payload (Image data / PointCloud2 fields) so a difference can
be explained. The `<bag>.metrics.json` reports beside the bags are compared key by key
(`--ignore-key` drops wall-clock keys, e.g. `wall_s`). Exit 0 when everything is identical,
1 otherwise. Used to show that a refactor leaves `emotive-bag process` outputs unchanged.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from msg_adapters.bags import deserialize_message, open_bag
from msg_adapters.bags import read_raw as read_bag_raw
from msg_adapters.images import image_to_numpy
from msg_adapters.pointcloud import pointcloud2_to_array


def read_messages(bag: Path) -> tuple[dict[str, list[tuple[int, bytes]]], dict[str, str]]:
    """topic -> [(log time ns, serialised bytes)] and topic -> message type."""
    out: dict[str, list[tuple[int, bytes]]] = {}
    types: dict[str, str] = {}
    with open_bag(bag) as reader:
        conns = list(reader.connections)
        for conn in conns:
            types[conn.topic] = conn.msgtype
        for conn, t_ns, raw in read_bag_raw(reader, conns):
            out.setdefault(conn.topic, []).append((int(t_ns), bytes(raw)))
    return out, types


def _array(msgtype: str, msg: Any) -> np.ndarray | None:
    if msgtype == "sensor_msgs/msg/Image":
        return np.asarray(image_to_numpy(msg), dtype=np.float64)
    if msgtype == "sensor_msgs/msg/PointCloud2":
        cloud = pointcloud2_to_array(msg)
        return np.stack([np.asarray(cloud[n], np.float64) for n in cloud.dtype.names or ()])
    return None


def explain(bag: Path, topic: str, a: bytes, b: bytes) -> str:
    """The largest absolute difference of two messages' payloads (of `topic` in `bag`), in words."""
    with open_bag(bag) as reader:
        conn = next(c for c in reader.connections if c.topic == topic)
        try:
            msgs = deserialize_message(reader, a, conn), deserialize_message(reader, b, conn)
        except Exception as err:  # noqa: BLE001 - a report, not a check
            return f"messages not comparable ({err})"
    msgtype = conn.msgtype
    try:
        xa, xb = _array(msgtype, msgs[0]), _array(msgtype, msgs[1])
    except Exception as err:  # noqa: BLE001 - a report, not a check
        return f"payloads not comparable ({err})"
    if xa is None or xb is None:
        return f"{msgtype}: {len(a)} vs {len(b)} bytes"
    if xa.shape != xb.shape:
        return f"payload shapes {xa.shape} vs {xb.shape}"
    both = np.isfinite(xa) & np.isfinite(xb)
    nan_diff = int((np.isfinite(xa) != np.isfinite(xb)).sum())
    diff = float(np.abs(xa[both] - xb[both]).max()) if both.any() else 0.0
    return f"max |diff| {diff:.3g} over {both.sum()} finite values, {nan_diff} NaN mismatches"


def compare_reports(old: Path, new: Path, ignore: set[str]) -> list[str]:
    """Lines naming each report key whose value differs (nested keys joined by '.')."""
    if not old.is_file() and not new.is_file():
        return []
    if not (old.is_file() and new.is_file()):
        return [f"report present in only one of {old}, {new}"]

    def flat(d: Any, prefix: str = "") -> dict[str, Any]:
        if isinstance(d, dict):
            items: dict[str, Any] = {}
            for k, v in d.items():
                items.update(flat(v, f"{prefix}{k}."))
            return items
        return {prefix[:-1]: d}

    a, b = flat(json.loads(old.read_text())), flat(json.loads(new.read_text()))
    lines = []
    for key in sorted(set(a) | set(b)):
        if key.split(".")[-1] in ignore or key in ignore:
            continue
        if a.get(key, "<absent>") != b.get(key, "<absent>"):
            lines.append(f"report {key}: {a.get(key, '<absent>')!r} -> {b.get(key, '<absent>')!r}")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old", type=Path)
    p.add_argument("new", type=Path)
    p.add_argument("--ignore-key", action="append", default=[], help="report key to skip (repeatable)")
    args = p.parse_args(argv)
    (old, _), (new, _) = read_messages(args.old), read_messages(args.new)
    same = True
    print(f"{'topic':<42} {'old':>5} {'new':>5} {'identical':>9}")
    for topic in sorted(set(old) | set(new)):
        a, b = old.get(topic, []), new.get(topic, [])
        ident = sum(x == y for x, y in zip(a, b, strict=False))
        print(f"{topic:<42} {len(a):>5} {len(b):>5} {ident:>9}")
        if ident != len(a) or len(a) != len(b):
            same = False
            first = next((i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), None)
            if first is not None:
                (ta, ra), (tb, rb) = a[first], b[first]
                why = explain(args.old, topic, ra, rb)
                print(f"  first difference at message {first} (t {ta} vs {tb}): {why}")
    for line in compare_reports(
        args.old.with_name(args.old.name + ".metrics.json"),
        args.new.with_name(args.new.name + ".metrics.json"),
        set(args.ignore_key),
    ):
        same = False
        print(line)
    print("IDENTICAL" if same else "DIFFERENT")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
