"""Child processes of a command: each dies with the process that started it."""

from __future__ import annotations

import signal

__all__ = ["die_with_parent"]


def die_with_parent() -> None:
    """In the child, before it runs: SIGKILL when this process ends. A supervisor killed
    outright (SIGKILL, which it cannot pass on) would otherwise leave its child in the run,
    its heartbeats still going, and the partners waiting on a process nobody watches.
    Linux only (prctl); elsewhere the child outlives a killed supervisor."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux
        pass
