"""Event codecs: evt3 / mono / libcaer / legacy decoders, evt3 / mono encoders, PacketDecoder.

References: the upstream event_camera_codecs checksums of the real recordings
(test/decoder_test.cpp), a slow per-word port of the upstream evt3 loop written here,
per-event struct unpacking for mono and libcaer, and hand-built streams with known content.
"""

from __future__ import annotations

import importlib.util
import os
import struct
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emotive_core.errors import EmotiveError
from emotive_core.events import EVENT_DTYPE
from emotive_core.recordings.evt3_words import (
    Evt3BackendError,
    Evt3FormatError,
    Evt3State,
    decode_evt3,
    encode_evt3,
    evt3_backend,
)
from msg_adapters.events import (
    DecoderStateError,
    EventMessageError,
    PacketDecoder,
    SensorSizeError,
    UnsupportedEncodingError,
)
from msg_adapters.legacy import decode_legacy
from msg_adapters.libcaer import LibcaerFormatError, decode_libcaer
from msg_adapters.mono import MonoFormatError, decode_mono, encode_mono

CODECS = "event_camera_codecs"


# ------------------------------------------------------------------ references
def ref_evt3(buf: bytes, width: int, height: int, state: dict | None = None):
    """Per-word evt3 decoder following upstream evt3_decoder.h; returns (events, triggers, state)."""
    s = (
        dict(valid=False, high=0, low=0, y=0, base=0, pol=0, seen_high=False)
        if state is None
        else dict(state)
    )
    events, triggers = [], []
    for word in struct.unpack(f"<{len(buf) // 2}H", bytes(buf)):
        c, v = word >> 12, word & 0xFFF
        if c == 8:
            last = s["high"] & 0xFFF
            if v < last and last - v > 10:
                s["high"] += 1 << 12
            s["high"] = (s["high"] & ~0xFFF) | v
            s["seen_high"] = True
            continue
        if c == 6:
            s["low"] = v
            s["valid"] = s["valid"] or s["seen_high"]
            continue
        if not s["valid"]:
            continue
        t = (s["high"] << 12) | s["low"]
        if c == 0:
            s["y"] = v & 0x7FF
        elif c == 2:
            if (v & 0x7FF) < width and s["y"] < height:
                events.append((v & 0x7FF, s["y"], t, v >> 11))
        elif c == 3:
            s["base"], s["pol"] = v & 0x7FF, v >> 11
        elif c in (4, 5):
            nbits = 12 if c == 4 else 8
            for i in range(nbits):
                if v >> i & 1 and s["base"] + i < width and s["y"] < height:
                    events.append((s["base"] + i, s["y"], t, s["pol"]))
            s["base"] += nbits
        elif c == 10:
            triggers.append((t, v & 1, (v >> 8) & 0xF))
    return events, triggers, s


def as_tuples(events: np.ndarray) -> list[tuple[int, int, int, int]]:
    return list(
        zip(
            events["x"].tolist(),
            events["y"].tolist(),
            events["t"].tolist(),
            events["p"].tolist(),
            strict=True,
        )
    )


def words(*ws: int) -> bytes:
    return struct.pack(f"<{len(ws)}H", *ws)


def packet(
    encoding: str, payload: object, *, width=640, height=480, seq=0, time_base=0, stamp_ns=0, big=False
):
    """A duck-typed EventPacket (what rclpy / rosbags messages look like to the decoder)."""
    stamp = SimpleNamespace(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    return SimpleNamespace(
        header=SimpleNamespace(stamp=stamp, frame_id="cam"),
        height=height,
        width=width,
        seq=seq,
        time_base=time_base,
        encoding=encoding,
        is_bigendian=big,
        events=payload,
    )


def read_bag(path: Path):
    from msg_adapters.bags import iter_messages, open_bag

    with open_bag(path) as reader:
        return [m.msg for m in iter_messages(reader, "/event_camera/events")]


@pytest.fixture(scope="module")
def evt3_msgs(real_data):
    return read_bag(real_data / CODECS / "test_data_evt3_trigger")


def random_events(rng, n, *, width=640, height=480, t_max=40_000_000, rows=False):
    e = np.empty(n, dtype=EVENT_DTYPE)
    e["t"] = np.sort(rng.integers(0, t_max, n))
    e["x"] = rng.integers(0, width, n)
    e["y"] = rng.integers(0, height if not rows else 4, n)
    e["p"] = rng.integers(0, 2, n)
    if rows:  # sensor-like row bursts: equal t and y, increasing x (exercises vector words)
        e["t"] //= 997
        e = e[np.lexsort((e["x"], e["p"], e["y"], e["t"]))]
        e = e[np.r_[True, (np.diff(e["x"].astype(int)) != 0) | (np.diff(e["t"]) != 0)]]
    return e


# ------------------------------------------------------------------ real recordings
def test_evt3_recording_counts_and_upstream_checksums(evt3_msgs):
    dec = PacketDecoder(errors="raise")
    ev = np.concatenate([dec.decode(m) for m in evt3_msgs])
    assert ev.size == 82_469
    assert int(np.count_nonzero(ev["p"] == 1)) == 41_439 and int(np.count_nonzero(ev["p"] == 0)) == 41_030
    assert dec.sensor_size == (720, 1280) and ev["x"].max() < 1280 and ev["y"].max() < 720
    assert (np.diff(ev["t"]) >= 0).all()
    assert 1.2 < (ev["t"][-1] - ev["t"][0]) / 1e6 < 1.3
    # upstream decoder_test.cpp evt3_trigger checksums (t in ns there)
    assert int(ev["t"].sum()) * 1000 == 1222326831810000
    assert int(ev["x"].astype(np.int64).sum()) == 42078718
    assert int(ev["y"].astype(np.int64).sum()) == 31656267
    assert dec.stats.packets == 105 and dec.stats.triggers == 2 and dec.stats.dropped == 0
    assert dec.stats.seq_gaps == 0


def test_evt3_recording_triggers_and_reference(evt3_msgs):
    state, ref_state, trig = None, None, []
    for m in evt3_msgs[:40]:
        res = decode_evt3(m.events, state, width=m.width, height=m.height)
        state = res.state
        ref_ev, ref_tr, ref_state = ref_evt3(m.events.tobytes(), m.width, m.height, ref_state)
        assert as_tuples(res.events) == ref_ev
        assert [tuple(r) for r in res.triggers.tolist()] == ref_tr
        trig.append(res.triggers)
    for m in evt3_msgs[40:]:
        res = decode_evt3(m.events, state, width=m.width, height=m.height)
        state = res.state
        trig.append(res.triggers)
    tr = np.concatenate(trig)
    # upstream checksums of the trigger events: sum t = 29096982000 ns, edges 1, ids 0
    assert tr.size == 2 and int(tr["t"].sum()) * 1000 == 29096982000
    assert int(tr["edge"].sum()) == 1 and int(tr["id"].sum()) == 0


def test_evt3_ros_time_offset(evt3_msgs):
    dec = PacketDecoder()
    first = dec.decode(evt3_msgs[0])
    stamp = evt3_msgs[0].header.stamp.sec * 10**9 + evt3_msgs[0].header.stamp.nanosec
    t_valid = dec._evt3.first_time_us
    assert t_valid is not None and t_valid <= int(first["t"][0])
    assert dec.to_ros_time_ns(t_valid) == stamp
    got = dec.to_ros_time_ns(first["t"][:3])
    assert got.dtype == np.int64 and (got == first["t"][:3] * 1000 + (stamp - t_valid * 1000)).all()


def test_libcaer_recording_counts_and_upstream_checksums(real_data):
    msgs = read_bag(real_data / CODECS / "test_data_libcaer_rollover")
    dec = PacketDecoder(errors="raise")
    ev = np.concatenate([dec.decode(m) for m in msgs])
    assert ev.size == 334_331 and int(np.count_nonzero(ev["p"] == 1)) == 181_908
    assert dec.sensor_size == (480, 640) and ev["x"].max() < 640 and ev["y"].max() < 480
    assert (np.diff(ev["t"]) >= 0).all() and 1.95 < (ev["t"][-1] - ev["t"][0]) / 1e6 < 2.01
    ros = dec.to_ros_time_ns(ev["t"]).astype(np.uint64)
    # upstream decoder_test.cpp libcaer_decode: uint64 (wrapping) sum of t in ns, sums of x, y
    assert int(ros.sum(dtype=np.uint64)) == 15762826572202229126
    assert int(ev["x"].astype(np.int64).sum()) == 111651612
    assert int(ev["y"].astype(np.int64).sum()) == 82801007
    # per-event reference on one packet: time_base + ts * 1000 ns
    m = msgs[5]
    data, ts = zip(*struct.iter_unpack("<Ii", m.events.tobytes()), strict=True)
    mine = PacketDecoder()
    got = mine.decode(m)
    assert got["x"].tolist() == [d >> 17 & 0x7FFF for d in data]
    assert got["y"].tolist() == [d >> 2 & 0x7FFF for d in data]
    assert got["p"].tolist() == [d >> 1 & 1 for d in data]
    assert mine.to_ros_time_ns(got["t"]).tolist() == [m.time_base + t * 1000 for t in ts]


def test_mono_fixture(real_data):
    msgs = read_bag(real_data / CODECS / "test_data_mono_cd")
    dec = PacketDecoder(errors="raise")
    ev = np.concatenate([dec.decode(m) for m in msgs])
    # upstream mono_cd_test checksums: sum t 4950000 ns, x 34450, y 26450, p 50
    assert ev.size == 100 and int(ev["t"].sum()) * 1000 == 4950000
    assert int(ev["x"].astype(int).sum()) == 34450 and int(ev["y"].astype(int).sum()) == 26450
    assert int(ev["p"].sum()) == 50 and dec.encoding == "mono"
    # ROS time = header.stamp + offset: the second packet's first event is at its stamp
    stamp2 = msgs[1].header.stamp.sec * 10**9 + msgs[1].header.stamp.nanosec
    assert dec.to_ros_time_ns(int(ev["t"][50])) == stamp2


# ------------------------------------------------------------------ evt3 word semantics
def test_evt3_all_word_types_handmade():
    TH, TL, Y, X, B, V12, V8, TRIG, OTH, C4, C12 = 8, 6, 0, 2, 3, 4, 5, 10, 14, 7, 15
    buf = words(
        (X << 12) | 7,  # before a valid time: dropped
        (TH << 12) | 3,
        (TL << 12) | 5,  # t = 3 << 12 | 5
        (Y << 12) | (1 << 11) | 10,  # y = 10, system-type bit ignored
        (X << 12) | (1 << 11) | 100,  # (100, 10, p=1)
        (B << 12) | 200,  # base 200, p = 0
        (V12 << 12) | 0b100000000101,  # x = 200, 202, 211; base -> 212
        (V8 << 12) | 0b10000001,  # x = 212, 219; base -> 220
        (OTH << 12) | 0x19,
        (C4 << 12) | 1,
        (C12 << 12) | 2,  # ignored
        (TRIG << 12) | (3 << 8) | 1,  # trigger id 3, edge 1
        (1 << 12) | 5,
        (9 << 12),  # unknown types: counted
        (TL << 12) | 9,
        (X << 12) | 2000,  # x >= width: dropped
        (Y << 12) | 600,  # y >= height
        (X << 12) | 1,  # dropped (y out of range)
    )
    res = decode_evt3(buf, width=640, height=480)
    t0 = (3 << 12) | 5
    assert as_tuples(res.events) == [
        (100, 10, t0, 1),
        (200, 10, t0, 0),
        (202, 10, t0, 0),
        (211, 10, t0, 0),
        (212, 10, t0, 0),
        (219, 10, t0, 0),
    ]
    assert res.triggers.tolist() == [(t0, 1, 3)]
    assert res.before_valid_time == 1 and res.unknown_words == 2 and res.out_of_range == 2
    assert res.state.base_x == 220 and res.state.y == 600 and res.state.time_us == (3 << 12) | 9
    ref_ev, ref_tr, _ = ref_evt3(buf, 640, 480)
    assert as_tuples(res.events) == ref_ev and [tuple(t) for t in res.triggers.tolist()] == ref_tr


def test_evt3_wrap_and_jitter():
    TH, TL, X, Y = 8, 6, 2, 0
    buf = words(
        (TH << 12) | 4000,
        (TL << 12) | 1,
        (Y << 12) | 1,
        (X << 12) | 1,
        (TH << 12) | 3995,
        (X << 12) | 2,  # back by 5 <= 10: jitter, no wrap
        (TH << 12) | 4095,
        (TH << 12) | 2,
        (TL << 12) | 7,
        (X << 12) | 3,  # wrap: + 2^24 us
    )
    res = decode_evt3(buf, width=10, height=10)
    assert res.events["t"].tolist() == [(4000 << 12) | 1, (3995 << 12) | 1, (1 << 24) + ((2 << 12) | 7)]
    assert res.wraps == 1


def test_evt3_state_carries_across_packets():
    rng = np.random.default_rng(1)
    ev = random_events(rng, 5000, rows=True)
    buf, _ = encode_evt3(ev)
    cuts = np.sort(rng.choice(np.arange(1, buf.size // 2), 9, replace=False)) * 2
    state, out = None, []
    for part in np.split(buf, cuts):  # cut anywhere between words, even inside a row / vector
        res = decode_evt3(part, state, width=640, height=480)
        state = res.state
        out.append(res.events)
    assert np.array_equal(np.concatenate(out), ev)


# ------------------------------------------------------------------ round trips
@st.composite
def event_arrays(draw):
    n = draw(st.integers(0, 300))
    gaps = draw(
        st.lists(
            st.sampled_from([0, 0, 0, 1, 3, 4095, 4096, 70_000, 1 << 24, (1 << 24) + 5, 9 << 24]),
            min_size=n,
            max_size=n,
        )
    )
    e = np.empty(n, dtype=EVENT_DTYPE)
    e["t"] = np.cumsum(np.asarray(gaps, dtype=np.int64)) + draw(st.integers(0, 1 << 25))
    e["x"] = draw(st.lists(st.integers(0, 2047), min_size=n, max_size=n)) if n else []
    e["y"] = draw(st.lists(st.integers(0, 3), min_size=n, max_size=n)) if n else []
    e["p"] = draw(st.lists(st.integers(0, 1), min_size=n, max_size=n)) if n else []
    return e


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(event_arrays(), st.integers(1, 4))
def test_evt3_roundtrip_property(ev, n_packets):
    state, dstate, out, raw = None, None, [], b""
    for part in np.array_split(ev, n_packets):
        buf, state = encode_evt3(part, state)
        res = decode_evt3(buf, dstate, width=2048, height=2048)
        dstate = res.state
        out.append(res.events)
        raw += buf.tobytes()
    got = np.concatenate(out)
    assert np.array_equal(got, ev)
    assert as_tuples(got) == ref_evt3(raw, 2048, 2048)[0]  # the slow reference agrees


def test_evt3_roundtrip_large_and_vectors():
    rng = np.random.default_rng(2)
    for rows in (False, True):
        ev = random_events(rng, 50_000, rows=rows)
        buf, _ = encode_evt3(ev)
        assert np.array_equal(decode_evt3(buf, width=640, height=480).events, ev)
    codes = np.bincount(buf.view("<u2") >> 12, minlength=16)
    assert codes[4] > 0 and codes[5] > 0 and codes[3] > 0  # vectors were used


def test_mono_roundtrip_and_reference():
    rng = np.random.default_rng(3)
    ev = random_events(rng, 3000, t_max=4_000_000)
    buf, tb = encode_mono(ev)
    assert tb == int(ev["t"].min()) * 1000
    got = decode_mono(buf, tb, width=640, height=480).events
    assert np.array_equal(got, ev)
    ref = [
        (w >> 32 & 0xFFFF, w >> 48 & 0x7FFF, (tb + (w & 0xFFFFFFFF)) // 1000, w >> 63)
        for (w,) in struct.iter_unpack("<Q", buf.tobytes())
    ]
    assert as_tuples(got) == ref


def test_encoders_refuse_what_they_cannot_carry():
    ev = np.zeros(2, dtype=EVENT_DTYPE)
    ev["t"] = [5, 3]
    with pytest.raises(Evt3FormatError, match="non-decreasing"):
        encode_evt3(ev)
    ev["t"] = [0, 1]
    ev["x"] = [2048, 0]
    with pytest.raises(Evt3FormatError, match="x > 2047"):
        encode_evt3(ev)
    ev["x"] = 0
    ev["t"] = [0, 5_000_000]
    with pytest.raises(MonoFormatError, match="32-bit"):
        encode_mono(ev)


# ------------------------------------------------------------------ bad input
def test_bad_payloads_raise_typed_errors():
    with pytest.raises(Evt3FormatError, match="3 bytes"):
        decode_evt3(b"\x00\x80\x00", width=10, height=10)
    with pytest.raises(MonoFormatError, match="7 bytes"):
        decode_mono(bytes(7), 0, width=10, height=10)
    with pytest.raises(LibcaerFormatError, match="12 bytes"):
        decode_libcaer(bytes(12), 0, width=10, height=10)
    with pytest.raises(Evt3FormatError, match="0..255"):
        decode_evt3([1, 256], width=10, height=10)
    with pytest.raises(Evt3FormatError, match="payload type"):
        decode_evt3(12.5, width=10, height=10)


def test_packet_decoder_bad_packets_counted_or_raised():
    good, _ = encode_evt3(random_events(np.random.default_rng(4), 100))
    dec = PacketDecoder()
    assert dec.decode(packet("evt3", good.tobytes()[:-1], seq=0)).size == 0  # truncated: odd bytes
    assert dec.stats.bad_packets == 1 and dec.stats.dropped == 1 and dec.stats.packets == 1
    assert "not a whole number" in dec.stats.last_error
    assert dec.decode(packet("evt3", good, seq=1)).size == 100  # state untouched by the bad one
    with pytest.raises(Evt3FormatError):
        PacketDecoder(errors="raise").decode(packet("evt3", good.tobytes()[:-1]))
    with pytest.raises(UnsupportedEncodingError, match="libcaer_cmp"):
        dec.decode(packet("libcaer_cmp", b""))
    with pytest.raises(UnsupportedEncodingError, match="is_bigendian"):
        PacketDecoder().decode(packet("mono", b"", big=True))
    with pytest.raises(SensorSizeError, match="width=0"):
        PacketDecoder().decode(packet("evt3", good, width=0))
    with pytest.raises(SensorSizeError, match="changed"):
        dec.decode(packet("evt3", good, width=320, seq=2))
    with pytest.raises(EventMessageError):
        dec.decode(SimpleNamespace(data=b""))
    with pytest.raises(DecoderStateError):
        PacketDecoder().to_ros_time_ns(0)


def test_out_of_range_and_seq_gaps_counted():
    ev = random_events(np.random.default_rng(5), 1000, t_max=2_000_000)
    mono, tb = encode_mono(ev)
    dec = PacketDecoder()
    got = dec.decode(packet("mono", mono, width=320, height=240, seq=10, time_base=tb))
    inside = (ev["x"] < 320) & (ev["y"] < 240)
    assert np.array_equal(got, ev[inside])
    assert dec.stats.out_of_range == dec.stats.dropped == int((~inside).sum())
    dec.decode(packet("mono", mono[:80], width=320, height=240, seq=14, time_base=tb))
    dec.decode(packet("mono", list(mono[:8].tolist()), width=320, height=240, seq=15, time_base=tb))
    assert dec.stats.seq_gaps == 3 and dec.stats.packets == 3
    dec.decode(packet("mono", bytearray(8), width=320, height=240, seq=3, time_base=tb))
    assert dec.stats.seq_resets == 1
    # libcaer: invalid-bit events and out-of-range coordinates are counted
    rec = (
        struct.pack("<Ii", (5 << 17) | (6 << 2) | 3, 10)
        + struct.pack("<Ii", (5 << 17) | 2, 11)
        + struct.pack("<Ii", (700 << 17) | 1, 12)
    )
    lres = decode_libcaer(rec, 0, width=640, height=480)
    assert as_tuples(lres.events) == [(5, 6, 10, 1)] and lres.invalid == 1 and lres.out_of_range == 1


def test_legacy_arrays_rclpy_rosbags_and_duck():
    from msg_adapters.typestore import get_typestore

    store = get_typestore()
    Time = store.types["builtin_interfaces/msg/Time"]
    evs = [(3, 4, 1, 999_999_999, True), (700, 4, 2, 1500, False), (5, 6, 2, 2999, False)]
    for pkg in ("dvs_msgs", "prophesee_event_msgs"):
        Event = store.types[f"{pkg}/msg/Event"]
        objs = [Event(x=x, y=y, ts=Time(sec=s, nanosec=ns), polarity=p) for x, y, s, ns, p in evs]
        res = decode_legacy(objs, width=640, height=480)
        # t = sec * 1e6 + nanosec // 1000 (rounded down)
        assert as_tuples(res.events) == [(3, 4, 1_999_999, 1), (5, 6, 2_000_002, 0)] and res.out_of_range == 1
    rclpy_dvs = pytest.importorskip("dvs_msgs.msg")
    from builtin_interfaces.msg import Time as RTime

    msg = rclpy_dvs.EventArray(
        height=480,
        width=640,
        events=[rclpy_dvs.Event(x=x, y=y, ts=RTime(sec=s, nanosec=ns), polarity=p) for x, y, s, ns, p in evs],
    )
    dec = PacketDecoder()
    assert as_tuples(dec.decode(msg)) == [(3, 4, 1_999_999, 1), (5, 6, 2_000_002, 0)]
    assert dec.stats.dropped == 1 and dec.to_ros_time_ns(5) == 5000
    with pytest.raises(EmotiveError, match="lacks a field"):
        decode_legacy([SimpleNamespace(x=1, y=2)], width=10, height=10)


def test_rclpy_event_packet_payload():
    ecm = pytest.importorskip("event_camera_msgs.msg")
    ev = random_events(np.random.default_rng(6), 500)
    buf, _ = encode_evt3(ev)
    msg = ecm.EventPacket(height=480, width=640, seq=1, encoding="evt3")
    msg.events = buf.tobytes()  # stored as array('B')
    assert np.array_equal(PacketDecoder(errors="raise").decode(msg), ev)


# ------------------------------------------------------------------ fuzzing
@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=600), st.sampled_from(["evt3", "mono", "libcaer"]), st.integers(1, 2100))
def test_fuzz_decoders_never_crash(data, encoding, size):
    dec = PacketDecoder(errors="raise")
    try:
        ev = dec.decode(packet(encoding, data, width=size, height=max(1, size // 2), time_base=1 << 40))
    except EmotiveError:
        assert len(data) % (2 if encoding == "evt3" else 8)  # only a ragged payload may raise
        return
    assert ev.dtype == EVENT_DTYPE
    assert (ev["x"] < size).all() and (ev["y"] < max(1, size // 2)).all()
    assert set(np.unique(ev["p"]).tolist()) <= {0, 1}


# ------------------------------------------------------------------ evt3 backends: numba vs numpy
# Two independent implementations (a per-word numba state machine and the vectorised numpy
# decoder) must agree on every field of every result, state carried across packets.
HAS_NUMBA = importlib.util.find_spec("numba") is not None
needs_numba = pytest.mark.skipif(not HAS_NUMBA, reason="numba is not installed")


def assert_same_result(a, b) -> None:
    assert a.events.dtype == b.events.dtype == EVENT_DTYPE and np.array_equal(a.events, b.events)
    assert a.triggers.dtype == b.triggers.dtype and np.array_equal(a.triggers, b.triggers)
    counts = ("out_of_range", "unknown_words", "before_valid_time", "wraps")
    assert [getattr(a, c) for c in counts] == [getattr(b, c) for c in counts]
    assert a.state == b.state


def decode_both(parts, state, width, height):
    """Decode byte packets with both backends, each carrying its own state; returns the numba results."""
    s_nb, s_np, out = state, state, []
    for part in parts:
        r_nb = decode_evt3(part, s_nb, width=width, height=height, backend="numba")
        r_np = decode_evt3(part, s_np, width=width, height=height, backend="numpy")
        assert_same_result(r_nb, r_np)
        s_nb, s_np = r_nb.state, r_np.state
        out.append(r_nb)
    return out


def split_words(buf: bytes, cuts: list[int]) -> list[bytes]:
    """Split a word buffer at word indices `cuts` (any order, repeats allowed: empty packets)."""
    n = len(buf) // 2
    bounds = [0, *sorted(min(c, n) for c in cuts), n]
    return [buf[2 * a : 2 * b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


garbage_word = st.builds(
    lambda c, v: (c << 12) | v,
    st.sampled_from([0, 0, 2, 2, 2, 3, 4, 5, 6, 6, 8, 8, 10, 1, 7, 9, 11, 12, 13, 14, 15]),
    st.integers(0, 4095),
)
some_state = st.one_of(
    st.none(),
    st.builds(
        Evt3State,
        has_valid_time=st.booleans(),
        high=st.integers(0, 1 << 28),
        low=st.integers(0, 4095),
        y=st.integers(0, 2047),
        base_x=st.integers(0, 0xFFFF),
        polarity=st.integers(0, 1),
    ),
)


@needs_numba
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(garbage_word, max_size=400),
    st.lists(st.integers(0, 400), max_size=4),
    some_state,
    st.integers(1, 2100),
    st.integers(1, 2100),
)
def test_evt3_backends_agree_on_garbage_words(ws, cuts, state, width, height):
    buf = words(*ws)
    res = decode_both(split_words(buf, cuts), state, width, height)
    if state is None and not cuts:  # one packet from scratch: the slow upstream port agrees too
        ref_ev, ref_tr, _ = ref_evt3(buf, width, height)
        assert as_tuples(res[0].events) == ref_ev
        assert [tuple(t) for t in res[0].triggers.tolist()] == ref_tr


@needs_numba
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    event_arrays(),
    st.integers(0, 2**32 - 1),
    st.booleans(),
    st.lists(st.integers(0, 4000), max_size=5),
    st.sampled_from([(2048, 2048), (640, 480), (300, 2)]),
)
def test_evt3_backends_agree_on_valid_streams(ev, seed, rows, cuts, size):
    if rows:  # sensor-like bursts instead: many VECT_BASE_X / VECT_12 / VECT_8 words
        ev = random_events(np.random.default_rng(seed), 2000, rows=True)
    buf, _ = encode_evt3(ev)
    res = decode_both(split_words(buf.tobytes(), cuts), None, *size)
    if 1 in cuts:
        # the first packet ends right after the first TIME_HIGH: as upstream (findValidTime's
        # TIME_HIGH flag is local to one buffer) the time only becomes valid at a later pair
        return
    got = np.concatenate([r.events for r in res])
    inside = (ev["x"] < size[0]) & (ev["y"] < size[1])
    assert np.array_equal(got, ev[inside])  # the encoder's input is the independent reference
    assert sum(r.out_of_range for r in res) == int((~inside).sum())


@needs_numba
def test_evt3_backends_agree_on_recording(evt3_msgs):
    res = decode_both([m.events for m in evt3_msgs], None, 1280, 720)
    assert sum(r.events.size for r in res) == 82_469 and sum(r.triggers.size for r in res) == 2


def test_evt3_backend_selection(monkeypatch):
    from emotive_core.recordings import evt3_numba

    buf, _ = encode_evt3(random_events(np.random.default_rng(7), 200))
    with pytest.raises(Evt3BackendError, match="'cuda'"):
        decode_evt3(buf, width=640, height=480, backend="cuda")  # type: ignore[arg-type]
    monkeypatch.setenv("EMOTIVE_NO_NUMBA", "1")
    assert evt3_backend() == "numpy"

    def boom(*args, **kwargs):
        raise AssertionError("the numba path ran although EMOTIVE_NO_NUMBA=1")

    with monkeypatch.context() as m:
        m.setattr(evt3_numba, "decode_numba", boom)
        assert decode_evt3(buf, width=640, height=480).events.size == 200
    monkeypatch.delenv("EMOTIVE_NO_NUMBA")
    assert evt3_backend() == ("numba" if HAS_NUMBA else "numpy")
    monkeypatch.setattr(evt3_numba.KERNELS, "get", lambda: None)  # numba unusable
    with pytest.raises(Evt3BackendError, match="numba"):
        decode_evt3(buf, width=640, height=480, backend="numba")
    assert decode_evt3(buf, width=640, height=480).events.size == 200  # auto falls back


@needs_numba
@pytest.mark.slow
def test_evt3_numba_without_a_writable_cache_dir():
    # no cache locator applies (as with a read-only install and no writable home): numba
    # compiles without the on-disk cache instead of failing; results stay right
    code = (
        "import numpy as np, warnings\n"
        "from emotive_core.recordings.evt3_words import evt3_backend, decode_evt3\n"
        "assert evt3_backend() == 'numba'\n"
        "r = decode_evt3(bytes([3, 0x80, 5, 0x60, 9, 0x00, 7, 0x28]), width=10, height=10)\n"
        "print(r.events.tolist())\n"
    )
    env = dict(os.environ, NUMBA_CACHE_LOCATOR_CLASSES="IPythonCacheLocator")
    env.pop("EMOTIVE_NO_NUMBA", None)
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[(7, 9, 12293, 1)]"  # t = 3 << 12 | 5
    assert "cannot cache" in out.stderr


@pytest.mark.parametrize("backend", [pytest.param("numba", marks=needs_numba), "numpy"])
def test_evt3_boundaries_both_backends(backend):
    TH, TL, X, Y, B, V12 = 8, 6, 2, 0, 3, 4
    # TIME_HIGH back by exactly WRAP_TOLERANCE = 10 (100 -> 90): jitter; back by 11 (90 -> 79): a wrap
    buf = words(
        (TH << 12) | 100, (TL << 12) | 1, (Y << 12) | 1, (X << 12) | 1, (TH << 12) | 90, (X << 12) | 2
    )
    res = decode_evt3(buf, width=10, height=10, backend=backend)
    assert res.events["t"].tolist() == [(100 << 12) | 1, (90 << 12) | 1] and res.wraps == 0
    res = decode_evt3(words((TH << 12) | 79, (X << 12) | 3), res.state, width=10, height=10, backend=backend)
    assert res.events["t"].tolist() == [(1 << 24) | (79 << 12) | 1] and res.wraps == 1
    # the vector base is 16 bits (upstream uint16): 0xFFF8 + 12 wraps to 4
    st0 = replace(res.state, base_x=0xFFF8)
    res = decode_evt3(
        words((V12 << 12) | 0xFFF, (V12 << 12) | 0b11), st0, width=10, height=10, backend=backend
    )
    assert res.events["x"].tolist() == [4, 5] and res.out_of_range == 12 and res.state.base_x == 16
    res = decode_evt3(
        words((B << 12) | (1 << 11) | 7, (V12 << 12) | 0b101), res.state, width=10, height=10, backend=backend
    )
    assert as_tuples(res.events) == [
        (7, 1, (1 << 24) | (79 << 12) | 1, 1),
        (9, 1, (1 << 24) | (79 << 12) | 1, 1),
    ]
    assert res.out_of_range == 0 and res.state.base_x == 19 and res.state.polarity == 1
