"""Synthetic driving-like event sequences with exact ground truth (CarlaEvent3D stand-in).

A pinhole camera drives along a circular arc through a textured ground plane, building facades,
a far backdrop and independently moving textured rectangles (vehicles, pedestrians); log
intensity is ray cast per pixel at a high internal frame rate and events come from
`esim.EventSimulator`; the labels come from the geometry. Read top-down:

- `config.py`: `SceneConfig` (image size, camera, timing, scene ranges), `SyntheticError`
- `conditions.py`: `Condition`, `CONDITIONS` (day, night, sunset, cloudy, fog, rain)
- `atlas.py`: `TextureAtlas` (mip-mapped trilinear texture lookup)
- `driving_textures.py`: `make_texture` (ground, facade, object, far)
- `camera.py`: `PixelRays` (pixel rays, projection, flow to projected points; also `layered.py`'s)
- `geometry.py`: `EgoMotion`, `Surface` (world frame = camera frame at t = 0)
- `ground_truth.py`: `window_labels` (flow, M, masks of one window; also `layered.py`'s)
- `scene.py`: `Scene` (ray caster, renderer, labels)
- `sampling.py`: `sample_scene` (a random driving scene)
- `simulate.py`: `simulate_scene_events` (render, ESIM, noise, rain streaks)
- `sequence.py`: `SyntheticSequence`, `generate_sequence`
"""

from emotive_core.data.synthetic.atlas import TextureAtlas
from emotive_core.data.synthetic.camera import NEAR_M, PixelRays
from emotive_core.data.synthetic.conditions import CONDITION_NAMES, CONDITIONS, Condition, get_condition
from emotive_core.data.synthetic.config import SceneConfig, SyntheticError
from emotive_core.data.synthetic.driving_textures import make_texture
from emotive_core.data.synthetic.geometry import EgoMotion, Surface
from emotive_core.data.synthetic.ground_truth import inside_frame, window_labels
from emotive_core.data.synthetic.sampling import sample_scene
from emotive_core.data.synthetic.scene import Scene
from emotive_core.data.synthetic.sequence import (
    SampleLabels,
    SyntheticSequence,
    generate_sequence,
    labelled_sequence,
    sequence_duration_us,
)
from emotive_core.data.synthetic.simulate import rain_streaks, simulate_scene_events

__all__ = [
    "CONDITIONS",
    "CONDITION_NAMES",
    "NEAR_M",
    "Condition",
    "EgoMotion",
    "PixelRays",
    "SampleLabels",
    "Scene",
    "SceneConfig",
    "Surface",
    "SyntheticError",
    "SyntheticSequence",
    "TextureAtlas",
    "generate_sequence",
    "get_condition",
    "inside_frame",
    "labelled_sequence",
    "make_texture",
    "rain_streaks",
    "sample_scene",
    "sequence_duration_us",
    "simulate_scene_events",
    "window_labels",
]
