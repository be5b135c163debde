"""A small recorder: subscribe to topics with rclpy and write them to an mcap rosbag2, atomically.

There is no `ros2 bag` on PyPI; the demo records the node's outputs with this.

    python -m emotive_ros.bag_record OUT --topics /event_camera/emotive_node/flow,/diagnostics --duration 10

Messages are taken serialised (`raw=True`) and written as they are (CDR), with the receive time
(the node's clock, ns) as bag time. Event topics are subscribed BEST_EFFORT, others RELIABLE. The
bag is written under a temporary name and renamed when recording ends without error.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from emotive_core.errors import EmotiveError

__all__ = ["BagRecorder", "RecordError", "discover_types", "main", "record"]


class RecordError(EmotiveError):
    """A topic whose type cannot be found or imported, or a recorder used after closing."""


class BagRecorder:
    """Subscriptions on `node` that write every message of `topics` (topic -> `pkg/msg/Name`) to `writer`
    (a `msg_adapters.bags.McapWriter`). Thread-safe; `counts` holds messages written per topic."""

    def __init__(self, node: Any, writer: Any, topics: Mapping[str, str]) -> None:
        from emotive_ros.bag_play import _qos, rclpy_class
        from msg_adapters.typestore import event_kind, normalize_typename

        self.node = node
        self.writer = writer
        self.counts: dict[str, int] = {}
        self.last_receive_s: float | None = None
        self._lock = threading.Lock()
        self._open = True
        self.subscriptions = []
        for topic, msgtype in topics.items():
            name = normalize_typename(msgtype)
            writer.add_topic(topic, name)
            self.counts[topic] = 0
            self.subscriptions.append(
                node.create_subscription(
                    rclpy_class(name),
                    topic,
                    self._callback(topic),
                    _qos(event_kind(name) is not None),
                    raw=True,
                )
            )

    def _callback(self, topic: str) -> Any:
        def on_message(data: bytes) -> None:
            with self._lock:
                if not self._open:
                    return
                self.writer.write_raw(topic, self.node.get_clock().now().nanoseconds, bytes(data))
                self.counts[topic] += 1
                self.last_receive_s = time.monotonic()

        return on_message

    def publishers_ready(self) -> bool:
        """True when every subscribed topic has at least one publisher."""
        return all(s.get_publisher_count() > 0 for s in self.subscriptions)

    def close(self) -> None:
        """Stop writing (later messages are ignored) and destroy the subscriptions."""
        with self._lock:
            self._open = False
        for s in self.subscriptions:
            self.node.destroy_subscription(s)
        self.subscriptions = []


@contextmanager
def record(
    path: str | Path, node: Any, topics: Mapping[str, str], *, overwrite: bool = False
) -> Iterator[BagRecorder]:
    """Record `topics` on `node` into the mcap bag `path` while the block runs (the caller spins the node)."""
    from msg_adapters.bags import write_mcap

    with write_mcap(path, overwrite=overwrite) as writer:
        rec = BagRecorder(node, writer, topics)
        try:
            yield rec
        finally:
            rec.close()


def discover_types(node: Any, topics: list[str], timeout_s: float = 10.0) -> dict[str, str]:
    """Topic -> type from the ROS graph, waiting up to `timeout_s` for every topic to appear."""
    deadline = time.monotonic() + timeout_s
    while True:
        graph = dict(node.get_topic_names_and_types())
        missing = [t for t in topics if t not in graph]
        if not missing:
            return {t: graph[t][0] for t in topics}
        if time.monotonic() > deadline:
            raise RecordError(f"topics {missing} have no publisher after {timeout_s:.0f} s (give TOPIC:TYPE)")
        time.sleep(0.1)


def main(argv: list[str] | None = None) -> int:
    """`python -m emotive_ros.bag_record OUT --topics T[:TYPE],... [--duration S]` (Ctrl-C stops)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    p = argparse.ArgumentParser(prog="emotive-record", description="record topics to an mcap rosbag2")
    p.add_argument("out", type=Path)
    p.add_argument("--topics", required=True, help="comma-separated TOPIC or TOPIC:pkg/msg/Type")
    p.add_argument("--duration", type=float, default=0.0, help="seconds to record (0 = until Ctrl-C)")
    p.add_argument("--force", action="store_true", help="overwrite OUT")
    args = p.parse_args(argv)
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("emotive_bag_recorder", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        given = [t.strip() for t in args.topics.split(",") if t.strip()]
        typed = {t.split(":", 1)[0]: t.split(":", 1)[1] for t in given if ":" in t}
        untyped = [t for t in given if ":" not in t]
        if untyped:
            typed.update(discover_types(node, untyped))
        with record(args.out, node, typed, overwrite=args.force) as rec:
            end = time.monotonic() + args.duration if args.duration > 0 else None
            try:
                while end is None or time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.1)
            except KeyboardInterrupt:
                pass
        for topic, n in sorted(rec.counts.items()):
            print(f"recorded   {topic}: {n} messages")
        print(f"wrote      {args.out}")
    except EmotiveError as err:
        print(f"emotive-record: error: {err}", file=sys.stderr)
        return 2
    finally:
        executor.shutdown()
        node.destroy_node()
        if ctx.ok():
            rclpy.shutdown(context=ctx)
    return 0


if __name__ == "__main__":
    sys.exit(main())
