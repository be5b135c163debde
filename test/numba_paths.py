"""Helpers of the tests that cross-check the numba kernels against their numpy fallback: the
numpy path inside a block (`emotive_core.numba_kernels.numpy_path`) and small random windows."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from emotive_core.events import make_events
from emotive_core.numba_kernels import numpy_path

__all__ = ["numpy_path", "random_windows"]


@st.composite
def random_windows(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, tuple[int, int], int, int]:
    """Small random windows: events (any order, window ends included), rectified xy with some
    off the sensor; (events, xy [N, 2], (H, W), t_start, t_end)."""
    height, width = draw(st.integers(1, 6)), draw(st.integers(1, 7))
    t0 = draw(st.sampled_from([0, -40_000, 3, 7, 1_600_000_000_000_000]))
    span = draw(st.integers(1, 10**6))
    n = draw(st.integers(0, 50))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    t = rng.integers(t0, t0 + span + 1, n)
    if n >= 2:
        t[:2] = [t0, t0 + span]
    ev = make_events(rng.integers(0, width, n), rng.integers(0, height, n), t, rng.integers(0, 2, n))
    xy = np.stack([rng.uniform(-1.5, width + 0.5, n), rng.uniform(-1.5, height + 0.5, n)], axis=1)
    xy[: n // 4] = np.round(xy[: n // 4])  # integer and exact -1 / W border cases
    return ev, xy, (height, width), t0, t0 + span
