"""The ``bayesarm`` command's process entry (``[project.scripts]``): signal handlers first, then
bayesarm.

``import bayesarm`` loads JAX and NumPyro (seconds). A console script that imports
``bayesarm.cli`` at its top line would print a traceback for a Ctrl-C or a SIGTERM in that time
and exit with Python's status, not the command's. Here nothing of bayesarm is imported until the
handlers are in place; a signal during the import is noted and acted on when the import ends
(raised inside it, it would be an ImportError or lost): one line and exit 130 (SIGINT) or 143
(SIGTERM). From then on :mod:`bayesarm.cli.signals` handles them.
"""

from __future__ import annotations

import functools
import signal
import sys

__all__ = ["main"]


_received: list[int] = []


def _record(signum, frame):
    """During the import: only note the signal. Raised there, a KeyboardInterrupt becomes an
    ImportError inside NumPy or JAX, or is swallowed by a callback and lost."""
    _received.append(signum)


def _raise(signum, frame):
    _received.append(signum)
    raise KeyboardInterrupt


def _interrupted() -> int:
    print("bayesarm: interrupted; nothing was written", file=sys.stderr)
    return 128 + _received[0]


def main() -> int:
    """Run ``bayesarm`` with ``sys.argv``; returns the exit status."""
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
        return _interrupted()
