"""Ctrl-C during training: the first stops cleanly after the current step (and saves)."""

from __future__ import annotations

import signal
import sys
import threading
from typing import Any


def catch_sigint() -> tuple[threading.Event, Any]:
    """(flag, restore): the first SIGINT sets `flag` (training stops after the current step and
    saves) and hands SIGINT back to the previous handler, so a second Ctrl-C interrupts at once.
    Outside the main thread nothing is installed."""
    flag = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        return flag, lambda: None
    previous = signal.getsignal(signal.SIGINT)

    def on_sigint(signum: int, frame: Any) -> None:
        flag.set()
        signal.signal(signal.SIGINT, previous)
        print("emotive-train: Ctrl-C: stopping after this step and saving (Ctrl-C again to abort)",
              file=sys.stderr, flush=True)

    signal.signal(signal.SIGINT, on_sigint)
    return flag, lambda: signal.signal(signal.SIGINT, previous)

