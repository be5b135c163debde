"""Events of a scene: render it at `config.render_hz`, run ESIM, add its noise and rain streaks."""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from emotive_core.data.esim import EsimConfig, EventSimulator
from emotive_core.data.synthetic.conditions import Condition
from emotive_core.data.synthetic.config import SceneConfig
from emotive_core.events import EVENT_DTYPE


class RenderableScene(Protocol):
    """What `simulate_scene_events` needs of a scene (a driving `Scene` or a `LayeredScene`)."""

    config: SceneConfig
    condition: Condition
    duration_us: int

    def render_log(self, t_s: np.ndarray) -> np.ndarray:
        """float32 [T, H, W] log intensity at times t_s [T] (s)."""
        ...


def rain_streaks(
    sensor_size: tuple[int, int],
    t_start_us: int,
    t_end_us: int,
    rate_per_1e4_px_hz: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Rain streak noise: short, fast, nearly vertical bright streaks; each crossed pixel fires ON
    then, about 1 ms later, OFF. Sorted EVENT_DTYPE."""
    h, w = sensor_size
    mean = rate_per_1e4_px_hz * h * w / 1e4 * (t_end_us - t_start_us) * 1e-6
    n = int(rng.poisson(mean)) if mean > 0 else 0
    scale = w / 960.0
    xs, ys, ts, ps = [], [], [], []
    for _ in range(n):
        length = max(3, int(rng.uniform(8.0, 30.0) * scale))
        ang = math.pi / 2 + rng.normal(0.0, 0.15)
        speed = rng.uniform(3.0, 8.0) * max(scale, 0.1)  # px per ms
        x0, y0 = rng.uniform(0, w), rng.uniform(-0.2 * h, h)
        t_s = rng.uniform(t_start_us, t_end_us)
        k = np.arange(length)
        x = np.rint(x0 + k * math.cos(ang)).astype(np.int64)
        y = np.rint(y0 + k * math.sin(ang)).astype(np.int64)
        t_on = t_s + k / speed * 1000.0
        dur = rng.uniform(500.0, 1500.0)
        ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
        for tt, pol in ((t_on, 1), (t_on + dur, 0)):
            keep = ok & (tt < t_end_us)
            xs.append(x[keep])
            ys.append(y[keep])
            ts.append(np.floor(tt[keep]).astype(np.int64))
            ps.append(np.full(int(keep.sum()), pol, dtype=np.int8))
    out = np.empty(sum(a.size for a in xs), dtype=EVENT_DTYPE)
    if out.size:
        out["x"], out["y"] = np.concatenate(xs), np.concatenate(ys)
        out["t"], out["p"] = np.concatenate(ts), np.concatenate(ps)
        out = out[np.argsort(out["t"], kind="stable")]
    return out



def simulate_scene_events(
    scene: RenderableScene,
    rng: np.random.Generator,
    *,
    chunk_pixels: int = 200_000,
    esim: EsimConfig | None = None,
) -> np.ndarray:
    """Render `scene` at config.render_hz over [0, duration_us] and run ESIM (`esim`, default: the
    condition's); add its noise and the rain streaks. Sorted EVENT_DTYPE events in [0, duration_us)."""
    cfg, cond = scene.config, scene.condition
    esim = esim or EsimConfig(
        contrast_pos=cond.contrast,
        contrast_neg=cond.contrast,
        threshold_sigma=cond.threshold_sigma,
        refractory_us=cfg.esim_refractory_us,
        noise_rate_hz=cond.noise_rate_hz,
    )
    sim = EventSimulator((cfg.height, cfg.width), esim, rng)
    times_us = np.arange(0, scene.duration_us + 1, cfg.step_us, dtype=np.int64)
    per_chunk = max(1, chunk_pixels // (cfg.height * cfg.width))
    parts = []
    first = True
    for start in range(0, times_us.size, per_chunk):
        tc = times_us[start : start + per_chunk]
        frames = scene.render_log(tc * 1e-6)
        for i, t in enumerate(tc):
            if first:
                sim.reset(frames[i], float(t))
                first = False
            else:
                parts.append(sim.step(frames[i], float(t)))
    parts.append(sim.noise(0, scene.duration_us))
    if cond.rain_streaks_hz > 0:
        parts.append(rain_streaks((cfg.height, cfg.width), 0, scene.duration_us, cond.rain_streaks_hz, rng))
    events = np.concatenate(parts)
    events = events[np.argsort(events["t"], kind="stable")]
    return events[events["t"] < scene.duration_us]
