"""Event recording readers (`emotive_core.recordings`): every reader on the real files of
`../shared/data/real/` against an independent decode written here (numpy / struct / scipy,
or another library), RAW EVT 2.0 / 2.1 / 3.0 from an independent encoder, every edge case
on hand-made files, and convert -> bag -> export round trips through `emotive-bag`."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from emotive_core.events import EVENT_DTYPE
from emotive_core.recordings import (
    MissingSensorSizeError,
    RecordingError,
    RecordingFormatError,
    TruncatedRecordingError,
    UnknownFormatError,
    open_recording,
    parse_sensor_size,
    read_events,
    split_recording_spec,
)


def all_events(path: Path, sensor_size=None, max_events: int = 1_000_000) -> tuple[np.ndarray, object]:
    rec = open_recording(path, sensor_size)
    chunks = list(rec.chunks(max_events))
    assert all(0 < c.size <= max_events for c in chunks)
    ev = np.concatenate(chunks) if chunks else np.empty(0, dtype=EVENT_DTYPE)
    assert ev.dtype == EVENT_DTYPE
    return ev, rec


def assert_same(ev: np.ndarray, x, y, t, p) -> None:
    """Count, first / last events, ON fraction, and every event."""
    x, y, t, p = (np.asarray(a).ravel().astype(np.int64) for a in (x, y, t, p))
    assert ev.size == t.size
    first = (int(x[0]), int(y[0]), int(t[0]), int(p[0]))
    last = (int(x[-1]), int(y[-1]), int(t[-1]), int(p[-1]))
    assert (int(ev["x"][0]), int(ev["y"][0]), int(ev["t"][0]), int(ev["p"][0])) == first
    assert (int(ev["x"][-1]), int(ev["y"][-1]), int(ev["t"][-1]), int(ev["p"][-1])) == last
    assert np.count_nonzero(ev["p"]) / ev.size == pytest.approx(np.count_nonzero(p) / p.size, abs=0)
    assert (ev["x"] == x).all() and (ev["y"] == y).all() and (ev["t"] == t).all() and (ev["p"] == p).all()


# ------------------------------------------------------------------ real files
def test_matlab_evbench_davis240(real_data):
    import scipy.io

    path = real_data / "evbench" / "seq_0001_e.mat"
    m = scipy.io.loadmat(path)
    ev, rec = all_events(path, (180, 240), max_events=50_000)
    assert rec.format == "matlab" and rec.sensor_size == (180, 240)
    assert ev.size == 132_784
    assert_same(ev, m["x"], m["y"], m["ts"], m["pol"])


def test_matlab_atis_car_td_struct_one_based(real_data):
    import scipy.io

    path = real_data / "atis_car" / "example_data.mat"
    td = scipy.io.loadmat(path)["TD"][0, 0]
    x, y = td["x"].ravel().astype(np.int64) - 1, td["y"].ravel().astype(np.int64) - 1
    ev, _ = all_events(path, (240, 304))
    assert ev.size == 242_040 and int(ev["x"].max()) == 303 and int(ev["y"].max()) == 239
    assert_same(ev, x, y, td["ts"], td["p"])
    with pytest.raises(RecordingFormatError, match="outside the sensor"):
        all_events(path, (200, 304))


def test_aedat4_tonic_against_faery(real_data):
    import faery

    path = real_data / "tonic" / "sample.aedat4"
    parts = []
    with faery.aedat.Decoder(path) as d:
        for track, packet in d:
            if track.data_type == "events" and len(packet):
                parts.append(np.array(packet))
    ref = np.concatenate(parts)
    ev, rec = all_events(path)
    assert rec.format == "aedat4" and rec.sensor_size == (240, 320)
    assert ev.size == 111_954
    assert_same(ev, ref["x"], ref["y"], ref["t"], ref["on"])


def ref_es_dvs(path: Path) -> tuple[tuple[int, int], np.ndarray]:
    """Event Stream 2.x DVS decoder after the specification (neuromorphic-paris/event_stream)."""
    data = path.read_bytes()
    assert data[:12] == b"Event Stream" and data[12] == 2 and data[15] == 1
    w, h = struct.unpack_from("<HH", data, 16)
    out, t, i, n = [], 0, 20, len(data)
    while i < n:
        b = data[i]
        if b == 0xFF:  # overflow: + 127 us
            t += 127
            i += 1
        elif b == 0xFE:  # reset
            i += 1
        else:
            t += b >> 1
            x, y = struct.unpack_from("<HH", data, i + 1)
            out.append((x, h - 1 - y, t, b & 1))  # y counted from the top row
            i += 5
    return (h, w), np.array(out, dtype=np.int64)


def test_event_stream_faery_dvs(real_data):
    path = real_data / "faery" / "dvs.es"
    size, ref = ref_es_dvs(path)
    ev, rec = all_events(path, max_events=100_000)
    assert rec.format == "event-stream" and rec.sensor_size == size == (240, 320)
    assert ev.size == 473_225
    assert_same(ev, ref[:, 0], ref[:, 1], ref[:, 2], ref[:, 3])


def test_dat_evk4(real_data):
    path = real_data / "evk4_rect" / "rect_fast_cut_cd.dat"
    raw = path.read_bytes()
    i = 0
    while raw[i : i + 1] == b"%":
        i = raw.index(b"\n", i) + 1
    assert (raw[i], raw[i + 1]) in ((0, 8), (12, 8))
    words = np.frombuffer(raw[i + 2 :], dtype="<u4").reshape(-1, 2)
    w = words[:, 1]
    ev, rec = all_events(path)
    assert rec.format == "prophesee-dat" and rec.sensor_size == (720, 1280)
    assert ev.size == 4_195_561
    assert np.count_nonzero(ev["p"]) / ev.size == pytest.approx(0.067, abs=0.001)  # README: 6.7 % ON
    assert_same(ev, w & 0x3FFF, (w >> 14) & 0x3FFF, words[:, 0], (w >> 28) != 0)


# ------------------------------------------------------------------ RAW, independent encoders
def known_events(n: int = 3000, seed: int = 1, width: int = 320, height: int = 240) -> np.ndarray:
    rng = np.random.default_rng(seed)
    ev = np.zeros(n, dtype=EVENT_DTYPE)
    ev["t"] = np.sort(rng.integers(0, 40_000_000, n))  # 40 s: crosses 24-bit (evt3) wraps
    ev["x"] = rng.integers(0, width, n)
    ev["y"] = rng.integers(0, height, n)
    ev["p"] = rng.integers(0, 2, n)
    return ev


def raw_file(path: Path, header: str, payload: bytes) -> Path:
    path.write_bytes(header.encode() + payload)
    return path


def enc_evt3(ev: np.ndarray) -> bytes:
    """EVT 3.0 words: TIME_HIGH (every 2^12 us step crossed, so wraps are visible), TIME_LOW,
    ADDR_Y, ADDR_X per event (the spec's simplest form)."""
    out, high = [], -1
    for e in ev:
        t = int(e["t"])
        while high < (t >> 12):
            high = (t >> 12) if high < 0 else min(high + 2048, t >> 12)
            out.append((0x8 << 12) | (high & 0xFFF))
        out += [
            (0x6 << 12) | (t & 0xFFF),
            (0x0 << 12) | int(e["y"]),
            (0x2 << 12) | (int(e["p"]) << 11) | int(e["x"]),
        ]
    return struct.pack(f"<{len(out)}H", *out)


def enc_evt2(ev: np.ndarray) -> bytes:
    """EVT 2.0 32-bit words: TIME_HIGH (t >> 6) then CD_OFF / CD_ON (t & 63, x, y)."""
    out, high = [], -1
    for e in ev:
        t = int(e["t"])
        if t >> 6 != high:
            high = t >> 6
            out.append((0x8 << 28) | high)
        out.append((int(e["p"]) << 28) | ((t & 63) << 22) | (int(e["x"]) << 11) | int(e["y"]))
    return struct.pack(f"<{len(out)}I", *out)


def enc_evt21(ev: np.ndarray) -> bytes:
    """EVT 2.1 64-bit words: TIME_HIGH, then EVT_NEG / EVT_POS with a 32-pixel valid mask (one bit here)."""
    out, high = [], -1
    for e in ev:
        t, x = int(e["t"]), int(e["x"])
        if t >> 6 != high:
            high = t >> 6
            out.append((0x8 << 60) | (high << 32))
        out.append(
            (int(e["p"]) << 60) | ((t & 63) << 54) | ((x & ~31) << 43) | (int(e["y"]) << 32) | (1 << (x & 31))
        )
    return struct.pack(f"<{len(out)}Q", *out)


@pytest.mark.parametrize(
    ("header", "encode", "fmt"),
    [
        ("% format EVT3;height=240;width=320\n% end\n", enc_evt3, "prophesee-raw-evt3"),
        ("% evt 3.0\n% geometry 320x240\n", enc_evt3, "prophesee-raw-evt3"),
        ("% format EVT2;height=240;width=320\n% end\n", enc_evt2, "prophesee-raw-evt2"),
        ("% evt 2.0\n% geometry 320x240\n% end\n", enc_evt2, "prophesee-raw-evt2"),
        ("% format EVT21;height=240;width=320\n% end\n", enc_evt21, "prophesee-raw-evt21"),
    ],
)
def test_raw_round_trip_against_independent_encoder(tmp_path, header, encode, fmt):
    ev = known_events()
    if encode is enc_evt2:
        ev["t"] %= 1 << 34  # EVT 2.0 time is 34 bits
    path = raw_file(tmp_path / "rec.raw", header, encode(ev))
    got, rec = all_events(path, max_events=700)
    assert rec.format == fmt and rec.sensor_size == (240, 320)
    assert_same(got, ev["x"], ev["y"], ev["t"], ev["p"])


def test_raw_evt3_vectors_and_block_boundaries(tmp_path, monkeypatch):
    from emotive_core.recordings import prophesee

    # VECT_BASE_X + VECT_12: 3 events at x = 24, 26, 35 (bits 0, 2, 11), y 7, ON, t = 5000 us
    words = [
        (0x8 << 12) | 1,
        (0x6 << 12) | (5000 - 4096),
        (0x0 << 12) | 7,
        (0x3 << 12) | (1 << 11) | 24,
        (0x4 << 12) | 0x805,
    ]
    path = raw_file(
        tmp_path / "v.raw", "% format EVT3;height=16;width=64\n% end\n", struct.pack("<5H", *words)
    )
    monkeypatch.setattr(prophesee, "_RAW_BLOCK", 4)  # state carried across 4-byte reads
    got, _ = all_events(path)
    assert got.tolist() == [(24, 7, 5000, 1), (26, 7, 5000, 1), (35, 7, 5000, 1)]


# ------------------------------------------------------------------ other layouts, hand-made
def test_text_npz_npy_h5_and_aedat2(tmp_path):
    ev = known_events(500, seed=3)
    x, y, t, p = (ev[k].astype(np.int64) for k in ("x", "y", "t", "p"))
    size = (240, 320)
    # text: t in seconds, p -1 / 1 in one, 0 / 1 in the other; comment and blank lines skipped
    lines = "".join(f"{ti / 1e6:.6f} {xi} {yi} {pi}\n" for ti, xi, yi, pi in zip(t, x, y, p, strict=True))
    (tmp_path / "e.txt").write_text("# t x y p\n\n" + lines)
    assert_same(all_events(tmp_path / "e.txt", size, max_events=64)[0], x, y, t, p)
    np.savez(tmp_path / "e.npz", x=x, y=y, t=t, p=2 * p - 1, sensor_size=np.array(size))
    got, rec = all_events(tmp_path / "e.npz")
    assert rec.sensor_size == size
    assert_same(got, x, y, t, p)
    np.save(tmp_path / "e.npy", ev)
    assert_same(all_events(tmp_path / "e.npy", size)[0], x, y, t, p)
    # HDF5: DSEC events.h5 (the project's writer) and plain root datasets with float seconds
    from emotive_core.data.h5events import write_events_h5

    write_events_h5(tmp_path / "dsec.h5", ev, t_offset_us=int(t[0]) - 1_234_567)
    got, rec = all_events(tmp_path / "dsec.h5", size)
    assert rec.format == "hdf5-dsec"
    assert_same(got, x, y, t, p)
    import h5py

    with h5py.File(tmp_path / "plain.h5", "w") as f:
        f["x"], f["y"], f["t"], f["p"] = x, y, t / 1e6, p
        f.attrs["height"], f.attrs["width"] = size
    got, rec = all_events(tmp_path / "plain.h5")
    assert rec.format == "hdf5" and rec.sensor_size == size
    assert_same(got, x, y, t, p)
    # AEDAT 2 (jAER DAVIS240): big-endian address / timestamp pairs; an APS sample is skipped
    y = y % 180
    addr = (y << 22) | (x << 12) | (p << 11)
    pairs = np.stack([addr, t], 1).astype(">u4")
    aps = np.array([[(1 << 31) | 5, int(t[0])]], dtype=">u4")
    body = np.concatenate([aps, pairs]).astype(">u4").tobytes()  # big-endian words
    (tmp_path / "e.aedat").write_bytes(b"#!AER-DAT2.0\r\n# HardwareInterface: DAVIS240C\r\n" + body)
    got, rec = all_events(tmp_path / "e.aedat", (180, 320))
    assert rec.format == "aedat2"
    assert_same(got, x, y, t, p)
    assert open_recording(tmp_path / "e.aedat").sensor_size == (180, 240)  # from the header


def test_32bit_time_wraps_across_read_blocks(tmp_path, monkeypatch):
    from emotive_core.recordings import inivation, prophesee

    monkeypatch.setattr(prophesee, "_DAT_BLOCK", 3)
    monkeypatch.setattr(inivation, "_AEDAT2_BLOCK", 3)
    t = np.array([2**32 - 300, 2**32 - 200, 2**32 - 100, 2**32 + 50, 2**32 + 60, 2**33 - 9, 2**33 + 9])
    x, y, p = np.arange(7) % 4, (np.arange(7) // 2) % 4, np.arange(7) % 2
    word = x | (y << 14) | (p << 28)
    body = np.stack([t % 2**32, word], 1).astype("<u4").tobytes()
    (tmp_path / "w.dat").write_bytes(b"% Height 4\n% Width 4\n% Version 2\n% end\n\x00\x08" + body)
    assert_same(all_events(tmp_path / "w.dat", max_events=2)[0], x, y, t, p)
    addr = (y << 22) | (x << 12) | (p << 11)
    body = np.stack([addr, t % 2**32], 1).astype(">u4").tobytes()
    (tmp_path / "w.aedat").write_bytes(b"#!AER-DAT2.0\r\n" + body)
    assert_same(all_events(tmp_path / "w.aedat", (4, 4), max_events=2)[0], x, y, t, p)


def test_read_events_time_range(tmp_path):
    ev = known_events(400, seed=4)
    np.save(tmp_path / "e.npy", ev)
    t0, t1 = int(ev["t"][100]), int(ev["t"][300])
    got, size = read_events(tmp_path / "e.npy", (240, 320), t_start_us=t0, t_end_us=t1)
    ref = ev[(ev["t"] >= t0) & (ev["t"] < t1)]
    assert size == (240, 320) and got.tolist() == ref.tolist()


# ------------------------------------------------------------------ edge cases
def test_empty_unknown_and_missing_files(tmp_path):
    (tmp_path / "empty.raw").write_bytes(b"")
    with pytest.raises(RecordingFormatError, match="empty"):
        open_recording(tmp_path / "empty.raw")
    (tmp_path / "x.xyz").write_bytes(b"\x01\x02garbage")
    with pytest.raises(UnknownFormatError, match="unknown event file format"):
        open_recording(tmp_path / "x.xyz")
    (tmp_path / "old.aedat").write_bytes(b"#!AER-DAT3.1\r\n")
    with pytest.raises(UnknownFormatError, match="AEDAT version"):
        open_recording(tmp_path / "old.aedat")
    with pytest.raises(RecordingError, match="no such file"):
        open_recording(tmp_path / "none.dat")
    # header only, no events: zero chunks
    path = raw_file(tmp_path / "h.raw", "% format EVT3;height=4;width=4\n% end\n", b"")
    assert list(open_recording(path).chunks()) == []


def test_truncated_files(tmp_path):
    raw = raw_file(
        tmp_path / "t.raw", "% format EVT3;height=240;width=320\n% end\n", enc_evt3(known_events(5))[:-1]
    )
    with pytest.raises(TruncatedRecordingError, match="mid-word"):
        open_recording(raw)
    raw2 = raw_file(
        tmp_path / "t2.raw", "% format EVT2;height=240;width=320\n% end\n", enc_evt2(known_events(5))[:-2]
    )
    with pytest.raises(TruncatedRecordingError):
        open_recording(raw2)
    dat = tmp_path / "t.dat"
    dat.write_bytes(b"% Height 4\n% Width 4\n% Version 2\n\x00\x08" + bytes(8 * 3 + 5))
    with pytest.raises(TruncatedRecordingError, match="8-byte events"):
        open_recording(dat)
    (tmp_path / "h.raw").write_bytes(b"% format EVT3;height=4")
    with pytest.raises(TruncatedRecordingError, match="header"):
        open_recording(tmp_path / "h.raw")
    np.savez(tmp_path / "e.npz", x=[1], y=[1], t=[1], p=[1])
    data = (tmp_path / "e.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(TruncatedRecordingError, match="npz"):
        open_recording(tmp_path / "cut.npz", (4, 4))
    (tmp_path / "cut.aedat").write_bytes(b"#!AER-DAT2.0\r\n" + bytes(12))
    with pytest.raises(TruncatedRecordingError):
        open_recording(tmp_path / "cut.aedat", (4, 4))


def test_wrong_headers_and_values(tmp_path):
    bad = raw_file(tmp_path / "b.raw", "% format EVT9;height=4;width=4\n% end\n", b"")
    with pytest.raises(RecordingFormatError, match="EVT9"):
        open_recording(bad)
    nofmt = raw_file(tmp_path / "n.raw", "% date 2024-01-01\n% geometry 4x4\n% end\n", b"")
    with pytest.raises(RecordingFormatError, match="no event format"):
        open_recording(nofmt)
    geo = raw_file(tmp_path / "g.raw", "% evt 3.0\n% geometry 4 by 4\n% end\n", b"")
    with pytest.raises(RecordingFormatError, match="geometry"):
        open_recording(geo)
    dat = tmp_path / "w.dat"
    dat.write_bytes(b"% Height 4\n% Width 4\n% Version 2\n\x00\x10" + bytes(16))
    with pytest.raises(RecordingFormatError, match="event size 16"):
        open_recording(dat)
    (tmp_path / "c.txt").write_text("0.1 1 2\n")
    with pytest.raises(RecordingFormatError, match="4 columns"):
        list(open_recording(tmp_path / "c.txt", (4, 4)).chunks())
    (tmp_path / "back.txt").write_text("0.2 1 1 1\n0.1 1 1 0\n")
    with pytest.raises(RecordingFormatError, match="goes back in time"):
        list(open_recording(tmp_path / "back.txt", (4, 4)).chunks())
    (tmp_path / "word.txt").write_text("0.2 one 1 1\n")
    with pytest.raises(RecordingFormatError, match="line"):
        list(open_recording(tmp_path / "word.txt", (4, 4)).chunks())
    np.savez(tmp_path / "k.npz", x=[1], y=[1], ts=[1], p=[1])
    with pytest.raises(RecordingFormatError, match="lacks arrays"):
        open_recording(tmp_path / "k.npz", (4, 4))
    import scipy.io

    scipy.io.savemat(tmp_path / "m.mat", {"a": np.arange(3)})
    with pytest.raises(RecordingFormatError, match="no variables"):
        open_recording(tmp_path / "m.mat", (4, 4))
    (tmp_path / "bad.es").write_bytes(b"Event Stream\x02\x00\x00\x09")
    with pytest.raises(RecordingFormatError, match="Event Stream"):
        open_recording(tmp_path / "bad.es")


def test_missing_sensor_size(tmp_path):
    (tmp_path / "e.txt").write_text("0.1 1 1 1\n")
    raw = raw_file(tmp_path / "e.raw", "% format EVT3\n% end\n", b"")
    np.save(tmp_path / "e.npy", known_events(3))
    import scipy.io

    scipy.io.savemat(tmp_path / "e.mat", {"x": [1], "y": [1], "ts": [1], "p": [1]})
    for path in (tmp_path / "e.txt", raw, tmp_path / "e.npy", tmp_path / "e.mat"):
        with pytest.raises(MissingSensorSizeError, match="--sensor-size"):
            open_recording(path)
    assert open_recording(raw, (4, 4)).sensor_size == (4, 4)
    assert parse_sensor_size("480x640") == (480, 640)
    for text in ("640", "0x4", "axb"):
        with pytest.raises(RecordingFormatError, match="HEIGHTxWIDTH"):
            parse_sensor_size(text)
    assert split_recording_spec("seq.mat:180x240") == ("seq.mat", (180, 240))
    assert split_recording_spec("/data/cam:2/seq.es") == ("/data/cam:2/seq.es", None)
    assert split_recording_spec("rec.npz") == ("rec.npz", None)
    with pytest.raises(RecordingFormatError, match="HEIGHTxWIDTH"):
        split_recording_spec("seq.mat:0x240")


# ------------------------------------------------------------------ emotive-bag
def run_bag_tool(*argv: str) -> int:
    from emotive_ros.bag_tool import main

    return main([*argv])


def test_convert_events_to_bag_and_export_round_trip(real_data, tmp_path, capsys):
    src = real_data / "atis_car" / "example_data.mat"
    ref, _ = read_events(src, (240, 304))
    bag = tmp_path / "atis"
    assert (
        run_bag_tool("convert", "events", str(src), str(bag), "--sensor-size", "240x304", "--no-progress")
        == 0
    )
    assert run_bag_tool("info", str(bag)) == 0
    assert "/event_camera/events" in capsys.readouterr().out
    out = tmp_path / "atis.npz"
    assert run_bag_tool("export-events", str(bag), str(out), "--no-progress") == 0
    with np.load(out) as z:
        assert z["sensor_size"].tolist() == [240, 304]
        for k in ("x", "y", "t", "p"):
            assert (z[k] == ref[k]).all(), k
    # export-events and info straight from the recording file
    out2 = tmp_path / "direct.h5"
    assert run_bag_tool("export-events", str(src), str(out2), "--sensor-size", "240x304") == 0
    got, size = read_events(out2)
    assert size == (240, 304) and got.tolist() == ref.tolist()
    capsys.readouterr()
    assert run_bag_tool("info", str(src)) == 2  # no sensor size in a .mat
    assert "--sensor-size" in capsys.readouterr().err
    assert run_bag_tool("info", str(src), "--sensor-size", "240x304") == 0
    assert "242040 (" in capsys.readouterr().out


def test_convert_events_raw_evt3_through_the_packet_decoder(tmp_path):
    from msg_adapters.bags import iter_messages, open_bag
    from msg_adapters.events import PacketDecoder

    ev = known_events(2000, seed=5)  # 40 s: 24-bit wraps in the source and in the bag
    path = raw_file(tmp_path / "w.raw", "% format EVT3;height=240;width=320\n% end\n", enc_evt3(ev))
    assert run_bag_tool("convert", "events", str(path), str(tmp_path / "bag"), "--packet-us", "5000") == 0
    dec = PacketDecoder(errors="raise")
    with open_bag(tmp_path / "bag") as reader:
        got = np.concatenate([dec.decode(m.msg) for m in iter_messages(reader, "/event_camera/events")])
    assert got.tolist() == ev.tolist()
    assert dec.stats.time_resets == 0 and dec.stats.wraps == 2
