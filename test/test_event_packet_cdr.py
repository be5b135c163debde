"""EventPacket read from its CDR bytes (`msg_adapters.event_packet_cdr`), against two writers:
rclpy's own serialisation (what the node takes from DDS) and rosbags' (little- and big-endian);
every truncation and damaged field is a typed error; through DDS, a damaged packet is one bad
packet and the node decodes the next."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pytest

from msg_adapters.event_packet_cdr import EventPacketCdrError, event_packet_from_cdr
from msg_adapters.events import EventMessageError

CASES = [  # frame_id / encoding lengths move every later field's alignment
    dict(frame_id="", encoding="evt3", n=0, big=False),
    dict(frame_id="a", encoding="mono", n=1, big=True),
    dict(frame_id="cam", encoding="evt3", n=3, big=False),
    dict(frame_id="event_camera_optical_frame", encoding="evt2.1", n=22_000, big=False),
    dict(frame_id="ünï", encoding="", n=7, big=True),
]


def _fields(case: dict[str, Any], k: int) -> dict[str, Any]:
    rng = np.random.default_rng(k)
    return dict(
        sec=int(rng.integers(-(2**31), 2**31)),
        nanosec=int(rng.integers(0, 10**9)),
        frame_id=case["frame_id"],
        height=int(rng.integers(0, 2**32)),
        width=int(rng.integers(0, 2**32)),
        seq=int(rng.integers(0, 2**63)) * 2 + 1,  # the top bit set: read as unsigned
        time_base=int(rng.integers(0, 2**63)),
        encoding=case["encoding"],
        is_bigendian=case["big"],
        events=rng.integers(0, 256, case["n"], dtype=np.uint8),
    )


def _rclpy_bytes(f: dict[str, Any]) -> bytes:
    from event_camera_msgs.msg import EventPacket
    from rclpy.serialization import serialize_message

    from msg_adapters.images import header

    msg = EventPacket(
        header=header(0, f["frame_id"]),
        height=f["height"],
        width=f["width"],
        seq=f["seq"],
        time_base=f["time_base"],
        encoding=f["encoding"],
        is_bigendian=f["is_bigendian"],
        events=f["events"].tobytes(),
    )
    msg.header.stamp.sec, msg.header.stamp.nanosec = f["sec"], f["nanosec"]
    return bytes(serialize_message(msg))


def _rosbags_bytes(f: dict[str, Any], little_endian: bool) -> bytes:
    from msg_adapters.typestore import get_typestore

    ts = get_typestore()
    T = ts.types
    msg = T["event_camera_msgs/msg/EventPacket"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=f["sec"], nanosec=f["nanosec"]), frame_id=f["frame_id"]
        ),
        height=f["height"],
        width=f["width"],
        seq=f["seq"],
        time_base=f["time_base"],
        encoding=f["encoding"],
        is_bigendian=f["is_bigendian"],
        events=f["events"],
    )
    return bytes(ts.serialize_cdr(msg, "event_camera_msgs/msg/EventPacket", little_endian=little_endian))


def _assert_read(buf: bytes, f: dict[str, Any]) -> None:
    v = event_packet_from_cdr(buf)
    h = v.header
    assert (h.stamp.sec, h.stamp.nanosec, h.frame_id) == (f["sec"], f["nanosec"], f["frame_id"])
    assert (v.height, v.width, v.seq, v.time_base) == (f["height"], f["width"], f["seq"], f["time_base"])
    assert (v.encoding, v.is_bigendian) == (f["encoding"], f["is_bigendian"])
    np.testing.assert_array_equal(v.events, f["events"])
    assert v.events.dtype == np.uint8 and not v.events.flags.writeable  # a view of the bytes, no copy


@pytest.mark.parametrize("k", range(len(CASES)))
def test_fields_equal_what_rclpy_and_rosbags_wrote(k: int) -> None:
    f = _fields(CASES[k], k)
    _assert_read(_rclpy_bytes(f), f)
    for little in (True, False):
        _assert_read(_rosbags_bytes(f, little), f)


def test_every_truncation_and_damage_is_a_typed_error() -> None:
    f = _fields(CASES[3], 3)
    f["events"] = f["events"][:40]
    good = _rclpy_bytes(f)
    for n in range(len(good)):  # every prefix is short of some field
        with pytest.raises(EventPacketCdrError, match="truncated|encapsulation"):
            event_packet_from_cdr(good[:n])
    with pytest.raises(EventPacketCdrError, match="encapsulation 0101"):
        event_packet_from_cdr(b"\x01\x01" + good[2:])
    frame_len = int.from_bytes(good[12:16], "little")
    no_nul = bytearray(good)
    no_nul[16 + frame_len - 1] = ord("x")
    with pytest.raises(EventPacketCdrError, match="frame_id is not NUL-terminated"):
        event_packet_from_cdr(bytes(no_nul))
    huge = bytearray(good)
    huge[12:16] = (2**32 - 1).to_bytes(4, "little")  # a length past the end
    with pytest.raises(EventPacketCdrError, match="truncated in header.frame_id"):
        event_packet_from_cdr(bytes(huge))
    assert issubclass(EventPacketCdrError, EventMessageError)


def test_damaged_serialised_packet_through_dds_is_one_bad_packet(ros_context: Any) -> None:
    """A publisher of raw bytes (as a broken driver might send) on the node's event topic: the node
    counts the damaged packet (typed reason in diagnostics), survives, and decodes the good one."""
    import rclpy
    from event_camera_msgs.msg import EventPacket
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from emotive_ros.node import EVENT_QOS, EmotiveNode
    from emotive_stream.predictors import MeanDisplacementPredictor

    node = EmotiveNode(
        predictor=MeanDisplacementPredictor(),
        context=ros_context,
        parameter_overrides=[Parameter("event_type", value="event_camera_msgs/msg/EventPacket")],
        namespace="/cdr",
    )
    helper = rclpy.create_node("cdr_helper", context=ros_context)
    pub = helper.create_publisher(EventPacket, "/cdr/events", EVENT_QOS)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(helper)
    node.stream.active = True  # decode without an output subscriber
    node.stream.poll_subscribers = lambda: None  # type: ignore[method-assign]
    try:
        deadline = time.monotonic() + 10
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.02)
        f = _fields(dict(frame_id="cam", encoding="evt3", n=0, big=False), 0)
        f.update(height=4, width=4, time_base=0, seq=0, sec=1, nanosec=0)
        from emotive_core.events import EVENT_DTYPE
        from emotive_core.recordings.evt3_words import encode_evt3

        ev = np.zeros(3, EVENT_DTYPE)
        ev["x"], ev["y"], ev["t"], ev["p"] = [0, 1, 2], [3, 2, 1], [10, 20, 30], [1, 0, 1]
        data, _ = encode_evt3(ev, None)
        f["events"] = np.asarray(data, np.uint8)
        good = _rclpy_bytes(f)
        pub.publish(good[: len(good) - 3])  # serialised bytes: cut inside the payload
        f["seq"] = 1
        pub.publish(_rclpy_bytes(f))
        stats = node.pipeline.decoder.stats
        while (stats.packets < 1 or node.stream.counters.bad_packets < 1) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.02)
        assert node.stream.counters.bad_packets == 1
        why = node.stream.counters.last_error
        assert why.startswith("EventPacketCdrError: EventPacket CDR: truncated in events"), why
        assert stats.packets == 1 and node.intake.thread.is_alive()
        assert node.pipeline.windower.stats.events_in == 3
    finally:
        ex.shutdown()
        node.destroy_node()
        helper.destroy_node()
