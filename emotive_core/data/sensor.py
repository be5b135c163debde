"""Sensor-like event simulation settings, randomised per sequence (ESIM / v2e noise models).

`sample_sensor` draws one `SensorModel` from `SensorRanges`: a sensor size from `SENSOR_SIZES`
(240 x 180 to 1280 x 720), a target event rate (log-uniform, 0.05 to 5 M ev/s), ON / OFF
threshold asymmetry, per-pixel threshold mismatch, refractory period, background activity and
hot pixels. `calibrate_contrast` turns the target rate into the nominal contrast threshold of one
scene: the events of a pixel over a short interval are about |delta log I| / C, so
C = (summed |d log I / dt| over the sensor) / rate bounds it from above on a few pilot frame
runs; bisection against ESIM on those runs (started in steady state) finds it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from emotive_core.data.esim import EsimConfig, simulate_events
from emotive_core.errors import EmotiveError

#: (height, width) of common event sensors: DAVIS240, DAVIS346, VGA (Gen3 / DVXplorer-like), HD (Gen4).
SENSOR_SIZES: tuple[tuple[int, int], ...] = ((180, 240), (260, 346), (480, 640), (720, 1280))


class SensorError(EmotiveError):
    """Bad sensor-model ranges or calibration input."""


def _check_range(name: str, lo_hi: tuple[float, float], low: float = 0.0) -> None:
    lo, hi = lo_hi
    if not low <= lo <= hi or not math.isfinite(hi):
        raise SensorError(f"SensorRanges.{name}: need {low} <= low <= high < inf, got {lo_hi}")


@dataclass(frozen=True)
class SensorRanges:
    """Ranges (low, high) the per-sequence sensor model is drawn from (log-uniform where noted).

    event_rate_mevs: target event rate, M events / s (log-uniform).
    contrast: the calibrated nominal threshold is clipped to this (log-intensity units).
    on_off_ratio: C_on / C_off (log-uniform). sigma_frac: threshold mismatch std / C.
    refractory_us: (log-uniform). noise_rate_hz: background activity per pixel (log-uniform).
    hot_pixel_fraction: fraction of hot pixels. hot_pixel_rate_hz: per hot pixel (log-uniform).
    """

    event_rate_mevs: tuple[float, float] = (0.05, 5.0)
    contrast: tuple[float, float] = (0.05, 1.0)
    on_off_ratio: tuple[float, float] = (0.8, 1.25)
    sigma_frac: tuple[float, float] = (0.0, 0.2)
    refractory_us: tuple[float, float] = (5.0, 500.0)
    noise_rate_hz: tuple[float, float] = (0.01, 5.0)
    hot_pixel_fraction: tuple[float, float] = (0.0, 2e-4)
    hot_pixel_rate_hz: tuple[float, float] = (50.0, 2000.0)

    def __post_init__(self) -> None:
        for name in (
            "event_rate_mevs",
            "contrast",
            "on_off_ratio",
            "refractory_us",
            "noise_rate_hz",
            "hot_pixel_rate_hz",
        ):
            _check_range(name, getattr(self, name), low=1e-12)
        _check_range("sigma_frac", self.sigma_frac)
        _check_range("hot_pixel_fraction", self.hot_pixel_fraction)
        if self.hot_pixel_fraction[1] > 1.0:
            raise SensorError(f"SensorRanges.hot_pixel_fraction: must be <= 1, got {self.hot_pixel_fraction}")


@dataclass(frozen=True)
class SensorModel:
    """One drawn sensor: size (H, W), target rate (ev / s) and the noise part of its ESIM settings
    (the nominal contrast comes from `calibrate_contrast`)."""

    size: tuple[int, int]
    event_rate_evs: float  # target signal events per second on this size
    contrast_range: tuple[float, float]
    on_off_ratio: float
    sigma_frac: float
    refractory_us: float
    noise_rate_hz: float
    hot_pixel_fraction: float
    hot_pixel_rate_hz: float

    def esim_config(self, contrast: float) -> EsimConfig:
        """ESIM settings at nominal threshold `contrast` (geometric mean of C_on and C_off), clipped
        to the model's contrast range."""
        c = float(np.clip(contrast, *self.contrast_range))
        r = math.sqrt(self.on_off_ratio)
        return EsimConfig(
            contrast_pos=c * r,
            contrast_neg=c / r,
            threshold_sigma=self.sigma_frac * c,
            refractory_us=self.refractory_us,
            noise_rate_hz=self.noise_rate_hz,
            hot_pixel_fraction=self.hot_pixel_fraction,
            hot_pixel_rate_hz=self.hot_pixel_rate_hz,
            random_start=True,
        )

    def summary(self) -> dict[str, object]:
        """Plain-type description for metadata.yaml."""
        return {
            "size": list(self.size),
            "event_rate_evs": self.event_rate_evs,
            "on_off_ratio": self.on_off_ratio,
            "sigma_frac": self.sigma_frac,
            "refractory_us": self.refractory_us,
            "noise_rate_hz": self.noise_rate_hz,
            "hot_pixel_fraction": self.hot_pixel_fraction,
            "hot_pixel_rate_hz": self.hot_pixel_rate_hz,
        }


def _log_uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    lo, hi = lo_hi
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def sample_sensor(
    rng: np.random.Generator,
    ranges: SensorRanges | None = None,
    size: tuple[int, int] | None = None,
) -> SensorModel:
    """Draw a sensor model: one of SENSOR_SIZES (uniformly) and its event rate (ranges.event_rate_mevs
    holds for any size within SENSOR_SIZES' pixel counts). A fixed `size` replaces the drawn one;
    outside those pixel counts the rate is scaled by pixels / nearest bound (same events per pixel)."""
    r = ranges or SensorRanges()
    drawn = SENSOR_SIZES[int(rng.integers(len(SENSOR_SIZES)))]
    rate = _log_uniform(rng, r.event_rate_mevs) * 1e6
    if size is None:
        size = drawn
    counts = [h * w for h, w in SENSOR_SIZES]
    n = size[0] * size[1]
    rate *= n / min(max(n, min(counts)), max(counts))
    return SensorModel(
        size=(int(size[0]), int(size[1])),
        event_rate_evs=rate,
        contrast_range=r.contrast,
        on_off_ratio=_log_uniform(rng, r.on_off_ratio),
        sigma_frac=float(rng.uniform(*r.sigma_frac)),
        refractory_us=_log_uniform(rng, r.refractory_us),
        noise_rate_hz=_log_uniform(rng, r.noise_rate_hz),
        hot_pixel_fraction=float(rng.uniform(*r.hot_pixel_fraction)),
        hot_pixel_rate_hz=_log_uniform(rng, r.hot_pixel_rate_hz),
    )


def _pilot_rate(runs: list[np.ndarray], step_us: float, c: float) -> float:
    """ESIM signal events per second over the pilot runs at threshold c (no mismatch, refractory
    or noise; references started in steady state, as the sequences are)."""
    cfg = EsimConfig(c, c, threshold_sigma=0.0, min_contrast=1e-9, refractory_us=0.0, random_start=True)
    times = step_us * np.arange(runs[0].shape[0])
    fired = sum(simulate_events(r, times, cfg, rng=0).size for r in runs)
    return fired / (len(runs) * float(times[-1]) * 1e-6)


def calibrate_contrast(
    render_log: Callable[[np.ndarray], np.ndarray],
    duration_s: float,
    step_s: float,
    event_rate_evs: float,
    pilots: int = 4,
    pilot_frames: int = 50,
    iterations: int = 8,
) -> float:
    """Nominal threshold C giving about `event_rate_evs` signal events per second.

    `render_log(t [T] s) -> [T, H, W]` log intensity, rendered for `pilots` runs of `pilot_frames`
    frames `step_s` apart. Every event needs C of log change, so C0 = sum |dL / dt| / rate is an
    upper bound; C is then found by `iterations` bisection steps in log C on [C0 / 100, C0] against
    the ESIM rate of the runs (`_pilot_rate`). Returns +inf for a still scene."""
    if not (duration_s > step_s > 0 and event_rate_evs > 0 and pilots >= 1 and pilot_frames >= 2):
        raise SensorError(
            f"calibrate_contrast: need duration_s > step_s > 0, rate > 0, pilots >= 1, pilot_frames >= 2;"
            f" got {duration_s}, {step_s}, {event_rate_evs}, {pilots}, {pilot_frames}"
        )
    span = (pilot_frames - 1) * step_s
    starts = np.linspace(0.0, max(duration_s - span, 0.0), pilots)
    runs = [render_log(t0 + step_s * np.arange(pilot_frames)).astype(np.float64) for t0 in starts]
    change = sum(float(np.abs(np.diff(r, axis=0)).sum()) for r in runs) / (pilots * span)
    if not change > 0:
        return math.inf
    lo, hi = math.log(change / event_rate_evs / 100.0), math.log(change / event_rate_evs)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if _pilot_rate(runs, step_s * 1e6, math.exp(mid)) > event_rate_evs:
            lo = mid
        else:
            hi = mid
    return float(math.exp(0.5 * (lo + hi)))
