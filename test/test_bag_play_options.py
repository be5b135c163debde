"""`emotive-bag info` time span; `emotive-bag play --clock --remap --wait-for-node`."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path
from typing import Any

from test_bags import TOOL, events, write_event_bag

ROOT = Path(__file__).resolve().parents[1]


def test_info_shows_duration_start_and_end(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    write_event_bag(bag, events(100))  # packets stamped 1e18 + k ms, k = 0..4
    r = subprocess.run(
        [*TOOL, "info", str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    assert r.returncode == 0, r.stderr
    assert "duration   0.004 s" in r.stdout
    assert "start      2001-09-09T01:46:40.000+00:00 (1000000000000000000 ns)" in r.stdout
    assert "end        2001-09-09T01:46:40.004+00:00 (1000000000004000000 ns)" in r.stdout


def test_play_waits_for_the_named_node_remaps_and_publishes_clock(ros_context: Any, tmp_path: Path) -> None:
    """A decoy subscriber is there first; the player must wait for /x/listener (created 2 s
    later), which then gets the message on the remapped topic, and /clock carries bag time.
    The topic is a RELIABLE one (/cam/flow): best-effort data to a subscriber that has just
    appeared may be lost before its side of the match completes (a loaded machine)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Image

    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, depth=10)

    bag = tmp_path / "bag"
    write_event_bag(bag, events(100))
    decoy = rclpy.create_node("decoy", context=ros_context)
    decoy.create_subscription(Image, "/cam9/flow", lambda m: None, qos)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(decoy)
    player = subprocess.Popen(
        [
            *TOOL,
            "play",
            str(bag),
            "--rate",
            "0",
            "--topics",
            "/cam/flow",
            "--remap",
            "/cam/flow:=/cam9/flow",
            "--clock",
            "1000",
            "--wait-for-subscribers",
            "60",
            "--wait-for-node",
            "/x/listener",
        ],
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    got: list = []
    clock: list = []
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.0:
            executor.spin_once(timeout_sec=0.05)
        assert player.poll() is None  # still waiting (the decoy does not count)
        listener = rclpy.create_node("listener", namespace="/x", context=ros_context)
        listener.create_subscription(Image, "/cam9/flow", got.append, qos)
        listener.create_subscription(Clock, "/clock", clock.append, 10)
        executor.add_node(listener)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (player.poll() is None or len(got) < 1):
            executor.spin_once(timeout_sec=0.05)
        out = player.communicate(timeout=30)[0]
    finally:
        if player.poll() is None:
            player.kill()
        executor.shutdown()
    assert player.returncode == 0, out
    assert "published  /cam/flow as /cam9/flow: 1 messages" in out
    assert len(got) == 1 and (got[0].height, got[0].width, got[0].encoding) == (2, 2, "32FC2")
    stamps = [m.clock.sec * 10**9 + m.clock.nanosec for m in clock]
    assert stamps == [10**18]  # the bag time of the message played


def test_the_named_node_counts_only_once_the_publisher_has_matched_every_compatible_reader() -> None:
    """`_subscribed`: the graph lists the named node's subscription before the publisher's own match
    completes (a message sent then is lost); an incompatible (RELIABLE to a best-effort writer) reader
    never matches and must not be waited for."""
    from types import SimpleNamespace

    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from emotive_ros.bag_play import PlayOptions, _subscribed

    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)

    def info(ns: str, name: str, qos: QoSProfile) -> SimpleNamespace:
        return SimpleNamespace(node_namespace=ns, node_name=name, qos_profile=qos)

    graph = [info("/", "decoy", reliable), info("/x", "listener", reliable)]
    node = SimpleNamespace(get_subscriptions_info_by_topic=lambda topic: graph)
    opts = PlayOptions(wait_for_node="/x/listener")

    def pub(matched: int, qos: QoSProfile = reliable) -> SimpleNamespace:
        return SimpleNamespace(topic_name="/t", qos_profile=qos, get_subscription_count=lambda: matched)

    assert not _subscribed(node, pub(1), opts)  # the decoy matched, the listener only in the graph
    assert _subscribed(node, pub(2), opts)
    graph.append(info("/", "rqt", reliable))  # incompatible with a best-effort writer
    graph[0] = info("/", "decoy", best_effort)
    graph[1] = info("/x", "listener", best_effort)
    assert _subscribed(node, pub(2, best_effort), opts)
    assert not _subscribed(node, pub(1, best_effort), opts)
    graph[1] = info("/y", "listener", best_effort)  # not the named node
    assert not _subscribed(node, pub(2, best_effort), opts)
