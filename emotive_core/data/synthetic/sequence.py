"""`SyntheticSequence` (all events of a sequence and its per-sample labels) and `generate_sequence`.

Sample i of an n-sample sequence starts at (i + 1) * window_us, so its previous window is
[i * window_us, (i + 1) * window_us) and the sequence lasts (n + 1) windows.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from emotive_core.data.esim import EsimConfig
from emotive_core.data.sample import Sample, WindowLabels
from emotive_core.data.synthetic.conditions import get_condition
from emotive_core.data.synthetic.config import SceneConfig, SyntheticError
from emotive_core.data.synthetic.sampling import sample_scene
from emotive_core.data.synthetic.scene import Scene
from emotive_core.data.synthetic.simulate import RenderableScene, simulate_scene_events
from emotive_core.events import slice_time


@dataclass
class SampleLabels:
    """Ground truth of one sample (see Sample for names, shapes and units)."""

    t_start_us: int
    flow: np.ndarray
    flow_valid: np.ndarray
    flow_at: dict[float, tuple[np.ndarray, np.ndarray]]
    mid: np.ndarray
    mid_valid: np.ndarray
    depth: np.ndarray
    instance: np.ndarray


@dataclass
class SyntheticSequence:
    """One generated sequence: all events over [0, duration_us) and the per-sample labels."""

    name: str
    condition: str
    sensor_size: tuple[int, int]
    K: np.ndarray
    window_us: int
    duration_us: int
    events: np.ndarray
    labels: list[SampleLabels]
    metadata: dict[str, object] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.labels)

    def sample(self, index: int) -> Sample:
        """Sample `index` with its two event windows cut from the sequence's events."""
        lab = self.labels[index]
        t0, dt = lab.t_start_us, self.window_us
        return Sample(
            events_prev=slice_time(self.events, t0 - dt, t0, assume_sorted=True).copy(),
            events_curr=slice_time(self.events, t0, t0 + dt, assume_sorted=True).copy(),
            sensor_size=self.sensor_size,
            t_start_us=t0,
            window_us=dt,
            flow=lab.flow,
            flow_valid=lab.flow_valid,
            flow_at=lab.flow_at,
            mid=lab.mid,
            mid_valid=lab.mid_valid,
            depth=lab.depth,
            K=self.K.copy(),
            instance=lab.instance,
            condition=self.condition,
            sequence=self.name,
            index=index,
        )



class LabelledScene(RenderableScene, Protocol):
    """A scene that also labels its windows (a driving `Scene` or a `LayeredScene`)."""

    def ground_truth(self, t0_us: int) -> WindowLabels:
        """Exact labels for the window [t0, t0 + window) (see Sample for names, shapes, units)."""
        ...


def sequence_duration_us(config: SceneConfig, n_samples: int, caller: str) -> int:
    """The length (us) of a sequence of `n_samples` windows: n_samples + 1 windows."""
    if n_samples < 1:
        raise SyntheticError(f"{caller}: n_samples must be >= 1, got {n_samples}")
    return (n_samples + 1) * config.window_us


def labelled_sequence(
    scene: LabelledScene,
    events: np.ndarray,
    n_samples: int,
    duration_us: int,
    name: str,
    condition: str,
    metadata: dict[str, object],
) -> SyntheticSequence:
    """The sequence of `scene`'s `events` with the labels of its `n_samples` windows; `metadata`
    followed by the render rate and the focal length."""
    config = scene.config
    labels = []
    for i in range(n_samples):
        t0 = (i + 1) * config.window_us
        labels.append(SampleLabels(t_start_us=t0, **scene.ground_truth(t0)))
    return SyntheticSequence(
        name=name,
        condition=condition,
        sensor_size=(config.height, config.width),
        K=config.intrinsics,
        window_us=config.window_us,
        duration_us=duration_us,
        events=events,
        labels=labels,
        metadata={**metadata, "render_hz": config.render_hz, "focal_px": config.focal_px},
    )


def generate_sequence(
    config: SceneConfig,
    condition: str,
    n_samples: int,
    seed: int | np.random.SeedSequence,
    name: str = "seq",
    *,
    scene: Scene | None = None,
    esim: EsimConfig | None = None,
) -> SyntheticSequence:
    """One driving sequence of `n_samples` consecutive windows (`scene`: drawn from the seed when
    None), events by ESIM with `esim` (default: the condition's). Deterministic per seed."""
    duration = sequence_duration_us(config, n_samples, "generate_sequence")
    cond = get_condition(condition)
    rng = np.random.default_rng(seed)
    if scene is None:
        scene = sample_scene(config, cond, duration, rng)
    events = simulate_scene_events(scene, rng, esim=esim)
    meta: dict[str, object] = {
        "ego_speed_mps": scene.ego.speed_mps,
        "ego_yaw_rate_rps": scene.ego.yaw_rate_rps,
        "objects": [
            {
                "kind": s.kind,
                "instance": s.instance,
                "velocity_mps": list(s.velocity),
                "half_size_m": [s.bounds[1], s.bounds[3]],
            }
            for s in scene.surfaces
            if s.instance > 0
        ],
    }
    return labelled_sequence(scene, events, n_samples, duration, name, cond.name, meta)
