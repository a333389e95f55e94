"""The memory budget of every computation: one limit, one way of stating sizes, one refusal.

Sizes are estimated before anything is allocated, so that a request that cannot fit is
refused with one line naming what the user set (CLI exit 2) instead of an XLA allocation
failure after minutes of work. The limit is ``HARWING_MEMORY_LIMIT_GB`` (gigabytes, a
finite number > 0) if set, else half the machine's memory, at most 16 GiB. The estimators
of each computation (eigen-analyses and runs in :mod:`harwing_jax.services.resources`, the
damper loop's dense output in :mod:`harwing_jax.simulate.damper_loop`) all end here.
"""

from __future__ import annotations

import math
import os

__all__ = ["GIB", "check_bytes", "memory_limit", "size_text"]

GIB = 1024**3


def memory_limit() -> int:
    """Bytes a single computation may use."""
    text = os.environ.get("HARWING_MEMORY_LIMIT_GB")
    if text:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0):
            raise ValueError(
                f"HARWING_MEMORY_LIMIT_GB = {text[:40]!r} is invalid: must be a finite "
                "number of gigabytes > 0"
            )
        return max(1, int(min(value * GIB, 2.0**62)))  # 1e300 GB: no limit, not an overflow
    try:
        physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        physical = 8 * GIB
    return int(min(physical // 2, 16 * GIB))


def size_text(n_bytes: float) -> str:
    """A memory size in the unit that gives it three significant digits (never "0.0 GiB")."""
    if not math.isfinite(n_bytes):
        return "more than any machine has"
    for unit, scale in (("TiB", 1024 * GIB), ("GiB", GIB), ("MiB", 1024**2), ("KiB", 1024)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.3g} {unit}"
    return f"{int(n_bytes)} bytes"


def check_bytes(need: float, *, what: str, cause: str, remedy: str) -> None:
    """ValueError if ``what`` needs more than :func:`memory_limit` bytes (or an estimate that
    is not finite): one line that starts with ``cause``, the key or argument whose size sets
    ``need``, and ends with ``remedy``."""
    limit = memory_limit()
    if not need <= limit:
        raise ValueError(
            f"{cause}: {what} needs about {size_text(need)}, more than the limit of "
            f"{size_text(limit)} (HARWING_MEMORY_LIMIT_GB); {remedy}"
        )
