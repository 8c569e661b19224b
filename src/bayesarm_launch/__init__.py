"""The ``bayesarm`` command's process entry (``[project.scripts]``): signal handlers first, then
bayesarm.

``import bayesarm`` loads JAX and NumPyro (seconds). A console script that imports
``bayesarm.cli`` at its top line would print a traceback for a Ctrl-C or a SIGTERM in that time
and exit with Python's status, not the command's. Here nothing of bayesarm is imported until the
handlers are in place; a signal during the import is noted and acted on when the import ends
(raised inside it, it would be an ImportError or lost): one line and exit 130 (SIGINT) or 143
(SIGTERM). From then on :mod:`bayesarm.cli.signals` handles them.

A signal once the command's results are in place is too late to undo them: ignored (exit 0,
the results whole), through the interpreter's shutdown (which restores the default handlers,
under which a late Ctrl-C killed the process: exit -2, found by the slow tier's random-moment
test).

An interrupted command leaves the process at once (``os._exit`` after flushing its output): the
interrupt reaches the main thread while XLA's threads may still run the program it waited on
(NUTS), and the interpreter's shutdown under them was seen to crash (exit -11 instead of 130, one
run in the slow tier, 2026-12-24). Nothing is left to write by then: the command's files are
written whole or not at all, its temporaries removed before it returns.
"""

from __future__ import annotations

import functools
import os
import signal
import sys

__all__ = ["main"]


_received: list[int] = []


def _record(signum, frame):
    """During the import: only note the signal. Raised there, a KeyboardInterrupt becomes an
    ImportError inside NumPy or JAX, or is swallowed by a callback and lost."""
    _received.append(signum)


def _final() -> bool:
    """Whether the command's results are in place (:func:`bayesarm.cli.signals.final`)."""
    signals = sys.modules.get("bayesarm.cli.signals")
    return signals is not None and signals.final()


def _raise(signum, frame):
    if _final():  # the results are in place: too late to undo them
        return
    _received.append(signum)
    raise KeyboardInterrupt


def _interrupted() -> int:
    print("bayesarm: interrupted; nothing was written", file=sys.stderr)
    return 128 + _received[0]


def main() -> int:
    """Run ``bayesarm`` with ``sys.argv``; returns the exit status, or, interrupted, leaves the
    process with it (the module's description)."""
    code = _main()
    if _received or code in (128 + signal.SIGINT, 128 + signal.SIGTERM):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    for s in (signal.SIGINT, signal.SIGTERM):  # the command is over: the interpreter's
        signal.signal(s, signal.SIG_IGN)  # shutdown (XLA's, seconds) would die of one (-2)
    return code


def _main() -> int:
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _record)
    try:
        from bayesarm.cli.commands import main as command
    except BaseException:
        if _received:  # the import failed because it was interrupted
            return _interrupted()
        raise
    if _received:  # at most the import's seconds later than the signal
        return _interrupted()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _raise)
    from bayesarm.cli.signals import quiet_interrupts

    sys.unraisablehook = functools.partial(quiet_interrupts, sys.unraisablehook)
    try:
        return command()  # its own handlers while it runs, these again after
    except KeyboardInterrupt:
        return 0 if _final() else _interrupted()
