"""Sensor-like event noise: measured statistics against their settings (hot-pixel rate,
refractory gap, threshold spread, background rate), per-sequence sensor draws and the
event-rate calibration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emotive_core.data.esim import EsimConfig, EsimError, EventSimulator, simulate_events
from emotive_core.data.sensor import (
    SENSOR_SIZES,
    SensorError,
    SensorRanges,
    calibrate_contrast,
    sample_sensor,
)


def _static(sim: EventSimulator, dur_us: int) -> np.ndarray:
    frame = np.zeros((sim.height, sim.width))
    sim.reset(frame, 0.0)
    signal = sim.step(frame, float(dur_us))
    assert signal.size == 0
    return sim.noise(0, dur_us)


def test_hot_pixels_fire_at_their_rate_with_one_polarity() -> None:
    h, w, frac, rate, dur = 40, 50, 0.01, 800.0, 2_000_000
    sim = EventSimulator((h, w), EsimConfig(hot_pixel_fraction=frac, hot_pixel_rate_hz=rate), rng=5)
    ev = _static(sim, dur)
    flat = ev["y"].astype(np.int64) * w + ev["x"]
    pixels = np.unique(flat)
    assert pixels.size == round(frac * h * w) == sim.hot_pixels.size  # 20 hot pixels, nothing else
    assert set(pixels.tolist()) == set(sim.hot_pixels.tolist())
    counts = np.bincount(flat, minlength=h * w)[pixels]
    expected = rate * dur * 1e-6  # 1600 per pixel
    assert counts.mean() == pytest.approx(expected, rel=3.0 / math.sqrt(expected * pixels.size))
    assert counts.var() == pytest.approx(expected, rel=0.6)  # Poisson
    for px in pixels[:5]:
        assert np.unique(ev["p"][flat == px]).size == 1
    assert np.all(np.diff(ev["t"]) >= 0) and ev["t"].min() >= 0 and ev["t"].max() < dur


def test_background_rate_beside_hot_pixels() -> None:
    h, w, bg, dur = 30, 40, 3.0, 4_000_000
    cfg = EsimConfig(noise_rate_hz=bg, hot_pixel_fraction=2 / (h * w), hot_pixel_rate_hz=500.0)
    sim = EventSimulator((h, w), cfg, rng=2)
    ev = _static(sim, dur)
    flat = ev["y"].astype(np.int64) * w + ev["x"]
    cold = ~np.isin(flat, sim.hot_pixels)
    expected = bg * (h * w - 2) * dur * 1e-6  # 14,376
    assert cold.sum() == pytest.approx(expected, abs=4 * math.sqrt(expected))
    assert abs(ev["p"][cold].mean() - 0.5) < 0.02


def test_no_hot_pixels_leaves_the_random_stream_unchanged() -> None:
    a = EventSimulator((8, 8), EsimConfig(noise_rate_hz=50.0), rng=9)
    b = EventSimulator((8, 8), EsimConfig(noise_rate_hz=50.0, hot_pixel_rate_hz=100.0), rng=9)
    assert np.array_equal(a.c_pos, b.c_pos)
    assert np.array_equal(a.noise(0, 100_000), b.noise(0, 100_000))
    with pytest.raises(EsimError, match="hot_pixel_fraction"):
        EsimConfig(hot_pixel_fraction=1.5)


def test_threshold_spread_measured_from_event_counts() -> None:
    # a slow log-intensity ramp of 6 units: pixel i fires floor(6 / C_i) ON events
    n, c, sigma, total = 4000, 0.2, 0.02, 6.0
    cfg = EsimConfig(contrast_pos=c, contrast_neg=c, threshold_sigma=sigma, refractory_us=0.0)
    times = np.linspace(0.0, 1e6, 200)
    frames = np.broadcast_to((times / 1e6 * total)[:, None, None], (200, 1, n)).copy()
    ev = simulate_events(frames, times, cfg, rng=4)
    counts = np.bincount(ev["x"], minlength=n)
    assert np.all(ev["p"] == 1)
    c_est = total / (counts + 0.5)  # count = floor(total / C): C within [total / (k + 1), total / k]
    assert c_est.mean() == pytest.approx(c, rel=0.02)
    assert c_est.std() == pytest.approx(sigma, rel=0.15)


def test_refractory_gap_is_respected_and_reached() -> None:
    refr = 300.0
    cfg = EsimConfig(contrast_pos=0.1, contrast_neg=0.1, threshold_sigma=0.0, refractory_us=refr)
    # ramp of 1 log unit per ms: a crossing every 100 us without the refractory period
    times = np.arange(0.0, 20_001.0, 50.0)
    frames = np.broadcast_to((times / 1000.0)[:, None, None], (times.size, 3, 4)).copy()
    ev = simulate_events(frames, times, cfg, rng=0)
    for px in range(12):
        t = np.sort(ev["t"][(ev["y"].astype(int) * 4 + ev["x"]) == px])
        gaps = np.diff(t)
        # crossings every 100 us: after each event the ones inside the dead time are dropped and the
        # first one at or after it fires (300 us, or 400 us when float rounding puts it just before)
        assert gaps.min() >= refr - 1  # times are rounded to whole microseconds
        assert gaps.max() <= refr + 100 + 1
        assert 20_000 / 400 - 1 <= t.size <= 20_000 / 300 + 1


def test_sensor_draws_cover_the_ranges() -> None:
    rng = np.random.default_rng(0)
    draws = [sample_sensor(rng) for _ in range(400)]
    assert {d.size for d in draws} == set(SENSOR_SIZES)
    assert (240, 180)[::-1] in SENSOR_SIZES and (720, 1280) in SENSOR_SIZES
    rates = np.array([d.event_rate_evs for d in draws])
    assert rates.min() >= 0.05e6 and rates.max() <= 5e6
    assert rates.min() < 0.1e6 and rates.max() > 3e6
    assert np.median(np.log10(rates)) == pytest.approx(math.log10(math.sqrt(0.05e6 * 5e6)), abs=0.15)
    r = SensorRanges()
    for d in draws[:50]:
        e = d.esim_config(0.3)
        assert e.contrast_pos / e.contrast_neg == pytest.approx(d.on_off_ratio)
        assert math.sqrt(e.contrast_pos * e.contrast_neg) == pytest.approx(0.3)
        assert r.refractory_us[0] <= e.refractory_us <= r.refractory_us[1]
        assert r.noise_rate_hz[0] <= e.noise_rate_hz <= r.noise_rate_hz[1]
        assert 0 <= e.hot_pixel_fraction <= r.hot_pixel_fraction[1]
    assert draws[0].esim_config(50.0).contrast_pos == pytest.approx(
        r.contrast[1] * math.sqrt(draws[0].on_off_ratio)
    )
    for i in range(3):  # a fixed size keeps the draw; below 240 x 180 the rate scales with the pixels
        real = sample_sensor(np.random.default_rng(i))
        small = sample_sensor(np.random.default_rng(i), size=(20, 30))
        vga = sample_sensor(np.random.default_rng(i), size=(480, 640))
        assert small.size == (20, 30) and small.noise_rate_hz == real.noise_rate_hz
        assert small.event_rate_evs == pytest.approx(real.event_rate_evs * 600 / (180 * 240))
        assert vga.event_rate_evs == real.event_rate_evs
    with pytest.raises(SensorError, match="event_rate_mevs"):
        SensorRanges(event_rate_mevs=(5.0, 1.0))


@pytest.mark.parametrize("target", [2e4, 2e5])
def test_calibrated_threshold_gives_the_target_rate(target: float) -> None:
    # per-pixel sinusoids of different phase: sum |dL / dt| is known, events ~ sum |dL| / C
    h, w, dur_s = 10, 20, 0.5
    phase = np.random.default_rng(1).uniform(0, 2 * np.pi, (h, w))

    def render(t: np.ndarray) -> np.ndarray:
        return 2.0 * np.sin(2 * np.pi * 4.0 * np.asarray(t)[:, None, None] + phase)

    c = calibrate_contrast(render, dur_s, 1e-3, target, pilots=64)
    times = np.arange(0.0, dur_s + 1e-9, 1e-4)
    ev = simulate_events(render(times), times * 1e6, EsimConfig(c, c, 0.0, 1e-6, 0.0), rng=0)
    assert ev.size / dur_s == pytest.approx(target, rel=0.15)
    assert calibrate_contrast(lambda t: np.zeros((len(t), 2, 2)), 1.0, 0.01, 1e5) == math.inf


def test_random_start_puts_references_within_the_thresholds() -> None:
    cfg = EsimConfig(contrast_pos=0.3, contrast_neg=0.1, threshold_sigma=0.0, random_start=True)
    sim = EventSimulator((50, 80), cfg, rng=1)
    frame = np.zeros((50, 80))
    sim.reset(frame, 0.0)
    offset = frame.ravel() - sim._ref  # d = L - ref
    assert offset.min() > -0.1 and offset.max() < 0.3
    assert offset.mean() == pytest.approx(0.1, abs=0.01)  # uniform on (-0.1, 0.3)
    assert sim.step(frame, 10.0).size == 0
    # a small uniform rise now fires the pixels that sat close to their ON threshold
    ev = sim.step(frame + 0.15, 20.0)
    assert ev.size / frame.size == pytest.approx(0.15 / 0.4, abs=0.02) and np.all(ev["p"] == 1)
