"""Issue 15 point 5: an evt3 time going back by more than 10 TIME_HIGH counts is not always
a 24-bit wrap. The packet's header stamp tells a wrap from a jump back (looped bag, sensor
reset, garbage words); the sensor-to-ROS time is re-anchored and `time_resets` counts it."""

from __future__ import annotations

import struct
from types import SimpleNamespace

import numpy as np

from emotive_core.events import EVENT_DTYPE
from emotive_core.recordings.evt3_words import Evt3EncoderState, encode_evt3
from msg_adapters.events import PacketDecoder

W, H = 64, 48
EPOCH_US = 1 << 24


def pkt(payload: np.ndarray | bytes, stamp_ns: int, seq: int) -> SimpleNamespace:
    stamp = SimpleNamespace(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    return SimpleNamespace(
        header=SimpleNamespace(stamp=stamp, frame_id="cam"),
        height=H,
        width=W,
        seq=seq,
        time_base=0,
        encoding="evt3",
        is_bigendian=False,
        events=np.frombuffer(bytes(payload), dtype=np.uint8),
    )


def stream(t_us: np.ndarray, ros_offset_ns: int, seq0: int = 0) -> tuple[list[SimpleNamespace], np.ndarray]:
    """One event per time in `t_us`, one packet each (a new evt3 stream: fresh encoder),
    stamped like a driver: stamp = sensor time of the packet's first event + offset."""
    ev = np.zeros(t_us.size, dtype=EVENT_DTYPE)
    ev["t"] = t_us
    ev["x"] = np.arange(t_us.size) % W
    ev["y"] = np.arange(t_us.size) % H
    ev["p"] = np.arange(t_us.size) % 2
    state = Evt3EncoderState()
    msgs = []
    for i in range(ev.size):
        payload, state = encode_evt3(ev[i : i + 1], Evt3EncoderState(high=state.high, t=state.t))
        msgs.append(pkt(payload, int(t_us[i]) * 1000 + ros_offset_ns, seq0 + i))
    return msgs, ev


def decode_all(dec: PacketDecoder, msgs: list[SimpleNamespace]) -> np.ndarray:
    return np.concatenate([dec.decode(m) for m in msgs])


def test_evt3_looped_bag_is_not_taken_for_a_24bit_wrap():
    # a 6 s bag played twice (stamps loop with it): today's main adds 2^24 us to the second pass
    t = np.arange(0, 6_000_000, 200_000, dtype=np.int64) + 1_000
    msgs, ev = stream(t, 0)
    dec = PacketDecoder(errors="raise")
    got = decode_all(dec, msgs + msgs)
    assert got["t"].tolist() == ev["t"].tolist() * 2
    assert dec.stats.wraps == 0 and dec.stats.time_resets == 1
    assert dec.to_ros_time_ns(int(got["t"][-1])) == int(t[-1]) * 1000


def test_evt3_sensor_reset_reanchors_ros_time():
    # sensor counter restarts (5.8 s -> 0.3 s) while ROS time goes on: no 2^24 us jump, the
    # ROS time of later events follows their stamps again
    offset = 1_000 * 10**9
    t1 = np.arange(0, 6_000_000, 200_000, dtype=np.int64)
    m1, _ = stream(t1, offset)
    t2 = np.arange(300_000, 2_000_000, 100_000, dtype=np.int64)
    reset_ns = offset + 6_000_000 * 1000
    m2, _ = stream(t2, reset_ns - 300_000 * 1000, seq0=len(m1))
    dec = PacketDecoder(errors="raise")
    decode_all(dec, m1)
    second = decode_all(dec, m2)
    assert second["t"].tolist() == t2.tolist()
    assert dec.stats.time_resets == 1 and dec.stats.wraps == 0
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in m2])
    assert (dec.to_ros_time_ns(second["t"]) == stamps).all()


def test_evt3_real_wrap_kept_when_the_stamp_agrees():
    # the 24-bit counter wraps while ROS time goes on 16.78 s: a wrap, no reset
    t = np.arange(EPOCH_US - 3_000_000, EPOCH_US + 3_000_000, 250_000, dtype=np.int64)
    msgs, ev = stream(t, 7 * 10**9)
    dec = PacketDecoder(errors="raise")
    got = decode_all(dec, msgs)
    assert got["t"].tolist() == t.tolist()
    assert dec.stats.wraps >= 1 and dec.stats.time_resets == 0


def test_evt3_garbage_time_high_does_not_shift_later_stamps():
    # one packet whose TIME_HIGH goes back by 100 counts (garbage), then the stream goes on
    t = np.arange(0, 3_000_000, 100_000, dtype=np.int64) + 2_000_000
    msgs, ev = stream(t, 0)
    th = (t[10] >> 12) - 100
    bad = struct.pack("<4H", (8 << 12) | th, (6 << 12) | 5, (0 << 12) | 1, (2 << 12) | 1)
    msgs.insert(11, pkt(bad, int(t[10]) * 1000 + 50_000_000, 99))
    dec = PacketDecoder(errors="raise")
    got = decode_all(dec, msgs)
    good = np.delete(got["t"], 11)
    assert good.tolist() == t.tolist()  # no event after the garbage is 16.78 s late
    assert dec.stats.time_resets >= 1 and dec.stats.wraps == 0
    assert abs(dec.to_ros_time_ns(int(got["t"][-1])) - int(t[-1]) * 1000) < 100_000_000
