"""Issue 15 (bag half): `emotive-bag` never loses data, never leaves partial outputs, reads
damaged and unusual bags honestly. Every bag here is made by the test itself."""

from __future__ import annotations

import os
import re
import resource
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from emotive_core.events import EVENT_DTYPE
from emotive_ros.bag_process import process_bag
from emotive_ros.bag_tool import main as bag_main
from emotive_ros.process_options import ProcessError
from emotive_stream.predictors import MeanDisplacementPredictor
from msg_adapters.bags import BagError, iter_messages, list_topics, open_bag, write_mcap
from msg_adapters.images import header
from msg_adapters.mono import encode_mono
from msg_adapters.typestore import get_typestore

TOOL = [sys.executable, "-m", "emotive_ros.bag_tool"]
H, W = 48, 64
TOPIC = "/event_camera/events"


def mono_bag(path: Path, n_packets: int = 40, *, bad_payload: int = 0, events_per_ms: int = 50) -> Path:
    """n 1-ms mono packets of random events; the first `bad_payload` carry an odd byte count."""
    Packet = get_typestore().types["event_camera_msgs/msg/EventPacket"]
    rng = np.random.default_rng(0)
    with write_mcap(path) as w:
        w.add_topic(TOPIC, "event_camera_msgs/msg/EventPacket")
        for k in range(n_packets):
            ev = np.zeros(events_per_ms, EVENT_DTYPE)
            ev["t"] = 1_000_000 + k * 1000 + np.sort(rng.integers(0, 1000, events_per_ms))
            ev["x"], ev["y"] = rng.integers(0, W, events_per_ms), rng.integers(0, H, events_per_ms)
            ev["p"] = rng.integers(0, 2, events_per_ms)
            data, base = encode_mono(ev)
            if k < bad_payload:
                data = data[:-3]
            stamp = 10**18 + k * 10**6
            msg = Packet(
                header=header(stamp, "cam", "rosbags"),
                height=H,
                width=W,
                seq=k,
                time_base=base,
                encoding="mono",
                is_bigendian=False,
                events=np.asarray(data, np.uint8),
            )
            w.write(TOPIC, stamp, msg)
    return path


def _process(inp: Path, out: Path, **kw: object) -> object:
    from emotive_stream.pipeline import PipelineConfig

    cfg = PipelineConfig(window_us=5000)
    return process_bag(
        inp, out, cfg, predictor=MeanDisplacementPredictor(), progress=False, report=False, **kw
    )


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".partial" in p.name)


# -------------------------------------------------------------- 1. any exception per message
def test_process_mono_time_base_2_63_is_dropped_not_fatal(tmp_path: Path) -> None:
    bag = mono_bag(tmp_path / "in")
    Packet = get_typestore().types["event_camera_msgs/msg/EventPacket"]
    with write_mcap(tmp_path / "in2") as w, open_bag(bag) as r:
        w.add_topic(TOPIC, "event_camera_msgs/msg/EventPacket")
        for k, m in enumerate(iter_messages(r, TOPIC)):
            msg = m.msg
            if k == 20:
                msg = Packet(
                    **{**{f: getattr(msg, f) for f in msg.__dataclass_fields__}, "time_base": 1 << 63}
                )
            w.write(TOPIC, m.timestamp_ns, msg)
    s = _process(tmp_path / "in2", tmp_path / "out")
    assert s.messages == 40 and s.windows > 0


# -------------------------------------------------------------- 2. --force IN IN
def test_process_force_in_in_refuses_and_keeps_the_input(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    bag = mono_bag(tmp_path / "in")
    files = sorted(p.name for p in bag.iterdir())
    assert bag_main(["process", str(bag), str(bag), "--force", "--no-progress"]) == 2
    assert "is the input" in capsys.readouterr().err
    assert bag_main(["process", str(bag), str(bag / "sub"), "--force", "--no-progress"]) == 2
    assert sorted(p.name for p in bag.iterdir()) == files
    assert list_topics(bag)[0].count == 40


def test_replacing_an_output_never_leaves_neither(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The old bag was deleted before the new one was renamed in: a failing rename lost both."""
    out = mono_bag(tmp_path / "out", n_packets=3)
    real_replace = os.replace

    def flaky_replace(a: object, b: object) -> None:
        if Path(str(b)) == out:
            raise OSError(5, "simulated rename failure")
        real_replace(a, b)  # type: ignore[arg-type]

    monkeypatch.setattr(os, "replace", flaky_replace)
    try:
        with write_mcap(out, overwrite=True) as w:
            w.add_topic("/x", "sensor_msgs/msg/Image")
    except OSError:
        pass
    monkeypatch.undo()
    topics = {t.name: t.count for t in list_topics(out)}
    assert topics in ({TOPIC: 3}, {"/x": 0}), topics  # the old or the new, never neither
    assert _leftovers(tmp_path) == []


# -------------------------------------------------------------- 3. signals, stale partials
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_sighup_during_process_remove_partials(tmp_path: Path, sig: signal.Signals) -> None:
    bag = mono_bag(tmp_path / "in", n_packets=3000, events_per_ms=20)
    out = tmp_path / "o" / "out"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    proc = subprocess.Popen(
        [*TOOL, "process", str(bag), str(out), "--no-progress", "--window-ms", "1", "--iterations", "1"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (out.parent.is_dir() and _leftovers(out.parent)):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    assert _leftovers(out.parent), "the run never started writing"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert err.strip().splitlines()[-1].endswith("partial outputs removed"), err
    assert "Traceback" not in err
    assert _leftovers(out.parent) == [] and not out.exists()


def test_stale_partial_from_a_killed_run_is_removed_next_run(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    bag = mono_bag(tmp_path / "in", n_packets=5)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".out.{dead.pid}.abc123.partial"
    (stale / "out").mkdir(parents=True)
    (stale / "out" / "big.mcap").write_bytes(b"x" * 1000)
    _process(bag, tmp_path / "out")
    assert not stale.exists()
    assert "killed run" in capsys.readouterr().err
    assert _leftovers(tmp_path) == []


# -------------------------------------------------------------- 4. disk full / read-only
def _limit_file_size() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes past the limit fail with EFBIG instead
    resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))


@pytest.mark.parametrize("target", ["process", "export.h5", "export.npz"])
def test_disk_full_one_line_error_nothing_left(tmp_path: Path, target: str) -> None:
    """ENOSPC stand-in: a 20 kB file-size rlimit (EFBIG on write), in a subprocess."""
    bag = mono_bag(tmp_path / "in", n_packets=200)
    outdir = tmp_path / "o"
    outdir.mkdir()
    if target == "process":
        args = ["process", str(bag), str(outdir / "out"), "--no-progress", "--window-ms", "2"]
        args += ["--checkpoint", "", "--iterations", "1"]
    else:
        args = ["export-events", str(bag), str(outdir / ("ev" + Path(target).suffix)), "--no-progress"]
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]), PYTHONDONTWRITEBYTECODE="1")
    res = subprocess.run(
        [*TOOL, *args], env=env, capture_output=True, text=True, preexec_fn=_limit_file_size, timeout=300
    )
    err_lines = [ln for ln in res.stderr.strip().splitlines() if "error" in ln]
    assert res.returncode == 1, res.stderr
    assert res.returncode != -signal.SIGSEGV
    assert len(err_lines) == 1 and "File too large" in err_lines[0], res.stderr
    assert "Traceback" not in res.stderr
    assert list(outdir.iterdir()) == []


@pytest.mark.parametrize("name", ["ev.h5", "ev.npz"])
def test_disk_full_enospc_on_a_small_tmpfs(tmp_path: Path, name: str) -> None:
    """A real full disk (ENOSPC): a 64 kB tmpfs, as root; `.h5` segfaulted at exit on bfdb477."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    bag = mono_bag(tmp_path / "in", n_packets=200, events_per_ms=500)  # 100k events: ~1 MB
    small = tmp_path / "small"
    small.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(small)]).returncode:
        pytest.skip("no tmpfs can be mounted")
    try:
        env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
        res = subprocess.run(
            [*TOOL, "export-events", str(bag), str(small / name), "--no-progress"],
            env=env, capture_output=True, text=True, timeout=300,
        )
        err_lines = [ln for ln in res.stderr.strip().splitlines() if "error" in ln]
        assert res.returncode == 1, res.stderr
        assert len(err_lines) == 1 and "No space left on device" in err_lines[0], res.stderr
        assert "Traceback" not in res.stderr
        assert list(small.iterdir()) == []
    finally:
        subprocess.run(["umount", str(small)], check=True)


@pytest.fixture
def read_only_dir(tmp_path: Path) -> Iterator[Path]:
    """A folder nobody may write into: a read-only tmpfs as root (root ignores mode bits), else 0o555."""
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() == 0:
        if subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)]).returncode:
            pytest.skip("root, and no read-only tmpfs can be mounted")
        try:
            yield ro
        finally:
            subprocess.run(["umount", str(ro)], check=True)
    else:
        ro.chmod(0o555)
        try:
            yield ro
        finally:
            ro.chmod(0o755)


@pytest.mark.parametrize("name", ["ev.h5", "ev.npz"])
def test_read_only_output_one_line_error(
    tmp_path: Path, read_only_dir: Path, name: str, capsys: pytest.CaptureFixture
) -> None:
    bag = mono_bag(tmp_path / "in", n_packets=5)
    assert bag_main(["export-events", str(bag), str(read_only_dir / name), "--no-progress"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ("Read-only file system" in err[0] or "Permission denied" in err[0]), err
    assert list(read_only_dir.iterdir()) == []


# -------------------------------------------------------------- 11. one-line OSError / Ctrl-C
def test_bag_tool_oserror_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    bag = mono_bag(tmp_path / "in", n_packets=5)
    (tmp_path / "ev.npz").mkdir()  # a folder where the output file should go
    rc = bag_main(["export-events", str(bag), str(tmp_path / "ev.npz"), "--force", "--no-progress"])
    assert rc == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("emotive-bag export-events: error:"), err
    assert "folder is in the way" in err[0]
    assert (tmp_path / "ev.npz").is_dir() and _leftovers(tmp_path) == []


def test_bag_tool_keyboard_interrupt_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    import emotive_ros.bag_tool as tool

    def interrupted(*a: object, **k: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(tool, "run_info", interrupted)
    monkeypatch.setattr(tool, "SUBCOMMANDS", [tool.add_info])
    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)  # main replaces it once interrupted
    assert tool.main(["info", str(tmp_path)]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["emotive-bag info: interrupted (SIGINT); partial outputs removed"]


def _interrupted_info(tmp_path: Path, work: str) -> subprocess.CompletedProcess:
    """`emotive-bag info` in a subprocess whose subcommand is `work(*a, **k)`, defined in `work`."""
    script = "import os, signal, sys, time\nimport emotive_ros.bag_tool as tool\n" + work + """
tool.run_info = work
tool.SUBCOMMANDS = [tool.add_info]
sys.exit(tool.main(["info", sys.argv[1]]))
"""
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    return subprocess.run(
        [sys.executable, "-c", script, str(tmp_path)], env=env, capture_output=True, text=True, timeout=60
    )


HUP_LINE = "emotive-bag info: interrupted (SIGHUP); partial outputs removed"


def test_a_signal_swallowed_by_a_finaliser_is_delivered_again(tmp_path: Path) -> None:
    """A handler that runs inside a __del__ or a ctypes callback (llvmlite's, while numba compiles)
    raises into an unraisable context: without a second delivery the run ignored SIGHUP."""
    res = _interrupted_info(tmp_path, """
class Victim:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGHUP)
        for _ in range(1000):  # the handler runs here, inside the finaliser
            pass
def work(*a, **k):
    Victim()
    for _ in range(500):  # 5 s of work the signal must stop
        time.sleep(0.01)
    return 0
""")
    assert res.returncode == 128 + signal.SIGHUP, res.stderr
    assert res.stderr.strip().splitlines() == [HUP_LINE]


def test_interrupt_inside_a_constructor_still_ends_on_the_one_line(tmp_path: Path) -> None:
    """A signal inside llvmlite's constructors leaves objects whose __del__ fails at exit; that
    noise must not follow the one line (it did: a flaky SIGHUP test on a cold numba cache)."""
    res = _interrupted_info(tmp_path, """
kept = []
class HalfBuilt:  # like llvmlite's ObjectRef: __del__ needs what __init__ never set
    def __init__(self):
        kept.append(self)
        raise tool.interrupts.Terminated(signal.SIGHUP)
    def __del__(self):
        self._ptr.close()
def work(*a, **k):
    HalfBuilt()
""")
    assert res.returncode == 128 + signal.SIGHUP, res.stderr
    assert res.stderr.strip().splitlines() == [HUP_LINE]


# -------------------------------------------------------------- 8. undecodable bags, CRC
def test_bag_where_most_messages_fail_to_decode_is_an_error(tmp_path: Path) -> None:
    bag = mono_bag(tmp_path / "in", n_packets=20, bad_payload=15)
    with pytest.raises(ProcessError, match="15 of 20 event messages"):
        _process(bag, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    with pytest.raises(BagError, match="15 of 20 event messages"):
        from emotive_ros.bag_tool import export_events

        export_events(bag, tmp_path / "ev.npz", progress=False)
    assert not (tmp_path / "ev.npz").exists()


def test_redefined_schema_leaving_unread_bytes_is_an_error(tmp_path: Path) -> None:
    """A bag whose EventPacket schema lacks fields: rosbags leaves bytes unread -> counted, error."""
    bag = mono_bag(tmp_path / "in", n_packets=10)
    mcap_file = next(bag.glob("*.mcap"))
    _rewrite_schema(mcap_file, "event_camera_msgs/msg/EventPacket", "ros2msg", b"uint32 height\n")
    meta = bag / "metadata.yaml"  # no type hash (older rosbag2), so only the data can tell
    meta.write_text(
        re.sub(r"type_description_hash:\s*RIHS01_\w+", "type_description_hash: ''", meta.read_text())
    )
    with pytest.raises(ProcessError, match="10 of 10 event messages"):
        _process(bag, tmp_path / "out")


def test_mcap_chunk_crc_failure_is_reported(tmp_path: Path) -> None:
    bag = mono_bag(tmp_path / "in", n_packets=20)
    f = next(bag.glob("*.mcap"))
    _rewrite_schema(f, "", "", b"")  # the mcap library writes chunk CRCs (as ros2 bag record does)
    data = bytearray(f.read_bytes())
    data[len(data) // 3] ^= 0xFF  # inside the (only) chunk
    f.write_bytes(bytes(data))
    with pytest.raises(BagError, match="corrupt"):
        _process(bag, tmp_path / "out")


# -------------------------------------------------------------- 10. ros2idl, storage_identifier
IDL_EVENT_PACKET = b"""// generated from rosidl_adapter/resource/msg.idl.em
// with input from event_camera_msgs/msg/EventPacket.msg
// generated code does not contain a copyright notice

#include "std_msgs/msg/Header.idl"

module event_camera_msgs {
  module msg {
    @verbatim (language="comment", text=
      "A packet of events")
    struct EventPacket {
      std_msgs::msg::Header header;
      uint32 height;
      uint32 width;
      uint64 seq;
      uint64 time_base;
      string encoding;
      boolean is_bigendian;
      sequence<uint8> events;
    };
  };
};
"""


def _rewrite_schema(mcap_file: Path, name: str, encoding: str, data: bytes) -> None:
    """Copy an mcap file with the schema `name` replaced (what `ros2 bag record` would write)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    tmp = mcap_file.with_suffix(".tmp")
    with open(mcap_file, "rb") as fin, open(tmp, "wb") as fout:
        reader = make_reader(fin)
        writer = Writer(fout)
        writer.start(profile="ros2", library="test")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages():
            if channel.id not in channels:
                if schema.id not in schemas:
                    if schema.name == name:
                        schemas[schema.id] = writer.register_schema(name, encoding, data)
                    else:
                        schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id], channel.metadata
                )
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    tmp.replace(mcap_file)


def test_ros2idl_mcap_schema_from_ros2_bag_record_is_read(tmp_path: Path) -> None:
    bag = mono_bag(tmp_path / "in", n_packets=40)
    want = _process(bag, tmp_path / "out0").windows
    _rewrite_schema(
        next(bag.glob("*.mcap")), "event_camera_msgs/msg/EventPacket", "ros2idl", IDL_EVENT_PACKET
    )
    s = _process(bag, tmp_path / "out")
    assert want > 0 and (s.messages, s.bad_messages, s.windows) == (40, 0, want)


@pytest.mark.parametrize("rename", [False, True], ids=["suffix", "magic"])
def test_empty_storage_identifier_storage_from_file(tmp_path: Path, rename: bool) -> None:
    bag = mono_bag(tmp_path / "in", n_packets=10)
    meta = bag / "metadata.yaml"
    text = meta.read_text().replace("storage_identifier: mcap", "storage_identifier: ''")
    if rename:
        f = next(bag.glob("*.mcap"))
        f.rename(bag / "in_0")
        text = text.replace(f.name, "in_0")
    assert "storage_identifier: ''" in text
    meta.write_text(text)
    assert [(t.name, t.count) for t in list_topics(bag)] == [(TOPIC, 10)]


# -------------------------------------------------------------- 9. bounded GT matching, streaming export
def test_gt_evaluator_bounded_when_gt_stamps_never_match() -> None:
    from emotive_stream.gt_matching import GtEvaluator

    ev = GtEvaluator(tolerance_us=10_000)
    flow, mid = np.zeros((2, 4, 5), np.float32), np.ones((4, 5), np.float32)
    for k in range(500):
        t = 10**18 + k * 100_000_000
        ev.add_gt("flow", t + 50_000_000, flow)  # always 50 ms off: never within 10 ms
        ev.add_prediction(t, 100_000, flow, mid)
    assert len(ev.pending) <= 32 and len(ev.gt["flow"]) <= 32
    rep = ev.report()
    assert rep["matched"] == 0 and rep["unmatched_predictions"] == 500


def test_export_events_streams_instead_of_holding_the_recording(tmp_path: Path) -> None:
    import tracemalloc

    from emotive_ros.bag_tool import export_events

    bag = mono_bag(tmp_path / "in", n_packets=100, events_per_ms=10_000)  # 1 M events, 13 MB decoded
    for suffix in (".npz", ".h5"):
        tracemalloc.start()
        s = export_events(bag, tmp_path / f"ev{suffix}", progress=False)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert s["events"] == 1_000_000
        assert peak < 8_000_000, f"{suffix}: peak {peak / 1e6:.1f} MB"  # decoded events: 13 MB
    got = np.load(tmp_path / "ev.npz")
    ref = np.concatenate([np.frombuffer(bytes(m.msg.events), "<u8") for m in _msgs(bag)])
    assert (got["x"] == ((ref >> np.uint64(32)) & np.uint64(0xFFFF))).all()
    assert got["t"].size == 1_000_000 and (np.diff(got["t"]) >= 0).all()
    import h5py
    import hdf5plugin  # noqa: F401

    with h5py.File(tmp_path / "ev.h5") as f:
        t = f["events/t"][:].astype(np.int64) + int(f["t_offset"][()])
        assert (t == got["t"]).all() and (f["events/x"][:] == got["x"]).all()
        ms = f["ms_to_idx"][:]
        rel = t - int(f["t_offset"][()])
        assert (ms == np.searchsorted(rel, np.arange(ms.size) * 1000, side="left")).all()


def _msgs(bag: Path) -> list:
    with open_bag(bag) as r:
        return list(iter_messages(r, TOPIC))


# -------------------------------------------------------------- 6. --sensor-width / --sensor-height
def test_process_sensor_size_above_limit_needs_override(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    Packet = get_typestore().types["event_camera_msgs/msg/EventPacket"]
    bag = mono_bag(tmp_path / "in", n_packets=30)
    with write_mcap(tmp_path / "big") as w:
        w.add_topic(TOPIC, "event_camera_msgs/msg/EventPacket")
        for m in _msgs(bag):
            fields = {f: getattr(m.msg, f) for f in m.msg.__dataclass_fields__}
            w.write(TOPIC, m.timestamp_ns, Packet(**{**fields, "height": 8000, "width": 8000}))
    args = ["process", str(tmp_path / "big"), "--no-progress", "--window-ms", "5", "--iterations", "1"]
    assert bag_main([*args[:2], str(tmp_path / "o1"), *args[2:]]) == 2
    assert "8000x8000" in capsys.readouterr().err and not (tmp_path / "o1").exists()
    size = ["--sensor-height", str(H), "--sensor-width", str(W)]
    assert bag_main([*args[:2], str(tmp_path / "o2"), *args[2:], *size]) == 0
    assert list_topics(tmp_path / "o2")[0].count > 0
