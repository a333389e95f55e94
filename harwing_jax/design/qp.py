"""A small dense convex QP with linear inequalities, solved by a primal active-set method.

    minimise  g^T p + p^T H p / 2   subject to   C p <= r,   with r >= 0

so that p = 0 is feasible (the subproblem of an SQP step from a feasible design: ``r`` is
each constraint's slack there). H must be symmetric positive definite (a damped BFGS matrix
is). This is Nocedal & Wright's Algorithm 16.3 from p = 0 with an empty working set: each
iteration solves the equality-constrained QP of the working set by its KKT system, then
either moves to the first blocking constraint (and adds it) or, at the subspace minimum,
drops the constraint with the most negative multiplier; it stops when every working
multiplier is >= 0.

Why it is written here: the design problems have a handful of variables (positions, sizes,
a lever arm) and their bounds plus one budget row, and no library of the JAX ecosystem
solves an inequality-constrained QP with an active set inside ``jit`` (optax projects,
optimistix minimises without constraints, jaxopt's OSQP is an ADMM method that returns no
exact active set, and jaxopt is no longer maintained). An active set is what the design
needs: the bounds a damper sits on, and their multipliers, are part of the answer.

A blocking constraint is added only when the step moves into it (C_i dp > 0, beyond
round-off) while it
keeps every working row (C_W dp = 0), so C_i is independent of the working rows and the
KKT matrix stays non-singular. Rows with ``present`` False are not constraints at all (an
infinite bound).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

__all__ = ["QPSolution", "solve_qp"]


class QPSolution(eqx.Module):
    step: Float[Array, " k"]
    """The minimiser p."""
    multipliers: Float[Array, " m"]
    """lambda >= 0 of every row (0 off the working set): g + H p + C^T lambda = 0."""
    active: Bool[Array, " m"]
    """The final working set."""
    iterations: Int[Array, ""]
    converged: Bool[Array, ""]
    """Every working multiplier >= 0 within the iteration limit."""


class _State(eqx.Module):
    p: Float[Array, " k"]
    working: Bool[Array, " m"]
    multipliers: Float[Array, " m"]
    iterations: Int[Array, ""]
    done: Bool[Array, ""]


def _subspace_step(H, g, C, p, working):
    """(dp, lambda) of min over dp of the QP at p + dp with C_W dp = 0."""
    k, m = H.shape[0], C.shape[0]
    w = working.astype(H.dtype)
    Cw = C * w[:, None]
    # Rows off the working set get lambda_i = 0 from the identity block.
    kkt = jnp.block([[H, Cw.T], [Cw, jnp.diag(1.0 - w)]])
    rhs = jnp.concatenate([-(g + H @ p), jnp.zeros((m,), H.dtype)])
    sol = jnp.linalg.solve(kkt, rhs)
    return sol[:k], sol[k:] * w


def solve_qp(
    H: Float[Array, "k k"],
    g: Float[Array, " k"],
    C: Float[Array, "m k"],
    r: Float[Array, " m"],
    present: Bool[Array, " m"],
    max_iterations: int | None = None,
) -> QPSolution:
    """The active-set solution of the QP of the module docstring, from p = 0."""
    k, m = H.shape[0], C.shape[0]
    limit = 3 * (k + m) if max_iterations is None else max_iterations
    r = jnp.where(present, jnp.maximum(r, 0.0), jnp.inf)
    scale = 1.0 + jnp.max(jnp.abs(g))

    def body(s: _State) -> _State:
        dp, lam = _subspace_step(H, g, C, s.p, s.working)
        still = jnp.max(jnp.abs(dp)) <= 1e-13 * (1.0 + jnp.max(jnp.abs(s.p)))
        # At the subspace minimum: done if no working multiplier is negative, else the
        # most negative leaves the working set.
        worst = jnp.argmin(jnp.where(s.working, lam, jnp.inf))
        optimal = still & ~(lam[worst] < -1e-12 * scale)
        release = still & ~optimal
        # Otherwise move towards p + dp as far as the first blocking constraint allows.
        Cd = C @ dp
        slack = r - C @ s.p
        # A row the step moves into by round-off only (C_i dp ~ 1e-17, as a bound opposite
        # a working one) is not blocking: adding it would make the working set dependent.
        tiny = 1e-12 * jnp.max(jnp.abs(dp)) * jnp.max(jnp.abs(C), axis=1)
        moving = present & ~s.working & (Cd > tiny)
        ratio = jnp.where(moving, jnp.maximum(slack, 0.0) / jnp.where(moving, Cd, 1.0), jnp.inf)
        blocking = jnp.argmin(ratio)
        alpha = jnp.minimum(1.0, ratio[blocking])
        blocked = ~still & (ratio[blocking] < 1.0)
        p = jnp.where(still, s.p, s.p + alpha * dp)
        working = s.working
        working = jnp.where(release, working.at[worst].set(False), working)
        working = jnp.where(blocked, working.at[blocking].set(True), working)
        return _State(p, working, lam, s.iterations + 1, optimal)

    def going(s: _State):
        return ~s.done & (s.iterations < limit)

    start = _State(
        p=jnp.zeros((k,), H.dtype),
        working=jnp.zeros((m,), bool),
        multipliers=jnp.zeros((m,), H.dtype),
        iterations=jnp.zeros((), int),
        done=jnp.asarray(False),
    )
    out = jax.lax.while_loop(going, body, start)
    return QPSolution(
        step=out.p,
        multipliers=jnp.maximum(out.multipliers, 0.0),
        active=out.working,
        iterations=out.iterations,
        converged=out.done,
    )
