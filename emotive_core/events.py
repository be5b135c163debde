"""Event arrays: the one structured dtype, construction, validation, sorting and slicing.

An event array is a 1-D numpy structured array of `EVENT_DTYPE`: pixel column `x` and row `y`
(integers, full-sensor pixels), time `t` (int64 microseconds) and polarity `p` (0/1; the
math uses `2 p - 1`). Rectified (sub-pixel) coordinates travel separately as a float
`xy [N, 2]` array (column, row) next to the events; see `check_xy` and `on_sensor_mask`.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cached_property

import numpy as np

from emotive_core.errors import EmotiveError

EVENT_DTYPE = np.dtype([("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "i1")])
_FIELDS = ("x", "y", "t", "p")
_U16_MAX = int(np.iinfo(np.uint16).max)
_F64_EXACT = 2**53  # integers below this are exact in float64


class InvalidEventsError(EmotiveError):
    """An event array (or its coordinates / time window) is malformed."""


def _first_bad(bad: np.ndarray) -> tuple[int, int]:
    """(how many True, index of the first True) of a boolean mask."""
    count = int(np.count_nonzero(bad))
    return count, int(np.argmax(bad)) if count else -1


def _as_1d(name: str, values: object) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise InvalidEventsError(f"events.{name}: expected a 1-D array, got shape {arr.shape}")
    return arr


def _check_integer_range(name: str, arr: np.ndarray, lo: int, hi: int) -> None:
    """Raise unless `arr` has an integer (or bool) dtype and every value is in [lo, hi]."""
    if arr.size == 0:  # an empty list has dtype float64: nothing to convert wrongly
        return
    if arr.dtype.kind not in "iub":
        raise InvalidEventsError(
            f"events.{name}: expected integer values, got dtype {arr.dtype}"
            + (" (pass rectified float coordinates as `xy`)" if name in ("x", "y") else "")
        )
    if arr.dtype.kind == "u" and hi >= int(np.iinfo(arr.dtype).max) and lo <= 0:
        return
    bad = (arr < lo) | (arr > hi)
    count, first = _first_bad(bad)
    if count:
        raise InvalidEventsError(
            f"events.{name}: {count} of {arr.size} values outside [{lo}, {hi}]; "
            f"first bad index {first} ({name}={arr[first]})"
        )


def make_events(x: object, y: object, t: object, p: object) -> np.ndarray:
    """Build a validated `EVENT_DTYPE` array [N] from four equal-length 1-D arrays.

    x, y: integer pixels (0..65535); t: integer microseconds (int64 range); p: 0/1 (bool ok).
    Order is kept as given (no sorting, no sortedness check: see `validate_events`).
    """
    cols = {name: _as_1d(name, v) for name, v in zip(_FIELDS, (x, y, t, p), strict=True)}
    lengths = {name: arr.size for name, arr in cols.items()}
    if len(set(lengths.values())) > 1:
        raise InvalidEventsError(f"events: field lengths differ: {lengths}")
    i64 = np.iinfo(np.int64)
    _check_integer_range("x", cols["x"], 0, _U16_MAX)
    _check_integer_range("y", cols["y"], 0, _U16_MAX)
    if cols["t"].dtype == np.uint64:
        _check_integer_range("t", cols["t"], 0, int(i64.max))
    else:
        _check_integer_range("t", cols["t"], int(i64.min), int(i64.max))
    _check_integer_range("p", cols["p"], 0, 1)
    out = np.empty(lengths["x"], dtype=EVENT_DTYPE)
    for name, arr in cols.items():
        out[name] = arr
    return out


def _check_dtype(events: object) -> np.ndarray:
    if not isinstance(events, np.ndarray):
        raise InvalidEventsError(f"events: expected a numpy structured array, got {type(events).__name__}")
    if events.ndim != 1:
        raise InvalidEventsError(f"events: expected a 1-D array, got shape {events.shape}")
    names = events.dtype.names
    if names is None:
        raise InvalidEventsError(
            f"events: expected a structured array of EVENT_DTYPE, got dtype {events.dtype}"
        )
    for name in _FIELDS:
        if name not in names:
            raise InvalidEventsError(f"events.{name}: field missing (fields are {names}); use make_events()")
        want = EVENT_DTYPE[name]
        got = events.dtype[name]
        if got != want:
            raise InvalidEventsError(f"events.{name}: dtype {got}, expected {want}")
    return events


def check_sensor_size(sensor_size: object) -> tuple[int, int]:
    """Return `(height, width)` as positive ints or raise InvalidEventsError."""
    try:
        # any object may come in: a non-iterable raises TypeError, caught below
        height, width = (int(v) for v in sensor_size)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise InvalidEventsError(f"sensor_size: expected (height, width), got {sensor_size!r}") from None
    if height <= 0 or width <= 0:
        raise InvalidEventsError(f"sensor_size: height and width must be positive, got {sensor_size!r}")
    return height, width


def validate_events(
    events: np.ndarray,
    sensor_size: tuple[int, int] | None = None,
    *,
    require_sorted: bool = True,
) -> np.ndarray:
    """Check an `EVENT_DTYPE` array and return it unchanged.

    Checks: dtype and fields; with `sensor_size=(height, width)`, `x < width` and `y < height`;
    `p` in {0, 1}; with `require_sorted`, `t` non-decreasing. Raises InvalidEventsError naming
    the field, how many events are bad, the first bad index and the limit.
    """
    _check_dtype(events)
    if events.size == 0:
        return events
    if sensor_size is not None:
        height, width = check_sensor_size(sensor_size)
        for name, limit, dim in (("x", width, "width"), ("y", height, "height")):
            col = events[name]
            if int(col.max()) >= limit:
                count, first = _first_bad(col >= limit)
                raise InvalidEventsError(
                    f"events.{name}: {count} of {events.size} events have {name} >= {dim} {limit} "
                    f"(sensor_size (height, width) = ({height}, {width})); "
                    f"first bad index {first} ({name}={col[first]})"
                )
    p = events["p"]
    if p.view(np.uint8).max() > 1:  # -1 as uint8 is 255: one pass catches both sides
        count, first = _first_bad((p != 0) & (p != 1))
        raise InvalidEventsError(
            f"events.p: {count} of {events.size} events have polarity outside {{0, 1}}; "
            f"first bad index {first} (p={p[first]})"
        )
    if require_sorted and events.size > 1:
        t = events["t"]
        back = t[1:] < t[:-1]
        count, first = _first_bad(back)
        if count:
            raise InvalidEventsError(
                f"events.t: {count} of {events.size} events go backwards in time (t must be "
                f"non-decreasing); first bad index {first + 1} (t={t[first + 1]} after "
                f"t={t[first]}); use sort_events()"
            )
    return events


def check_window(events: np.ndarray, t_start: int, t_end: int) -> tuple[int, int]:
    """Check `t_start < t_end` and every event time in the closed window [t_start, t_end] (us)."""
    t_start, t_end = int(t_start), int(t_end)
    if t_end <= t_start:
        raise InvalidEventsError(f"time window: t_end ({t_end} us) must be after t_start ({t_start} us)")
    if events.size:
        t = events["t"]
        if int(t.min()) < t_start or int(t.max()) > t_end:
            count, first = _first_bad((t < t_start) | (t > t_end))
            raise InvalidEventsError(
                f"events.t: {count} of {events.size} events outside the window [{t_start}, {t_end}] us; "
                f"first bad index {first} (t={t[first]}); cut the window with slice_time()"
            )
    return t_start, t_end


def check_xy(xy: object, num_events: int) -> np.ndarray:
    """Validate rectified coordinates: float `[N, 2]` (column x, row y, pixels), all finite."""
    arr = np.asarray(xy)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] != num_events:
        raise InvalidEventsError(
            f"xy: expected shape ({num_events}, 2) (one (x, y) per event), got {arr.shape}"
        )
    if arr.dtype.kind != "f":
        raise InvalidEventsError(f"xy: expected float coordinates, got dtype {arr.dtype}")
    if arr.size and not np.isfinite(arr).all():
        count, first = _first_bad(~np.isfinite(arr).all(axis=1))
        raise InvalidEventsError(f"xy: {count} of {num_events} rows are not finite; first bad index {first}")
    return arr


def on_sensor_mask(xy: np.ndarray, sensor_size: tuple[int, int]) -> np.ndarray:
    """bool [N]: events whose (bi)linear kernel touches the pixel grid, `-1 < x < W`, `-1 < y < H`.

    Rectified events outside this area contribute nothing and are counted as dropped.
    """
    height, width = check_sensor_size(sensor_size)
    x, y = xy[:, 0], xy[:, 1]
    return (x > -1.0) & (x < width) & (y > -1.0) & (y < height)


def is_sorted(events: np.ndarray) -> bool:
    """True when `t` is non-decreasing."""
    t = _check_dtype(events)["t"]
    return bool(t.size < 2 or (t[1:] >= t[:-1]).all())


def sort_events(events: np.ndarray) -> np.ndarray:
    """A copy sorted by `t` (stable: equal times keep their order)."""
    _check_dtype(events)
    return events[np.argsort(events["t"], kind="stable")]


def slice_time(events: np.ndarray, t_start: int, t_end: int, *, assume_sorted: bool = False) -> np.ndarray:
    """View of the events with `t_start <= t < t_end` (us, half-open), by binary search on sorted `t`.

    Checks sortedness (one pass) unless `assume_sorted`.
    """
    _check_dtype(events)
    if t_end < t_start:
        raise InvalidEventsError(f"slice_time: t_end ({t_end} us) is before t_start ({t_start} us)")
    if not assume_sorted:
        validate_events(events, require_sorted=True)
    t = events["t"]
    lo, hi = np.searchsorted(t, [t_start, t_end], side="left")
    return events[lo:hi]


def concatenate_events(parts: Sequence[np.ndarray], *, sort: bool = False) -> np.ndarray:
    """Join event arrays into one new array.

    Without `sort`, every part must be sorted and the parts must follow each other in time
    (non-decreasing across boundaries), else InvalidEventsError naming the part. With
    `sort`, the result is stably sorted by `t`.
    """
    for k, part in enumerate(parts):
        try:
            _check_dtype(part)
        except InvalidEventsError as err:
            raise InvalidEventsError(f"part {k}: {err}") from None
    if not parts:
        return np.empty(0, dtype=EVENT_DTYPE)
    out = np.concatenate([np.asarray(part, dtype=EVENT_DTYPE) for part in parts])
    if sort:
        return out[np.argsort(out["t"], kind="stable")]
    last_t: int | None = None
    last_k = -1
    for k, part in enumerate(parts):
        if part.size == 0:
            continue
        try:
            validate_events(part, require_sorted=True)
        except InvalidEventsError as err:
            raise InvalidEventsError(f"part {k}: {err}") from None
        if last_t is not None and int(part["t"][0]) < last_t:
            raise InvalidEventsError(
                f"events.t: part {k} starts at t={int(part['t'][0])} us, before the end of part "
                f"{last_k} (t={last_t} us); pass sort=True to merge"
            )
        last_t, last_k = int(part["t"][-1]), k
    return out


def polarity_sign(events: np.ndarray) -> np.ndarray:
    """float32 [N]: polarity as -1 / +1 (`2 p - 1`)."""
    p = _check_dtype(events)["p"]
    return (p.astype(np.float32) * np.float32(2.0)) - np.float32(1.0)


class WindowColumns:
    """One window's events, checked, as the flat columns the representations accumulate.

    Built by `prepare_window`; columns are computed once on first use and shared (so a voxel
    and a kymograph of the same window read the structured array once per field).
    """

    def __init__(
        self,
        height: int,
        width: int,
        t_start: int,
        t_end: int,
        events: np.ndarray,
        xy: np.ndarray | None,
        dropped: int,
    ) -> None:
        self.height, self.width = height, width
        self.t_start, self.t_end = t_start, t_end
        self.events, self.xy, self.dropped = events, xy, dropped

    @property
    def size(self) -> int:
        """Number of (kept) events."""
        return int(self.events.size)

    @cached_property
    def pol(self) -> np.ndarray:
        """float64 [N]: polarity -1 / +1."""
        pol = np.multiply(self.events["p"], 2.0, dtype=np.float64)
        pol -= 1.0
        return pol

    @cached_property
    def dt(self) -> np.ndarray:
        """float64 [N]: `t - t_start`, microseconds."""
        if max(abs(self.t_start), abs(self.t_end)) < _F64_EXACT:  # every t in between is exact in float64
            return np.subtract(self.events["t"], float(self.t_start), dtype=np.float64)
        return (self.events["t"] - self.t_start).astype(np.float64)

    @cached_property
    def x(self) -> np.ndarray:
        """intp [N]: integer column."""
        return self.events["x"].astype(np.intp)

    @cached_property
    def y(self) -> np.ndarray:
        """intp [N]: integer row."""
        return self.events["y"].astype(np.intp)


def prepare_window(
    events: np.ndarray,
    sensor_size: tuple[int, int],
    t_start: int,
    t_end: int,
    xy: np.ndarray | None = None,
) -> WindowColumns:
    """Common input checks of the event representations.

    Validates `events` (fields, `x < width`, `y < height`, `p`; sortedness is not needed),
    the window (every `t` in [t_start, t_end] us) and, when given, rectified `xy [N, 2]`.
    Rectified events that miss the sensor (`on_sensor_mask`) are removed and counted in
    `dropped`.
    """
    height, width = check_sensor_size(sensor_size)
    validate_events(events, None if xy is not None else (height, width), require_sorted=False)
    t_start, t_end = check_window(events, t_start, t_end)
    dropped = 0
    if xy is not None:
        xy = check_xy(xy, events.size).astype(np.float64, copy=False)
        keep = on_sensor_mask(xy, (height, width))
        dropped = int(keep.size - np.count_nonzero(keep))
        if dropped:
            events, xy = events[keep], xy[keep]
    return WindowColumns(height, width, t_start, t_end, events, xy, dropped)
