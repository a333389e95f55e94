"""Optimisers (optax) of a damper design, several starts in one compiled program.

**L-BFGS** (the default): optax's L-BFGS with its zoom line search (strong Wolfe) on the
unconstrained vector of :class:`DesignSpace`'s smooth reparametrisation (positions l sin^2 u,
sizes on a sphere with a slack), so that the bounds and the budget hold exactly without a
projection. The flutter speed has kinks where the critical branch switches, which is where
a max-min optimum sits; BFGS with a Wolfe line search still converges onto such kinks in
practice (Lewis & Overton, Math. Program. 2013), and measured here it reaches the optimum
an SLSQP run finds from the same start (harwing benchmark, ``optimize`` row). The line
search is warm-started like the steps. It stops when the projected gradient vanishes
(``gtol``) or the best objective improves by less than ``ftol`` of itself for
``lbfgs_patience`` steps.

**Projected Adam** (``method="adam"``, and the forward-mode time-domain objective, whose
gradient the line search's reverse mode cannot take). One step at design x (feasible,
evaluated, its gradient known):

1. Adam's update of the objective's gradient (negated where it is maximised), in variables
   scaled by :meth:`DesignSpace.scales` so that one learning rate suits metres and
   N m s/rad alike, times a trust factor;
2. the trial design: x plus the update, projected onto the feasible set;
3. the objective there, warm-started from x's evaluation (:meth:`evaluate`). A trial whose
   status is not FOUND (no flutter point in range, an unstable loop, a failed solve), or
   that does not improve the objective, is rejected: x stays, Adam's state is not
   advanced, and the trust factor halves, so a status, never a NaN, steers the search, and
   the objective never worsens. An accepted step grows the factor back towards 1.

It stops when the projected gradient's norm (scaled, relative to the objective) falls
below ``gtol`` (a constrained optimum at a vertex of the feasible set, or a smooth one),
or the best objective has improved by less than ``ftol`` of itself over the last
``patience`` steps (Adam's steps do not shrink with the gradient, so near a smooth optimum
or a kink of the flutter speed, where the critical branch switches, this is the test that
ends it), or the trust factor has collapsed below ``xtol`` (every nearby step rejected),
or after ``steps``. The learning rate decays exponentially to ``final_rate`` of its start
over ``steps``, so that Adam settles. The best design visited is the result.

Starts run one after another (``jax.lax.map``) rather than vmapped: under ``vmap`` both
branches of the warm start's ``lax.cond`` would run, and each step would cost a full search.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, Bool, Float, Int

from ..params import Parameters
from .objectives import AbstractObjective, Evaluation
from .space import DesignSpace

__all__ = [
    "STOP_REASONS",
    "History",
    "OptimizerSettings",
    "Problem",
    "StartState",
    "advance",
    "begin",
]


class OptimizerSettings(eqx.Module):
    """How the optimiser steps and when it stops."""

    method: str = eqx.field(static=True, default="lbfgs")
    """"lbfgs" (optax's L-BFGS and zoom line search on the smooth reparametrisation of
    :class:`DesignSpace`) or "adam" (projected Adam)."""
    steps: int = eqx.field(static=True, default=100)
    """Most steps per start."""
    learning_rate: float = 0.05
    """Adam's first step, as a fraction of each variable's scale."""
    final_rate: float = 0.05
    """The learning rate after ``steps``, as a fraction of the first."""
    gtol: float = 1e-6
    """Projected-gradient norm (scaled variables) relative to |objective| that stops."""
    ftol: float = 1e-6
    """Relative improvement of the best objective over ``patience`` steps that stops."""
    patience: int = eqx.field(static=True, default=25)
    """Adam's; L-BFGS, whose steps shrink with the gradient, stops after ``lbfgs_patience``."""
    lbfgs_patience: int = eqx.field(static=True, default=6)
    linesearch_steps: int = eqx.field(static=True, default=16)
    """Most objective evaluations of one L-BFGS line search."""
    xtol: float = 1e-6
    """Trust factor below which the start stops (every nearby step rejected)."""


class Problem(eqx.Module):
    """An objective of the damper design, the variables it moves, and the rest."""

    objective: AbstractObjective
    space: DesignSpace
    parameters: Parameters

    def evaluate(self, x: Float[Array, " k"], hint: Evaluation):
        """(evaluation, gradient of its value in x) at design x."""

        def value(x):
            ev = self.objective.evaluate(self.space.set(self.parameters, x), hint)
            return ev.value, ev

        if self.objective.gradient_mode == "forward":
            grad, ev = jax.jacfwd(value, has_aux=True)(x)
        else:
            (_, ev), grad = jax.value_and_grad(value, has_aux=True)(x)
        return ev, grad


class History(eqx.Module):
    """Per step of one start (row 0: the start; rows after the last step: NaN)."""

    objective: Float[Array, " n"]
    gradient_norm: Float[Array, " n"]
    """Projected gradient norm in scaled variables."""
    variables: Float[Array, "n k"]
    flutter_speed: Float[Array, " n"]
    """m/s where the objective finds it (NaN otherwise)."""
    accepted: Bool[Array, " n"]


class StartState(eqx.Module):
    """Where one start stands."""

    x: Float[Array, " k"]
    u: Float[Array, " m"]
    """The optimiser's own variables: x for Adam, the unconstrained vector for L-BFGS."""
    evaluation: Evaluation
    grad: Float[Array, " k"]
    opt_state: optax.OptState
    trust: Float[Array, ""]
    step: Int[Array, ""]
    rejected: Int[Array, ""]
    evaluations: Int[Array, ""]
    """Objective evaluations (value and gradient) so far, line searches included."""
    converged: Bool[Array, ""]
    reason: Int[Array, ""]
    """A key of :data:`STOP_REASONS` (0 while running)."""
    best_x: Float[Array, " k"]
    best: Evaluation
    """The best evaluation so far (in the objective's sense), at ``best_x``."""
    best_grad: Float[Array, " k"]
    stalled: Int[Array, ""]
    """Steps since the best objective last improved by more than ``ftol`` of itself."""
    history: History


def _optimizer(settings: OptimizerSettings) -> optax.GradientTransformation:
    if settings.method == "lbfgs":
        return optax.lbfgs(linesearch=optax.scale_by_zoom_linesearch(settings.linesearch_steps))
    if settings.method != "adam":
        raise ValueError(f"method: {settings.method!r} is unknown; allowed: lbfgs, adam")
    schedule = optax.exponential_decay(
        settings.learning_rate, transition_steps=settings.steps, decay_rate=settings.final_rate
    )
    return optax.adam(schedule)


PROBE = 1e-3
"""Step, in scaled variables, of the projected-gradient test: small enough to read the
tangent cone at an active bound, large against round-off."""


def _projected_gradient(problem: Problem, x, grad, sign):
    """(x - P(x - t s g)) / (t s) in scaled variables with t = PROBE: the gradient of the
    minimised objective where no bound is active, its component along the feasible set
    where one is, zero at a KKT point."""
    scales = problem.space.scales()
    descent = sign * grad * scales  # d(minimised objective)/d(scaled variable)
    moved = problem.space.project(x - descent * scales * PROBE)
    return (x - moved) / (scales * PROBE)


def _record(h: History, i, ev: Evaluation, gnorm, x, accepted) -> History:
    return History(
        objective=h.objective.at[i].set(ev.value),
        gradient_norm=h.gradient_norm.at[i].set(gnorm),
        variables=h.variables.at[i].set(x),
        flutter_speed=h.flutter_speed.at[i].set(ev.flutter_speed),
        accepted=h.accepted.at[i].set(accepted),
    )


def _size(problem: Problem, value):
    """What the relative stopping tests measure changes against."""
    return jnp.maximum(jnp.abs(value), problem.objective.floor)


def _sign(problem: Problem) -> float:
    return -1.0 if problem.objective.maximise else 1.0


def begin(problem: Problem, settings: OptimizerSettings, x0: Float[Array, " k"]) -> StartState:
    """One start at x0 (projected first), evaluated afresh."""
    x = problem.space.project(x0)
    if settings.method == "lbfgs":
        u = problem.space.from_design(x)
        x = problem.space.to_design(u)
    else:
        u = x
    cold = problem.objective(problem.space.set(problem.parameters, x))
    ev, grad = problem.evaluate(x, cold)
    sign = _sign(problem)
    pg = _projected_gradient(problem, x, grad, sign)
    gnorm = jnp.linalg.norm(pg)
    n, k = settings.steps + 1, x.shape[0]
    nan = jnp.full((n,), jnp.nan)
    history = History(nan, nan, jnp.full((n, k), jnp.nan), nan, jnp.zeros((n,), bool))
    history = _record(history, 0, ev, gnorm, x, jnp.asarray(True))
    bad = ~ev.ok
    g_done = gnorm <= settings.gtol * _size(problem, ev.value)
    return StartState(
        x=x,
        u=u,
        evaluation=ev,
        grad=grad,
        opt_state=_optimizer(settings).init(u),
        trust=jnp.ones(()),
        step=jnp.zeros((), int),
        rejected=jnp.zeros((), int),
        evaluations=jnp.ones((), int),
        converged=jnp.asarray(bad | g_done, dtype=bool),
        reason=jnp.where(bad, 4, jnp.where(g_done, 1, 0)),
        best_x=x,
        best=ev,
        best_grad=grad,
        stalled=jnp.zeros((), int),
        history=history,
    )


def _adam_step(problem: Problem, settings: OptimizerSettings, s: StartState):
    # The polishing half starts from the best design explored.
    jump = s.step == settings.steps // 2
    s = dataclasses.replace(
        s,
        x=jnp.where(jump, s.best_x, s.x),
        evaluation=jax.tree.map(lambda a, b: jnp.where(jump, a, b), s.best, s.evaluation),
        grad=jnp.where(jump, s.best_grad, s.grad),
    )
    sign = _sign(problem)
    scales = problem.space.scales()
    updates, opt_state = _optimizer(settings).update(sign * s.grad * scales, s.opt_state)
    trial = problem.space.project(s.x + s.trust * updates * scales)
    ev, grad = problem.evaluate(trial, s.evaluation)
    # After the first half of the steps only an improving step is taken: across a kink of
    # the objective (the flutter speed where two branches cross at once, which is where a
    # max-min optimum sits) Adam's fixed-length steps would oscillate for ever; rejected,
    # they shrink until they land. Before, worse steps are taken too: Adam's momentum then
    # carries a start over ridges to better optima, and the best design is kept anyway.
    improved = sign * ev.value < sign * s.best.value
    polishing = s.step >= settings.steps // 2
    ok = ev.ok & jnp.all(jnp.isfinite(grad)) & (improved | ~polishing)
    states = (opt_state, s.opt_state)
    return s, trial, trial, ev, grad, states, ok, polishing, settings.patience, 1


def _lbfgs_step(problem: Problem, settings: OptimizerSettings, s: StartState):
    space, sign = problem.space, _sign(problem)
    current = sign * s.evaluation.value
    # A design without a value (no flutter point in range, an unstable loop) reads to the
    # line search as far worse than the current one, so its Armijo test shrinks the step:
    # the status steers, and no NaN enters L-BFGS's memory.
    worse = current + 1e3 * (1.0 + jnp.abs(current))

    def value_fn(u):
        ev = problem.objective.evaluate(
            space.set(problem.parameters, space.to_design(u)), s.evaluation
        )
        return jnp.where(ev.ok, sign * ev.value, worse)

    _, pullback = jax.vjp(space.to_design, s.u)
    (g_u,) = pullback(sign * s.grad)
    opt = _optimizer(settings)
    updates, opt_state = opt.update(
        g_u, s.opt_state, s.u, value=current, grad=g_u, value_fn=value_fn
    )
    u = s.u + updates
    trial = space.to_design(u)
    ev, grad = problem.evaluate(trial, s.evaluation)
    # A step the line search accepted but that evaluates worse means the objective jumped
    # (a hump mode touching zero drops the flutter speed at once): it is not taken, and
    # L-BFGS's memory of the smooth part is dropped, so that the next step is a fresh
    # steepest-descent search from here.
    no_worse = sign * ev.value <= current + 1e-12 * jnp.abs(current)
    ok = ev.ok & jnp.all(jnp.isfinite(grad)) & jnp.all(jnp.isfinite(u)) & no_worse
    states = (opt_state, opt.init(s.u))
    searched = optax.tree_utils.tree_get(opt_state, "num_linesearch_steps")
    return (
        s,
        u,
        trial,
        ev,
        grad,
        states,
        ok,
        jnp.asarray(True),
        settings.lbfgs_patience,
        1 + searched,
    )


def _step(problem: Problem, settings: OptimizerSettings, s: StartState) -> StartState:
    stepper = _lbfgs_step if settings.method == "lbfgs" else _adam_step
    s, u_trial, trial, ev, grad, states, ok, polishing, patience, used = stepper(
        problem, settings, s
    )
    opt_state, on_reject = states
    sign = _sign(problem)
    x = jnp.where(ok, trial, s.x)
    u = jnp.where(ok, u_trial, s.u)
    evaluation = jax.tree.map(lambda a, b: jnp.where(ok, a, b), ev, s.evaluation)
    grad = jnp.where(ok, grad, s.grad)
    opt_state = jax.tree.map(lambda a, b: jnp.where(ok, a, b), opt_state, on_reject)
    gnorm = jnp.linalg.norm(_projected_gradient(problem, x, grad, sign))
    step = s.step + 1
    # Compared in the minimised sense: sign * value.
    gain = sign * (s.best.value - evaluation.value)
    better = ok & (gain > 0)
    best = jax.tree.map(lambda a, b: jnp.where(better, a, b), evaluation, s.best)
    best_x = jnp.where(better, x, s.best_x)
    best_grad = jnp.where(better, grad, s.best_grad)
    marked = ok & (gain > settings.ftol * _size(problem, s.best.value))
    stalled = jnp.where(marked, 0, s.stalled + 1)
    trust = jnp.where(ok, jnp.minimum(1.0, 1.5 * s.trust), 0.5 * s.trust)
    g_done = ok & (gnorm <= settings.gtol * _size(problem, evaluation.value))
    f_done = polishing & (stalled >= patience)
    t_done = trust < settings.xtol
    limit = step >= settings.steps
    reason = jnp.select([g_done, f_done, t_done, limit], [1, 2, 5, 3], 0)
    return StartState(
        x=x,
        u=u,
        evaluation=evaluation,
        grad=grad,
        opt_state=opt_state,
        trust=trust,
        step=step,
        rejected=s.rejected + (~ok),
        evaluations=s.evaluations + used,
        converged=jnp.asarray(reason > 0, dtype=bool),
        reason=reason,
        best_x=best_x,
        best=best,
        best_grad=best_grad,
        stalled=stalled,
        history=_record(s.history, step, evaluation, gnorm, x, ok),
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
            return ~s.converged & (s.step < stop)

        return jax.lax.while_loop(going, lambda s: _step(problem, settings, s), s)

    return jax.lax.map(one, states)


STOP_REASONS = {
    0: "running",
    1: "projected gradient below gtol",
    2: "objective improved less than ftol over the last patience steps",
    3: "step limit",
    4: "the start has no objective value",
    5: "every nearby step rejected (trust below xtol)",
}
"""What each :attr:`StartState.reason` code means."""
