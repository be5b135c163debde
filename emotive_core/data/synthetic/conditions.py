"""Scene conditions of the driving family: lighting, weather and sensor settings (`CONDITIONS`)."""

from __future__ import annotations

from dataclasses import dataclass

from emotive_core.data.synthetic.config import SyntheticError


@dataclass(frozen=True)
class Condition:
    """Lighting / weather / sensor parameter set of one scene condition.

    illumination: radiance scale (linear, 1 = bright day). texture_contrast: albedo
    modulation in (0, 1). dark_level: additive sensor floor (linear; a high floor relative
    to the illumination flattens log contrast). shading: spread of the per-surface brightness
    (0 = flat lighting). noise_rate_hz: background events per pixel per second.
    contrast / threshold_sigma: ESIM threshold and its mismatch. fog_beta (1/m), fog_level
    (fraction of illumination): radiance -> R exp(-beta d) + fog (1 - exp(-beta d)).
    rain_streaks_hz: rain streaks per second per 10^4 pixels.
    """

    name: str
    illumination: float
    texture_contrast: float
    dark_level: float
    shading: float
    noise_rate_hz: float
    contrast: float = 0.2
    threshold_sigma: float = 0.03
    fog_beta: float = 0.0
    fog_level: float = 0.0
    rain_streaks_hz: float = 0.0


CONDITIONS: dict[str, Condition] = {
    c.name: c
    for c in (
        Condition(
            "day", illumination=1.0, texture_contrast=0.7, dark_level=0.01, shading=0.8, noise_rate_hz=0.05
        ),
        Condition(
            "night",
            illumination=0.04,
            texture_contrast=0.6,
            dark_level=0.012,
            shading=0.5,
            noise_rate_hz=5.0,
            threshold_sigma=0.05,
        ),
        Condition(
            "sunset",
            illumination=0.25,
            texture_contrast=0.55,
            dark_level=0.03,
            shading=0.6,
            noise_rate_hz=0.5,
        ),
        Condition(
            "cloudy", illumination=0.6, texture_contrast=0.5, dark_level=0.01, shading=0.1, noise_rate_hz=0.1
        ),
        Condition(
            "fog",
            illumination=0.8,
            texture_contrast=0.6,
            dark_level=0.01,
            shading=0.4,
            noise_rate_hz=0.05,
            fog_beta=0.06,
            fog_level=0.75,
        ),
        Condition(
            "rain",
            illumination=0.45,
            texture_contrast=0.55,
            dark_level=0.02,
            shading=0.3,
            noise_rate_hz=0.3,
            rain_streaks_hz=150.0,
        ),
    )
}
CONDITION_NAMES: tuple[str, ...] = tuple(CONDITIONS)


def get_condition(name: str) -> Condition:
    """The named condition or SyntheticError listing the known names."""
    try:
        return CONDITIONS[name]
    except KeyError:
        raise SyntheticError(f"condition {name!r} unknown; known: {', '.join(CONDITION_NAMES)}") from None
