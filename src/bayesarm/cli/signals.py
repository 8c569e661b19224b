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

__all__ = [
    "exit_status",
    "final",
    "final_swap",
    "handled",
    "pending",
    "quiet_interrupts",
    "raise_if_pending",
]

_received: list[int] = []
#: ``held``: signals are recorded, not raised (while a result set swaps in); ``final``: the
#: command's results are in place, and a signal is too late to undo them: ignored.
_state = {"held": False, "final": False}


def _handler(signum, frame):
    if _state["final"]:
        return
    _received.append(signum)
    if not _state["held"]:
        raise KeyboardInterrupt


@contextlib.contextmanager
def final_swap():
    """Around the renames that put a result set in place (:func:`bayesarm.files.write_results`'s
    ``swap``): a signal then is held back (raised between the two renames, it would leave the
    new set in place with "nothing was written" said), and once the set is in place the command
    is done: later signals are ignored (:func:`final`; the process entry ignores them to the
    exit: status 0, the results whole). A signal held back during the renames is dropped."""
    _state["held"] = True
    try:
        yield
        _state["final"] = True
        _received.clear()
    finally:
        _state["held"] = False


def final() -> bool:
    """Whether the command's results are in place (a signal now is too late to undo them)."""
    return _state["final"]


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
    _state.update(held=False, final=False)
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
