"""Parsing of the command line's numeric ranges (``--vary``, ``--speeds``), worded as flags."""

from __future__ import annotations

import math

import numpy as np

# The speed bounds and the quoting rules are imported where they are used: they import
# JAX, which the command must not import before it has checked the environment JAX reads
# at its import (app.main).

__all__ = ["MAP_POINTS", "MAX_POINTS", "map_speeds", "sweep_speeds", "vary_axes", "vary_values"]

MAX_POINTS = 100_000
"""The most values a ``--vary`` study or speeds a ``--speeds`` grid may have."""


def _count(flag: str, text, lo: int, hi: int = MAX_POINTS) -> int:
    """N of ``flag``: an integer written in digits, in [lo, hi]."""
    from ...rules import quoted, shorten

    allowed = f"must be an integer in [{lo}, {hi}]"
    try:
        n = int(text)  # "1e6" and "2.0" are not integers as written; say so, not ">= 1"
    except ValueError:
        raise ValueError(
            f"{flag}: N = {quoted(text)} is invalid: {allowed}, written in digits"
        ) from None
    if not lo <= n <= hi:
        raise ValueError(f"{flag}: N = {shorten(str(n), 30)} is invalid: {allowed}")
    return n


def vary_axes(args) -> dict:
    """``{KEY: values}`` of every ``--vary KEY START STOP N`` (a design grid when there are
    several, the first varying slowest), at most MAX_POINTS members in all."""
    axes = {}
    for spec in args.vary:
        key, values = vary_values(spec)
        if key in axes:
            raise ValueError(f"--vary: {key} given twice; give each key once")
        axes[key] = values
    members = math.prod(len(v) for v in axes.values())
    if members > MAX_POINTS:
        raise ValueError(
            f"--vary: the grid has {members} members, more than {MAX_POINTS}; use fewer values"
        )
    return axes


def vary_values(spec):
    """KEY and the N values from START to STOP of one ``--vary KEY START STOP N``.

    N = 1 is one value, so it needs START = STOP: with START != STOP it could span neither
    end, and taking START alone would drop STOP silently."""
    key, start, stop, n = spec
    try:
        start, stop = float(start), float(stop)
    except ValueError:
        raise ValueError("--vary: START and STOP must be numbers") from None
    n = _count("--vary", n, 1)
    if not (np.isfinite(start) and np.isfinite(stop)):
        raise ValueError(f"--vary: START and STOP must be finite, got {start} {stop}")
    if n == 1 and start != stop:
        raise ValueError(
            f"--vary: N = 1 cannot span START..STOP ({start!r}..{stop!r}); give N >= 2, "
            "or START = STOP for a single value"
        )
    return key, np.linspace(start, stop, n)


def sweep_speeds(args, cfg):
    """MIN, MAX and N of ``--speeds`` (default: the preset's search range, 300 points),
    checked before any work: MAX must be a flutter search's speed_max (the sweep is followed
    by a flutter search over [max(MIN, SPEED_LOWEST), MAX]), and MIN = 0 is refused where the
    scheme cannot be analysed at rest."""
    from ...config.validation import SPEED_HIGHEST, SPEED_LOWEST

    if args.speeds is None:
        return float(cfg.flutter.speed_min), float(cfg.flutter.speed_max), 300
    lo, hi, n = args.speeds
    try:
        lo, hi = float(lo), float(hi)
    except ValueError:
        raise ValueError("--speeds: MIN and MAX must be numbers (m/s)") from None
    n = _count("--speeds", n, 2)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise ValueError(f"--speeds: need finite 0 <= MIN < MAX (m/s), got {lo} {hi}")
    if not SPEED_LOWEST < hi <= SPEED_HIGHEST:
        raise ValueError(
            f"--speeds: MAX = {hi!r} is invalid: must satisfy {SPEED_LOWEST:g} < MAX <= "
            f"{SPEED_HIGHEST:g} m/s (the flutter search that follows the sweep runs from "
            f"max(MIN, {SPEED_LOWEST:g}) to MAX)"
        )
    if lo == 0:
        from ...control import scheme_named
        from ...services.sweep import zero_speed_refusal

        reason = zero_speed_refusal(cfg, scheme_named(args.control))
        if reason:
            raise ValueError(
                f"--speeds: MIN = 0 is invalid for --control {args.control}: {reason}"
            )
    return lo, hi, n


MAP_POINTS = 1000
"""The most speeds of a stability map's grid."""


def map_speeds(args) -> tuple[float, float, int]:
    """MIN, MAX and N of a stability map's ``--speeds``: 0 < MIN < MAX <= SPEED_HIGHEST,
    2 <= N <= MAP_POINTS (every point is a time-domain run per amplitude)."""
    from ...config.validation import SPEED_HIGHEST

    lo, hi, n = args.speeds
    try:
        lo, hi = float(lo), float(hi)
    except ValueError:
        raise ValueError("--speeds: MIN and MAX must be numbers (m/s)") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi <= SPEED_HIGHEST):
        raise ValueError(
            f"--speeds: need finite 0 < MIN < MAX <= {SPEED_HIGHEST:g} (m/s), got {lo} {hi}"
        )
    return lo, hi, _count("--speeds", n, 2, MAP_POINTS)
