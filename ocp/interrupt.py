"""Ctrl-C that is never swallowed.

CasADi catches a KeyboardInterrupt raised inside an Ipopt solve, prints a warning and returns status
"NonIpopt_Exception_Thrown" (or "User_Requested_Stop"); the caller would go on with the next start. While
`watching()` is active, SIGINT also sets a flag, and `check()` (called after every solver call) raises
KeyboardInterrupt again when the flag is set, so the run stops within one solver call.
"""
from __future__ import annotations

import contextlib
import signal

_requested = False
# the statuses CasADi reports for a solve it cut short because of an exception in a callback or a signal
INTERRUPTED_STATUSES = ("User_Requested_Stop", "NonIpopt_Exception_Thrown")


def _handler(signum, frame):
    global _requested
    if _requested:  # a burst of Ctrl-C: the first one is already stopping the run; no traceback from the rest
        return
    _requested = True
    raise KeyboardInterrupt


def requested() -> bool:
    return _requested


def check() -> None:
    """Raise KeyboardInterrupt if a SIGINT arrived while watching (a solver may have swallowed it)."""
    if _requested:
        raise KeyboardInterrupt


@contextlib.contextmanager
def watching(ignore_after: bool = False):
    """Install the flagging SIGINT handler for the block (main thread only; elsewhere a no-op).
    `ignore_after`: if interrupted, leave SIGINT ignored (a process about to exit: the rest of a Ctrl-C
    burst must not end in a traceback)."""
    global _requested
    _requested = False
    try:
        previous = signal.signal(signal.SIGINT, _handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN if (_requested and ignore_after) else previous)
        _requested = False
