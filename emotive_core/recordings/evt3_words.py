"""Prophesee EVT 3.0 (`evt3`) word decoder and encoder, numba + vectorised numpy.

The one evt3 decoder of the project: Prophesee RAW files (`emotive_core.recordings`) and ROS
`EventPacket`s (`msg_adapters.events`) both decode through `decode_evt3`. No ROS and no
message logic here. The decoder state (`Evt3State`) carries across packets.

One concern a module: the word types, state and errors (`evt3_format`), a numba-compiled
one-pass state machine (`evt3_numba`, the default when numba imports; compiled on first use,
cached on disk) and a vectorised numpy decoder (`evt3_numpy`, the fallback; `EMOTIVE_NO_NUMBA=1`
or `backend="numpy"` forces it) that give identical results, and the encoder (`evt3_encode`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Literal

import numpy as np

from emotive_core.numba_kernels import Backend
from emotive_core.recordings import evt3_numba
from emotive_core.recordings.evt3_encode import Evt3EncoderState, encode_evt3
from emotive_core.recordings.evt3_format import (
    ADDR_X,
    ADDR_Y,
    CONTINUED_4,
    CONTINUED_12,
    EXT_TRIGGER,
    OTHERS,
    TIME_HIGH,
    TIME_LOW,
    TRIGGER_DTYPE,
    VECT_8,
    VECT_12,
    VECT_BASE_X,
    WRAP_TOLERANCE,
    Evt3BackendError,
    Evt3DecodeResult,
    Evt3FormatError,
    Evt3State,
    as_words,
)
from emotive_core.recordings.evt3_numpy import decode_numpy

__all__ = [
    "ADDR_X",
    "ADDR_Y",
    "CONTINUED_4",
    "CONTINUED_12",
    "EXT_TRIGGER",
    "OTHERS",
    "TIME_HIGH",
    "TIME_LOW",
    "TRIGGER_DTYPE",
    "VECT_8",
    "VECT_12",
    "VECT_BASE_X",
    "WRAP_TOLERANCE",
    "Evt3BackendError",
    "Evt3DecodeResult",
    "Evt3EncoderState",
    "Evt3FormatError",
    "Evt3State",
    "decode_evt3",
    "encode_evt3",
    "evt3_backend",
]


def decode_evt3(
    buf: object,
    state: Evt3State | None = None,
    *,
    width: int,
    height: int,
    backend: Backend = "auto",
    out: np.ndarray | None = None,
) -> Evt3DecodeResult:
    """Decode one evt3 buffer; returns events (x < width, y < height, t in us) and the new state.

    `state` is not modified; pass `result.state` to the next call. `backend`: "auto" (numba
    when it imports and `EMOTIVE_NO_NUMBA` is unset, else numpy), "numba" or "numpy"; both
    give identical results. Raises Evt3FormatError for an odd byte count or a payload that is
    not bytes, Evt3BackendError for an unknown backend or "numba" without numba. `out`: a
    writable C-contiguous EVENT_DTYPE array the numba backend decodes into where it holds the
    decoder's bound (the result's events are then a view of its head; compare their address);
    elsewhere the events are a new array.
    """
    if width <= 0 or height <= 0:
        raise Evt3FormatError(f"evt3: sensor size must be positive, got width={width} height={height}")
    kernel = evt3_numba.KERNELS.select(backend, Evt3BackendError)
    words = as_words(buf)
    st = state if state is not None else Evt3State()
    if kernel is not None:
        return evt3_numba.decode_numba(words, st, int(width), int(height), kernel, out)
    return decode_numpy(words, replace(st), int(width), int(height))


def evt3_backend() -> Literal["numba", "numpy"]:
    """The backend `decode_evt3(backend="auto")` uses now (compiles the numba kernels if needed)."""
    return evt3_numba.KERNELS.backend()
