"""The optimisers of a damper design, several starts in one compiled program.

Two solvers share one driver (:func:`begin`, :func:`advance`), one state
(:class:`StartState`), one history and one stopping vocabulary (:class:`Status` values):

- :class:`~.sqp.SQP` (the default): a sequential quadratic programme in the design's own
  variables, bounds and budget kept exactly by an active-set QP, curvature from damped
  BFGS, an Armijo backtracking line search, every evaluation warm-started from the last.
- :class:`~.adam.ProjectedAdam`: Adam's steps projected onto the feasible set, for the
  forward-mode time-domain objective (noisy at the scale of a line search).

Every start stops on a first-order (KKT) test, never on "improved less than": the
projected gradient (:func:`~.problem.kkt`) below ``gtol`` of the objective, which holds
only where every active bound's multiplier has the right sign. Otherwise it stops where
no step along its direction improves the objective (``NO_DESCENT``: a kink of the
flutter speed, where two branches cross at once, ends there), where Adam's best stops
improving (``STALLED``), or at the step limit (``STEP_LIMIT``).

Starts run one after another (``jax.lax.map``) rather than vmapped: under ``vmap`` both
branches of the warm start's ``lax.cond`` would run, and each step would cost a full search.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..status import Status
from .adam import ProjectedAdam
from .objectives import Evaluation
from .problem import Problem, kkt
from .solver import NO_HINT, AbstractSolver, History, OptimizerSettings, StartState
from .sqp import SQP

__all__ = [
    "METHODS",
    "NO_HINT",
    "History",
    "OptimizerSettings",
    "StartState",
    "advance",
    "begin",
    "solver_named",
    "state_like",
]


def _where(c, a, b):
    return jax.tree.map(lambda u, v: jnp.where(c, u, v), a, b)


def _record(h: History, i, ev: Evaluation, residual, x, accepted) -> History:
    return History(
        objective=h.objective.at[i].set(ev.value),
        kkt_residual=h.kkt_residual.at[i].set(residual),
        variables=h.variables.at[i].set(x),
        flutter_speed=h.flutter_speed.at[i].set(ev.flutter_speed),
        accepted=h.accepted.at[i].set(accepted),
    )


def begin(problem: Problem, settings: OptimizerSettings, x0: Float[Array, " k"]) -> StartState:
    """One start at x0 (projected onto the feasible set first), evaluated afresh."""
    solver = solver_named(settings.method)
    x = problem.space.project(x0)
    # Evaluated from no hint: the same full search as a cold evaluation, so that one
    # program both starts searches and verifies designs.
    ev, grad = problem.evaluate(x, NO_HINT)
    residual, multipliers = kkt(problem, x, grad, ev.value)
    n, k = settings.steps + 1, x.shape[0]
    nan = jnp.full((n,), jnp.nan)
    history = History(nan, nan, jnp.full((n, k), jnp.nan), nan, jnp.zeros((n,), bool))
    bad = ~ev.ok | ~jnp.all(jnp.isfinite(grad))
    converged = ~bad & (residual <= settings.gtol) & solver.kkt_stops
    zero = jnp.zeros((), int)
    s = StartState(
        x=x,
        evaluation=ev,
        grad=grad,
        kkt_residual=residual,
        multipliers=multipliers,
        step=zero,
        evaluations=jnp.ones((), int),
        rejected=zero,
        done=bad | converged,
        status=jnp.where(bad, Status.NO_OBJECTIVE, Status.CONVERGED),
        best_x=x,
        best=ev,
        best_grad=grad,
        inner=None,
        history=_record(history, 0, ev, residual, x, jnp.asarray(True)),
    )
    return dataclasses.replace(s, inner=solver.init(problem, settings, s))


def _step(problem: Problem, settings: OptimizerSettings, s: StartState) -> StartState:
    solver = solver_named(settings.method)
    proposal, inner, used, stop = solver.step(problem, settings, s)
    ok = proposal.accepted
    x = jnp.where(ok, proposal.x, s.x)
    evaluation = _where(ok, proposal.evaluation, s.evaluation)
    grad = jnp.where(ok, proposal.grad, s.grad)
    residual, multipliers = kkt(problem, x, grad, evaluation.value)
    residual = jnp.where(ok, residual, s.kkt_residual)
    multipliers = jnp.where(ok, multipliers, s.multipliers)
    sign = problem.sign
    better = ok & (sign * evaluation.value < sign * s.best.value)
    step = s.step + 1
    converged = ok & (residual <= settings.gtol) & solver.kkt_stops
    status = jnp.select(
        [converged, stop >= 0, step >= settings.steps],
        [Status.CONVERGED, stop, Status.STEP_LIMIT],
        Status.CONVERGED,
    )
    done = converged | (stop >= 0) | (step >= settings.steps)
    return StartState(
        x=x,
        evaluation=evaluation,
        grad=grad,
        kkt_residual=residual,
        multipliers=multipliers,
        step=step,
        evaluations=s.evaluations + used,
        rejected=s.rejected + (~ok & (used > 0)),
        done=done,
        status=status,
        best_x=jnp.where(better, x, s.best_x),
        best=_where(better, evaluation, s.best),
        best_grad=jnp.where(better, grad, s.best_grad),
        inner=inner,
        history=_record(s.history, step, evaluation, residual, x, ok),
    )


def advance(
    problem: Problem, settings: OptimizerSettings, states: StartState, chunk: int
) -> StartState:
    """Up to ``chunk`` more steps of every start (a stacked StartState); starts that have
    stopped stay as they are. Called again and again by the host, which reports progress
    in between: the compiled program is the same for every call."""

    def one(s):
        stop = s.step + chunk

        def going(s):
            return ~s.done & (s.step < stop)

        return jax.lax.while_loop(going, lambda s: _step(problem, settings, s), s)

    return jax.lax.map(one, states)


def state_like(settings: OptimizerSettings, k: int, m: int) -> StartState:
    """A StartState of zeros with the structure, shapes and dtypes :func:`begin` returns for
    k variables and m constraint rows, built without tracing (what calling an exported
    program needs to rebuild its result, and a blank input where a program ignores one)."""
    f, i, b = np.zeros(()), np.zeros((), np.int64), np.zeros((), bool)
    ev = Evaluation(f, i, f, f)
    vec = np.zeros((k,))
    n = settings.steps + 1
    history = History(np.zeros(n), np.zeros(n), np.zeros((n, k)), np.zeros(n),
                      np.zeros(n, bool))  # fmt: skip
    return StartState(
        x=vec, evaluation=ev, grad=vec, kkt_residual=f, multipliers=np.zeros((m,)), step=i,
        evaluations=i, rejected=i, done=b, status=i, best_x=vec, best=ev, best_grad=vec,
        inner=solver_named(settings.method).inner_like(settings, k), history=history,
    )  # fmt: skip


def solver_named(method: str) -> AbstractSolver:
    solvers = {"sqp": SQP, "adam": ProjectedAdam}
    if method not in solvers:
        raise ValueError(f"method: {method!r} is unknown; allowed: {', '.join(METHODS)}")
    return solvers[method]()


METHODS = ("sqp", "adam")
"""The names ``--method`` accepts."""
