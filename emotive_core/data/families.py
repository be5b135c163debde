"""Which scene family, sensor size and event noise make sequence i of an `emotive-generate` run.

family: `driving` (synthetic/), `layered` (layered.py) or `mix` (even sequences driving, odd
layered). noise: `condition` (the driving condition's ESIM settings; ESIM defaults for layered
scenes) or `sensor` (a `sensor.SensorModel` drawn per sequence, its threshold calibrated to the
drawn event rate). sensor_size: `fixed` (the config's height x width) or `random` (one of
`sensor.SENSOR_SIZES` per sequence). With driving / condition / fixed a sequence is exactly
`synthetic.generate_sequence` of the same seed (datasets made before these options stay valid).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from emotive_core.data.esim import EsimConfig
from emotive_core.data.layered import LayeredScene, generate_layered_sequence, sample_layered_scene
from emotive_core.data.sensor import SENSOR_SIZES, calibrate_contrast, sample_sensor
from emotive_core.data.synthetic import (
    SceneConfig,
    SyntheticError,
    SyntheticSequence,
    generate_sequence,
    sample_scene,
)

FAMILIES: tuple[str, ...] = ("driving", "layered", "mix")
NOISE_MODES: tuple[str, ...] = ("condition", "sensor")
SENSOR_SIZE_MODES: tuple[str, ...] = ("fixed", "random")


def family_of(family: str, index: int) -> str:
    """The family (driving or layered) of sequence `index` of a `family` run."""
    if family not in FAMILIES:
        raise SyntheticError(f"family {family!r} unknown; known: {', '.join(FAMILIES)}")
    if family == "mix":
        return ("driving", "layered")[index % 2]
    return family


def make_sequence(
    family: str,
    config: SceneConfig,
    condition: str,
    n_samples: int,
    seed: np.random.SeedSequence,
    name: str,
    index: int,
    *,
    noise: str = "condition",
    sensor_size: str = "fixed",
) -> SyntheticSequence:
    """Sequence `index` (its family from `family_of`) with `n_samples` windows, deterministic per seed."""
    if noise not in NOISE_MODES:
        raise SyntheticError(f"noise {noise!r} unknown; known: {', '.join(NOISE_MODES)}")
    if sensor_size not in SENSOR_SIZE_MODES:
        raise SyntheticError(f"sensor_size {sensor_size!r} unknown; known: {', '.join(SENSOR_SIZE_MODES)}")
    fam = family_of(family, index)
    if fam == "driving" and noise == "condition" and sensor_size == "fixed":
        seq = generate_sequence(config, condition, n_samples, seed, name=name)
        seq.metadata["family"] = fam
        return seq
    s_sensor, s_scene, s_events = seed.spawn(3)
    rng = np.random.default_rng(s_sensor)
    size = None if sensor_size == "random" else (config.height, config.width)
    sensor = sample_sensor(rng, size=size) if noise == "sensor" else None
    if size is None:
        size = sensor.size if sensor is not None else SENSOR_SIZES[int(rng.integers(len(SENSOR_SIZES)))]
    cfg = replace(config, height=int(size[0]), width=int(size[1]))
    duration = (n_samples + 1) * cfg.window_us
    scene_rng = np.random.default_rng(s_scene)
    scene = (
        sample_scene(cfg, condition, duration, scene_rng)
        if fam == "driving"
        else sample_layered_scene(cfg, duration, scene_rng)
    )
    esim: EsimConfig | None = None
    contrast = None
    if sensor is not None:
        contrast = calibrate_contrast(
            scene.render_log, duration * 1e-6, cfg.step_us * 1e-6, sensor.event_rate_evs
        )
        esim = sensor.esim_config(contrast)
    if not isinstance(scene, LayeredScene):  # fam == "driving"
        seq = generate_sequence(cfg, condition, n_samples, s_events, name=name, scene=scene, esim=esim)
    else:
        seq = generate_layered_sequence(cfg, n_samples, s_events, name=name, esim=esim, scene=scene)
    seq.metadata["family"] = fam
    seq.metadata["event_rate_evs"] = float(seq.events.size / (duration * 1e-6))
    if sensor is not None and esim is not None:
        seq.metadata["sensor"] = {
            **sensor.summary(),
            "calibrated_contrast": float(contrast)
            if contrast is not None and np.isfinite(contrast)
            else None,
            "contrast_pos": esim.contrast_pos,
            "contrast_neg": esim.contrast_neg,
            "threshold_sigma": esim.threshold_sigma,
        }
    return seq
