"""Prophesee files: RAW (EVT 2.0, EVT 2.1, EVT 3.0) and DAT (CD events).

Both start with ASCII header lines beginning with `%`. RAW: `% format EVT3;height=720;width=1280`
(Metavision >= 4), or the older `% evt 3.0` / `% geometry 1280x720`. DAT: `% Height 720`,
`% Width 1280`, `% Version 2`, then two bytes (event type, event size), then fixed-size events.

Conventions:
- RAW: time is the sensor's microsecond counter; EVT 3.0 through the project's word decoder
  (`evt3_words`, 24-bit counter unrolled), EVT 2.0 / 2.1 by `_decode_evt2` (34-bit time;
  faery 0.7.1 refuses the `% format EVT21` header Metavision writes); events before the
  first TIME_HIGH have no time and are skipped;
  polarity 1 = ON (CD_ON / EVT_POS), as written by the sensor.
- DAT: `uint32` t (us, unrolled where it wraps), `uint32` x bits 0-13, y bits 14-27,
  p bits 28-31 (1 = ON; any non-zero value is ON).
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from emotive_core.recordings.base import (
    SIZE_HINT,
    MissingSensorSizeError,
    Recording,
    RecordingFormatError,
    TruncatedRecordingError,
    build_chunk,
)

__all__ = ["DatRecording", "RawRecording", "read_percent_header"]

#: Bytes read per step from a RAW file (bounded memory).
_RAW_BLOCK = 1 << 22
_DAT_BLOCK = 1 << 20  # events
_RAW_VERSIONS = {
    "evt3": "evt3",
    "evt3.0": "evt3",
    "evt2": "evt2",
    "evt2.0": "evt2",
    "evt21": "evt2.1",
    "evt2.1": "evt2.1",
}


def read_percent_header(path: Path) -> tuple[list[str], int]:
    """The `%` header lines of a Prophesee file (without the `% `) and the byte offset after them."""
    lines: list[str] = []
    with open(path, "rb") as f:
        offset = 0
        while True:
            first = f.read(1)
            if first != b"%":
                break
            line = f.readline()
            offset += 1 + len(line)
            text = line.decode("latin-1").strip()
            if not line.endswith(b"\n"):
                raise TruncatedRecordingError(f"{path}: the file ends inside its '%' header")
            lines.append(text)
            if text == "end":
                break
    return lines, offset


def _raw_header(path: Path, lines: list[str]) -> tuple[str, tuple[int, int] | None]:
    """(version "evt2" | "evt2.1" | "evt3", (height, width) or None) from RAW header lines."""
    version: str | None = None
    size: tuple[int, int] | None = None
    for line in lines:
        key, _, value = line.partition(" ")
        key = key.lower()
        if key == "format":
            name, *opts = value.split(";")
            version = _RAW_VERSIONS.get(name.strip().lower().replace(" ", ""))
            if version is None:
                raise RecordingFormatError(f"{path}: RAW '% format {value}' is not EVT 2.0, 2.1 or 3.0")
            kv = dict(o.split("=", 1) for o in opts if "=" in o)
            if "height" in kv and "width" in kv:
                size = (int(kv["height"]), int(kv["width"]))
        elif key == "evt" and version is None:
            version = _RAW_VERSIONS.get("evt" + value.strip())
            if version is None:
                raise RecordingFormatError(f"{path}: RAW '% evt {value}' is not 2.0, 2.1 or 3.0")
        elif key == "geometry" and size is None:
            m = re.fullmatch(r"\s*(\d+)\s*x\s*(\d+)\s*", value)
            if not m:
                raise RecordingFormatError(f"{path}: RAW '% geometry {value}': expected WIDTHxHEIGHT")
            size = (int(m.group(2)), int(m.group(1)))
    if version is None:
        raise RecordingFormatError(
            f"{path}: RAW header names no event format ('% format EVT3;...' or '% evt 3.0' missing)"
        )
    return version, size


class RawRecording(Recording):
    """Prophesee RAW, EVT 2.0 / 2.1 / 3.0 (module docstring: conventions)."""

    def __init__(self, path: str | os.PathLike[str], sensor_size: tuple[int, int] | None = None) -> None:
        path = Path(path)
        lines, self._offset = read_percent_header(path)
        if not lines:
            raise RecordingFormatError(
                f"{path}: a Prophesee RAW file starts with '%' header lines; none found"
            )
        self.version, header_size = _raw_header(path, lines)
        size = header_size or sensor_size
        if size is None:
            raise MissingSensorSizeError(
                f"{path}: the RAW header has no '% format ...;height=;width=' nor '% geometry'; "
                f"{SIZE_HINT}"
            )
        self.format = f"prophesee-raw-{self.version.replace('.', '')}"
        super().__init__(path, sensor_size or size)
        word = 2 if self.version == "evt3" else (8 if self.version == "evt2.1" else 4)
        n = self.path.stat().st_size - self._offset
        if n % word:
            raise TruncatedRecordingError(
                f"{self.path}: {n} payload bytes is not a whole number of {word}-byte {self.version} words "
                "(the file ends mid-word)"
            )

    def _parts(self) -> Iterator[np.ndarray]:
        if self.version == "evt3":
            yield from self._evt3_parts()
        else:
            yield from self._evt2_parts()

    def _evt3_parts(self) -> Iterator[np.ndarray]:
        from emotive_core.recordings.evt3_words import Evt3State, decode_evt3

        h, w = self.sensor_size
        state = Evt3State()
        with open(self.path, "rb") as f:
            f.seek(self._offset)
            while block := f.read(_RAW_BLOCK):
                res = decode_evt3(np.frombuffer(block, dtype=np.uint8), state, width=w, height=h)
                state = res.state
                if res.events.size:
                    yield res.events

    def _evt2_parts(self) -> Iterator[np.ndarray]:
        h, w = self.sensor_size
        wide = self.version == "evt2.1"
        dtype = "<u8" if wide else "<u4"
        high = -1  # last TIME_HIGH (t >> 6); -1: none yet, events before it have no time
        with open(self.path, "rb") as f:
            f.seek(self._offset)
            while block := f.read(_RAW_BLOCK // (4 if wide else 1)):
                words = np.frombuffer(block, dtype=dtype).astype(np.uint64)
                ev, high = _decode_evt2(words, high, wide)
                if ev.size:
                    yield ev


def _decode_evt2(words: np.ndarray, high: int, wide: bool) -> tuple[np.ndarray, int]:
    """EVT 2.0 (uint32 words) / EVT 2.1 (uint64 words) -> events, and the last TIME_HIGH.

    EVT 2.0: type bits 31-28 (0 CD_OFF, 1 CD_ON, 8 TIME_HIGH = t >> 6 in bits 27-0), CD: t & 63
    in bits 27-22, x 21-11, y 10-0. EVT 2.1: the same in bits 63-32, plus for CD a 32-bit mask
    (bits 31-0) of the pixels x + i, x aligned on 32. Other types (triggers, others) are skipped.
    """
    top = words >> np.uint64(32) if wide else words
    code = (top >> np.uint64(28)).astype(np.int64)
    is_th = code == 8
    pos = np.flatnonzero(is_th)
    th = (top[pos] & np.uint64(0x0FFFFFFF)).astype(np.int64)
    idx = np.maximum.accumulate(np.where(is_th, np.arange(words.size), -1)) if words.size else pos
    cur = np.where(idx >= 0, np.concatenate(([high], th))[np.searchsorted(pos, idx, side="right")], high)
    cd = ((code == 0) | (code == 1)) & (cur >= 0)
    t = (cur[cd] << 6) | ((top[cd] >> np.uint64(22)) & np.uint64(63)).astype(np.int64)
    x = ((top[cd] >> np.uint64(11)) & np.uint64(0x7FF)).astype(np.int64)
    y = (top[cd] & np.uint64(0x7FF)).astype(np.int64)
    p = code[cd].astype(np.int8)
    if wide:
        mask = (words[cd] & np.uint64(0xFFFFFFFF)).astype("<u4")
        bits = np.unpackbits(mask.view(np.uint8).reshape(-1, 4), axis=1, bitorder="little")
        row, bit = np.nonzero(bits)  # word order, then increasing x
        x, y, t, p = x[row] + bit, y[row], t[row], p[row]
    new_high = int(th[-1]) if th.size else high
    return build_chunk(x, y, t, p), new_high


class DatRecording(Recording):
    """Prophesee DAT with CD events (module docstring: layout and conventions)."""

    format = "prophesee-dat"

    def __init__(self, path: str | os.PathLike[str], sensor_size: tuple[int, int] | None = None) -> None:
        path = Path(path)
        lines, offset = read_percent_header(path)
        info = {}
        for line in lines:
            key, _, value = line.partition(" ")
            info[key.lower()] = value.strip()
        size = (int(info["height"]), int(info["width"])) if "height" in info and "width" in info else None
        if size is None and sensor_size is None:
            raise MissingSensorSizeError(
                f"{path}: the DAT header has no '% Height' / '% Width'; {SIZE_HINT}"
            )
        # not both None: the MissingSensorSizeError above
        super().__init__(path, sensor_size or size)  # type: ignore[arg-type]
        with open(path, "rb") as f:
            f.seek(offset)
            head = f.read(2)
        if len(head) < 2:
            raise TruncatedRecordingError(f"{path}: DAT file ends before its (event type, event size) bytes")
        ev_type, ev_size = head[0], head[1]
        if ev_size != 8:
            raise RecordingFormatError(
                f"{path}: DAT event size {ev_size} bytes; only 8-byte CD events are read"
            )
        if ev_type not in (0, 12):  # 0x00 / 0x0C: CD events (Metavision file types)
            raise RecordingFormatError(f"{path}: DAT event type {ev_type:#04x} is not CD (0x00 or 0x0c)")
        self._offset = offset + 2
        n = path.stat().st_size - self._offset
        if n % 8:
            raise TruncatedRecordingError(f"{path}: {n} event bytes is not a whole number of 8-byte events")
        self.num_events = n // 8

    def _parts(self) -> Iterator[np.ndarray]:
        if not self.num_events:
            return
        raw = np.memmap(self.path, dtype="<u4", mode="r", offset=self._offset, shape=(self.num_events, 2))
        wraps = 0
        last = None
        for a in range(0, self.num_events, _DAT_BLOCK):
            blk = np.asarray(raw[a : a + _DAT_BLOCK])
            t32 = blk[:, 0].astype(np.int64)
            # uint32 us wraps after 71.6 min: a drop by more than half the range is a wrap
            prev = np.concatenate(([t32[0] if last is None else last], t32[:-1]))
            wrap = np.cumsum(prev - t32 > (1 << 31))
            t = t32 + ((wraps + wrap) << 32)
            wraps += int(wrap[-1])
            last = int(t32[-1])
            word = blk[:, 1]
            yield build_chunk(word & 0x3FFF, (word >> 14) & 0x3FFF, t, ((word >> 28) != 0).astype(np.int8))
        del raw
