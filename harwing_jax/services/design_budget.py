"""Problem (b) of the design service: the least total viscous size with no flutter below a
target speed, by bisection on the budget over problem (a)'s verified optimum."""

from __future__ import annotations

from collections.abc import Callable

from ..status import Status
from .prepare import NumericalFailure

__all__ = ["BUDGET_RTOL", "least_budget"]

BUDGET_RTOL = 1e-3
"""Relative width at which the bisection on the budget stops."""
MAX_DOUBLINGS = 12


def least_budget(
    best_speed: Callable, total: float, target: float, progress: Callable | None = None
):
    """(what ``best_speed`` returned with it, [[budget, speed], ...], least budget).

    ``best_speed(B)`` -> (verified best flutter speed m/s or None, anything): problem (a) at
    budget B. The feasible set grows with B, so its best flutter speed does not fall as B
    grows: the least feasible B is bracketed by doubling from ``total``, then bisected."""
    trials = []

    def judged(b):
        speed, found = best_speed(b)
        trials.append([float(b), speed])
        if progress is not None:
            progress(f"budget {b:.6g} N m s/rad: best flutter speed {speed} m/s")
        return speed is not None and speed >= target, found

    hi = max(total, 1e-3)
    lo = 0.0
    feasible, at_hi = judged(hi)
    doublings = 0
    while not feasible:
        lo = hi  # the largest budget known to be too small
        doublings += 1
        if doublings > MAX_DOUBLINGS:
            raise NumericalFailure(
                Status.NOT_CONVERGED,
                f"no budget up to {hi:.4g} N m s/rad keeps the wing free of flutter below "
                f"target_speed = {target} m/s (raise flutter.speed_max if the flutter point "
                "left the search range)",
            )
        hi *= 2.0
        feasible, at_hi = judged(hi)
    while hi - lo > BUDGET_RTOL * hi:
        mid = 0.5 * (lo + hi)
        feasible, at_mid = judged(mid)
        if feasible:
            hi, at_hi = mid, at_mid
        else:
            lo = mid
    return at_hi, trials, hi
