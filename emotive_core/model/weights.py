"""The embedded default model: a checkpoint shipped inside the package (`emotive_core/weights/`)."""

from __future__ import annotations

import math
import os
from importlib import resources
from pathlib import Path

DEFAULT_WEIGHTS = "default.pt"
DEFAULT_SHA256 = "default.pt.sha256"  # `sha256sum` line of the shipped file, checked on every load
MODEL_CARD = "MODEL_CARD.md"
# Points the node, the bag tool and the demo at another checkpoint (or "" for none).
ENV_VAR = "EMOTIVE_DEFAULT_CHECKPOINT"
#: `extra` key of a published checkpoint's input size (H, W) for `input_scale: auto`
INPUT_SIZE_KEY = "input_size"


def default_checkpoint() -> Path | None:
    """Path of the embedded default checkpoint, or None if this build ships none.

    `$EMOTIVE_DEFAULT_CHECKPOINT` overrides it (an empty value means "no default model").
    """
    override = os.environ.get(ENV_VAR)
    if override is not None:
        return Path(override).expanduser() if override else None
    path = Path(str(resources.files("emotive_core") / "weights" / DEFAULT_WEIGHTS))
    return path if path.is_file() else None


def model_card() -> Path | None:
    """Path of the default model's card (training command, data, metrics), if shipped."""
    path = Path(str(resources.files("emotive_core") / "weights" / MODEL_CARD))
    return path if path.is_file() else None


def training_input_size(extra: dict | None) -> tuple[int, int] | None:
    """(H, W) whose pixel count `input_scale: auto` brings a sensor to, from a checkpoint's `extra`
    metadata; None (auto runs at scale 1) when it does not say. Read, in order:
    `extra["input_size"]` (stamped when a checkpoint is published, `scripts/publish_default.py`),
    None for a model trained on crops (`augment.crop`: crops keep the sensor's pixel scale),
    `extra["train_size"]` (written by `emotive-train`), the size of generated training data
    (`...["data"]["generate"]` when `data.root` is unset).
    """
    if not extra:
        return None
    stamped = extra.get(INPUT_SIZE_KEY)
    if stamped is not None:
        try:
            h, w = (int(v) for v in stamped)
        except (TypeError, ValueError):
            h = w = 0
        if h <= 0 or w <= 0:
            raise ValueError(
                f"checkpoint extra[{INPUT_SIZE_KEY!r}] = {stamped!r}: expected [H, W], positive ints"
            )
        return h, w
    data = (extra.get("train_config") or {}).get("data") or {}
    if (data.get("augment") or {}).get("crop"):
        return None  # crops of frames at the sensor's own pixel scale (its train_size is the crop)
    size = extra.get("train_size")
    if size is not None:
        return int(size[0]), int(size[1])
    gen = data.get("generate") or {}
    if data.get("root") is None and gen.get("height") and gen.get("width"):
        return int(gen["height"]), int(gen["width"])
    return None


#: `input_scale: auto` never goes below this (the node's input_scale range, 1/8).
MIN_INPUT_SCALE = 0.125


def auto_input_scale(sensor_size: tuple[int, int], train_size: tuple[int, int] | None) -> float:
    """The input scale that brings `sensor_size` (H, W) to the training size's pixel count:
    `sqrt(h w / (H W))` clipped to [1/8, 1]; 1 when the training size is unknown."""
    if train_size is None:
        return 1.0
    ratio = math.sqrt(train_size[0] * train_size[1] / (sensor_size[0] * sensor_size[1]))
    return min(1.0, max(MIN_INPUT_SCALE, ratio))


#: the label-free tools (`emotive-eval --unlabelled`, `emotive-adapt`) run the network on events scaled so
#: the sensor's longer side is at most this many px (design choice: the default model was trained at
#: 96 x 128 and CPU time grows with the pixel count). The node uses `auto_input_scale` instead.
AUTO_INPUT_SIDE_PX = 128


def longer_side_input_scale(size: tuple[int, int]) -> float:
    """`min(1, AUTO_INPUT_SIDE_PX / max(H, W))` for an (H, W) sensor: the label-free tools' auto scale."""
    return min(1.0, AUTO_INPUT_SIDE_PX / float(max(size)))


def shipped_sha256(path: str | os.PathLike[str]) -> str | None:
    """The SHA-256 (hex) that the package ships for `path` when it is the embedded default, else None."""
    weights = Path(str(resources.files("emotive_core") / "weights"))
    try:
        if Path(path).resolve() != (weights / DEFAULT_WEIGHTS).resolve():
            return None
        return (weights / DEFAULT_SHA256).read_text().split()[0]
    except (OSError, IndexError):
        return None
