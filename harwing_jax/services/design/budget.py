"""Problem (b): the least total viscous size with no flutter below a target speed.

The best flutter speed at budget B (problem (a)'s verified optimum) does not fall as B
grows, since the feasible set grows with it; so the least budget that reaches the target
is bracketed from B = 0 (the wing without dampers, answered at once where it already
reaches the target) and the configured total, doubled until it reaches it, then closed to
BUDGET_RTOL by the Illinois variant of regula falsi on best_speed(B) - target, falling back
to bisection where a trial shrinks the bracket by less than half (the best speed can jump
where the optimal layout changes). The reported design is the feasible end, verified.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from ...status import Status
from ..prepare import NumericalFailure

__all__ = ["BUDGET_RTOL", "least_budget"]

BUDGET_RTOL = 1e-4
"""Relative width at which the bracket on the least budget stops."""
MAX_DOUBLINGS = 40


def least_budget(
    best_speed: Callable,
    unloaded: float,
    total: float,
    target: float,
    progress: Callable | None = None,
):
    """(what ``best_speed`` returned with the least feasible budget, [[budget, speed], ...],
    least budget); (None, trials, 0.0) where the wing without dampers already flutters at
    or above ``target`` (``unloaded``, m/s; inf where it does not flutter in range).

    ``best_speed(B)`` -> (verified best flutter speed m/s, inf where none in range, NaN
    where it failed; anything): problem (a) at budget B."""
    trials = [[0.0, unloaded]]
    if unloaded >= target:
        return None, trials, 0.0

    def judged(b):
        speed, found = best_speed(b)
        trials.append([float(b), speed])
        if progress is not None:
            progress(f"budget {b:.6g} N m s/rad: best flutter speed {speed:.6g} m/s")
        return speed - target, found

    lo, g_lo = 0.0, unloaded - target
    hi = max(total, 1e-3)
    g_hi, at_hi = judged(hi)
    doublings = 0
    while not g_hi >= 0:
        lo, g_lo = hi, g_hi
        doublings += 1
        if doublings > MAX_DOUBLINGS:
            raise NumericalFailure(
                Status.NOT_CONVERGED,
                f"no budget up to {hi:.4g} N m s/rad keeps the wing free of flutter below "
                f"target_speed = {target} m/s (raise flutter.speed_max if the flutter point "
                "left the search range)",
            )
        hi *= 2.0
        g_hi, at_hi = judged(hi)
    kept = None  # which end the last trial kept ("lo" or "hi"), for Illinois' halving
    width_before = math.inf
    while hi - lo > BUDGET_RTOL * hi:
        width = hi - lo
        finite = math.isfinite(g_lo) and math.isfinite(g_hi) and g_hi > g_lo
        if finite and width <= 0.5 * width_before:
            mid = (lo * g_hi - hi * g_lo) / (g_hi - g_lo)
            mid = min(max(mid, lo + 0.01 * width), hi - 0.01 * width)
        else:
            mid = 0.5 * (lo + hi)
        width_before = width
        g_mid, at_mid = judged(mid)
        if g_mid >= 0:
            hi, g_hi, at_hi = mid, g_mid, at_mid
            if kept == "lo":
                g_lo *= 0.5
            kept = "lo"
        else:
            lo, g_lo = mid, g_mid
            if kept == "hi":
                g_hi *= 0.5
            kept = "hi"
    return at_hi, trials, hi
