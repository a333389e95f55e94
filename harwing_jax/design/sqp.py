"""Sequential quadratic programming in the design's own variables.

One step from the feasible design x (scaled variables z = x / scales, so that metres and
N m s/rad weigh alike; g the gradient of the minimised objective):

1. the QP  min g^T p + p^T H p / 2  subject to the bounds and the budget row at z + p
   (:func:`~.qp.solve_qp`, an active set: a damper reaching the root or the tip, a size
   reaching zero or the budget binding are met exactly, not approached);
2. a backtracking line search on z + t p from t = 1 (every point of the segment is
   feasible: the set is convex), taking the first t with sufficient decrease (Armijo),
   each trial warm-started from x's evaluation, the next t from the cubic through the
   values and slopes at 0 and t (:func:`cubic_step`);
3. a BFGS update of H from the step and the change of gradient, damped as Powell's
   (so H stays positive definite where the curvature along the step is negative), scaled
   by y^T y / s^T y at the first update (Nocedal & Wright eq. 6.20).

The first H is |g|_inf / ``first_step`` times the identity: the first step is a projected
steepest-descent step of ``first_step`` in scaled variables.

Why this and not the smooth reparametrisation L-BFGS ran on before (issue 23): with
c = B z^2 / |z|^2 a size at its bound is a stationary point of the map, so the search
converged into the vertex of the optimum linearly (a factor 0.75 per step) and took 158
evaluations; an active-set method lands on the bounds that are active in its first steps
and then converges like Newton's method on the rest.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ..status import Status
from .problem import Problem, kkt_parts
from .qp import solve_qp
from .solver import AbstractSolver, OptimizerSettings, Proposal, StartState

__all__ = ["ESCAPE_STEP", "SQP", "SQPState", "WEAK", "bfgs_update", "cubic_step"]

WEAK = 1e-6
"""An active bound whose multiplier (scaled variables) is below this fraction of the
objective is weakly active: the first-order test cannot tell a maximum there from a
saddle."""
ESCAPE_STEP = 0.05
"""The probe off a weakly active bound, in scaled variables (5 % of the span for a
position)."""


class SQPState(eqx.Module):
    hessian: Float[Array, "k k"]
    """BFGS approximation of the minimised objective's Hessian in scaled variables."""
    updated: Bool[Array, ""]
    """Whether H has been updated once (its scale set from curvature)."""


def bfgs_update(H, s, y, updated):
    """Powell-damped BFGS update of H from the step s and gradient change y; on the first
    update H is first rescaled to (y^T y / s^T y) I where s^T y > 0."""
    sy = s @ y
    k = H.shape[0]
    rescale = ~updated & (sy > 0)
    H = jnp.where(rescale, (y @ y) / jnp.where(rescale, sy, 1.0) * jnp.eye(k), H)
    Hs = H @ s
    sHs = s @ Hs
    # Self-scaling (Oren and Luenberger): where the curvature along the step is less than
    # H predicts, all of H shrinks by that ratio, so that a face along which the
    # objective is nearly linear is crossed in a few steps rather than many.
    tau = jnp.where((sy > 0) & (sHs > 0), jnp.minimum(1.0, sy / jnp.where(sHs > 0, sHs, 1.0)), 1.0)
    H, Hs, sHs = tau * H, tau * Hs, tau * sHs
    theta = jnp.where(sy >= 0.2 * sHs, 1.0, 0.8 * sHs / jnp.where(sHs - sy > 0, sHs - sy, 1.0))
    r = theta * y + (1.0 - theta) * Hs
    sr = s @ r
    new = H - jnp.outer(Hs, Hs) / sHs + jnp.outer(r, r) / sr
    good = (sHs > 0) & (sr > 0) & jnp.all(jnp.isfinite(new))
    return jnp.where(good, 0.5 * (new + new.T), H)


def cubic_step(f0, d0, t, ft, dt):
    """The next trial of a backtracking line search: the minimiser of the cubic through
    phi(0) = f0, phi'(0) = d0 < 0, phi(t) = ft, phi'(t) = dt (Nocedal & Wright eq. 3.59),
    kept within [t / 10, t / 2]; halving where the cubic has no real minimiser. Every
    trial is evaluated with its gradient anyway, so the cubic costs nothing and lands
    where halving would take several trials."""
    d1 = d0 + dt - 3.0 * (f0 - ft) / (0.0 - t)
    disc = d1 * d1 - d0 * dt
    d2 = jnp.sqrt(jnp.maximum(disc, 0.0))
    denom = dt - d0 + 2.0 * d2
    trial = t - t * (dt + d2 - d1) / jnp.where(denom != 0, denom, 1.0)
    good = (disc >= 0) & (denom != 0) & jnp.isfinite(trial)
    return jnp.clip(jnp.where(good, trial, 0.5 * t), 0.1 * t, 0.5 * t)


class _Search(eqx.Module):
    tries: jax.Array
    t: jax.Array
    found: jax.Array
    proposal: Proposal


class SQP(AbstractSolver):
    """The active-set SQP of the module docstring."""

    kkt_stops: ClassVar[bool] = False  # it stops itself, after checking the weak bounds

    def init(self, problem: Problem, settings: OptimizerSettings, s: StartState) -> SQPState:
        g = problem.sign * s.grad * problem.space.scales()
        scale = jnp.max(jnp.abs(g))
        scale = jnp.where(jnp.isfinite(scale) & (scale > 0), scale, 1.0) / settings.first_step
        return SQPState(scale * jnp.eye(g.shape[0]), jnp.asarray(False))

    def inner_like(self, settings: OptimizerSettings, k: int) -> SQPState:
        return SQPState(np.zeros((k, k)), np.zeros((), bool))

    def step(self, problem: Problem, settings: OptimizerSettings, s: StartState):
        space, sign = problem.space, problem.sign
        sc = space.scales()
        z = s.x / sc
        g = sign * s.grad * sc
        f = sign * s.evaluation.value
        H = s.inner.hessian
        C, d, present = space.constraints()
        # A first-order point is not the end where a bound is active with a zero
        # multiplier: a damper at the root or the tip sees a zero position gradient
        # whatever the curvature (the aileron shapes cos(k pi y / l) are flat there), so
        # such a point may be a saddle. The step then probes off that bound instead.
        residual, lam, slack = kkt_parts(problem, s.x, s.grad, s.evaluation.value)
        stationary = residual <= settings.gtol
        weak = present & (slack <= 1e-12) & (lam <= WEAK * problem.size(s.evaluation.value))
        row = jnp.argmax(weak)
        escape = stationary & jnp.any(weak)
        qp = solve_qp(H, g, C, slack, present)
        p = jnp.where(escape, -ESCAPE_STEP * C[row] / jnp.max(jnp.abs(C[row])), qp.step)
        slope = jnp.where(escape, 0.0, g @ p)
        short = stationary & ~escape
        short |= ~escape & ((jnp.max(jnp.abs(p)) <= settings.xtol) | ~(slope < 0))

        def body(ls: _Search) -> _Search:
            x = space.project((z + ls.t * p) * sc)
            ev, grad = problem.evaluate(x, s.evaluation)
            f_t = sign * ev.value
            decrease = jnp.where(
                escape,
                f_t < f - 1e-12 * jnp.abs(f),
                f_t <= f + settings.armijo * ls.t * slope,
            )
            valued = ev.ok & jnp.all(jnp.isfinite(grad))
            ok = valued & decrease
            shorter = jnp.where(
                valued, cubic_step(f, slope, ls.t, f_t, (sign * grad * sc) @ p), 0.5 * ls.t
            )
            return _Search(
                tries=ls.tries + 1,
                t=jnp.where(ok, ls.t, shorter),
                found=ok,
                proposal=Proposal(x, ev, grad, ok),
            )

        def going(ls: _Search):
            # An escape probe is tried once: a saddle shows at once or not at all.
            limit = jnp.where(escape, 1, settings.backtracks)
            return ~ls.found & (ls.tries < limit) & ~short

        start = _Search(
            tries=jnp.zeros((), int),
            t=jnp.ones(()),
            found=jnp.asarray(False),
            proposal=Proposal(s.x, s.evaluation, s.grad, jnp.asarray(False)),
        )
        ls = jax.lax.while_loop(going, body, start)
        proposal = ls.proposal
        g_new = sign * proposal.grad * sc
        H_new = bfgs_update(H, proposal.x / sc - z, g_new - g, s.inner.updated)
        inner = SQPState(hessian=jnp.where(ls.found, H_new, H), updated=s.inner.updated | ls.found)
        stop = jnp.where(
            ls.found,
            -1,
            jnp.where(stationary, Status.CONVERGED, Status.NO_DESCENT),
        )
        return proposal, inner, ls.tries, stop
