"""Interrupts as outcomes: SIGINT and SIGTERM at any moment end a command with one line and exit
130 or 143, nothing written, an earlier ``--out`` as it was.

Python turns SIGINT into a KeyboardInterrupt wherever the main thread happens to be; raised inside
a callback that swallows exceptions (JAX's garbage-collector callback: "Exception ignored in
...") it is lost and the run goes on. The handlers here also record the signal, so a command that
carries on checks :func:`pending` before it writes and stops there (:func:`raise_if_pending`).
SIGTERM, by default an unannounced death, is handled the same way. ``bayesarm``'s process entry
(:mod:`bayesarm_launch`) installs equivalent handlers before importing bayesarm at all: the
import takes seconds.
"""

from __future__ import annotations

import contextlib
import functools
import signal
import sys
import threading

__all__ = ["exit_status", "handled", "pending", "quiet_interrupts", "raise_if_pending"]

_received: list[int] = []


def _handler(signum, frame):
    _received.append(signum)
    raise KeyboardInterrupt


def pending() -> int | None:
    """The first signal received while :func:`handled` was in force, or None."""
    return _received[0] if _received else None


def raise_if_pending() -> None:
    """Raise KeyboardInterrupt if a signal arrived (its first raise may have been swallowed)."""
    if _received:
        raise KeyboardInterrupt


def exit_status() -> int:
    """128 + the signal number: 130 for SIGINT, 143 for SIGTERM."""
    return 128 + (pending() or signal.SIGINT)


@contextlib.contextmanager
def handled():
    """SIGINT and SIGTERM recorded and raised as KeyboardInterrupt while in force (the main
    thread only: elsewhere signals cannot be handled); the previous handlers after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _received.clear()
    previous = {s: signal.signal(s, _handler) for s in (signal.SIGINT, signal.SIGTERM)}
    hook = sys.unraisablehook
    sys.unraisablehook = functools.partial(quiet_interrupts, hook)
    try:
        yield
    finally:
        sys.unraisablehook = hook
        for s, h in previous.items():
            signal.signal(s, h)


def quiet_interrupts(hook, unraisable) -> None:
    """An unraisable-exception hook that stays silent for the KeyboardInterrupt of a handled
    signal (Python would print "Exception ignored in ..." with its traceback: the one line the
    command prints says it) and passes everything else to ``hook``."""
    if isinstance(unraisable.exc_value, KeyboardInterrupt):
        return
    hook(unraisable)
