"""Issue 15 point 13: what the tests start binds UDP on the loopback only.

A node and a bag player run as two processes with the test environment (conftest.py:
`emotive_ros.dds.loopback_env`); their UDP sockets are read from /proc/net/udp{,6} through
the socket inodes of /proc/PID/fd. Any bound address other than 127.0.0.1 / ::1 fails.
"""

from __future__ import annotations

import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros

LOOPBACK = {"127.0.0.1", "::1"}


def udp_binds(pid: int) -> list[tuple[str, int]]:
    """(local address, port) of every UDP socket that process `pid` holds."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    out = []
    for table, family in (("/proc/net/udp", socket.AF_INET), ("/proc/net/udp6", socket.AF_INET6)):
        if not os.path.exists(table):
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            cols = line.split()
            if cols[9] not in inodes:
                continue
            hex_addr, hex_port = cols[1].split(":")
            raw = bytes.fromhex(hex_addr)
            if family == socket.AF_INET:
                addr = socket.inet_ntop(family, struct.pack("<I", int(hex_addr, 16)))
            else:  # four little-endian 32-bit words
                addr = socket.inet_ntop(family, b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4)))
            out.append((addr, int(hex_port, 16)))
    return out


def test_udp_binds_reader_decodes_the_kernel_table() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as t:
            t.bind(("0.0.0.0", 0))
            got = udp_binds(os.getpid())
            assert ("127.0.0.1", s.getsockname()[1]) in got and ("0.0.0.0", t.getsockname()[1]) in got


def _bag(path: Path) -> Path:
    from emotive_core.events import EVENT_DTYPE
    from msg_adapters.bags import write_mcap
    from msg_adapters.images import header
    from msg_adapters.mono import encode_mono
    from msg_adapters.typestore import get_typestore

    Packet = get_typestore().types["event_camera_msgs/msg/EventPacket"]
    with write_mcap(path) as w:
        w.add_topic("/event_camera/events", "event_camera_msgs/msg/EventPacket")
        for k in range(2000):
            ev = np.zeros(8, EVENT_DTYPE)
            ev["t"] = 1_000_000 + k * 1000 + np.arange(8)
            ev["x"], ev["y"] = 3, np.arange(8)
            data, base = encode_mono(ev)
            stamp = 10**18 + k * 10**6
            w.write(
                "/event_camera/events",
                stamp,
                Packet(
                    header=header(stamp, "cam", "rosbags"),
                    height=16,
                    width=16,
                    seq=k,
                    time_base=base,
                    encoding="mono",
                    is_bigendian=False,
                    events=data,
                ),
            )
    return path


def test_node_and_player_bind_loopback_only(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "bag")
    from emotive_ros.dds import loopback_env

    env = loopback_env(domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    env.update(PYTHONUNBUFFERED="1", PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    log_node, log_play = tmp_path / "node.log", tmp_path / "play.log"
    with open(log_node, "w") as ln, open(log_play, "w") as lp:
        node = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "emotive_ros.node",
                "--ros-args",
                "-r",
                "__ns:=/event_camera",
                "-p",
                "device:=cpu",
            ],
            env=env,
            stdout=ln,
            stderr=subprocess.STDOUT,
        )
        play = subprocess.Popen(
            [sys.executable, "-m", "emotive_ros.bag_tool", "play", str(bag), "--loop", "0"],
            env=env,
            stdout=lp,
            stderr=subprocess.STDOUT,
        )
        try:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and "subscribed to" not in log_node.read_text():
                assert node.poll() is None and play.poll() is None, (
                    log_node.read_text() + log_play.read_text()
                )
                time.sleep(0.2)
            # the node found the player's topic in the graph: discovery works on the loopback
            assert "subscribed to" in log_node.read_text(), log_node.read_text()
            binds = {"node": udp_binds(node.pid), "player": udp_binds(play.pid)}
        finally:
            for p in (play, node):
                p.send_signal(signal.SIGINT)
            for p in (play, node):
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    for who, socks in binds.items():
        assert socks, f"{who}: no UDP socket found (the check would prove nothing)"
        wide = [s for s in socks if s[0] not in LOOPBACK]
        assert not wide, f"{who} binds outside the loopback: {wide} (all: {socks})"
