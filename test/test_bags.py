"""Bags and `emotive-bag`: reading the real rosbag2 sqlite3 recordings, writing mcap atomically,
event-topic detection, and `export-events` to npz / h5 run as a subprocess."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from emotive_core.events import EVENT_DTYPE
from emotive_core.recordings.evt3_words import encode_evt3
from msg_adapters.bags import (
    BagError,
    TopicInfo,
    find_event_topic,
    iter_messages,
    list_topics,
    open_bag,
    write_mcap,
)
from msg_adapters.events import PacketDecoder
from msg_adapters.images import flow_msg, header
from msg_adapters.typestore import get_typestore

CODECS = "event_camera_codecs"
TOOL = [sys.executable, "-m", "emotive_ros.bag_tool"]


def events(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    e = np.empty(n, dtype=EVENT_DTYPE)
    e["t"] = np.sort(rng.integers(0, 3_000_000, n))
    e["x"], e["y"], e["p"] = rng.integers(0, 640, n), rng.integers(0, 480, n), rng.integers(0, 2, n)
    return e


def write_event_bag(
    path: Path, ev: np.ndarray, *, extra_event_topic: bool = False, n_packets: int = 5
) -> None:
    store = get_typestore()
    Packet = store.types["event_camera_msgs/msg/EventPacket"]
    with write_mcap(path) as w:
        w.add_topic("/cam/events", "event_camera_msgs/msg/EventPacket")
        w.add_topic("/cam/flow", "sensor_msgs/msg/Image")
        if extra_event_topic:
            w.add_topic("/cam2/events", "dvs_msgs/msg/EventArray")
        state = None
        for seq, part in enumerate(np.array_split(ev, n_packets)):
            buf, state = encode_evt3(part, state)
            stamp = 10**18 + seq * 10**6
            msg = Packet(
                header=header(stamp, "cam", "rosbags"),
                height=480,
                width=640,
                seq=seq,
                time_base=0,
                encoding="evt3",
                is_bigendian=False,
                events=buf,
            )
            w.write("/cam/events", stamp, msg)
        w.write("/cam/flow", 10**18, flow_msg(np.zeros((2, 2, 2), np.float32), 10**18, "cam", "rosbags"))


def test_real_bags_topics_and_messages(real_data):
    for name, count in (
        ("test_data_evt3_trigger", 105),
        ("test_data_libcaer_rollover", 201),
        ("test_data_mono_cd", 2),
    ):
        topics = list_topics(real_data / CODECS / name)
        assert len(topics) == 1 and topics[0].name == "/event_camera/events" and topics[0].count == count
        assert find_event_topic(topics) == topics[0]
    with open_bag(real_data / CODECS / "test_data_mono_cd") as reader:
        msgs = list(iter_messages(reader, "/event_camera/events"))
    assert [m.msg.seq for m in msgs] == [0, 1] and msgs[0].timestamp_ns <= msgs[1].timestamp_ns
    assert msgs[0].msg.encoding == "mono"
    with pytest.raises(BagError, match="no such"):
        list_topics(real_data / "nope")


def test_event_topic_detection_errors():
    ev = TopicInfo("/a", "event_camera_msgs/msg/EventPacket", 3)
    dvs = TopicInfo("/b", "dvs_msgs/EventArray", 2)  # ROS 1 name
    img = TopicInfo("/img", "sensor_msgs/msg/Image", 1)
    assert find_event_topic([ev, img]) == ev
    assert find_event_topic([ev, dvs], "/b") == dvs
    with pytest.raises(BagError, match="several event topics.*/a.*/b"):
        find_event_topic([ev, dvs, img])
    with pytest.raises(BagError, match="no event topic.*/img"):
        find_event_topic([img])
    with pytest.raises(BagError, match="not an event message"):
        find_event_topic([ev, img], "/img")
    with pytest.raises(BagError, match="not in the bag"):
        find_event_topic([ev], "/zzz")


def test_mcap_write_read_roundtrip_and_atomicity(tmp_path):
    ev = events(3000)
    bag = tmp_path / "bag"
    write_event_bag(bag, ev, extra_event_topic=True)
    topics = {t.name: t for t in list_topics(bag)}
    assert (
        topics["/cam/events"].count == 5
        and topics["/cam/flow"].count == 1
        and topics["/cam2/events"].count == 0
    )
    dec = PacketDecoder(errors="raise")
    with open_bag(bag) as reader:
        got = np.concatenate([dec.decode(m.msg) for m in iter_messages(reader, "/cam/events")])
    assert np.array_equal(got, ev) and dec.stats.seq_gaps == 0
    with pytest.raises(BagError, match="exists"):
        write_event_bag(bag, ev)
    # a failure while writing leaves neither the target nor a temporary folder behind
    target = tmp_path / "failed"
    with pytest.raises(RuntimeError), write_mcap(target) as w:
        w.add_topic("/x", "sensor_msgs/msg/Image")
        raise RuntimeError("boom")
    assert not target.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bag"]
    with write_mcap(bag, overwrite=True) as w:
        w.add_topic("/only", "sensor_msgs/msg/Image")
    assert [t.name for t in list_topics(bag)] == ["/only"]


def run_tool(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*TOOL, *args], capture_output=True, text=True, timeout=120)


def test_export_events_real_evt3_npz_and_h5(real_data, tmp_path):
    import h5py
    import hdf5plugin  # noqa: F401  (blosc filter for h5py)

    bag = real_data / CODECS / "test_data_evt3_trigger"
    out = tmp_path / "events.npz"
    r = run_tool("export-events", str(bag), str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "82469 (41439 ON, 41030 OFF)" in r.stdout and "triggers=2" in r.stdout
    with np.load(out) as z:
        assert sorted(z.files) == ["p", "sensor_size", "t", "x", "y"]
        x, y, t, p = z["x"], z["y"], z["t"], z["p"]
        assert z["sensor_size"].tolist() == [720, 1280]
    assert x.size == 82_469 and int((p == 1).sum()) == 41_439 and int(t.sum()) * 1000 == 1222326831810000
    r = run_tool("export-events", str(bag), str(out), "--no-progress")
    assert r.returncode == 2 and "exists" in r.stderr
    assert run_tool("export-events", str(bag), str(out), "--no-progress", "--force").returncode == 0

    h5 = tmp_path / "events.h5"
    r = run_tool("export-events", str(bag), str(h5), "--topic", "/event_camera/events", "--no-progress")
    assert r.returncode == 0, r.stderr
    with h5py.File(h5, "r") as f:
        t_off = int(f["t_offset"][()])
        th = f["events/t"][:].astype(np.int64)
        assert np.array_equal(th + t_off, t) and np.array_equal(f["events/x"][:], x)
        assert np.array_equal(f["events/y"][:], y) and np.array_equal(f["events/p"][:], p.astype(np.uint8))
        ms = f["ms_to_idx"][:].astype(np.int64)
    assert ms.size == th[-1] // 1000 + 1
    # independent check of ms_to_idx: first event at or after each millisecond
    k = np.arange(ms.size)
    assert (th[np.minimum(ms, th.size - 1)] >= k * 1000).all()
    assert ((ms == 0) | (th[np.maximum(ms - 1, 0)] < k * 1000)).all()


def test_bag_tool_info_and_errors(real_data, tmp_path):
    r = subprocess.run(
        [
            str(Path(sys.executable).with_name("emotive-bag")),
            "info",
            str(real_data / CODECS / "test_data_libcaer_rollover"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0 and "/event_camera/events" in r.stdout and "201" in r.stdout
    bag = tmp_path / "two"
    write_event_bag(bag, events(100), extra_event_topic=True)
    r = run_tool("export-events", str(bag), str(tmp_path / "e.npz"), "--no-progress")
    assert r.returncode == 2 and "several event topics" in r.stderr
    r = run_tool("export-events", str(bag), str(tmp_path / "e.txt"), "--topic", "/cam/events")
    assert r.returncode == 2 and "suffix" in r.stderr
    r = run_tool(
        "export-events", str(bag), str(tmp_path / "e.npz"), "--topic", "/cam/events", "--no-progress"
    )
    assert r.returncode == 0 and "100 (" in r.stdout
    assert not list(tmp_path.glob(".*partial"))
