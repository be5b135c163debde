"""16-bit PNG reading with Pillow (DSEC flow: 16-bit RGB; disparity: 16-bit grey).

Pillow opens 16-bit RGB PNGs as 8-bit "RGB" (it keeps only the high byte). Its PNG decoder
still undoes the zlib compression and the row filters correctly for 6-byte pixels, so we
decode the file twice through Pillow's own raw modes: "RGB;16B" yields the high bytes,
"RGB;16L" (read from big-endian data) the low bytes, and value = 256 * high + low. Grey
16-bit PNGs open as "I;16" / "I;16B" and need no trick.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image, ImageFile, UnidentifiedImageError

from emotive_core.data.sample import DatasetError


def _open(path: Path) -> ImageFile.ImageFile:
    if not path.is_file():
        raise DatasetError(f"{path}: PNG file not found")
    try:
        return Image.open(path)
    except (UnidentifiedImageError, OSError) as err:
        raise DatasetError(f"{path}: not a readable PNG ({err})") from None


def _decode_with(path: Path, rawmode: str) -> np.ndarray:
    with _open(path) as im:
        tile = im.tile[0]
        # a plain tuple for a Pillow whose tiles are not yet the `_Tile` named tuple (< 11)
        im.tile = [tile._replace(args=rawmode) if hasattr(tile, "_replace") else (*tile[:3], rawmode)]  # type: ignore[list-item]
        im.load()
        return np.asarray(im, dtype=np.uint8)


def read_png16(path: str | os.PathLike[str]) -> np.ndarray:
    """uint16 [H, W] (grey) or [H, W, 3] (RGB, channel order R, G, B as stored) of a 16-bit PNG.

    Raises DatasetError naming the file when it is missing, corrupt or not 16-bit grey / RGB.
    """
    p = Path(path)
    try:
        with _open(p) as im:
            mode, fmt = im.mode, im.format
            rawmode = im.tile[0][3] if im.tile else None
            if fmt != "PNG":
                raise DatasetError(f"{p}: expected a PNG, got format {fmt}")
            if mode in ("I;16", "I;16B", "I;16L"):
                im.load()
                return np.asarray(im, dtype=np.uint16).copy()
            if mode == "I" and rawmode in ("I;16B", "I;16", "I;16L"):
                im.load()
                return np.asarray(im).astype(np.uint16)
        if mode == "RGB" and rawmode == "RGB;16B":
            hi = _decode_with(p, "RGB;16B").astype(np.uint16)
            lo = _decode_with(p, "RGB;16L").astype(np.uint16)
            return (hi << 8) | lo
    except DatasetError:
        raise
    except (OSError, ValueError, SyntaxError, IndexError) as err:
        raise DatasetError(f"{p}: corrupt PNG ({err})") from None
    raise DatasetError(f"{p}: expected a 16-bit grey or 16-bit RGB PNG, got mode {mode} (raw {rawmode})")
