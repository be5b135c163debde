"""Prophesee EVT 3.0 (`evt3`) words: the word types, the decoder state and result, the errors.

The stream is 16-bit little-endian words, type in bits 15..12 (ros-event-camera /
event_camera_codecs `evt3_decoder.h`): nothing is emitted until a TIME_HIGH followed by a
TIME_LOW has been seen; TIME_LOW and TIME_HIGH update the time of the events that follow
them; the event time is `(time_high << 12) | time_low` microseconds, plus `2^24` us for each
wrap of the 24-bit counter (a wrap is a TIME_HIGH that drops by more than `WRAP_TOLERANCE`);
the ADDR_Y system-type bit 11 (master / slave camera) is ignored. Events outside the sensor,
words of unknown type and events before the first valid time are counted, not emitted.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_core.numba_kernels import KernelBackendError

ADDR_Y, ADDR_X, VECT_BASE_X, VECT_12, VECT_8 = 0, 2, 3, 4, 5
TIME_LOW, CONTINUED_4, TIME_HIGH, EXT_TRIGGER, OTHERS, CONTINUED_12 = 6, 7, 8, 10, 14, 15
#: Bit k set: word type k is not defined by EVT 3.0 (1, 9, 11, 12, 13); such words are counted.
UNKNOWN_BITS = sum(1 << k for k in (1, 9, 11, 12, 13))
#: A TIME_HIGH that goes back by at most this many steps is jitter, not a wrap (upstream value).
WRAP_TOLERANCE = 10
#: Largest coordinate evt3 can carry (11 bits).
MAX_COORD = 2047
#: External trigger records: time (us), edge (0 falling / 1 rising), channel id.
TRIGGER_DTYPE = np.dtype([("t", "<i8"), ("edge", "u1"), ("id", "u1")])
#: [4096] set bits of each 12-bit payload (int64 and uint8).
POPCOUNT = np.array([bin(i).count("1") for i in range(1 << 12)], dtype=np.int64)
POPCOUNT_U8 = POPCOUNT.astype(np.uint8)


class Evt3FormatError(EmotiveError):
    """An evt3 buffer that cannot be decoded (odd byte count, wrong dtype) or events evt3 cannot encode."""


class Evt3BackendError(KernelBackendError):
    """An unknown decoder backend name, or `backend="numba"` where numba cannot be used."""


@dataclass
class Evt3State:
    """Decoder state carried from one packet to the next.

    `high` is the full high time `t >> 12` including the wrap count (so `high >> 12` wraps);
    `low` the last TIME_LOW (12 bits); `y` the last ADDR_Y; `base_x`/`polarity` the vector state.
    `first_time_us` is the sensor time at which the time first became valid (None before).
    """

    has_valid_time: bool = False
    high: int = 0
    low: int = 0
    y: int = 0
    base_x: int = 0
    polarity: int = 0
    first_time_us: int | None = None

    @property
    def time_us(self) -> int:
        """Current decoder time in microseconds."""
        return (self.high << 12) | self.low


@dataclass
class Evt3DecodeResult:
    """What one buffer decoded to: events [N] `EVENT_DTYPE`, triggers [M] `TRIGGER_DTYPE`, counts."""

    events: np.ndarray
    triggers: np.ndarray
    out_of_range: int = 0
    unknown_words: int = 0
    before_valid_time: int = 0
    wraps: int = 0
    state: Evt3State = field(default_factory=Evt3State)


_WORD = np.dtype("<u2")


def as_words(buf: object) -> np.ndarray:
    """C-contiguous uint16 little-endian view [N] of a byte buffer (numpy uint8/uint16, bytes,
    array('B'), list)."""
    if isinstance(buf, np.ndarray):
        if buf.dtype == np.uint16 and buf.ndim == 1:
            return np.ascontiguousarray(buf, dtype=_WORD)
        if buf.dtype != np.uint8 or buf.ndim != 1:
            raise Evt3FormatError(f"evt3 buffer: expected 1-D uint8 bytes, got {buf.dtype} shape {buf.shape}")
        raw = buf
    elif isinstance(buf, list):
        raw = np.asarray(buf)
        if raw.size and (raw.dtype.kind not in "iu" or raw.min() < 0 or raw.max() > 255):
            raise Evt3FormatError("evt3 buffer: a list payload must hold integers 0..255")
        raw = raw.astype(np.uint8)
    else:
        try:
            # any payload object may come in: a non-buffer raises TypeError, caught below
            raw = np.frombuffer(buf, dtype=np.uint8)  # type: ignore[call-overload]
        except TypeError:
            raise Evt3FormatError(f"evt3 buffer: unsupported payload type {type(buf).__name__}") from None
    if raw.size % 2:
        raise Evt3FormatError(f"evt3 buffer: {raw.size} bytes is not a whole number of 16-bit words")
    return np.ascontiguousarray(raw).view(_WORD)
