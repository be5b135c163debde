"""The call a streaming pipeline makes of a model: `predict_window(window, sensor_size, iters, input_scale)`.

No torch here. A model implements `predict_window` (one window: its events, start and length);
`WindowPredictor` gives it `Emotive.predict`'s five-argument form too, so that signature is
written once (here) and a `Window` is never unpacked into arguments and repacked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

import numpy as np

__all__ = ["EventPair", "EventWindow", "WindowPredictor"]

MotionT = TypeVar("MotionT", covariant=True)


class EventWindow(Protocol):
    """One window of events as a predictor reads it (`emotive_stream.windows.Window` fits): the
    events (EVENT_DTYPE) of `[t_start_us, t_start_us + window_us)` and of the window before it.
    `t_start_us` None: the first event of `events_curr` (0 when there is none)."""

    @property
    def events_prev(self) -> np.ndarray: ...
    @property
    def events_curr(self) -> np.ndarray: ...
    @property
    def t_start_us(self) -> int | None: ...
    @property
    def window_us(self) -> int: ...


@dataclass(frozen=True)
class EventPair:
    """An `EventWindow` from plain arguments (what `WindowPredictor.predict` passes on)."""

    events_prev: np.ndarray
    events_curr: np.ndarray
    t_start_us: int | None = None
    window_us: int = 100_000


class WindowPredictor(Generic[MotionT]):
    """A model of `predict_window`; `predict` is the same call with the window's parts as arguments."""

    def predict_window(
        self,
        window: EventWindow,
        sensor_size: tuple[int, int],
        iters: int | None = None,
        input_scale: float = 1.0,
    ) -> MotionT:
        """The motion of `window` on a sensor of `sensor_size` (H, W): `iters` GRU iterations (None:
        the model's default), the network run on event coordinates scaled by `input_scale` in (0, 1]."""
        raise NotImplementedError

    def predict(
        self,
        events_prev: np.ndarray,
        events_curr: np.ndarray,
        sensor_size: tuple[int, int],
        t_start_us: int | None = None,
        window_us: int = 100_000,
        iters: int | None = None,
        input_scale: float = 1.0,
    ) -> MotionT:
        """3D motion of the window `[t0, t0 + window_us)` given the events of it and of the one before
        (`predict_window` of that window); t_start_us (t0) defaults to the first event of `events_curr`."""
        window = EventPair(events_prev, events_curr, t_start_us, window_us)
        return self.predict_window(window, sensor_size, iters, input_scale)
