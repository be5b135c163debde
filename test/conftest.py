"""Shared test set-up: DDS stays on the loopback, each test process gets its own domain."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from emotive_ros.dds import apply_loopback

# Must be set before any rclpy.init(): no DDS traffic may leave the loopback. The Fast DDS
# profile binds and sends on 127.0.0.1 only (emotive_ros/dds.py; ROS_AUTOMATIC_DISCOVERY_RANGE
# =LOCALHOST alone still binds every interface); subprocesses inherit it.
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))  # parallel runs never meet
apply_loopback(domain_id=int(os.environ["ROS_DOMAIN_ID"]))
# One compute thread per test process (and its subprocesses): on 2 shared cores torch's
# default of one thread per core oversubscribes and runs many times slower.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
REAL_DATA = SHARED / "data" / "real"


@pytest.fixture
def ros_context() -> Iterator[object]:
    """An isolated rclpy Context, initialised for one test and shut down after it."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)


@pytest.fixture(scope="session")
def real_data() -> Path:
    """`../shared/data/real`; tests that need it skip only if the checkout has no shared/."""
    if not REAL_DATA.is_dir():
        pytest.skip(f"no real recordings at {REAL_DATA}")
    return REAL_DATA


@pytest.fixture(scope="module")
def require_numba() -> None:
    """Skip unless the numba kernels of the representations are in use."""
    from emotive_core.representations import backend

    if backend() != "numba":
        pytest.skip("numba path off (EMOTIVE_NO_NUMBA) or numba unavailable")
