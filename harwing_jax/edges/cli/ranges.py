"""Parsing of the command line's numeric ranges (``--vary``, ``--speeds``), worded as flags."""

from __future__ import annotations

import numpy as np

__all__ = ["sweep_speeds", "vary_values"]


def vary_values(args):
    key, start, stop, n = args.vary
    try:
        start, stop = float(start), float(stop)
    except ValueError:
        raise ValueError("--vary: START and STOP must be numbers") from None
    try:
        n = int(n)
    except ValueError:
        raise ValueError("--vary: N must be an integer >= 1") from None
    if not (np.isfinite(start) and np.isfinite(stop)):
        raise ValueError(f"--vary: START and STOP must be finite, got {start} {stop}")
    if not 1 <= n <= 100_000:
        raise ValueError(f"--vary: N = {n} is invalid: must lie in [1, 100000]")
    return key, np.linspace(start, stop, n)


def sweep_speeds(args, cfg):
    if args.speeds is None:
        return float(cfg.flutter.speed_min), float(cfg.flutter.speed_max), 300
    lo, hi, n = args.speeds
    try:
        lo, hi = float(lo), float(hi)
    except ValueError:
        raise ValueError("--speeds: MIN and MAX must be numbers (m/s)") from None
    try:
        n = int(n)
    except ValueError:
        raise ValueError("--speeds: N must be an integer >= 2") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo < hi):
        raise ValueError(f"--speeds: need 0 <= MIN < MAX, got {lo} {hi}")
    if not 2 <= n <= 100_000:
        raise ValueError(f"--speeds: N = {n} is invalid: must lie in [2, 100000]")
    return lo, hi, n
