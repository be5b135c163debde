"""The live node's stream, without rclpy: what happens to each message between subscription and publisher.

Four threads touch it: the decode thread (`on_events`: decode + window, then `Worker.submit`),
the executor (`camera_info`, `depth_image`, `poll_subscribers`, parameter changes through `lock`),
the predict stage (`run_job`: the model, its output handed on) and the publish stage
(`publish_output`: the messages), so that publishing window k overlaps with predicting window
k + 1 (`emotive_stream.worker`). Events are decoded only while `wanted()` (somebody subscribes to
an output); when that returns, the stream restarts (a new decoder and window epoch), as after a
bag loop.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from emotive_core.errors import EmotiveError
from emotive_stream.pipeline import Job, Pipeline, WindowOutput
from emotive_stream.windows import Reset
from emotive_stream.worker import Worker, WorkerCounters

__all__ = ["IntakeCounters", "LiveStream", "PUBLISH_QUEUE_SIZE", "SENSOR_CHANGE_WARN_S"]

#: Predicted windows waiting to be published; when full, the oldest unpublished one is dropped.
PUBLISH_QUEUE_SIZE = 2

#: A sensor size change is said at most once per this many seconds (it repeats every packet).
SENSOR_CHANGE_WARN_S = 10.0


@dataclass
class IntakeCounters:
    """Event messages not turned into windows, since construction."""

    packets_not_decoded: int = 0  # skipped: nobody subscribed to any output
    bad_packets: int = 0  # failed to take, decode or window
    last_error: str = ""  # of the last bad packet
    inbox_dropped: int = 0  # dropped before decoding: the decode thread fell a queue depth behind


class LiveStream:
    """`pipeline` fed live; completed windows go through a predict `Worker` of `queue_size` (the
    model) and a publish `Worker` of `PUBLISH_QUEUE_SIZE` to `publish`, in order.

    `publish(out, stopping)` sends one window's outputs (nothing once `stopping()`); `wanted()`
    says whether anybody subscribes; `info(text)` / `warning(text)` log; `warn_once(key, text)`
    logs a warning once per key.
    """

    def __init__(
        self,
        pipeline: Pipeline,
        queue_size: int,
        publish: Callable[[WindowOutput, Callable[[], bool]], None],
        wanted: Callable[[], bool],
        info: Callable[[str], None],
        warning: Callable[[str], None],
        warn_once: Callable[[str, str], None],
    ) -> None:
        self.pipeline = pipeline
        self.lock = threading.Lock()  # the pipeline's inputs and settings: decode thread vs executor
        self.counters = IntakeCounters()
        self.active = False  # somebody subscribes to an output: decode events
        self._publish, self._wanted = publish, wanted
        self._info, self._warning, self._warn_once = info, warning, warn_once
        self._sensor_warned_at = -SENSOR_CHANGE_WARN_S
        self.scale_logged: tuple[int, int] | None = None  # sensor size of the last input-scale note
        work = WorkerCounters()  # both stages count here
        self.worker: Worker[Job] = Worker(
            self.run_job, queue_size, self._job_failed, work, "predict", self._warm_up_failed
        )
        self.warmed: tuple[int, int] | None = None  # the sensor size the predictor was warmed up for
        self.publisher: Worker[WindowOutput] = Worker(
            self.publish_output,
            PUBLISH_QUEUE_SIZE,
            lambda out, err: self._job_failed(out.job, err),
            work,
            "publish",
        )

    # ------------------------------------------------------------- inputs
    def restart(self) -> None:
        """Forget the decoder and window state (a new epoch)."""
        with self.lock:
            self.pipeline.restart_stream()

    def poll_subscribers(self) -> None:
        """Follow `wanted()`: decoding restarts cleanly when a subscriber returns."""
        active = self._wanted()
        if active and not self.active:
            self.restart()
        self.active = active

    def on_events(self, msg: Any, received: float | None = None) -> None:
        """Decode and window one event message; `received`: its arrival, monotonic s (default now)."""
        self.on_packets([msg], time.monotonic() if received is None else received)

    def on_packets(self, msgs: list[Any], received: float) -> None:
        """Decode and window consecutive event messages (`received`: the first one's arrival,
        monotonic s): in one pass where `Pipeline.feed_run` can, else each on its own, so that a
        bad message costs only itself."""
        while not self.active and msgs:
            try:
                self.poll_subscribers()  # a subscriber may have just arrived
            except Exception as err:  # the check failed: that costs the first message only
                self.bad_packet(err)
                msgs = msgs[1:]
                continue
            if not self.active:
                self.counters.packets_not_decoded += len(msgs)
                return
        if not msgs:
            return
        try:
            with self.lock:
                jobs = self.pipeline.feed_run(msgs) if len(msgs) > 1 else None
                fed = None if jobs is None else (jobs, self.pipeline.new_resets(), self.pipeline.sensor_size)
        except Exception as err:  # decoded in one pass, then failed: every message of it is lost
            self.bad_packet(err, len(msgs))
            return
        if fed is not None:
            self._fed(*fed, received)
            return
        for msg in msgs:
            try:
                with self.lock:
                    fed = (self.pipeline.feed(msg), self.pipeline.new_resets(), self.pipeline.sensor_size)
            except Exception as err:  # any failure of one message drops that message, never the node
                self.bad_packet(err)
                continue
            self._fed(*fed, received)

    def _fed(
        self, jobs: list[Job], resets: list[Reset], size: tuple[int, int] | None, received: float
    ) -> None:
        """After a feed: warm up for a new sensor size, say the time `resets` and hand the `jobs`
        to the predict stage."""
        if size is not None and size != self.warmed:
            self.warm_up(size)  # the first window of this size then does not pay the model's first costs
        for r in resets:
            what = "jumped backwards (bag loop?)" if r.reason == "backwards" else "jumped forward"
            what += " past max gap" if r.reason != "backwards" else ""
            self._warning(
                f"event time {what}: {r.last_t_us} us -> {r.new_t_us} us; windows restart (epoch {r.epoch})"
            )
        self.worker.submit(jobs, received)

    def bad_packet(self, err: Exception, count: int = 1) -> None:
        """Count `count` dropped event messages and remember why (diagnostics `bad_packets`,
        `last_error`)."""
        from msg_adapters.events import SensorSizeError

        c = self.counters
        c.bad_packets += count
        c.last_error = f"{type(err).__name__}: {err}"
        if isinstance(err, SensorSizeError) and "changed" in str(err):
            now = time.monotonic()
            if now - self._sensor_warned_at >= SENSOR_CHANGE_WARN_S:
                self._sensor_warned_at = now
                self._warning(f"event sensor size changed, packet dropped: {err}")
            return
        self._warn_once(f"feed:{type(err).__name__}", f"bad event message skipped: {err}")

    def camera_info(self, msg: Any) -> None:
        """A CameraInfo message: the intrinsics (one without them, or a bad one, is ignored)."""
        try:
            with self.lock:
                usable = self.pipeline.set_camera_info(msg)
        except EmotiveError as err:
            self._warn_once("k", f"CameraInfo ignored: {err}")
            return
        if not usable:
            self._warn_once("k0", "CameraInfo has no intrinsics (fx or fy is 0): ignored")

    def depth_image(self, msg: Any) -> None:
        """A depth Image (32FC1 m / 16UC1 mm); another encoding or size is ignored (said once)."""
        try:
            with self.lock:
                self.pipeline.set_depth_image(msg)
        except EmotiveError as err:
            self._warn_once("depth", f"depth image ignored: {err}")

    def warm_up(self, sensor_size: tuple[int, int]) -> None:
        """Warm the predictor up for `sensor_size` (H, W) on the predict stage's thread, before its
        next window (`Pipeline.warm_up`: ~0.8 s for the real-time profile's first window otherwise);
        once per size. The node calls it at start when the sensor size is set, the decode thread
        when the first packet tells it."""
        self.warmed = sensor_size

        def task() -> None:
            spent = self.pipeline.warm_up(sensor_size)
            if spent is not None:
                self._info(f"predictor warmed up for {sensor_size[1]}x{sensor_size[0]} in {spent:.2f} s")

        self.worker.run_first(task)

    def _warm_up_failed(self, err: Exception) -> None:
        self._warn_once(f"warm:{type(err).__name__}", f"predictor warm-up failed (windows go on): {err!r}")

    # ------------------------------------------------------------- stages
    def run_job(self, job: Job, received: float) -> bool:
        """Predict stage: process one window and hand its output to the publish stage; False when
        nobody subscribes."""
        if not self._wanted():
            return False
        if self.scale_logged != job.sensor_size:  # said once per sensor size / setting
            self.scale_logged = job.sensor_size
            self._info(self.pipeline.input_scale_note(job.sensor_size))
        self.publisher.submit([self.pipeline.process(job)], received)
        return True

    def publish_output(self, out: WindowOutput, received: float) -> bool:
        """Publish stage: build and publish one window's outputs (nothing once stopping)."""
        self._publish(out, lambda: self.publisher.stopping)
        return True

    def idle(self) -> bool:
        """True when no window is queued or being handled in either stage."""
        return self.worker.idle() and self.publisher.idle()  # upstream first: a hand-off is seen

    def stop(self) -> None:
        """Stop both stages and join their threads: publishing stops first (within one message),
        then the model (after the window it runs; that window is not published)."""
        self.publisher.stop()
        self.worker.stop()

    def _job_failed(self, job: Job, err: Exception) -> None:
        self._warn_once(f"work:{type(err).__name__}", f"window {job.seq} failed: {err!r}")
