"""The call a streaming pipeline makes of a model: `predict_window(window, sensor_size, iters, input_scale)`.

No torch here. A model implements `predict_window` (one window: its events, start and length);
`WindowPredictor` gives it `Emotive.predict`'s five-argument form too, so that signature is
written once (here) and a `Window` is never unpacked into arguments and repacked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

import numpy as np

from emotive_core.events import EVENT_DTYPE

__all__ = ["EventPair", "EventWindow", "WindowPredictor", "predict_made_up_windows"]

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

    def reset(self) -> None:
        """Forget any state carried from window to window (a stateless predictor has none)."""

    def warm_up(
        self, sensor_size: tuple[int, int], window_us: int, iters: int | None = None, input_scale: float = 1.0
    ) -> bool:
        """Pay the one-time costs (graph loading, first calls) for windows of `sensor_size` (H, W) now,
        not on the first real window; True when there were any. Nothing here (False): a model with
        such costs overrides it with `predict_made_up_windows`."""
        return False


def predict_made_up_windows(
    predictor: WindowPredictor[object],
    sensor_size: tuple[int, int],
    window_us: int,
    iters: int | None = None,
    input_scale: float = 1.0,
) -> bool:
    """Predict two made-up consecutive windows of `sensor_size` (H, W) (a streaming predictor's first
    and following-window paths), then `reset` the predictor; True (`warm_up`'s answer)."""
    H, W = sensor_size
    rng = np.random.default_rng(0)
    n = 4096  # a few events per window, spread over the sensor and the window
    parts = []
    for k in range(3):
        ev = np.zeros(n, EVENT_DTYPE)
        ev["x"], ev["y"] = rng.integers(0, W, n), rng.integers(0, H, n)
        ev["t"] = np.sort(rng.integers(0, window_us, n)) + k * window_us
        ev["p"] = rng.integers(0, 2, n)
        parts.append(ev)
    for k in (1, 2):
        window = EventPair(parts[k - 1], parts[k], k * window_us, window_us)
        predictor.predict_window(window, (H, W), iters, input_scale)
    predictor.reset()
    return True
