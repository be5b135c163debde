"""Event messages in: one stateful decoder per topic, for every supported message type.

`PacketDecoder.decode(msg)` takes `event_camera_msgs/EventPacket` (encodings `evt3`, `mono`,
`libcaer`), `event_array_msgs/EventArray` (same fields), `dvs_msgs/EventArray` or
`prophesee_event_msgs/EventArray`, as rclpy or rosbags messages (duck-typed on the
fields; the payload may be numpy, bytes, array('B') or a list), and returns an
`EVENT_DTYPE` array. The evt3 decoder state carries across packets.

Event time (us) and ROS time (ns) per encoding (`to_ros_time_ns`):
- evt3: `t` is the sensor's microsecond counter (24-bit wraps unrolled). ROS time =
  `t * 1000 + offset`, `offset` = header stamp of the first packet minus the sensor time
  at which that packet's time became valid (ROS-time clock drift is not modelled).
  The words alone cannot tell a 24-bit wrap from a jump back (a looped bag, a sensor reset,
  garbage words): a packet in which the word decoder took a wrap is checked against its
  header stamp. If its end time without those wraps is nearer the time the stamp predicts
  (`(stamp - offset) / 1000`), the time jumped back: the wraps are undone. On a jump back,
  or where the stamp disagrees with both by more than `TIME_RESET_TOLERANCE_US`, the offset
  is re-anchored on the first event after the jump (to the packet's stamp) and
  `stats.time_resets` counts it.
- mono: `t = (time_base + offset) // 1000` (sensor time). ROS time = `header.stamp + offset`
  (event_camera_msgs README), i.e. `t * 1000 + (stamp - time_base)` of the first packet
  (exact to the rounded-down sub-microsecond part).
- libcaer: `time_base` already is ROS time (host time at driver start plus sensor time), so
  `t = time_base // 1000 + ts`, and ROS time = `t * 1000 + time_base % 1000` (exact).
- dvs / prophesee arrays: `ts` is ROS time; `t = sec * 1e6 + nanosec // 1000`, ROS time =
  `t * 1000` (sub-microsecond part rounded down).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any, Literal, overload

import numpy as np

from emotive_core.errors import EmotiveError
from emotive_core.events import EVENT_DTYPE
from emotive_core.recordings.evt3_words import Evt3DecodeResult, Evt3State, decode_evt3
from msg_adapters.legacy import decode_legacy
from msg_adapters.libcaer import decode_libcaer
from msg_adapters.mono import decode_mono

#: An event message (EventPacket or a legacy EventArray) or its stamp, as rclpy or rosbags
#: builds it: classes without annotations, read by attribute.
RosMsg = Any

__all__ = [
    "SUPPORTED_ENCODINGS",
    "DecoderStateError",
    "DecoderStats",
    "EventMessageError",
    "PacketDecoder",
    "SensorSizeError",
    "UnsupportedEncodingError",
    "decode_packet",
    "stamp_to_ns",
]

SUPPORTED_ENCODINGS: tuple[str, ...] = ("evt3", "mono", "libcaer")
#: evt3: stamp vs sensor time disagreement (us) past which a wrap packet re-anchors the ROS time
#: (drivers stamp packets within a few ms of their events; a 24-bit epoch is 16.78 s)
TIME_RESET_TOLERANCE_US = 100_000


class EventMessageError(EmotiveError):
    """A message that is not one of the supported event messages (missing fields)."""


class UnsupportedEncodingError(EmotiveError):
    """An EventPacket encoding this decoder does not implement."""


class SensorSizeError(EmotiveError):
    """A zero sensor size, or one that changes between packets of one topic."""


class DecoderStateError(EmotiveError):
    """A question the decoder cannot answer yet (e.g. ROS time before the first packet)."""


@dataclass
class DecoderStats:
    """Counts over all packets of one decoder.

    `dropped` is everything not decoded: events outside the sensor (`out_of_range`), invalid
    events (`invalid`: libcaer valid bit clear or negative time), evt3 events before the first
    valid time (`before_valid_time`), evt3 words of unknown type (`unknown_words`) and whole
    packets that failed to decode (`bad_packets`, with `errors="drop"`; the last message is kept
    in `last_error`). `seq_gaps` counts messages lost according to `seq`; `seq_resets` counts
    packets whose `seq` did not increase; `time_resets` counts evt3 packets whose time jumped
    back or disagreed with the header stamp, so that the sensor-to-ROS time was re-anchored.
    """

    packets: int = 0
    events: int = 0
    seq_gaps: int = 0
    seq_resets: int = 0
    dropped: int = 0
    out_of_range: int = 0
    invalid: int = 0
    before_valid_time: int = 0
    unknown_words: int = 0
    bad_packets: int = 0
    triggers: int = 0
    wraps: int = 0
    time_resets: int = 0
    last_error: str | None = None

    def as_dict(self) -> dict[str, object]:
        """The counts as a plain dict (for printing and JSON)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def summary(self) -> str:
        """One line: the non-zero counts."""
        parts = [f"{k}={v}" for k, v in self.as_dict().items() if v and k != "last_error"]
        if self.last_error:
            parts.append(f"last_error={self.last_error!r}")
        return ", ".join(parts) if parts else "nothing decoded"


def stamp_to_ns(stamp: RosMsg) -> int:
    """builtin_interfaces/Time (`sec`, `nanosec`) -> int nanoseconds."""
    try:
        return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    except AttributeError:
        raise EventMessageError(
            f"header.stamp: expected sec and nanosec, got {type(stamp).__name__}"
        ) from None


def _is_packet(msg: RosMsg) -> bool:
    return all(hasattr(msg, f) for f in ("encoding", "events", "time_base", "width", "height"))


def _is_legacy(msg: RosMsg) -> bool:
    if not all(hasattr(msg, f) for f in ("events", "width", "height")) or hasattr(msg, "encoding"):
        return False
    ev = msg.events
    return isinstance(ev, Sequence) and not isinstance(ev, bytes | bytearray | str)


class PacketDecoder:
    """Stateful decoder for the event messages of one topic (see the module docstring).

    `errors="drop"` (default) counts a packet whose payload cannot be decoded (odd byte
    count, wrong payload type) in `stats.bad_packets` and returns no events for it;
    `errors="raise"` lets the typed error through. An unsupported encoding, a zero or
    changing sensor size and a message of another type always raise.
    """

    def __init__(self, *, errors: Literal["drop", "raise"] = "drop") -> None:
        if errors not in ("drop", "raise"):
            raise EmotiveError(f"PacketDecoder: errors must be 'drop' or 'raise', got {errors!r}")
        self.errors = errors
        self.stats = DecoderStats()
        self.encoding: str | None = None
        self._size: tuple[int, int] | None = None
        self._evt3 = Evt3State()
        self._last_seq: int | None = None
        self._ros_offset_ns: int | None = None
        self._first_stamp_ns: int | None = None
        self._offset_before_reset: int | None = None  # evt3: offset replaced by the last re-anchor

    @property
    def sensor_size(self) -> tuple[int, int] | None:
        """(height, width) in pixels from the messages; None before the first one."""
        return self._size

    def _check_size(self, msg: RosMsg) -> tuple[int, int]:
        height, width = int(msg.height), int(msg.width)
        if height <= 0 or width <= 0:
            raise SensorSizeError(
                f"event message: sensor size height={height} width={width} must be positive"
            )
        if self._size is not None and self._size != (height, width):
            raise SensorSizeError(
                f"event message: sensor size changed from (height, width) = {self._size} to {(height, width)}"
            )
        self._size = (height, width)
        return height, width

    def _check_kind(self, kind: str) -> None:
        if self.encoding is not None and self.encoding != kind:
            raise UnsupportedEncodingError(
                f"event message: encoding changed from {self.encoding!r} to {kind!r} on one topic"
            )
        self.encoding = kind

    def decode(self, msg: RosMsg) -> np.ndarray:
        """Decode one message to `EVENT_DTYPE` events [N] (t in us, inside the sensor)."""
        if _is_packet(msg):
            return self._decode_packet(msg)
        if _is_legacy(msg):
            return self._decode_legacy(msg)
        raise EventMessageError(
            f"unsupported event message {getattr(msg, '__msgtype__', type(msg).__name__)}: expected an "
            "EventPacket / event_array_msgs EventArray (encoding, time_base, events bytes) or a "
            "dvs_msgs / prophesee_event_msgs EventArray (events list)"
        )

    def _decode_packet(self, msg: RosMsg) -> np.ndarray:
        self._count_seq(msg)  # first: a packet rejected below is not also counted as a seq gap
        encoding = str(msg.encoding)
        if encoding not in SUPPORTED_ENCODINGS:
            raise UnsupportedEncodingError(
                f"EventPacket.encoding {encoding!r} is not supported "
                f"(supported: {', '.join(SUPPORTED_ENCODINGS)})"
            )
        if bool(getattr(msg, "is_bigendian", False)):
            raise UnsupportedEncodingError(
                f"EventPacket: is_bigendian=true is not supported for {encoding!r}"
            )
        self._check_kind(encoding)
        height, width = self._check_size(msg)
        stamp_ns = stamp_to_ns(msg.header.stamp)
        time_base = int(msg.time_base)
        st = self.stats
        st.packets += 1
        try:
            if encoding == "evt3":
                res = decode_evt3(msg.events, self._evt3, width=width, height=height)
                became_valid = res.state.has_valid_time and not self._evt3.has_valid_time
                if res.wraps:
                    wraps = self._check_evt3_wraps(res, self._evt3.high >> 12, stamp_ns)
                else:
                    wraps = 0
                    if self._offset_before_reset is not None and res.events.size:
                        self._confirm_reanchor(int(res.events["t"][0]), stamp_ns)
                self._evt3 = res.state
                if became_valid and self._ros_offset_ns is None and res.state.first_time_us is not None:
                    self._ros_offset_ns = stamp_ns - res.state.first_time_us * 1000
                st.unknown_words += res.unknown_words
                st.before_valid_time += res.before_valid_time
                st.triggers += res.triggers.size
                st.wraps += wraps
                st.out_of_range += res.out_of_range
                st.dropped += res.out_of_range + res.unknown_words + res.before_valid_time
                events = res.events
            elif encoding == "mono":
                mres = decode_mono(msg.events, time_base, width=width, height=height)
                if self._ros_offset_ns is None:
                    self._ros_offset_ns = stamp_ns - time_base
                st.out_of_range += mres.out_of_range
                st.dropped += mres.out_of_range
                events = mres.events
            else:
                lres = decode_libcaer(msg.events, time_base, width=width, height=height)
                if self._ros_offset_ns is None:
                    self._ros_offset_ns = time_base % 1000
                st.out_of_range += lres.out_of_range
                st.invalid += lres.invalid
                st.wraps += lres.wraps
                st.dropped += lres.out_of_range + lres.invalid
                events = lres.events
        except EmotiveError as err:
            if self.errors == "raise":
                raise
            st.bad_packets += 1
            st.dropped += 1
            st.last_error = f"packet {st.packets - 1} (seq {getattr(msg, 'seq', '?')}): {err}"
            return np.empty(0, dtype=EVENT_DTYPE)
        st.events += events.size
        return events

    def decode_run(
        self, msgs: Sequence[RosMsg], space: Callable[[int], np.ndarray | None] | None = None
    ) -> np.ndarray | None:
        """Decode consecutive evt3 packets in one kernel call: the events [N] `EVENT_DTYPE` that
        `decode` of each in turn would give, concatenated, and the same state and counts after.
        `space(n_words)`: where to write them (`decode_evt3`'s `out`; the result is then a view of
        its head where it was big enough), or None.

        None (nothing decoded, state unchanged; decode each with `decode`) where one call might
        not equal that: fewer than two messages, not all evt3 packets of the stream's sensor size
        with an even payload, no valid time or time reference yet, a pending re-anchor, or a wrap
        or a format error in the words (the per-packet checks then judge and count each packet).
        Joining the words is exact because the evt3 state carries from packet to packet.
        """
        size, state = self._size, self._evt3
        if (
            len(msgs) < 2
            or self.encoding != "evt3"
            or size is None
            or not state.has_valid_time
            or self._ros_offset_ns is None
            or self._offset_before_reset is not None
        ):
            return None
        payloads = []
        for msg in msgs:
            if (
                getattr(msg, "encoding", None) != "evt3"
                or (getattr(msg, "height", None), getattr(msg, "width", None)) != size
                or getattr(msg, "is_bigendian", False)
                or not hasattr(msg, "time_base")
            ):
                return None
            try:
                view = memoryview(msg.events)
            except TypeError:  # a list payload: the per-packet path reads it
                return None
            if view.nbytes % 2:
                return None
            payloads.append(view)
        words = b"".join(payloads)
        out = None if space is None else space(len(words) // 2)
        try:
            res = decode_evt3(words, state, width=size[1], height=size[0], out=out)
        except EmotiveError:
            return None
        if res.wraps:
            return None
        for msg in msgs:
            self._count_seq(msg)
        st = self.stats
        st.packets += len(msgs)
        st.unknown_words += res.unknown_words
        st.before_valid_time += res.before_valid_time
        st.triggers += res.triggers.size
        st.out_of_range += res.out_of_range
        st.dropped += res.out_of_range + res.unknown_words + res.before_valid_time
        st.events += res.events.size
        self._evt3 = res.state
        return res.events

    def _check_evt3_wraps(self, res: Evt3DecodeResult, epoch0: int, stamp_ns: int) -> int:
        """Tell the wraps the word decoder took in one packet from a jump back (module docstring).

        `epoch0`: the 24-bit epoch (`t >> 24`) before the packet. Edits `res` in place (event
        times, state) where the wraps are undone; returns the wraps kept.
        """
        if self._ros_offset_ns is None:  # no stamp reference yet: the words decide
            return res.wraps
        expected_us = (stamp_ns - self._ros_offset_ns) // 1000
        end_us = res.state.time_us
        undo_us = res.wraps << 24
        wrap_err, back_err = abs(end_us - expected_us), abs(end_us - undo_us - expected_us)
        t = res.events["t"]
        after = (t >> 24) > epoch0  # events after the first wrap the decoder took
        jumped_back = back_err < wrap_err
        if jumped_back:
            res.events["t"] = t - (((t >> 24) - epoch0) << 24)
            res.state.high -= res.wraps << 12
        if jumped_back or min(wrap_err, back_err) > TIME_RESET_TOLERANCE_US:
            self.stats.time_resets += 1
            if min(wrap_err, back_err) > TIME_RESET_TOLERANCE_US:  # (a looped bag keeps its offset)
                k = int(np.argmax(after))
                anchor_us = int(res.events["t"][k]) if after.any() else res.state.time_us
                self._offset_before_reset = self._ros_offset_ns
                self._ros_offset_ns = stamp_ns - anchor_us * 1000
        return 0 if jumped_back else res.wraps

    def _confirm_reanchor(self, t_us: int, stamp_ns: int) -> None:
        """The packet after a re-anchor: where the old offset fits its stamp better (the jump was
        a few garbage words, and the time came back), go back to it."""
        old, self._offset_before_reset = self._offset_before_reset, None
        assert old is not None and self._ros_offset_ns is not None
        if abs(t_us * 1000 + old - stamp_ns) < abs(t_us * 1000 + self._ros_offset_ns - stamp_ns):
            self._ros_offset_ns = old

    def _decode_legacy(self, msg: RosMsg) -> np.ndarray:
        self._check_kind("legacy")
        height, width = self._check_size(msg)
        res = decode_legacy(msg.events, width=width, height=height)
        if self._ros_offset_ns is None:
            self._ros_offset_ns = 0
        st = self.stats
        st.packets += 1
        st.out_of_range += res.out_of_range
        st.dropped += res.out_of_range
        st.events += res.events.size
        return res.events

    def _count_seq(self, msg: RosMsg) -> None:
        if not hasattr(msg, "seq"):
            return
        seq = int(msg.seq)
        if self._last_seq is not None:
            if seq > self._last_seq + 1:
                self.stats.seq_gaps += seq - self._last_seq - 1
            elif seq <= self._last_seq:
                self.stats.seq_resets += 1
        self._last_seq = seq

    @overload
    def to_ros_time_ns(self, t_us: int) -> int: ...
    @overload
    def to_ros_time_ns(self, t_us: np.ndarray) -> np.ndarray: ...

    def to_ros_time_ns(self, t_us: int | np.ndarray) -> int | np.ndarray:
        """ROS time (int ns) of event time(s) `t_us` (us), per the encoding (module docstring)."""
        if self._ros_offset_ns is None:
            raise DecoderStateError(
                "to_ros_time_ns: no time reference yet (decode the first packet with a valid time first)"
            )
        if isinstance(t_us, np.ndarray):
            return t_us.astype(np.int64) * 1000 + self._ros_offset_ns
        return int(t_us) * 1000 + self._ros_offset_ns


def decode_packet(msg: RosMsg, decoder: PacketDecoder | None = None) -> tuple[np.ndarray, PacketDecoder]:
    """Functional form: decode `msg` with `decoder` (a new one when None); returns (events, decoder)."""
    dec = decoder if decoder is not None else PacketDecoder()
    return dec.decode(msg), dec
