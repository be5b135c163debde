"""A bounded job queue and the inference thread that empties it (no rclpy).

The live node hands every completed window (`Job`) to `Worker.submit` from its decode thread; the
worker thread runs `handle(job)` (the model and publishing) one job at a time. When the queue is
full the OLDEST job is dropped (the newest is kept; drops are counted), so memory stays bounded
at any event rate.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from emotive_stream.pipeline import Job, PipelineError

__all__ = ["Worker", "WorkerCounters"]


@dataclass
class WorkerCounters:
    """Counts since construction (latencies in seconds, monotonic clock)."""

    queued: int = 0
    dropped: int = 0  # jobs dropped from the full queue
    no_subscriber: int = 0  # jobs not run: `handle` returned False (nobody wanted the outputs)
    published: int = 0  # jobs `handle` ran to the end
    errors: int = 0  # jobs `handle` raised on
    latency_last_s: float = 0.0  # last job: submitted (its packet received) -> handled
    latency_total_s: float = 0.0


class Worker:
    """One thread running `handle(job) -> bool` (False: skipped) on the jobs of a bounded queue.

    `on_error(job, err)` is told of each exception `handle` raises (the thread goes on), except
    while stopping (the caller's context may already be gone).
    """

    def __init__(
        self,
        handle: Callable[[Job], bool],
        queue_size: int,
        on_error: Callable[[Job, Exception], None],
        name: str = "emotive_inference",
    ) -> None:
        if queue_size < 1:
            raise PipelineError(f"queue_size must be >= 1, got {queue_size}")
        self.queue_size = queue_size
        self.counters = WorkerCounters()
        self.queue: deque[tuple[Job, float]] = deque()
        self._handle, self._on_error = handle, on_error
        self._cond = threading.Condition()
        self._busy = False
        self.stopping = False
        self.thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.thread.start()

    def submit(self, jobs: list[Job], received: float) -> None:
        """Queue `jobs` (their packet arrived at monotonic `received` s), dropping the oldest when full."""
        if not jobs:
            return
        with self._cond:
            for job in jobs:
                if len(self.queue) >= self.queue_size:
                    self.queue.popleft()
                    self.counters.dropped += 1
                self.queue.append((job, received))
                self.counters.queued += 1
            self._cond.notify()

    def idle(self) -> bool:
        """True when no job is queued or being handled."""
        with self._cond:
            return not self.queue and not self._busy

    def stop(self, timeout_s: float = 30.0) -> None:
        """Stop after the job being handled (queued ones are dropped) and join the thread."""
        with self._cond:
            self.stopping = True
            self._cond.notify_all()
        if self.thread.is_alive() and self.thread is not threading.current_thread():
            self.thread.join(timeout=timeout_s)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self.queue and not self.stopping:
                    self._cond.wait(0.5)
                if self.stopping:
                    return
                job, received = self.queue.popleft()
                self._busy = True
            try:
                self._run_job(job, received)
            finally:
                with self._cond:
                    self._busy = False

    def _run_job(self, job: Job, received: float) -> None:
        c = self.counters
        try:
            if not self._handle(job):
                c.no_subscriber += 1
                return
        except Exception as err:  # the worker must survive a bad window
            if not self.stopping:
                c.errors += 1
                self._on_error(job, err)
            return
        if self.stopping:
            return
        c.published += 1
        c.latency_last_s = time.monotonic() - received
        c.latency_total_s += c.latency_last_s
