"""Issue 15 (node half): one bad message never stops the node; honest /diagnostics.

The node's event callback is called directly (no DDS traffic needed); messages are rclpy
EventPackets built with the package's own encoders.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from emotive_core.events import EVENT_DTYPE
from emotive_stream.predictors import MeanDisplacementPredictor

pytestmark = pytest.mark.ros

H, W = 32, 40
OK, WARN = b"\x00", b"\x01"  # diagnostic_msgs DiagnosticStatus levels (byte fields in rclpy)


def mono_packet(k: int, *, time_base: int | None = None, seq: int | None = None, size: tuple = (H, W)) -> Any:
    from event_camera_msgs.msg import EventPacket

    from msg_adapters.images import header
    from msg_adapters.mono import encode_mono

    ev = np.zeros(H, EVENT_DTYPE)
    ev["t"] = 1_000_000 + k * 1000 + np.arange(H)
    ev["x"] = 5
    ev["y"] = np.arange(H)
    data, base = encode_mono(ev)
    return EventPacket(
        header=header(10**18 + k * 10**6, "cam"),
        height=size[0],
        width=size[1],
        seq=k if seq is None else seq,
        time_base=base if time_base is None else time_base,
        encoding="mono",
        is_bigendian=False,
        events=np.asarray(data, np.uint8).tobytes(),
    )


@pytest.fixture
def node(ros_context: Any) -> Iterator[Any]:
    from rclpy.parameter import Parameter

    from emotive_ros.node import EmotiveNode

    n = EmotiveNode(
        predictor=MeanDisplacementPredictor(),
        context=ros_context,
        parameter_overrides=[
            Parameter("window_ms", value=10),
            Parameter("event_type", value="event_camera_msgs/msg/EventPacket"),
        ],
    )
    # the node decodes events only while an output has a subscriber (issue 18): give it one
    import rclpy
    from sensor_msgs.msg import Image

    listener = rclpy.create_node("reliability_listener", context=ros_context)
    listener.create_subscription(Image, "/emotive_node/flow", lambda m: None, 1)
    deadline = time.monotonic() + 10.0
    while n._pubs["flow"].get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    n._any_subscriber = lambda: True  # decode as when an output has a subscriber (lazy decoding)
    try:
        yield n
    finally:
        n.destroy_node()
        listener.destroy_node()


def diag(node: Any) -> dict[str, str]:
    return {kv.key: kv.value for kv in node.diagnostics().values}


def test_mono_time_base_2_63_keeps_node_alive(node: Any) -> None:
    """A mono packet with time_base >= 2^63 raised OverflowError out of the callback (node exit)."""
    node._on_events(mono_packet(0))
    node._on_events(mono_packet(1, time_base=1 << 63))
    node._on_events(mono_packet(2, time_base=(1 << 64) - 1))
    node._on_events(mono_packet(3))
    assert node.pipeline.windower.stats.events_in >= 2 * H  # the good packets still arrive


def test_any_exception_from_one_message_is_dropped_and_counted(node: Any) -> None:
    class Boom:
        sensor_size = (H, W)
        stats = None

        def decode(self, msg: Any) -> np.ndarray:
            raise RuntimeError("decoder bug")

    node.pipeline.decoder = Boom()
    node._on_events(mono_packet(0))  # must not raise
    node._on_events(mono_packet(1))
    values = diag(node)
    assert values["bad_packets"] == "2"
    assert values["last_error"] == "RuntimeError: decoder bug"
    assert node.diagnostics().level == WARN  # bad packets in the recent past


def test_exception_on_the_decode_thread_drops_that_message_and_keeps_decoding(node: Any) -> None:
    """Packets go through the decode thread (`EventIntake.put`): a failure anywhere in handling one
    message (here: the subscriber check) counts it and the thread takes the next message."""
    calls = {"n": 0}
    real = node.stream.poll_subscribers

    def flaky() -> None:
        calls["n"] += 1
        if calls["n"] == 1:
            raise RuntimeError("graph query failed")
        real()

    node.stream.active = False  # every packet goes through the subscriber check
    node.stream.poll_subscribers = flaky
    for k in range(3):
        node.intake.put(mono_packet(k))
    deadline = time.monotonic() + 10.0
    while (node.intake.inbox or node.intake.decoding) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert diag(node)["bad_packets"] == "1"
    assert diag(node)["last_error"] == "RuntimeError: graph query failed"
    assert node.intake.thread.is_alive()
    assert node.pipeline.windower.stats.events_in == 2 * H  # the two later packets were decoded


def test_diagnostics_have_bad_packets_seq_resets_last_error(node: Any) -> None:
    node._on_events(mono_packet(0, seq=5))
    node._on_events(mono_packet(1, seq=6))
    node._on_events(mono_packet(2, seq=1))  # a driver restart
    values = diag(node)
    assert values["seq_resets"] == "1"
    assert values["bad_packets"] == "0" and values["last_error"] == ""
    assert "sensor_time_resets" in values


def test_rejected_packet_is_not_also_a_seq_gap(node: Any) -> None:
    node._on_events(mono_packet(0, seq=0))
    node._on_events(mono_packet(1, seq=1, size=(H + 1, W)))  # sensor size changed: rejected
    node._on_events(mono_packet(2, seq=2))
    values = diag(node)
    assert values["bad_packets"] == "1"
    assert "sensor size changed" in values["last_error"]
    assert values["seq_gaps"] == "0"


def test_diagnostics_warn_reflects_recent_past_not_a_counter(node: Any, monkeypatch: Any) -> None:
    import emotive_ros.diagnostics as diag_mod

    clock = [1000.0]
    monkeypatch.setattr(diag_mod.time, "monotonic", lambda: clock[0])
    node.counters.dropped = 3
    assert node.diagnostics().level == WARN  # drops just happened
    for _ in range(12):  # 12 s later with no new drops: OK again
        clock[0] += 1.0
        status = node.diagnostics()
    assert status.level == OK, status.message
    node.counters.dropped = 4
    clock[0] += 1.0
    assert node.diagnostics().level == WARN


def test_declared_sensor_size_8000x8000_is_dropped_and_parameters_override(ros_context: Any) -> None:
    from rclpy.parameter import Parameter

    from emotive_ros.node import EmotiveNode

    def make(**params: Any) -> Any:
        overrides = [
            Parameter("window_ms", value=1),
            Parameter("event_type", value="event_camera_msgs/msg/EventPacket"),
        ]
        node = EmotiveNode(
            predictor=MeanDisplacementPredictor(),
            context=ros_context,
            parameter_overrides=overrides + [Parameter(k, value=v) for k, v in params.items()],
        )
        node._any_subscriber = lambda: True  # decode as when an output has a subscriber
        return node

    n = make()
    try:
        for k in range(6):
            n._on_events(mono_packet(k, size=(8000, 8000)))
        values = diag(n)
        assert values["bad_packets"] == "6" and "8000x8000" in values["last_error"]
        assert n.counters.queued == 0
    finally:
        n.destroy_node()
    n = make(sensor_width=W, sensor_height=H)
    try:
        assert n.pipeline.config.sensor_size == (H, W)
        for k in range(6):
            n._on_events(mono_packet(k, size=(8000, 8000)))
        assert diag(n)["bad_packets"] == "0" and n.counters.queued > 0
    finally:
        n.destroy_node()
