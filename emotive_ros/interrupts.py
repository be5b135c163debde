"""Ctrl-C, SIGTERM and SIGHUP for the command-line tools: raised as KeyboardInterrupt so that the
`except BaseException` cleanups remove partial outputs on the way out, and never lost.

A Python signal handler runs at the next bytecode of the main thread, which can be inside a
finaliser or a ctypes callback (llvmlite's, while numba compiles): an exception raised there is
only reported to `sys.unraisablehook` and the run goes on as if no signal came. The hook installed
here delivers such a signal again (`_thread.interrupt_main`), and once an interrupt is being
handled it drops what finalisers of the objects it left half-built report on the way out.
"""

from __future__ import annotations

import _thread
import signal
import sys
from collections.abc import Callable
from typing import Any


class Terminated(KeyboardInterrupt):
    """SIGTERM / SIGHUP, raised like Ctrl-C; `signum` is the signal, str() its name."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


class _Hook:
    """What the hook needs: whether an interrupt is being handled, and the hook it replaced."""

    handling = False
    previous: Callable[[Any], object] | None = None


def _on_signal(signum: int, _frame: object) -> None:
    raise Terminated(signum)


def _unraisable(unraisable: Any) -> None:
    """`sys.unraisablehook`: a swallowed interrupt is delivered again; then finalisers' noise dropped."""
    if _Hook.handling:
        return
    if isinstance(unraisable.exc_value, KeyboardInterrupt):
        # from another thread: called here, the handler would run at once, inside this hook again
        sig = signal.Signals(signal_number(unraisable.exc_value))
        _thread.start_new_thread(_thread.interrupt_main, (sig,))
        return
    (_Hook.previous or sys.__unraisablehook__)(unraisable)


def install() -> None:
    """Raise Terminated on SIGTERM / SIGHUP and never lose an interrupt (main thread only)."""
    _Hook.handling = False
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _on_signal)
    if sys.unraisablehook is not _unraisable:
        _Hook.previous = sys.unraisablehook
    sys.unraisablehook = _unraisable


def uninstall() -> None:
    """Give `sys.unraisablehook` back, unless an interrupt is being handled (the process is on
    its way out and its finalisers' noise stays dropped)."""
    if not _Hook.handling and sys.unraisablehook is _unraisable:
        sys.unraisablehook = _Hook.previous or sys.__unraisablehook__


def handling(err: KeyboardInterrupt) -> int:
    """Mark the interrupt `err` as being handled; its exit status, 128 + the signal number."""
    _Hook.handling = True
    return 128 + signal_number(err)


def signal_number(err: KeyboardInterrupt) -> int:
    """The signal that raised `err`: SIGTERM / SIGHUP for Terminated, else SIGINT."""
    return err.signum if isinstance(err, Terminated) else int(signal.SIGINT)


def signal_name(err: KeyboardInterrupt) -> str:
    """`SIGTERM`, `SIGHUP` or `SIGINT`."""
    return signal.Signals(signal_number(err)).name
