"""The one sample type that every dataset loader yields, and the dataset error type."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TypedDict

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_core.events import EVENT_DTYPE, check_xy


class DatasetError(EmotiveError):
    """A dataset file is missing, corrupt or inconsistent; the message names the file."""


def _check_map(name: str, arr: object, shape: tuple[int, ...], kind: str) -> np.ndarray:
    if not isinstance(arr, np.ndarray):
        raise DatasetError(f"Sample.{name}: expected a numpy array, got {type(arr).__name__}")
    if arr.shape != shape:
        raise DatasetError(f"Sample.{name}: expected shape {shape}, got {arr.shape}")
    if arr.dtype.kind != kind:
        raise DatasetError(f"Sample.{name}: expected dtype kind '{kind}', got {arr.dtype}")
    return arr


class WindowLabels(TypedDict):
    """The labels of one window, named, shaped and in the units of `Sample`'s fields: what a
    synthetic scene computes and a CarlaEvent3D label file holds (all of them)."""

    flow: np.ndarray
    flow_valid: np.ndarray
    flow_at: dict[float, tuple[np.ndarray, np.ndarray]]
    mid: np.ndarray
    mid_valid: np.ndarray
    depth: np.ndarray
    instance: np.ndarray


@dataclass
class Sample:
    """Two adjacent event windows and the ground truth of the second one.

    events_prev: EVENT_DTYPE events with t in [t_start_us - window_us, t_start_us).
    events_curr: EVENT_DTYPE events with t in [t_start_us, t_start_us + window_us).
    sensor_size: (H, W).
    flow: float32 [2, H, W], (u, v) pixels from t_start_us to t_start_us + window_us.
    flow_valid: bool [H, W].
    flow_at: {tau: (flow float32 [2, H, W], valid bool [H, W])}, intermediate times tau in (0, 1).
    mid: float32 [H, W] motion in depth Z1 / Z0 of the point seen at t_start_us, or None.
    mid_valid: bool [H, W] or None (None exactly when mid is None).
    depth: float32 [H, W] z-depth in metres at t_start_us, or None.
    K: float64 [3, 3] pinhole intrinsics (pixels), or None.
    instance: int32 [H, W] instance ids (0 = static background), or None.
    condition: scene condition label ("day", "night", ...; "" if unknown).
    xy_prev / xy_curr: optional float32 [N, 2] rectified (x, y) of the events (DSEC sub-pixel).
    """

    events_prev: np.ndarray
    events_curr: np.ndarray
    sensor_size: tuple[int, int]
    t_start_us: int
    window_us: int
    flow: np.ndarray
    flow_valid: np.ndarray
    flow_at: dict[float, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    mid: np.ndarray | None = None
    mid_valid: np.ndarray | None = None
    depth: np.ndarray | None = None
    K: np.ndarray | None = None
    instance: np.ndarray | None = None
    condition: str = ""
    sequence: str = ""
    index: int = 0
    xy_prev: np.ndarray | None = None
    xy_curr: np.ndarray | None = None

    def check(self) -> Sample:
        """Validate shapes, dtypes and the event windows; return self or raise DatasetError."""
        h, w = (int(v) for v in self.sensor_size)
        t0, dt = int(self.t_start_us), int(self.window_us)
        if dt <= 0:
            raise DatasetError(f"Sample.window_us: must be positive, got {dt}")
        for name, ev, lo, hi in (
            ("events_prev", self.events_prev, t0 - dt, t0),
            ("events_curr", self.events_curr, t0, t0 + dt),
        ):
            if not isinstance(ev, np.ndarray) or ev.dtype != EVENT_DTYPE:
                raise DatasetError(f"Sample.{name}: expected an EVENT_DTYPE array")
            if ev.size and (int(ev["t"].min()) < lo or int(ev["t"].max()) >= hi):
                raise DatasetError(f"Sample.{name}: event times outside [{lo}, {hi}) us")
            if ev.size and (int(ev["x"].max()) >= w or int(ev["y"].max()) >= h):
                raise DatasetError(f"Sample.{name}: event coordinates outside the sensor (H, W) = ({h}, {w})")
        for name, xy, ev in (
            ("xy_prev", self.xy_prev, self.events_prev),
            ("xy_curr", self.xy_curr, self.events_curr),
        ):
            if xy is not None:
                try:
                    check_xy(xy, ev.size)
                except EmotiveError as err:
                    raise DatasetError(f"Sample.{name}: {err}") from None
        _check_map("flow", self.flow, (2, h, w), "f")
        _check_map("flow_valid", self.flow_valid, (h, w), "b")
        for tau, (f, v) in self.flow_at.items():
            if not 0.0 < float(tau) < 1.0:
                raise DatasetError(f"Sample.flow_at: tau {tau} outside (0, 1)")
            _check_map(f"flow_at[{tau}]", f, (2, h, w), "f")
            _check_map(f"flow_at[{tau}] valid", v, (h, w), "b")
        if (self.mid is None) != (self.mid_valid is None):
            raise DatasetError("Sample.mid and Sample.mid_valid must both be set or both be None")
        if self.mid is not None:
            _check_map("mid", self.mid, (h, w), "f")
            _check_map("mid_valid", self.mid_valid, (h, w), "b")
        if self.depth is not None:
            _check_map("depth", self.depth, (h, w), "f")
        if self.instance is not None:
            _check_map("instance", self.instance, (h, w), "i")
        if self.K is not None:
            _check_map("K", self.K, (3, 3), "f")
        return self
