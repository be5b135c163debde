"""Sensor pixels -> the network's input grid at an input scale: one integer table per axis.

The one rule for scaled event coordinates (`input_scale` < 1): pixel `c` of the sensor goes to
`floor(c * scale)` on a grid of `ceil(n * scale)` pixels, clamped to it (a coordinate past the sensor
lands on the grid's last pixel). The representation kernels read the tables while they scatter the
sensor's events, so no scaled copy of the events is built (`accumulate(..., grid=...)`); the numpy
path applies the same tables to a copy (`GridMap.apply`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from emotive_core.errors import EmotiveError

__all__ = ["COORD_RANGE", "GridMap", "GridMapError", "grid_map", "on_grid"]

#: Event coordinates are uint16: every table has an entry for each of their values.
COORD_RANGE = 1 << 16


class GridMapError(EmotiveError):
    """A scale outside (0, 1] or a sensor size that is not two positive integers."""


@dataclass(frozen=True, eq=False)
class GridMap:
    """x / y: int64 [COORD_RANGE] (read-only), the input-grid column / row of each sensor column / row;
    size: (H, W) of the input grid; sensor_size: (H, W) of the sensor; scale: px of the grid per sensor px."""

    x: np.ndarray
    y: np.ndarray
    size: tuple[int, int]
    sensor_size: tuple[int, int]
    scale: float

    def apply(self, events: np.ndarray) -> np.ndarray:
        """A copy of `events` (a structured array with x, y fields) with x, y on the input grid.

        Built field by field into a new array: copying the packed 13-byte records first cost twice as much.
        """
        out = np.empty_like(events)
        for name in events.dtype.names or ():
            if name == "x":
                out["x"] = self.x[events["x"]]
            elif name == "y":
                out["y"] = self.y[events["y"]]
            else:
                out[name] = events[name]
        return out


def _axis(n_in: int, scale: float) -> tuple[np.ndarray, int]:
    n_out = max(1, math.ceil(n_in * scale))
    table = np.minimum(np.floor(np.arange(COORD_RANGE) * scale), n_out - 1).astype(np.int64)
    table.flags.writeable = False
    return table, n_out


@functools.lru_cache(maxsize=16)
def _cached(height: int, width: int, scale: float) -> GridMap:
    y, h = _axis(height, scale)
    x, w = _axis(width, scale)
    return GridMap(x, y, (h, w), (height, width), scale)


def grid_map(sensor_size: tuple[int, int], scale: float) -> GridMap:
    """The map of a `sensor_size` (H, W) sensor onto its grid at `scale` in (0, 1] (cached per size and
    scale: building the two tables costs ~1 ms)."""
    try:
        height, width = (int(v) for v in sensor_size)
    except (TypeError, ValueError) as err:
        raise GridMapError(f"sensor_size must be (H, W) integers, got {sensor_size!r}") from err
    if height <= 0 or width <= 0:
        raise GridMapError(f"sensor_size must be positive, got {sensor_size!r}")
    scale = float(scale)
    if not 0.0 < scale <= 1.0:
        raise GridMapError(f"scale={scale}; expected in (0, 1]")
    return _cached(height, width, scale)


def on_grid(events: np.ndarray, size: tuple[int, int], grid: GridMap | None) -> np.ndarray:
    """`events` on the grid `size` (H, W): themselves without a `grid`, else `grid.apply(events)`
    (`grid.size` must be `size`)."""
    if grid is None:
        return events
    if tuple(int(v) for v in size) != grid.size:
        raise GridMapError(f"size {tuple(size)} is not the grid map's {grid.size}")
    return grid.apply(events)
