"""The optical-flow colour wheel (Middlebury / Baker et al. 2011), numpy only: the package's one
flow colour map (pictures, `~/flow_vis`, `emotive-bag process --vis`).

Hue = direction, saturation = magnitude / `max_magnitude`. Vectors longer than `max_magnitude`
take the rim colour of their direction (they are not darkened, unlike the reference code).
"""

from __future__ import annotations

import numpy as np

from emotive_core.errors import EmotiveError

__all__ = ["ColourWheelError", "colour_wheel", "flow_to_rgb", "uv_to_rgb"]

# Middlebury colour wheel: segments red-yellow, yellow-green, green-cyan, cyan-blue, blue-magenta,
# magenta-red with 15, 6, 4, 11, 13, 6 hues.
_SEGMENTS = (15, 6, 4, 11, 13, 6)


class ColourWheelError(EmotiveError):
    """A flow array of the wrong shape, or a non-positive scale."""


def colour_wheel() -> np.ndarray:
    """float64 [55, 3] RGB in 0..255: the wheel's hues, counter-clockwise from red."""
    wheel = np.zeros((sum(_SEGMENTS), 3))
    col = 0
    # per segment: the channel at 255, the channel that ramps, and whether it ramps up
    ramps = ((0, 1, True), (1, 0, False), (1, 2, True), (2, 1, False), (2, 0, True), (0, 2, False))
    for n, (c_full, c_ramp, rising) in zip(_SEGMENTS, ramps, strict=True):
        ramp = np.floor(255 * np.arange(n) / n)
        wheel[col : col + n, c_full] = 255
        wheel[col : col + n, c_ramp] = ramp if rising else 255 - ramp
        col += n
    return wheel


_WHEEL = colour_wheel()


def uv_to_rgb(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Normalised flow (`|(u, v)| <= 1` is inside the wheel) [H, W] each -> uint8 [H, W, 3] RGB."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    n = len(_WHEEL)
    rad = np.minimum(np.hypot(u, v), 1.0)  # clipped vectors: the rim colour, not a darker one
    a = np.arctan2(-v, -u) / np.pi
    fk = (a + 1) / 2 * (n - 1)
    k0 = np.floor(fk).astype(np.int64)
    k1 = (k0 + 1) % n
    f = (fk - k0)[..., None]
    col = ((1 - f) * _WHEEL[k0] + f * _WHEEL[k1]) / 255.0
    col = 1 - rad[..., None] * (1 - col)
    return np.floor(255 * col).astype(np.uint8)


def flow_to_rgb(
    flow: np.ndarray, max_magnitude: float | None = None, valid: np.ndarray | None = None
) -> np.ndarray:
    """Optical flow (pixels) `[2, H, W]` or `[H, W, 2]` -> uint8 `[H, W, 3]` RGB.

    `max_magnitude` (pixels) is the wheel's radius, so that several pictures share one scale;
    None: the largest finite magnitude of this flow. Pixels outside `valid` (`[H, W]` bool) or
    non-finite are black.
    """
    f = np.asarray(flow, dtype=np.float64)
    if f.ndim == 3 and f.shape[0] == 2 and f.shape[-1] != 2:
        f = np.moveaxis(f, 0, -1)
    if f.ndim != 3 or f.shape[-1] != 2:
        raise ColourWheelError(f"flow must be [2, H, W] or [H, W, 2], got shape {tuple(np.shape(flow))}")
    ok = np.all(np.isfinite(f), axis=-1)
    if valid is not None:
        m = np.asarray(valid, dtype=bool)
        if m.shape != ok.shape:
            raise ColourWheelError(f"valid mask shape {m.shape} does not match flow {ok.shape}")
        ok &= m
    f = np.where(ok[..., None], f, 0.0)
    if max_magnitude is None:
        max_magnitude = float(np.hypot(f[..., 0], f[..., 1]).max()) if f.size else 0.0
    elif not max_magnitude > 0:
        raise ColourWheelError(f"max_magnitude must be > 0 px, got {max_magnitude}")
    scale = max(float(max_magnitude), 1e-6)
    rgb = uv_to_rgb(f[..., 0] / scale, f[..., 1] / scale)
    rgb[~ok] = 0
    return rgb
