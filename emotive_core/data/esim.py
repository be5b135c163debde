"""ESIM-style event simulation from rendered log intensity (Rebecq et al., CoRL 2018).

Each pixel keeps a reference log intensity. Between two sub-frames the log intensity is
taken as linear in time; every crossing of `reference +/- C` emits one event at the
linearly interpolated crossing time and moves the reference by `C` (several events per
step when the change spans several thresholds). `C` differs per pixel and polarity
(mismatch: normal around the nominal value). A refractory period suppresses events that
follow the pixel's last emitted event too closely (the reference still moves, as in ESIM).
Background noise is a Poisson process per pixel with random polarity. Hot pixels (a random
fraction of the sensor, fixed per simulator) fire Poisson events of one fixed polarity at a
high rate, on top of the background.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_core.events import EVENT_DTYPE, check_sensor_size


class EsimError(EmotiveError):
    """Bad simulator configuration or input frames."""


@dataclass(frozen=True)
class EsimConfig:
    """Simulator parameters.

    contrast_pos / contrast_neg: nominal ON / OFF thresholds C (log-intensity units).
    threshold_sigma: std of the per-pixel threshold mismatch (log units; 0 = none).
    min_contrast: thresholds are clipped to at least this after the mismatch.
    refractory_us: minimum time between two emitted events of one pixel (microseconds).
    noise_rate_hz: background activity per pixel (events per second, both polarities).
    hot_pixel_fraction: fraction of the pixels that are hot (0 = none), drawn once per simulator.
    hot_pixel_rate_hz: event rate of each hot pixel (events per second, one polarity per pixel).
    random_start: reset() puts each reference uniformly within (-C_off, C_on) below the first frame
        (a pixel of a running sensor sits anywhere between its thresholds); False: reference =
        first frame, as ESIM.
    """

    contrast_pos: float = 0.2
    contrast_neg: float = 0.2
    threshold_sigma: float = 0.03
    min_contrast: float = 0.01
    refractory_us: float = 100.0
    noise_rate_hz: float = 0.0
    hot_pixel_fraction: float = 0.0
    hot_pixel_rate_hz: float = 0.0
    random_start: bool = False

    def __post_init__(self) -> None:
        for name in ("contrast_pos", "contrast_neg", "min_contrast"):
            if not getattr(self, name) > 0:
                raise EsimError(f"EsimConfig.{name}: must be > 0, got {getattr(self, name)}")
        for name in ("threshold_sigma", "refractory_us", "noise_rate_hz", "hot_pixel_rate_hz"):
            if not getattr(self, name) >= 0:
                raise EsimError(f"EsimConfig.{name}: must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.hot_pixel_fraction <= 1.0:
            raise EsimError(f"EsimConfig.hot_pixel_fraction: not in [0, 1]: {self.hot_pixel_fraction}")


def _empty() -> np.ndarray:
    return np.empty(0, dtype=EVENT_DTYPE)


def _pack(flat_idx: np.ndarray, t: np.ndarray, p: np.ndarray, width: int) -> np.ndarray:
    out = np.empty(flat_idx.size, dtype=EVENT_DTYPE)
    out["x"] = flat_idx % width
    out["y"] = flat_idx // width
    out["t"] = t
    out["p"] = p
    return out


def background_noise(
    sensor_size: tuple[int, int],
    t_start_us: int,
    t_end_us: int,
    rate_hz: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Poisson background events, `rate_hz` per pixel, uniform in [t_start_us, t_end_us), sorted by t."""
    height, width = check_sensor_size(sensor_size)
    if t_end_us < t_start_us:
        raise EsimError(f"background_noise: t_end_us ({t_end_us}) before t_start_us ({t_start_us})")
    if rate_hz < 0:
        raise EsimError(f"background_noise: rate_hz must be >= 0, got {rate_hz}")
    mean = rate_hz * height * width * (t_end_us - t_start_us) * 1e-6
    n = int(rng.poisson(mean)) if mean > 0 else 0
    if n == 0:
        return _empty()
    t = rng.integers(int(t_start_us), int(t_end_us), size=n, dtype=np.int64)
    flat = rng.integers(0, height * width, size=n)
    p = rng.integers(0, 2, size=n).astype(np.int8)
    order = np.argsort(t, kind="stable")
    return _pack(flat[order], t[order], p[order], width)


def hot_pixel_events(
    hot_pixels: np.ndarray,
    polarity: np.ndarray,
    width: int,
    t_start_us: int,
    t_end_us: int,
    rate_hz: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Poisson events at `rate_hz` from each flat pixel index in `hot_pixels` [K] with its fixed
    `polarity` [K] (0 / 1), uniform in [t_start_us, t_end_us), sorted by t."""
    if t_end_us < t_start_us:
        raise EsimError(f"hot_pixel_events: t_end_us ({t_end_us}) before t_start_us ({t_start_us})")
    if hot_pixels.size == 0 or rate_hz <= 0 or t_end_us == t_start_us:
        return _empty()
    counts = rng.poisson(rate_hz * (t_end_us - t_start_us) * 1e-6, size=hot_pixels.size)
    flat = np.repeat(hot_pixels, counts)
    p = np.repeat(polarity.astype(np.int8), counts)
    t = rng.integers(int(t_start_us), int(t_end_us), size=flat.size, dtype=np.int64)
    order = np.argsort(t, kind="stable")
    return _pack(flat[order], t[order], p[order], width)


class EventSimulator:
    """Streaming ESIM: `reset(L0, t0)` then `step(L, t)` per sub-frame; each step returns the
    events in (t_prev, t] (microseconds), sorted by time."""

    def __init__(
        self,
        sensor_size: tuple[int, int],
        config: EsimConfig | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        self.height, self.width = check_sensor_size(sensor_size)
        self.config = config or EsimConfig()
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        n = self.height * self.width
        cfg = self.config
        self.c_pos = np.maximum(
            cfg.contrast_pos + cfg.threshold_sigma * self.rng.standard_normal(n), cfg.min_contrast
        )
        self.c_neg = np.maximum(
            cfg.contrast_neg + cfg.threshold_sigma * self.rng.standard_normal(n), cfg.min_contrast
        )
        # drawn only when asked for, so a simulator without hot pixels uses the rng as before
        self.hot_pixels = np.empty(0, dtype=np.int64)
        self.hot_polarity = np.empty(0, dtype=np.int8)
        if cfg.hot_pixel_fraction > 0:
            k = round(cfg.hot_pixel_fraction * n)
            self.hot_pixels = np.sort(self.rng.choice(n, size=k, replace=False)).astype(np.int64)
            self.hot_polarity = self.rng.integers(0, 2, size=k).astype(np.int8)
        self._ref: np.ndarray | None = None
        self._prev: np.ndarray | None = None
        self._last = np.full(n, -np.inf)
        self._t = 0.0

    def _frame(self, log_frame: np.ndarray) -> np.ndarray:
        arr = np.asarray(log_frame, dtype=np.float64)
        if arr.shape != (self.height, self.width):
            raise EsimError(f"log frame: expected shape ({self.height}, {self.width}), got {arr.shape}")
        flat = arr.ravel()
        if not np.isfinite(flat).all():
            raise EsimError(f"log frame: {int(np.count_nonzero(~np.isfinite(flat)))} non-finite values")
        return flat

    def reset(self, log_frame: np.ndarray, t_us: float) -> None:
        """Start (or restart) at `log_frame` [H, W] at time `t_us`: references = that frame."""
        flat = self._frame(log_frame)
        self._ref = flat.copy()
        if self.config.random_start:  # offset d = L - ref uniform in (-C_off, C_on): no event yet
            self._ref -= 0.999 * self.rng.uniform(-self.c_neg, self.c_pos)
        self._prev = flat.copy()
        self._last[:] = -np.inf
        self._t = float(t_us)

    def step(self, log_frame: np.ndarray, t_us: float) -> np.ndarray:
        """Advance to `log_frame` [H, W] at `t_us` (> previous time); return the events emitted."""
        if self._ref is None or self._prev is None:
            raise EsimError("EventSimulator.step: call reset() with the first frame before step()")
        t_us = float(t_us)
        if not t_us > self._t:
            raise EsimError(f"EventSimulator.step: time {t_us} us is not after the previous {self._t} us")
        cur = self._frame(log_frame)
        t_prev, span = self._t, t_us - self._t
        d = cur - self._ref
        idx = np.flatnonzero((d >= self.c_pos) | (d <= -self.c_neg))
        out = _empty()
        if idx.size:
            pos = d[idx] > 0
            c = np.where(pos, self.c_pos[idx], self.c_neg[idx])
            sign = np.where(pos, 1.0, -1.0)
            n = np.floor(np.abs(d[idx]) / c).astype(np.int64)
            ref = self._ref[idx]
            lp = self._prev[idx]
            slope = cur[idx] - lp  # non-zero: |lp - ref| < c <= |cur - ref| on the crossing side
            last = self._last[idx]
            refr = self.config.refractory_us
            parts_i, parts_t, parts_p = [], [], []
            for k in range(1, int(n.max()) + 1):
                sel = np.flatnonzero(n >= k)
                level = ref[sel] + sign[sel] * k * c[sel]
                tk = t_prev + (level - lp[sel]) / slope[sel] * span
                ok = tk - last[sel] >= refr
                if not ok.any():
                    continue
                sel, tk = sel[ok], tk[ok]
                last[sel] = tk
                parts_i.append(sel)
                parts_t.append(tk)
            self._ref[idx] = ref + sign * n * c
            self._last[idx] = last
            if parts_i:
                sel = np.concatenate(parts_i)
                tk = np.concatenate(parts_t)
                order = np.argsort(tk, kind="stable")
                sel, tk = sel[order], tk[order]
                parts_p = pos[sel].astype(np.int8)
                out = _pack(idx[sel], np.rint(tk).astype(np.int64), parts_p, self.width)
        self._prev = cur
        self._t = t_us
        return out

    def noise(self, t_start_us: int, t_end_us: int) -> np.ndarray:
        """Background and hot-pixel events of this simulator's configuration in
        [t_start_us, t_end_us), sorted by t."""
        bg = background_noise(
            (self.height, self.width), t_start_us, t_end_us, self.config.noise_rate_hz, self.rng
        )
        if self.hot_pixels.size == 0:
            return bg
        hot = hot_pixel_events(
            self.hot_pixels, self.hot_polarity, self.width, t_start_us, t_end_us,
            self.config.hot_pixel_rate_hz, self.rng,
        )
        out = np.concatenate([bg, hot])
        return out[np.argsort(out["t"], kind="stable")]


def simulate_events(
    log_frames: np.ndarray,
    times_us: np.ndarray,
    config: EsimConfig | None = None,
    rng: np.random.Generator | int | None = None,
) -> np.ndarray:
    """Events from log-intensity frames [T, H, W] at increasing times [T] (us), plus background
    noise over [times[0], times[-1]); sorted by t."""
    frames = np.asarray(log_frames)
    times = np.asarray(times_us, dtype=np.float64)
    if frames.ndim != 3 or times.shape != (frames.shape[0],) or frames.shape[0] < 2:
        raise EsimError(
            f"simulate_events: need frames [T>=2, H, W] and times [T]; got {frames.shape}, {times.shape}"
        )
    sim = EventSimulator(frames.shape[1:], config, rng)
    sim.reset(frames[0], times[0])
    parts = [sim.step(frames[i], times[i]) for i in range(1, frames.shape[0])]
    events = np.concatenate(parts)
    if sim.config.noise_rate_hz > 0 or sim.hot_pixels.size:
        noise = sim.noise(int(np.ceil(times[0])), int(np.floor(times[-1])))
        events = np.concatenate([events, noise])
        events = events[np.argsort(events["t"], kind="stable")]
    return events
