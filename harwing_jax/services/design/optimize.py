"""The design optimisation service: a request checked whole (:mod:`.request`), the local
searches (:mod:`.search`), every start verified (:mod:`.verify`), one report
(:mod:`.report`).

Problems:

- (a) ``target_speed=None``: the objective optimised over the chosen variables, the total
  viscous size within ``budget`` (default: the configured total);
- (b) ``target_speed=U``: the least total viscous size with no flutter below U
  (:mod:`.budget`), every trial budget judged by a verified full search.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import numpy as np

from ...design import OptimizerSettings
from ...design.registry import objective_named
from ...params import Config
from ...status import Status
from ..api import flutter
from ..prepare import NumericalFailure, host_only
from .budget import least_budget
from .report import OptimizeHistory, OptimizeReport
from .request import DesignRequest
from .search import COLD, FLUTTER, Solved, solve, space_of
from .semi_active import semi_active_design
from .verify import design_config, design_result, host_design, start_result

__all__ = ["optimize", "solve_request"]


def _verified_speed(request: DesignRequest, solved: Solved) -> float:
    """The flutter speed of the best verified design (cold objective, then its full flutter
    search): inf where it has none in range, NaN where no start has a value or its
    analysis failed."""
    program, best_x = solved.program, solved.states.best_x
    ev = program.evaluate(COLD, best_x)
    ok = (np.asarray(ev.status) == Status.FOUND) & np.isfinite(np.asarray(ev.value))
    if not np.any(ok):
        return math.nan
    j = int(np.argmax(np.where(ok, -solved.problem.sign * np.asarray(ev.value), -np.inf)))
    point = program.evaluate(FLUTTER, best_x[j : j + 1])
    status = Status(int(point.status[0]))
    if status == Status.FOUND:
        return float(point.value[0])
    return math.inf if status == Status.STABLE_IN_RANGE else math.nan


def _unloaded_speed(request: DesignRequest) -> float:
    """The flutter speed with every damper size zero (inf where none in range)."""
    space = space_of(request.cfg, request.variables, 0.0)
    x = host_design(request.cfg, space)
    x[space.slices()["viscous_size"]] = 0.0
    rep = flutter(design_config(request.cfg, space, x), request.control)
    if rep.found:
        return rep.flutter_speed_m_s
    return math.inf if rep.reason == Status.STABLE_IN_RANGE.message else math.nan


def solve_request(request: DesignRequest, progress: Callable[[str], None] | None = None):
    """(solved searches, budget, problem (b)'s trials or None) of a checked request."""
    if request.target_speed is None:
        return solve(request, request.budget, progress), request.budget, None
    total = float(np.sum(request.cfg.dampers.viscous_size))

    def best_speed(b):
        solved = solve(request, b, progress, label=f"budget {b:.4g}: ")
        return _verified_speed(request, solved), solved

    unloaded = _unloaded_speed(request)
    found, trials, budget = least_budget(
        best_speed, unloaded, total, request.target_speed, progress
    )
    if found is None:  # no damper needed: the wing without them reaches the target
        return None, 0.0, trials
    return found, budget, trials


@host_only
def optimize(
    cfg: Config,
    *,
    objective="flutter-speed",
    variables=None,
    control=None,
    budget=None,
    target_speed=None,
    speed=None,
    starts=None,
    steps=None,
    seed: int = 0,
    method=None,
    devices: int = 1,
    edges=None,
    settings: OptimizerSettings | None = None,
    progress: Callable[[str], None] | None = None,
) -> OptimizeReport:
    """Optimise the damper design of ``cfg``: where the dampers go, how large they are (and
    the MR dampers' lever arm).

    Every argument left None takes the objective's default (its policy, as ``harwing
    optimize`` does): ``objective`` one of :data:`harwing_jax.design.registry.OBJECTIVES`
    (default flutter-speed); ``variables`` a subset of positions, viscous_size, lever_arm;
    ``control`` the scheme; ``budget`` the largest total viscous size (N m s/rad; default
    the configured total); ``target_speed`` problem (b) (m/s); ``speed`` where the
    objective needs one (m/s); ``starts`` spread starts (the configured design and a Latin
    hypercube); ``edges`` the box's edges as starts and the best design polished (default:
    where ``starts`` > 1); ``steps`` most steps per start; ``method`` "sqp" or "adam";
    ``devices`` JAX devices the starts split over. See the module docstring for the two
    problems.

    The ``semi-active-speed`` objective is a bisection of batched runs, not a program to
    differentiate: it goes to :func:`.semi_active.semi_active_design` (which returns a
    :class:`.semi_active_report.SemiActiveDesignReport` and takes the bounds of the search too),
    with ``control``, ``variables``, ``starts``, ``steps``, ``seed`` and ``progress``; the
    arguments it has no use for are refused."""
    if getattr(objective_named(objective), "batched", False):
        unused = dict(budget=budget, target_speed=target_speed, speed=speed, edges=edges,
                      settings=settings)  # fmt: skip
        given = [k for k, v in unused.items() if v is not None]
        if method not in (None, "pattern"):
            given.append("method")
        if devices != 1:
            given.append("devices")
        if given:
            raise ValueError(
                f"{', '.join(given)}: the semi-active-speed objective has no use for "
                f"{'it' if len(given) == 1 else 'them'} (a pattern search on the boundary of "
                "the configured initial condition)"
            )
        return semi_active_design(
            cfg, control=control, variables=variables, starts=starts, steps=steps, seed=seed,
            progress=progress,
        )  # fmt: skip
    request = DesignRequest.build(
        cfg, objective=objective, variables=variables, control=control, budget=budget,
        target_speed=target_speed, speed=speed, starts=starts, steps=steps, seed=seed,
        method=method, devices=devices, edges=edges, settings=settings,
    )  # fmt: skip
    for note in request.notes:
        if progress is not None:
            progress(note)
    solved, budget, trials = solve_request(request, progress)
    if solved is None:
        return _no_damper_needed(request, trials)
    return _report(request, solved, budget, trials)


def _asked(request: DesignRequest) -> dict:
    """The report's fields that restate the request."""
    return dict(
        objective=request.name,
        objective_unit=request.objective.unit,
        maximise=request.objective.maximise,
        control=request.control,
        variables=request.variables,
        method=request.method,
    )


def _no_damper_needed(request: DesignRequest, trials) -> OptimizeReport:
    space = space_of(request.cfg, request.variables, 0.0)
    x0 = host_design(request.cfg, space)
    x = x0.copy()
    x[space.slices()["viscous_size"]] = 0.0
    initial = design_result(request.cfg, space, x0, request.control, None)
    zero = design_result(request.cfg, space, x, request.control, None)
    empty = np.zeros((0, request.steps + 1))
    return OptimizeReport(
        **_asked(request),
        budget=0.0,
        target_speed_m_s=request.target_speed,
        speed_m_s=request.speed,
        initial=initial,
        optimized=zero,
        converged=True,
        steps=0,
        evaluations=0,
        starts=[],
        history=OptimizeHistory(
            empty, empty, np.zeros((0, request.steps + 1, x.size)), empty, empty.astype(bool)
        ),  # fmt: skip
        notes=request.notes
        + (
            "no damper needed: without any damper the wing does not flutter below "
            f"target_speed = {request.target_speed:g} m/s",
        ),
        budget_trials=trials,
    )


def _flutter_results(ev) -> list:
    """(speed m/s or None, reason) of each flutter point of ``ev`` (Evaluations whose value
    and status are a full flutter search's)."""
    out = []
    for v, c in zip(np.asarray(ev.value), np.asarray(ev.status), strict=True):
        status = Status(int(c))
        out.append((float(v) if status == Status.FOUND else None, status.message))
    return out


def _report(request: DesignRequest, solved: Solved, budget: float, trials) -> OptimizeReport:
    program, problem, states = solved.program, solved.problem, solved.states
    space = problem.space
    # Every start's best design verified cold: the reported numbers never rest on a warm
    # start alone. The first designs too.
    best_x = np.asarray(states.best_x)
    n = best_x.shape[0]
    first_x = np.asarray([s.x for s in solved.starts])
    # The configured design rides along with the best ones (one batch for both).
    both = program.evaluate(COLD, np.concatenate([best_x, first_x[:1]]))
    at_best = jax.tree.map(lambda a: a[:n], both)
    at_start = jax.tree.map(lambda a: a[n:], both)
    values = np.asarray(at_best.value)
    statuses = np.asarray(at_best.status)
    ok = (statuses == Status.FOUND) & np.isfinite(values)
    if not np.any(ok):
        reasons = sorted({Status(int(c)).message for c in statuses})
        raise NumericalFailure(
            Status(int(statuses[0])),
            f"no start reached a design where the {request.name} objective is defined: "
            + "; ".join(reasons),
        )
    winner = int(np.argmax(np.where(ok, -problem.sign * values, -np.inf)))
    linear = request.objective.needs_state_matrix
    # Every design's flutter speed from its full search, batched (a linear scheme); a
    # semi-active one only for the configured and the winning design (bisections of runs).
    if linear:
        if not request.objective.reports_flutter_point:
            both = program.evaluate(FLUTTER, np.concatenate([best_x, first_x[:1]]))
        points = _flutter_results(both)
    else:
        points = [None] * (n + 1)
    results = [
        start_result(
            request.cfg, space, states, j, solved.starts[j], request.control,
            float(values[j]) if ok[j] else None, nonlinear=(j == winner),
            flutter_point=points[j] if linear else None,
        )
        for j in range(n)
    ]  # fmt: skip
    first_ok = int(at_start.status[0]) == Status.FOUND and np.isfinite(at_start.value[0])
    initial = design_result(
        request.cfg, space, first_x[0], request.control,
        float(at_start.value[0]) if first_ok else None, flutter_point=points[n],
    )  # fmt: skip
    h = states.history
    return OptimizeReport(
        **_asked(request),
        budget=None if not math.isfinite(budget) else float(budget),
        target_speed_m_s=request.target_speed,
        speed_m_s=request.speed,
        initial=initial,
        optimized=results[winner].best,
        converged=results[winner].status == Status.CONVERGED,
        steps=int(np.sum(states.step)),
        evaluations=int(np.sum(states.evaluations)),
        starts=results,
        history=OptimizeHistory(
            objective=np.asarray(h.objective),
            kkt_residual=np.asarray(h.kkt_residual),
            variables=np.asarray(h.variables),
            flutter_speed=np.asarray(h.flutter_speed),
            accepted=np.asarray(h.accepted),
        ),
        notes=request.notes,
        budget_trials=trials,
    )
