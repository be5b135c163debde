"""The node's `/diagnostics` status: rates, counters and latencies, WARN on recent trouble."""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from emotive_stream.live import IntakeCounters
from emotive_stream.pipeline import StreamStats
from emotive_stream.worker import WorkerCounters

__all__ = ["RECENT_S", "NodeDiagnostics", "NodeState", "RecentTrouble", "pipeline_status"]

#: The diagnostics WARN level reflects drops / errors / bad packets of this many recent seconds.
RECENT_S = 10.0


@dataclass(frozen=True)
class NodeState:
    """What the status reports besides the counters."""

    name: str  # the node's name
    event_topic: str
    event_type: str  # '' while not subscribed
    event_type_switches: int
    model: str  # where the weights came from
    random_init: bool
    waiting: bool  # no event subscription, or (detect mode) no publisher of its type


class RecentTrouble:
    """(windows dropped, errors, bad packets) over the last RECENT_S seconds, from running totals.

    The baseline is the newest snapshot at least RECENT_S old (zeros while younger than that).
    """

    def __init__(self) -> None:
        self._history: deque[tuple[float, int, int, int]] = deque()  # (monotonic s, totals...)

    def update(self, now: float, dropped: int, errors: int, bad_packets: int) -> tuple[int, int, int]:
        hist = self._history
        while len(hist) > 1 and hist[1][0] <= now - RECENT_S:
            hist.popleft()
        base = hist[0][1:] if hist and hist[0][0] <= now - RECENT_S else (0, 0, 0)
        hist.append((now, dropped, errors, bad_packets))
        return dropped - base[0], errors - base[1], bad_packets - base[2]


class NodeDiagnostics:
    """The node's status over time: the event rate since the last status, the recent trouble."""

    def __init__(self) -> None:
        self._prev = (time.monotonic(), 0)  # (monotonic s, events received) at the last status
        self._recent = RecentTrouble()

    def status(
        self, state: NodeState, stats: StreamStats, work: WorkerCounters, intake: IntakeCounters
    ) -> DiagnosticStatus:
        """The node's DiagnosticStatus now."""
        now, events = time.monotonic(), stats.windower.events_in
        rate_hz = (events - self._prev[1]) / max(now - self._prev[0], 1e-6)
        self._prev = (now, events)
        return pipeline_status(state, rate_hz, stats, work, intake, self._recent.update, now)


def pipeline_status(
    state: NodeState,
    event_rate_hz: float,
    stats: StreamStats,
    work: WorkerCounters,
    intake: IntakeCounters,
    recent: Callable[[float, int, int, int], tuple[int, int, int]],
    now: float,
) -> DiagnosticStatus:
    """The DiagnosticStatus of these counters; `recent(now, dropped, errors, bad_packets)` gives the
    trouble of the recent past (`RecentTrouble.update`)."""
    ps, ws, ds = stats.pipeline, stats.windower, stats.decoder
    e2e_mean_ms = work.latency_total_s / work.published * 1e3 if work.published else 0.0
    bad_packets = intake.bad_packets + ds.bad_packets
    values = {
        "event_topic": state.event_topic,
        "event_type": state.event_type or "(waiting for the topic)",
        "event_type_switches": str(state.event_type_switches),
        "model": state.model + (" (RANDOM INIT)" if state.random_init else ""),
        "input_event_rate_hz": f"{event_rate_hz:.0f}",
        "events_received": str(ws.events_in),
        "windows_queued": str(work.queued),
        "windows_processed": str(ps.processed),
        "windows_published": str(work.published),
        "windows_dropped": str(work.dropped),
        "windows_publish_dropped": str(work.publish_dropped),
        "windows_no_subscriber": str(work.no_subscriber),
        "packets_not_decoded": str(intake.packets_not_decoded),
        "windows_empty_skipped": str(ws.empty_skipped),
        "windows_rate_limited": str(ps.rate_limited),
        "time_resets": str(ws.resets),
        "inference_latency_last_ms": f"{ps.inference_last_s * 1e3:.1f}",
        "inference_latency_mean_ms": f"{ps.inference_mean_s * 1e3:.1f}",
        "end_to_end_latency_last_ms": f"{work.latency_last_s * 1e3:.1f}",
        "end_to_end_latency_mean_ms": f"{e2e_mean_ms:.1f}",
        "seq_gaps": str(ds.seq_gaps),
        "decoder_dropped": str(ds.dropped),
        "late_events_dropped": str(ws.late_dropped),
        "overflow_events_dropped": str(ws.overflow_dropped),
        "errors": str(work.errors),
        "bad_packets": str(bad_packets),
        "seq_resets": str(ds.seq_resets),
        "sensor_time_resets": str(ds.time_resets),  # sensor-time resets seen by the evt3 decoder
        "last_error": intake.last_error or str(ds.last_error or ""),
    }
    level, message = DiagnosticStatus.OK, "running"
    trouble = recent(now, work.dropped + work.publish_dropped, work.errors, bad_packets)
    if state.waiting:
        level, message = DiagnosticStatus.WARN, "waiting for the event topic"
    elif state.random_init:
        level, message = DiagnosticStatus.WARN, "randomly initialised model"
    elif any(trouble):
        level = DiagnosticStatus.WARN
        message = (
            f"in the last {RECENT_S:.0f} s: {trouble[0]} windows dropped, {trouble[1]} errors, "
            f"{trouble[2]} bad packets"
        )
    return DiagnosticStatus(
        level=level,
        name=f"{state.name}: pipeline",
        message=message,
        hardware_id=state.event_topic,
        values=[KeyValue(key=k, value=v) for k, v in values.items()],
    )
