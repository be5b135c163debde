"""Loopback-only DDS for what the package starts itself (tests, `make demo`, benches).

`loopback_env()` returns the environment that pins Fast DDS to 127.0.0.1: the XML profile
`fastdds_loopback.xml` (UDPv4 with an interface allow-list of 127.0.0.1, no shared memory,
no multicast, unicast discovery to 127.0.0.1) as the default participant profile, the Fast
DDS RMW, and `ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT` so that the profile decides
(with `LOCALHOST`, rmw_fastrtps opens extra send sockets on every interface). A node run
by hand does not call this and keeps ROS's normal behaviour.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from importlib import resources
from pathlib import Path

__all__ = ["LOOPBACK_PROFILE", "apply_loopback", "loopback_env"]

#: The Fast DDS XML profile (package data).
LOOPBACK_PROFILE = Path(str(resources.files("emotive_ros") / "fastdds_loopback.xml"))


def loopback_env(base: Mapping[str, str] | None = None, *, domain_id: int | None = None) -> dict[str, str]:
    """`base` (default: os.environ) with the loopback-only DDS settings; never inherits a wider
    range or other peers from `base`. `domain_id` sets ROS_DOMAIN_ID."""
    env = dict(os.environ if base is None else base)
    env.update(
        FASTDDS_DEFAULT_PROFILES_FILE=str(LOOPBACK_PROFILE),
        FASTRTPS_DEFAULT_PROFILES_FILE=str(LOOPBACK_PROFILE),  # the Fast DDS 2.x name
        RMW_IMPLEMENTATION="rmw_fastrtps_cpp",
        ROS_AUTOMATIC_DISCOVERY_RANGE="SYSTEM_DEFAULT",
    )
    for key in ("ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY"):
        env.pop(key, None)
    env.pop("RMW_FASTRTPS_USE_QOS_FROM_XML", None)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    return env


def apply_loopback(domain_id: int | None = None) -> None:
    """Set the loopback-only settings in this process (before any rclpy.init)."""
    env = loopback_env(domain_id=domain_id)
    os.environ.update(env)
    for key in set(os.environ) - set(env):
        del os.environ[key]
