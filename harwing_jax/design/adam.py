"""Projected Adam (optax) for objectives whose value is too rough for a line search: the
forward-mode time-domain energy, whose runs change their step sequence from design to
design.

One step at design x (feasible, evaluated, its gradient known):

1. Adam's update of the minimised objective's gradient, in variables scaled by
   :meth:`~.space.DesignSpace.scales` so that one learning rate suits metres and N m s/rad
   alike, times a trust factor;
2. the trial design: x plus the update, projected onto the feasible set (optax's
   projections, :meth:`~.space.DesignSpace.project`);
3. the objective there, warm-started from x's evaluation. A trial without a value (no
   flutter point in range, an unstable loop, a failed solve) is rejected: x stays, Adam's
   state is not advanced and the trust factor halves, so a status, never a NaN, steers the
   search. In the second half of the steps only improving trials are taken (across a kink
   Adam's fixed-length steps would oscillate for ever; rejected, they shrink until they
   land); before, worse ones are taken too, so that momentum carries a start over ridges,
   and the best design is kept anyway. The second half starts from the best design.

It stops on the KKT test of the driver, when the best objective has improved by less
than ``ftol`` of itself over ``patience`` steps of the second half (``STALLED``), when the
trust factor falls below TRUST_FLOOR (``NO_DESCENT``), or at the step limit. The learning
rate decays exponentially to ``final_rate`` of its start over ``steps``.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Int

from ..status import Status
from .problem import Problem
from .solver import AbstractSolver, OptimizerSettings, Proposal, StartState

__all__ = ["AdamState", "ProjectedAdam", "TRUST_FLOOR"]

TRUST_FLOOR = 1e-6
"""The trust factor below which a start stops: every nearby step was rejected."""


class AdamState(eqx.Module):
    opt_state: optax.OptState
    trust: Array
    stalled: Int[Array, ""]
    """Steps since the best objective last improved by more than ``ftol`` of itself."""


def _adam(settings: OptimizerSettings) -> optax.GradientTransformation:
    schedule = optax.exponential_decay(
        settings.learning_rate, transition_steps=settings.steps, decay_rate=settings.final_rate
    )
    return optax.adam(schedule)


def _where(c, a, b):
    return jax.tree.map(lambda u, v: jnp.where(c, u, v), a, b)


class ProjectedAdam(AbstractSolver):
    def init(self, problem: Problem, settings: OptimizerSettings, s: StartState) -> AdamState:
        return AdamState(_adam(settings).init(s.x), jnp.ones(()), jnp.zeros((), int))

    def inner_like(self, settings: OptimizerSettings, k: int) -> AdamState:
        return AdamState(_adam(settings).init(np.zeros((k,))), np.ones(()), np.zeros((), np.int64))

    def step(self, problem: Problem, settings: OptimizerSettings, s: StartState):
        jump = s.step == settings.steps // 2
        s = dataclasses.replace(
            s,
            x=jnp.where(jump, s.best_x, s.x),
            evaluation=_where(jump, s.best, s.evaluation),
            grad=jnp.where(jump, s.best_grad, s.grad),
        )
        sign, scales = problem.sign, problem.space.scales()
        a = s.inner
        updates, opt_state = _adam(settings).update(sign * s.grad * scales, a.opt_state)
        trial = problem.space.project(s.x + a.trust * updates * scales)
        ev, grad = problem.evaluate(trial, s.evaluation)
        improved = sign * ev.value < sign * s.best.value
        polishing = s.step >= settings.steps // 2
        ok = ev.ok & jnp.all(jnp.isfinite(grad)) & (improved | ~polishing)
        gain = sign * (s.best.value - ev.value)
        marked = ok & (gain > settings.ftol * problem.size(s.best.value))
        stalled = jnp.where(marked, 0, a.stalled + 1)
        trust = jnp.where(ok, jnp.minimum(1.0, 1.5 * a.trust), 0.5 * a.trust)
        inner = AdamState(_where(ok, opt_state, a.opt_state), trust, stalled)
        stop = jnp.select(
            [polishing & (stalled >= settings.patience), trust < TRUST_FLOOR],
            [Status.STALLED, Status.NO_DESCENT],
            -1,
        )
        # The jump to the best design is part of the state even where the trial is
        # rejected: the proposal then is the best design itself.
        keep = Proposal(trial, ev, grad, ok)
        back = Proposal(s.x, s.evaluation, s.grad, jump)
        return _where(ok, keep, back), inner, 1, stop
