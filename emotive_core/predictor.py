"""The call a streaming pipeline makes of a model: `predict_window(window, sensor_size, iters, input_scale)`.

No torch here: `WindowPredictor` gives `predict_window` to any class with `Emotive.predict`'s
five-argument `predict` (Emotive, StreamingEmotive, stand-ins), so that signature is unpacked in
one place.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

__all__ = ["EventWindow", "WindowPredictor"]


class EventWindow(Protocol):
    """One window of events as a predictor reads it (`emotive_stream.windows.Window` fits): the
    events of the window `[t_start_us, t_start_us + window_us)` and of the one before (EVENT_DTYPE)."""

    @property
    def events_prev(self) -> np.ndarray: ...
    @property
    def events_curr(self) -> np.ndarray: ...
    @property
    def t_start_us(self) -> int: ...
    @property
    def window_us(self) -> int: ...


class WindowPredictor:
    """`predict_window(window, ...)`, the call of the streaming pipeline, for a class with `predict`."""

    def predict(
        self,
        events_prev: np.ndarray,
        events_curr: np.ndarray,
        sensor_size: tuple[int, int],
        t_start_us: int | None = None,
        window_us: int = 100_000,
        iters: int | None = None,
        input_scale: float = 1.0,
    ) -> Any:
        """The motion of the window `[t_start_us, t_start_us + window_us)` (the subclass's model)."""
        raise NotImplementedError

    def predict_window(
        self,
        window: EventWindow,
        sensor_size: tuple[int, int],
        iters: int | None = None,
        input_scale: float = 1.0,
    ) -> Any:
        """`predict` of one window (its events, start and length) on a sensor of `sensor_size` (H, W)."""
        return self.predict(
            window.events_prev,
            window.events_curr,
            sensor_size,
            t_start_us=window.t_start_us,
            window_us=window.window_us,
            iters=iters,
            input_scale=input_scale,
        )
