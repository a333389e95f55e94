"""The design optimisation service: where the dampers go and how large they are.

:func:`optimize` checks the request once, builds the objective (:mod:`harwing_jax.design`),
runs every start through one compiled program in chunks (progress in between), verifies
each start's best design with a cold, full flutter search, and reports plain numbers.

Problems:

- (a) ``target_speed=None``: the objective optimised over the chosen variables, the total
  viscous size within ``budget`` (default: the configured total);
- (b) ``target_speed=U``: the least total viscous size with no flutter below U. The least
  budget B whose best flutter speed (problem (a) at budget B) reaches U, by bisection on B:
  the feasible set grows with B, so the best flutter speed does not fall as B grows, and
  every trial budget is judged by a verified full search, never by the smooth margin alone.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import programs
from ..control import NONLINEAR_NAMES
from ..design import (
    STOP_REASONS,
    DesignSpace,
    FlutterMargin,
    FlutterSpeed,
    LyapunovEnergy,
    OptimizerSettings,
    Problem,
    TimeEnergy,
    advance,
    begin,
    spread_starts,
)
from ..params import Config
from ..status import Status
from .api import flutter
from .design_budget import least_budget
from .design_checks import OBJECTIVES, check_budget, check_request, parse_variables
from .prepare import (
    NumericalFailure,
    check_devices,
    check_speed,
    host_only,
    resolve_scheme,
    resolve_search,
)
from .sharding import over_members
from .timedomain import semi_active_flutter

__all__ = [
    "OBJECTIVES",
    "DesignResult",
    "OptimizeReport",
    "optimize",
    "parse_variables",
]

METHODS = ("lbfgs", "adam")


ENERGY_SPEED_FACTOR = 1.1
"""The energy objectives' default speed: this times the uncontrolled flutter speed."""

MARGIN_SPEED_FACTOR = 1.1
"""The margin's default upper speed: this times the configured design's flutter speed."""

MARGIN_RHO = 200.0
"""KS sharpness of the margin: within log(count)/200 (about 0.03) of the least damping."""

CONVERGED_REASONS = (1, 2, 5)
"""Stops that mean a local optimum (:data:`~harwing_jax.design.STOP_REASONS`): the projected
gradient vanished, the best objective stopped improving, or no improving step was left
above the trust floor (a kink of the flutter speed ends there). Not the step limit."""

STARTS, STEPS = 8, 150
"""Default starts and most steps per start."""
TIME_STARTS, TIME_STEPS = 2, 25
"""The time-energy objective's defaults (one evaluation takes about a second)."""
CHUNK = 25
"""Steps per call of the compiled program between progress reports."""


@dataclasses.dataclass(frozen=True)
class DesignResult:
    """One design, verified."""

    damper_positions_m: list
    viscous_size: list
    lever_arm_m: float
    flutter_speed_m_s: float | None
    flutter_reason: str
    objective: float | None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class OptimizeReport:
    objective: str
    objective_unit: str
    maximise: bool
    control: str
    variables: tuple
    budget: float | None
    target_speed_m_s: float | None
    speed_m_s: float | None
    initial: DesignResult
    optimized: DesignResult
    converged: bool
    steps: int
    evaluations: int
    """Objective evaluations (value and gradient) of every start, line searches included."""
    starts: list
    """Per start: its first design, its best design (verified), steps, reason."""
    history: dict
    """Arrays per start (start, step[, variable]): objective, gradient_norm, variables,
    flutter_speed, accepted."""
    budget_trials: list | None = None
    """Problem (b): [budget, best flutter speed] of every trial budget."""

    def to_dict(self) -> dict:
        out = {
            "objective": self.objective,
            "objective_unit": self.objective_unit,
            "maximise": self.maximise,
            "control": self.control,
            "variables": list(self.variables),
            "budget": self.budget,
            "target_speed_m_s": self.target_speed_m_s,
            "speed_m_s": self.speed_m_s,
            "initial": self.initial.to_dict(),
            "optimized": self.optimized.to_dict(),
            "converged": self.converged,
            "steps": self.steps,
            "evaluations": self.evaluations,
            "starts": self.starts,
        }
        if self.budget_trials is not None:
            out["budget_trials"] = self.budget_trials
        return out


def space_of(cfg: Config, variables, budget) -> DesignSpace:
    r = float(cfg.dampers.lever_arm)
    return DesignSpace(
        names=variables,
        n_dampers=cfg.dampers.n_dampers,
        semispan=jnp.asarray(float(cfg.wing.semispan)),
        budget=jnp.asarray(budget),
        lever_bounds=jnp.asarray([0.1 * r, 10.0 * r]),
        has_budget=math.isfinite(budget),
    )


def _begin_members(xs, shared):
    problem, settings = shared
    return jax.lax.map(lambda x: begin(problem, settings, x), xs)


def _advance_members(states, shared):
    problem, settings, chunk = shared
    return advance(problem, settings, states, chunk)


evaluate_many = eqx.filter_jit(
    lambda problem, xs: jax.lax.map(
        lambda x: problem.objective(problem.space.set(problem.parameters, x)), xs
    )
)


def _run_starts(problem, settings, xs, progress, label="", devices=1):
    # The starts split over devices (and processes): the state goes back to the host
    # between chunks for the progress line, a few kB a start.
    states = over_members(_begin_members, np.asarray(xs), (problem, settings), devices=devices)
    sign = 1.0 if problem.objective.maximise else -1.0
    while not bool(np.all(states.converged)):
        shared = (problem, settings, CHUNK)
        states = over_members(_advance_members, states, shared, devices=devices)
        if progress is not None:
            done = int(np.sum(np.where(states.converged, settings.steps, states.step)))
            total = settings.steps * xs.shape[0]
            values = np.asarray(states.best.value) * sign
            best = np.nanmax(np.where(np.isfinite(values), values, -np.inf)) * sign
            bar = "#" * int(20 * done / total)
            progress(
                f"{label}[{bar:<20}] {done}/{total} steps, best {problem.objective.name} "
                f"{best:.6g} {problem.objective.unit}".rstrip()
            )
    return states


def _flutter_of(cfg: Config, space: DesignSpace, x, control: str, nonlinear: bool = True):
    """Verified flutter speed (m/s or None) and its reason for the design x of ``cfg``:
    the linear flutter search, or for an MR scheme the semi-active search of runs (half a
    minute a design, so it runs where ``nonlinear`` asks)."""
    d = cfg.dampers
    parts = {k: np.asarray(v) for k, v in space.split(jnp.asarray(x)).items()}
    new = dataclasses.replace(
        d,
        positions=parts.get("positions", np.asarray(d.positions)),
        viscous_size=parts.get("viscous_size", np.asarray(d.viscous_size)),
        lever_arm=float(parts["lever_arm"][0]) if "lever_arm" in parts else d.lever_arm,
    )
    design_cfg = dataclasses.replace(cfg, dampers=new)
    try:
        if control in NONLINEAR_NAMES:
            if not nonlinear:
                return design_cfg, None, "not computed for every start (runs); see optimized"
            rep = semi_active_flutter(design_cfg, control)
        else:
            rep = flutter(design_cfg, control)
    except NumericalFailure as e:
        return design_cfg, None, str(e)
    return design_cfg, rep.flutter_speed_m_s, rep.reason


def _result(cfg, space, x, control, value, nonlinear=True) -> DesignResult:
    design_cfg, speed, reason = _flutter_of(cfg, space, x, control, nonlinear)
    d = design_cfg.dampers
    return DesignResult(
        damper_positions_m=np.asarray(d.positions, float).tolist(),
        viscous_size=np.asarray(d.viscous_size, float).tolist(),
        lever_arm_m=float(d.lever_arm),
        flutter_speed_m_s=speed,
        flutter_reason=reason,
        objective=None if value is None or not math.isfinite(value) else float(value),
    )


@host_only
def optimize(
    cfg: Config,
    *,
    objective: str = "flutter-speed",
    variables=("positions", "viscous_size"),
    control: str = "passive",
    budget: float | None = None,
    target_speed: float | None = None,
    speed: float | None = None,
    starts: int | None = None,
    steps: int | None = None,
    seed: int = 0,
    method: str | None = None,
    settings: OptimizerSettings | None = None,
    progress: Callable[[str], None] | None = None,
    devices: int = 1,
) -> OptimizeReport:
    """Optimise the damper design of ``cfg`` (see the module docstring for the problems);
    the starts split over ``devices`` devices (of every process of a distributed run)."""
    devices = check_devices(devices)
    variables = parse_variables(variables)
    # A time-domain evaluation costs about a second (8 runs of 4 s and their tangents)
    # where a flutter search costs milliseconds: fewer starts and steps by default.
    quick = objective == "time-energy"
    starts = (TIME_STARTS if quick else STARTS) if starts is None else starts
    steps = (TIME_STEPS if quick else STEPS) if steps is None else steps
    check_request(cfg, objective, variables, control, starts, steps)
    scheme = resolve_scheme(cfg, control, linear=objective != "time-energy")
    search = resolve_search(cfg)
    total = float(np.sum(cfg.dampers.viscous_size))
    if budget is None:
        budget = total if "viscous_size" in variables else math.inf
    else:
        budget = check_budget(budget)
    if target_speed is not None:
        if "viscous_size" not in variables:
            raise ValueError("target_speed: problem (b) sizes the dampers: add viscous_size")
        if objective != "flutter-speed":
            raise ValueError("target_speed: problem (b) uses the flutter-speed objective")
        target_speed = check_speed(target_speed, "target_speed")
    forward = objective == "time-energy"
    method = method or ("adam" if forward else "lbfgs")
    if method not in METHODS or (forward and method != "adam"):
        allowed = "adam (its gradient is taken in forward mode)" if forward else "lbfgs, adam"
        raise ValueError(f"method: {method!r} is invalid for {objective}; allowed: {allowed}")
    settings = dataclasses.replace(settings or OptimizerSettings(), steps=steps, method=method)
    parameters = programs.as_arrays(cfg.parameters)

    if objective in ("energy", "time-energy") and speed is None:
        base = flutter(cfg, "none")
        if not base.found:
            raise ValueError(
                "speed: the uncontrolled wing has no flutter point in the search range to "
                "place the default speed; give one"
            )
        speed = ENERGY_SPEED_FACTOR * base.flutter_speed_m_s
    if objective == "margin" and speed is None:
        start = flutter(cfg, control)
        if not start.found:
            raise ValueError(
                "speed: the configured design has no flutter point in the search range to "
                "place the margin's default upper speed; give one"
            )
        speed = MARGIN_SPEED_FACTOR * start.flutter_speed_m_s
    if speed is not None:
        speed = check_speed(speed, "speed")
        if objective == "margin" and not speed > float(search.speed_min):
            raise ValueError(
                f"speed = {speed} m/s is invalid for the margin: must exceed flutter.speed_min "
                f"= {float(search.speed_min)} m/s"
            )

    def build(b):
        space = space_of(cfg, variables, b)
        obj = objective_of(objective, scheme, search, speed)
        return Problem(obj, space, parameters), space

    def solve(b, label=""):
        problem, space = build(b)
        x0 = np.asarray(space.get(parameters))
        xs = spread_starts(space, np.asarray(space.project(jnp.asarray(x0))), starts, seed)
        states = _run_starts(problem, settings, xs, progress, label, devices)
        return problem, space, xs, states

    trials = None
    if target_speed is None:
        problem, space, xs, states = solve(budget)
    else:

        def best_speed(b):
            problem, space, xs, states = solve(b, label=f"budget {b:.4g}: ")
            cold = jax.device_get(evaluate_many(problem, jnp.asarray(states.best_x)))
            ok = np.asarray(cold.status) == Status.FOUND
            j = int(np.argmax(np.where(ok, np.asarray(cold.value), -np.inf)))
            # Judged like a user's own flutter run: the winner's full search.
            _, speed, _ = _flutter_of(cfg, space, states.best_x[j], control)
            return speed, (problem, space, xs, states)

        found, trials, budget = least_budget(best_speed, total, target_speed, progress)
        problem, space, xs, states = found

    # Every start's best design verified cold: the reported numbers never rest on a warm
    # start alone.
    best_x = np.asarray(states.best_x)
    cold = jax.device_get(evaluate_many(problem, jnp.asarray(best_x)))
    # All starts, not xs[:1]: the same shape reuses the program compiled for best_x.
    first = jax.device_get(evaluate_many(problem, jnp.asarray(xs)))
    sign = 1.0 if problem.objective.maximise else -1.0
    ok = (np.asarray(cold.status) == Status.FOUND) & np.isfinite(np.asarray(cold.value))
    if not np.any(ok):
        reasons = sorted({Status(int(c)).message for c in np.asarray(cold.status)})
        raise NumericalFailure(
            Status(int(cold.status[0])),
            f"no start reached a design where the {objective} objective is defined: "
            + "; ".join(reasons),
        )
    scores = np.where(ok, sign * np.asarray(cold.value), -np.inf)
    winner = int(np.argmax(scores))
    per_start = []
    for j in range(xs.shape[0]):
        value = float(cold.value[j]) if ok[j] else None
        res = _result(cfg, space, best_x[j], control, value, nonlinear=j == winner)
        per_start.append(
            {
                "start": np.asarray(xs[j]).tolist(),
                "best": res.to_dict(),
                "steps": int(states.step[j]),
                "rejected_steps": int(states.rejected[j]),
                "evaluations": int(states.evaluations[j]),
                "stopped": STOP_REASONS[int(states.reason[j])],
            }
        )
    initial_value = float(first.value[0]) if int(first.status[0]) == Status.FOUND else None
    h = states.history
    return OptimizeReport(
        objective=objective,
        objective_unit=problem.objective.unit,
        maximise=problem.objective.maximise,
        control=control,
        variables=variables,
        budget=None if not math.isfinite(budget) else float(budget),
        target_speed_m_s=target_speed,
        speed_m_s=speed,
        initial=_result(cfg, space, xs[0], control, initial_value),
        optimized=DesignResult(**per_start[winner]["best"]),
        converged=bool(ok[winner]) and int(states.reason[winner]) in CONVERGED_REASONS,
        steps=int(np.sum(states.step)),
        evaluations=int(np.sum(states.evaluations)),
        starts=per_start,
        history={
            "objective": np.asarray(h.objective),
            "gradient_norm": np.asarray(h.gradient_norm),
            "variables": np.asarray(h.variables),
            "flutter_speed": np.asarray(h.flutter_speed),
            "accepted": np.asarray(h.accepted),
        },
        budget_trials=trials,
    )


def objective_of(objective: str, scheme, search, speed):
    if objective == "flutter-speed":
        return FlutterSpeed(scheme, search)
    if objective == "margin":
        return FlutterMargin(
            scheme, jnp.asarray(search.speed_min), jnp.asarray(speed), jnp.asarray(MARGIN_RHO)
        )
    if objective == "energy":
        return LyapunovEnergy(scheme, jnp.asarray(speed))
    return TimeEnergy.for_speed(scheme, speed)
