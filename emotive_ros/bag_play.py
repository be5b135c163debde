"""`emotive-bag play BAG`: publish a bag's topics in real time with rclpy (there is no `ros2 bag` here).

Messages are published in bag-time order, paced by the bag time (`--rate` scales it), from
`--start` seconds after the first message, optionally looping. Event topics are published
BEST_EFFORT (like the drivers, depth 1000), everything else RELIABLE (depth 10). rosbag2 CDR
payloads are published as they are (`Publisher.publish(bytes)`); ROS 1 payloads are decoded with
rosbags and re-serialised to CDR. The rclpy message classes must exist (event_camera_msgs etc.
are built into the venv by `make setup`).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from emotive_core.errors import EmotiveError

__all__ = ["PlayError", "PlayOptions", "PlaySummary", "add_play", "play_bag", "rclpy_class", "run_play"]


class PlayError(EmotiveError):
    """Bad play options, a topic not in the bag, or a message type rclpy has no class for."""


@dataclass(frozen=True)
class PlayOptions:
    """Pacing: `rate` x real time (0 = as fast as possible), `start_s` into the bag, `loop` count
    (1 = once, 0 = forever), `topics` (None = all), `wait_for_subscribers_s` before starting
    (0 = do not wait), and `duration_s` of bag time per pass (None = to the end)."""

    rate: float = 1.0
    start_s: float = 0.0
    loop: int = 1
    topics: tuple[str, ...] | None = None
    wait_for_subscribers_s: float = 0.0
    duration_s: float | None = None
    wait_for_node: str | None = None  # full node name (/ns/name) that must subscribe to the event topics
    wait_for_count: int = 1  # subscribers each event topic must have
    clock_hz: float = (
        0.0  # > 0: publish /clock (bag time) at this rate of bag time, like ros2 bag play --clock
    )
    remap: tuple[tuple[str, str], ...] = ()  # (bag topic, published topic)

    def __post_init__(self) -> None:
        if not (self.rate >= 0.0) or self.rate > 1000.0:
            raise PlayError(f"rate must be in [0, 1000] (0 = as fast as possible), got {self.rate}")
        if not self.start_s >= 0.0:
            raise PlayError(f"start offset must be >= 0 s, got {self.start_s}")
        if self.loop < 0:
            raise PlayError(f"loop must be >= 0 (0 = forever), got {self.loop}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise PlayError(f"duration must be > 0 s, got {self.duration_s}")
        if self.wait_for_count < 1:
            raise PlayError(f"wait-for-count must be >= 1, got {self.wait_for_count}")
        if self.wait_for_node is not None and not self.wait_for_node.startswith("/"):
            raise PlayError(
                "wait-for-node must be a full node name like /event_camera/emotive_node, "
                f"got {self.wait_for_node!r}"
            )
        if not self.clock_hz >= 0:
            raise PlayError(f"clock rate must be >= 0 Hz, got {self.clock_hz}")
        for old, new in self.remap:
            if not (old.startswith("/") and new.startswith("/")):
                raise PlayError(f"remap {old}:={new}: both topics must be absolute (/name)")


@dataclass
class PlaySummary:
    """Messages published per topic and passes made."""

    published: dict[str, int] = field(default_factory=dict)
    passes: int = 0
    wall_s: float = 0.0


def rclpy_class(msgtype: str) -> Any:
    """The rclpy class of `pkg/msg/Name` (or ROS 1 `pkg/Name`)."""
    from msg_adapters.typestore import normalize_typename

    name = normalize_typename(msgtype)
    pkg, _, cls = name.split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), cls)
    except (ImportError, AttributeError) as err:
        raise PlayError(
            f"no rclpy class for {name} ({err}); was the interface package built (make setup)?"
        ) from None


def _qos(is_event: bool) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if is_event:
        return QoSProfile(
            reliability=ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.VOLATILE,
            history=HistoryPolicy.KEEP_LAST,
            depth=1000,
        )
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)


def play_bag(
    bag: str | Path,
    options: PlayOptions | None = None,
    *,
    node: Any = None,
    context: Any = None,
    progress: bool = False,
) -> PlaySummary:
    """Publish `bag` with rclpy. Uses `node` if given, else creates one in `context` (or the default
    context, which must be initialised); the caller shuts rclpy down."""
    from rclpy.node import Node

    from msg_adapters.bags import BagError, list_topics, open_bag
    from msg_adapters.typestore import event_kind, get_typestore, normalize_typename

    opts = options or PlayOptions()
    topics = list_topics(bag)
    names = {t.name: t for t in topics}
    chosen = list(opts.topics) if opts.topics is not None else list(names)
    missing = [t for t in chosen if t not in names]
    if missing:
        raise BagError(f"topics {missing} are not in the bag (topics: {', '.join(names) or 'none'})")
    own = node is None
    if own:
        node = (
            Node("emotive_bag_player", context=context) if context is not None else Node("emotive_bag_player")
        )
    store = get_typestore()
    renamed = dict(opts.remap)
    unknown = [old for old in renamed if old not in names]
    if unknown:
        raise BagError(f"remap: topics {unknown} are not in the bag (topics: {', '.join(names) or 'none'})")
    summary = PlaySummary(published={t: 0 for t in chosen})
    t_wall0 = time.monotonic()
    try:
        pubs = {}
        for t in chosen:
            info = names[t]
            pubs[t] = node.create_publisher(
                rclpy_class(info.msgtype), renamed.get(t, t), _qos(event_kind(info.msgtype) is not None)
            )
        clock_pub = None
        if opts.clock_hz > 0:
            from rosgraph_msgs.msg import Clock

            clock_pub = node.create_publisher(Clock, "/clock", 10)
        if opts.wait_for_subscribers_s > 0:
            deadline = time.monotonic() + opts.wait_for_subscribers_s
            events = [t for t in chosen if names[t].is_event_topic] or chosen
            while time.monotonic() < deadline and not all(_subscribed(node, pubs[t], opts) for t in events):
                time.sleep(0.05)
            time.sleep(1.0)  # let discovery settle on both sides (best-effort data before that is lost)
        passes = 0
        while opts.loop == 0 or passes < opts.loop:
            with open_bag(bag) as reader:
                conns = [c for c in reader.connections if c.topic in pubs]
                cdr = bool(getattr(reader, "is2", True))
                t_first: int | None = None
                t_wall_start = None
                last_clock: int | None = None
                for conn, t_bag, raw in reader.messages(connections=conns):
                    if t_first is None:
                        t_first = t_bag
                    rel = (t_bag - t_first) * 1e-9 - opts.start_s
                    if rel < 0:
                        continue
                    if opts.duration_s is not None and rel > opts.duration_s:
                        break
                    if t_wall_start is None:
                        t_wall_start = time.monotonic()
                    if opts.rate > 0:
                        delay = t_wall_start + rel / opts.rate - time.monotonic()
                        if delay > 0:
                            time.sleep(delay)
                    if clock_pub is not None and (
                        last_clock is None or t_bag - last_clock >= 1e9 / opts.clock_hz
                    ):
                        clock_pub.publish(_clock_msg(t_bag))
                        last_clock = t_bag
                    if cdr:
                        data = bytes(raw)
                    else:  # ROS 1: decode and re-serialise to CDR
                        msg = reader.deserialize(raw, conn.msgtype)
                        data = bytes(store.serialize_cdr(msg, normalize_typename(conn.msgtype)))
                    pubs[conn.topic].publish(data)
                    summary.published[conn.topic] += 1
            passes += 1
            summary.passes = passes
            if progress:
                print(f"emotive-bag play: pass {passes} done", file=sys.stderr)
        _wait_for_acks([*pubs.values(), *([clock_pub] if clock_pub is not None else [])])
    finally:
        summary.wall_s = time.monotonic() - t_wall0
        if own:
            node.destroy_node()
    return summary


#: how long the player waits, after its last message, for reliable subscribers to acknowledge all
#: data (a reliable message still unacknowledged when the process exits is lost; best effort: none)
ACK_TIMEOUT_S = 5.0


def _wait_for_acks(pubs: list[Any]) -> None:
    """Block until every publisher's data is acknowledged by its reliable readers, or `ACK_TIMEOUT_S`."""
    from rclpy.duration import Duration

    deadline = time.monotonic() + ACK_TIMEOUT_S
    for pub in pubs:
        left = max(0.0, deadline - time.monotonic())
        pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))


def _subscribed(node: Any, pub: Any, opts: PlayOptions) -> bool:
    """`pub` has `wait_for_count` subscribers and, if `wait_for_node` is given, that node subscribes
    and `pub` has matched it. The graph lists a subscription before the publisher's own match
    completes, and a message sent in between is lost (volatile QoS): so `pub` must have matched as
    many readers as the graph lists QoS-compatible subscriptions, the named node's among them."""
    from rclpy.qos import QoSCompatibility, qos_check_compatible

    matched = pub.get_subscription_count()
    if matched < opts.wait_for_count:
        return False
    if opts.wait_for_node is None:
        return True
    named, compatible = False, 0
    for info in node.get_subscriptions_info_by_topic(pub.topic_name):
        ns = info.node_namespace.rstrip("/")
        named = named or f"{ns}/{info.node_name}" == opts.wait_for_node
        compatible += qos_check_compatible(pub.qos_profile, info.qos_profile)[0] != QoSCompatibility.ERROR
    return named and matched >= compatible


def _clock_msg(t_ns: int) -> Any:
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    return Clock(clock=Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000))


def _remap(text: str) -> tuple[str, str]:
    old, sep, new = text.partition(":=")
    if not sep or not old or not new:
        raise argparse.ArgumentTypeError(f"expected OLD:=NEW, got {text!r}")
    return old, new


def add_play(sub: argparse._SubParsersAction) -> None:
    """The `play` subcommand of `emotive-bag`."""
    p = sub.add_parser("play", help="publish a bag's topics in real time with rclpy (events best effort)")
    p.add_argument("bag", type=Path, help="ROS 1 .bag file or rosbag2 folder (sqlite3 / mcap)")
    p.add_argument(
        "--rate", type=float, default=1.0, help="speed factor (default 1; 0 = as fast as possible)"
    )
    p.add_argument("--start", type=float, default=0.0, help="start this many seconds into the bag")
    p.add_argument("--duration", type=float, default=None, help="play this many seconds of bag time per pass")
    p.add_argument("--loop", type=int, default=1, help="passes over the bag (default 1; 0 = forever)")
    p.add_argument("--topics", default=None, help="comma-separated topics (default: all)")
    p.add_argument(
        "--wait-for-subscribers",
        type=float,
        default=0.0,
        help="wait up to this many seconds for subscribers on the event topic (default 0: no wait)",
    )
    p.add_argument(
        "--wait-for-node",
        default=None,
        help="with --wait-for-subscribers: wait for this node (full name, /event_camera/emotive_node)",
    )
    p.add_argument(
        "--wait-for-count",
        type=int,
        default=1,
        help="with --wait-for-subscribers: subscribers needed (default 1)",
    )
    p.add_argument(
        "--clock",
        type=float,
        nargs="?",
        const=40.0,
        default=0.0,
        metavar="HZ",
        help="publish /clock with the bag time (default off; --clock alone: 40 Hz, like ros2 bag play)",
    )
    p.add_argument(
        "--remap",
        type=_remap,
        action="append",
        default=[],
        metavar="OLD:=NEW",
        help="publish bag topic OLD as NEW (repeatable)",
    )
    p.set_defaults(func=run_play)


def run_play(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.context import Context

    topics: Iterable[str] | None = (
        [t.strip() for t in args.topics.split(",") if t.strip()] if args.topics else None
    )
    opts = PlayOptions(
        rate=args.rate,
        start_s=args.start,
        loop=args.loop,
        topics=tuple(topics) if topics is not None else None,
        wait_for_subscribers_s=args.wait_for_subscribers,
        duration_s=args.duration,
        wait_for_node=args.wait_for_node,
        wait_for_count=args.wait_for_count,
        clock_hz=args.clock,
        remap=tuple(args.remap),
    )
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        s = play_bag(args.bag, opts, context=ctx, progress=True)
    except KeyboardInterrupt:
        return 130
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)
    renamed = dict(opts.remap)
    for topic, n in sorted(s.published.items()):
        shown = f"{topic} as {renamed[topic]}" if topic in renamed else topic
        print(f"published  {shown}: {n} messages")
    print(f"passes     {s.passes} in {s.wall_s:.2f} s")
    return 0
