"""`SceneConfig`: the generator's image size, camera, timing and scene ranges (both scene families)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from emotive_core.errors import EmotiveError


class SyntheticError(EmotiveError):
    """Bad generator configuration."""


@dataclass(frozen=True)
class SceneConfig:
    """Generator parameters. Paper resolution is 320 x 960 (CarlaEvent3D); pixel speeds scale
    with the width. Ranges are (low, high) and are sampled uniformly per sequence / object."""

    height: int = 320
    width: int = 960
    hfov_deg: float = 90.0  # CARLA's default camera field of view
    window_us: int = 100_000  # paper: 100 ms per estimate
    render_hz: float = 1000.0
    taus: tuple[float, ...] = (0.25, 0.5, 0.75)
    boundary_px: int = 2  # paper (supp., motion in depth): boundaries masked; width is our choice
    # Flow labels only where the point is still in the image at t0 + dt (KITTI "noc"-like; DSEC
    # has no labels there either). Without it the near road at the bottom edge gives flows of
    # several image widths that no 1/8-resolution cost volume can match (choice, see docs).
    flow_in_frame_only: bool = True
    ego_speed_mps: tuple[float, float] = (0.0, 20.0)
    max_yaw_rad: float = 0.35  # total heading change over a sequence is kept below this
    camera_height_m: tuple[float, float] = (1.2, 1.8)
    wall_prob: float = 0.7
    wall_distance_m: tuple[float, float] = (5.0, 12.0)
    wall_height_m: tuple[float, float] = (4.0, 15.0)
    objects_per_second: float = 3.0
    min_objects: int = 2
    max_objects: int = 12
    min_object_depth_m: float = 1.5
    texture_size: int = 256
    esim_refractory_us: float = 100.0

    def __post_init__(self) -> None:
        if self.height < 8 or self.width < 8:
            raise SyntheticError(
                f"SceneConfig: height and width must be >= 8, got {self.height} x {self.width}"
            )
        if not 10.0 <= self.hfov_deg <= 150.0:
            raise SyntheticError(f"SceneConfig.hfov_deg: must be in [10, 150], got {self.hfov_deg}")
        if self.window_us <= 0:
            raise SyntheticError(f"SceneConfig.window_us: must be positive, got {self.window_us}")
        step = 1e6 / self.render_hz if self.render_hz > 0 else 0.0
        if not (self.render_hz > 0 and step >= 1 and self.window_us % round(step) == 0):
            raise SyntheticError(
                f"SceneConfig.render_hz: {self.render_hz} Hz must give an integer step (us) dividing "
                f"window_us {self.window_us}"
            )
        if any(not 0.0 < t < 1.0 for t in self.taus):
            raise SyntheticError(f"SceneConfig.taus: every tau must be in (0, 1), got {self.taus}")
        if self.texture_size < 16 or self.texture_size & (self.texture_size - 1):
            raise SyntheticError(
                f"SceneConfig.texture_size: must be a power of two >= 16, got {self.texture_size}"
            )

    @property
    def step_us(self) -> int:
        return round(1e6 / self.render_hz)

    @property
    def focal_px(self) -> float:
        return self.width / 2.0 / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def intrinsics(self) -> np.ndarray:
        """float64 [3, 3] K; principal point at the image centre ((W - 1) / 2, (H - 1) / 2)."""
        f = self.focal_px
        return np.array(
            [[f, 0.0, (self.width - 1) / 2.0], [0.0, f, (self.height - 1) / 2.0], [0.0, 0.0, 1.0]]
        )
