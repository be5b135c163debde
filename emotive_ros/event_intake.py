"""The node's event intake: packets taken from the event subscription by a decode thread.

rclpy's executor cost ~0.3 ms per 1 ms packet alone, ~0.6 ms beside the node's timers and
services (51 of the node's 92 ms of CPU per window, bench/node.py); a take loop ~0.08 ms. So no
executor serves the event subscription (`TakenByTheDecodeThread`): the decode thread takes its
messages every `INTAKE_PERIOD_S` (and at once after decoding) into a bounded inbox and hands
all that wait, at most `MAX_RUN`, to `handle(msgs, received)` at once (decode + window in one
pass where it can: the per-packet Python work is paid once per run; numba decodes without the
GIL, so the executor keeps serving timers and parameters meanwhile). The packets wait in the
subscription's DDS queue meanwhile; when the inbox is full the oldest packet goes (counted).
EventPackets are taken serialised and read by `msg_adapters.event_packet_cdr` (on the decode
thread, as part of the packet's decoding: a malformed one is a bad packet): 7.6-9.8 us per take
instead of 23-39 us.
"""

from __future__ import annotations

import functools
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.subscription import Subscription

from emotive_stream.live import IntakeCounters
from msg_adapters.event_packet_cdr import event_packet_from_cdr

__all__ = ["INTAKE_PERIOD_S", "MAX_RUN", "RAW_READERS", "EventIntake", "TakenByTheDecodeThread", "raw_reader"]

#: The decode thread takes event packets from the subscription every this many seconds.
INTAKE_PERIOD_S = 0.002

#: At most this many waiting packets are handed on together (one decode + window pass).
MAX_RUN = 64

#: Message types taken serialised, and their readers (bytes -> an object with the message's fields).
RAW_READERS: dict[str, Callable[[bytes], Any]] = {"event_camera_msgs/msg/EventPacket": event_packet_from_cdr}


@functools.cache
def raw_reader(msg_type: type) -> Callable[[bytes], Any] | None:
    """The reader of `msg_type`'s serialised messages (`RAW_READERS`), None to take it converted."""
    return RAW_READERS.get(f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}")


class TakenByTheDecodeThread(CallbackGroup):
    """The event subscription's group: no executor waits on it or takes from it (`can_execute` is
    False); the decode thread takes its messages (`EventIntake.take`)."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        return None


class EventIntake:
    """Inbox + decode thread for one event subscription (`sub`, set and cleared under `sub_lock`).

    `handle(msgs, received)` runs on the decode thread for the packets waiting, oldest first
    (`received`: the first one's arrival, monotonic s); an exception it raises, or a message
    that cannot be taken or read, goes to `on_error` and the thread goes on with the next.
    """

    def __init__(
        self,
        depth: int,
        handle: Callable[[list[Any], float], None],
        on_error: Callable[[Exception], None],
        counters: IntakeCounters,
        name: str = "emotive_decode",
    ) -> None:
        self.counters = counters  # inbox_dropped counted here
        self.group = TakenByTheDecodeThread()
        self.sub: Subscription | None = None  # the event subscription
        self.sub_lock = threading.Lock()  # `sub`: taken from vs created / destroyed
        # (message or serialised bytes, its reader or None, arrival in monotonic s)
        self.inbox: deque[tuple[Any, Callable[[bytes], Any] | None, float]] = deque(maxlen=depth)
        self.decoding = False
        self._cond = threading.Condition()
        self._handle, self._on_error = handle, on_error
        self._stop = False
        self.thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self.thread.start()

    def put(self, msg: Any, reader: Callable[[bytes], Any] | None = None) -> None:
        """Hand a packet to the decode thread (`reader`: for serialised bytes, what reads them); the
        oldest goes when the inbox is full (counted)."""
        with self._cond:
            if len(self.inbox) == self.inbox.maxlen:
                self.counters.inbox_dropped += 1  # the deque drops the oldest packet itself
            self.inbox.append((msg, reader, time.monotonic()))
            self._cond.notify()

    def take(self) -> int:
        """Take every packet waiting in the subscription into the inbox; how many."""
        n = 0
        with self.sub_lock:
            sub = self.sub
            reader = None if sub is None else raw_reader(sub.msg_type)
            while sub is not None and not self._stop:
                try:
                    taken = sub.handle.take_message(sub.msg_type, reader is not None)
                except Exception as err:  # noqa: BLE001 - a bad serialised message is one bad packet
                    self._on_error(err)
                    break
                if taken is None:
                    break
                self.put(taken[0], reader)
                n += 1
        return n

    def idle(self) -> bool:
        """True when no packet waits (in the subscription or the inbox) or is being decoded."""
        self.take()
        with self._cond:
            return not self.inbox and not self.decoding

    def drop_waiting(self, then: Callable[[], None]) -> None:
        """Drop the packets in the inbox, wait for the one being decoded, then call `then` (before
        any newer packet is decoded)."""
        with self._cond:
            self.inbox.clear()
            while self.decoding:
                self._cond.wait(0.005)
            then()

    def stop(self, timeout_s: float = 30.0) -> None:
        """Stop the decode thread (after the packet being decoded) and join it."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self.thread.is_alive():
            self.thread.join(timeout=timeout_s)

    def _loop(self) -> None:
        while True:
            if not self.take():
                with self._cond:
                    if not self.inbox and not self._stop:
                        self._cond.wait(INTAKE_PERIOD_S)
            with self._cond:
                if self._stop:
                    return
                if not self.inbox:
                    continue
                run = [self.inbox.popleft() for _ in range(min(len(self.inbox), MAX_RUN))]
                self.decoding = True
            try:
                msgs = []
                for msg, reader, _ in run:
                    try:
                        msgs.append(msg if reader is None else reader(msg))
                    except Exception as err:  # a packet that cannot be read is one bad packet
                        self._on_error(err)
                if msgs:
                    self._handle(msgs, run[0][2])
            except Exception as err:  # never let one message end the decode thread
                self._on_error(err)
            finally:
                with self._cond:
                    self.decoding = False
