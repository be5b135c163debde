"""Bounded queues and the threads that empty them (no rclpy): the live node's two stages.

The live node hands every completed window (`Job`) to the predict stage (`Worker.submit`, from its
decode thread); that thread runs the model and hands each window's output on to the publish stage,
whose thread builds and publishes its messages, so that predicting window k + 1 overlaps with
publishing window k. Each stage is one `Worker`: when its queue is full the OLDEST item is dropped
(the newest is kept; drops are counted), so memory stays bounded at any event rate. Both stages
count into one `WorkerCounters`.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, Literal, TypeVar

from emotive_stream.pipeline import PipelineError

__all__ = ["Stage", "Worker", "WorkerCounters"]

T = TypeVar("T")

#: "predict": the first stage (windows in: `queued`, `dropped`); "publish": the last one (a window
#: it handles to the end is `published`; its drops are `publish_dropped`).
Stage = Literal["predict", "publish"]


@dataclass
class WorkerCounters:
    """Window counts of both stages since construction (latencies in seconds, monotonic clock)."""

    queued: int = 0  # windows submitted to the predict stage
    dropped: int = 0  # windows dropped from the full predict queue (the model fell behind)
    publish_dropped: int = 0  # predicted windows dropped from the full publish queue (publishing fell behind)
    no_subscriber: int = 0  # windows not run: `handle` returned False (nobody wanted the outputs)
    published: int = 0  # windows the publish stage ran to the end
    errors: int = 0  # windows `handle` raised on (either stage)
    latency_last_s: float = 0.0  # last published window: its packet received -> published
    latency_total_s: float = 0.0


class Worker(Generic[T]):
    """One thread running `handle(item, received) -> bool` (False: skipped) on the items of a
    bounded queue, as `stage` of the live pipeline, counting into `counters`.

    `received` (monotonic s) is when the item's packet arrived; the predict stage passes it on with
    the item it hands to the publish stage. `on_error(item, err)` is told of each exception `handle`
    raises (the thread goes on), except while stopping (the caller's context may already be gone).
    """

    def __init__(
        self,
        handle: Callable[[T, float], bool],
        queue_size: int,
        on_error: Callable[[T, Exception], None],
        counters: WorkerCounters,
        stage: Stage,
        on_task_error: Callable[[Exception], None] | None = None,
    ) -> None:
        if queue_size < 1:
            raise PipelineError(f"queue_size must be >= 1, got {queue_size}")
        self.queue_size, self.stage = queue_size, stage
        self.counters = counters
        self.queue: deque[tuple[T, float]] = deque()
        self.tasks: deque[Callable[[], None]] = deque()  # `run_first`: before the next item
        self._handle, self._on_error = handle, on_error
        self.on_task_error = on_task_error
        self._cond = threading.Condition()
        self._busy = False
        self.stopping = False
        name = "emotive_inference" if stage == "predict" else "emotive_publish"
        self.thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.thread.start()

    def submit(self, items: list[T], received: float) -> None:
        """Queue `items` (their packet arrived at monotonic `received` s), dropping the oldest when full."""
        if not items:
            return
        c = self.counters
        with self._cond:
            for item in items:
                if len(self.queue) >= self.queue_size:
                    self.queue.popleft()
                    if self.stage == "predict":
                        c.dropped += 1
                    else:
                        c.publish_dropped += 1
                self.queue.append((item, received))
                if self.stage == "predict":
                    c.queued += 1
            self._cond.notify()

    def run_first(self, task: Callable[[], None]) -> None:
        """Run `task()` on this stage's thread before its next item (an exception it raises goes to
        `on_task_error`, if given, and the thread goes on)."""
        with self._cond:
            self.tasks.append(task)
            self._cond.notify()

    def idle(self) -> bool:
        """True when no task or item is queued or being handled."""
        with self._cond:
            return not self.queue and not self.tasks and not self._busy

    def stop(self, timeout_s: float = 30.0) -> None:
        """Stop after the item being handled (queued ones are dropped) and join the thread."""
        with self._cond:
            self.stopping = True
            self._cond.notify_all()
        if self.thread.is_alive() and self.thread is not threading.current_thread():
            self.thread.join(timeout=timeout_s)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self.queue and not self.tasks and not self.stopping:
                    self._cond.wait(0.5)
                if self.stopping:
                    return
                task = self.tasks.popleft() if self.tasks else None
                if task is None:
                    item, received = self.queue.popleft()
                self._busy = True
            try:
                if task is not None:
                    self._run_task(task)
                else:
                    self._run_item(item, received)
            finally:
                with self._cond:
                    self._busy = False

    def _run_task(self, task: Callable[[], None]) -> None:
        try:
            task()
        except Exception as err:  # the thread must survive a failed task
            if not self.stopping and self.on_task_error is not None:
                self.on_task_error(err)

    def _run_item(self, item: T, received: float) -> None:
        c = self.counters
        try:
            if not self._handle(item, received):
                c.no_subscriber += 1
                return
        except Exception as err:  # the thread must survive a bad window
            if not self.stopping:
                c.errors += 1
                self._on_error(item, err)
            return
        if self.stopping or self.stage == "predict":
            return
        c.published += 1
        c.latency_last_s = time.monotonic() - received
        c.latency_total_s += c.latency_last_s
