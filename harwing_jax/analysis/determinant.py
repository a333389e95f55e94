"""Divergence: the speed where det As(U) changes sign, refined by the Illinois method (a
determinant costs one LU factorisation, not an eigen-solve)."""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int, PyTree

from .brackets import NONE, REFINE_TOL, Candidates

__all__ = ["DetOutcome", "refine_determinant"]


class DetOutcome(eqx.Module):
    speed: Float[Array, ""]
    converged: Bool[Array, ""]
    exhausted: Bool[Array, ""]
    """No candidate interval."""
    solves: Int[Array, ""]
    """LU factorisations (no eigen-solves)."""


class _IllinoisState(eqx.Module):
    """The Illinois iteration's state on the scaled determinant."""

    a: Float[Array, ""]
    """Lower end of the bracket, m/s."""
    b: Float[Array, ""]
    """Upper end of the bracket, m/s."""
    fa: Float[Array, ""]
    """The scaled determinant at a (Illinois-halved when kept), dimensionless."""
    fb: Float[Array, ""]
    """The scaled determinant at b (Illinois-halved when kept), dimensionless."""
    side: Int[Array, ""]
    """Which end the last step moved: 1 for a, -1 for b, 0 before the first."""
    n: Int[Array, ""]
    """Determinants taken in the iteration."""
    ok: Bool[Array, ""]
    """Converged: the bracket is within 1e-12 relative, or the determinant vanished."""
    u: Float[Array, ""]
    """The root's estimate, m/s."""
    done: Bool[Array, ""]


def _logdet(system: PyTree, u: Float[Array, ""]) -> tuple[Float[Array, ""], Float[Array, ""]]:
    """(sign, log|det|) of As(u)."""
    sign, log = jnp.linalg.slogdet(system.state_matrix(u))
    return sign, log


def _confirmed_candidate(system: PyTree, cands: Candidates):
    """The first candidate interval whose ends the determinant confirms: (its index, the
    candidates looked at, sign and log|det| at both ends)."""
    m = cands.kind.shape[0]
    idx = jnp.arange(m)

    def after(c):
        return jnp.min(jnp.where((cands.kind > NONE) & (idx > c), idx, m))

    def ends(c):
        c = jnp.minimum(c, m - 1)
        return (*_logdet(system, cands.a[c]), *_logdet(system, cands.b[c]))

    # A parity change that the determinant does not confirm (the same sign at both ends)
    # came from roundoff flipping a near-zero pair: look on to the next candidate, so that
    # such a flip cannot hide a genuine divergence at a higher speed.
    def unconfirmed(s):
        c, looked, (sa, _, sb, _) = s
        return (c < m) & (sa * sb >= 0)

    def next_candidate(s):
        c, looked, _ = s
        c = after(c)
        return c, looked + 1, ends(c)

    first = after(jnp.asarray(-1))
    c, looked, (sa, la, sb, lb) = jax.lax.while_loop(
        unconfirmed, next_candidate, (first, jnp.asarray(1), ends(first))
    )
    return c, looked, sa, la, sb, lb


def _illinois_body(value, max_steps: int, s: _IllinoisState) -> _IllinoisState:
    """One Illinois step on ``value`` (the scaled determinant) inside the bracket."""
    a, b, fa, fb, side, n = s.a, s.b, s.fa, s.fb, s.side, s.n
    u = (a * fb - b * fa) / (fb - fa)
    u = jnp.where((u > a) & (u < b), u, 0.5 * (a + b))
    f = value(u)
    left = f * fa > 0  # the root lies in [u, b]
    # Illinois: halve the value kept twice in a row, so the bracket shrinks from both ends.
    fb_new = jnp.where(left & (side == 1), 0.5 * fb, fb)
    fa_new = jnp.where(~left & (side == -1), 0.5 * fa, fa)
    a_new = jnp.where(left, u, a)
    b_new = jnp.where(left, b, u)
    ok = (b_new - a_new <= REFINE_TOL * b_new) | (f == 0)
    return _IllinoisState(
        a=a_new,
        b=b_new,
        fa=jnp.where(left, f, fa_new),
        fb=jnp.where(left, fb_new, f),
        side=jnp.where(left, 1, -1),
        n=n + 1,
        ok=ok,
        u=jnp.where(f == 0, u, 0.5 * (a_new + b_new)),
        done=ok | (n + 1 >= max_steps),
    )


def refine_determinant(
    system: PyTree, cands: Candidates, *, start: Bool[Array, ""], max_steps: int = 100
) -> DetOutcome:
    """Divergence: the root of det As(U) in the first candidate interval whose ends the
    determinant confirms (opposite signs), by the Illinois method on det As(U) / |det As(a)|
    (log-determinants, so nothing overflows). A real eigenvalue passing through zero is
    exactly a sign change of the determinant, and a determinant costs one LU factorisation,
    not an eigen-solve."""
    m = cands.kind.shape[0]
    c, looked, sa, la, sb, lb = _confirmed_candidate(system, cands)
    none = c >= m
    c = jnp.minimum(c, m - 1)
    a, b = cands.a[c], cands.b[c]

    def value(u):
        # det / exp(chord of log|det|): +-1 at the ends, linear through the root, O(1) in
        # between, however many decades |det| itself spans across the interval.
        sign, log = _logdet(system, u)
        chord = la + (u - a) / (b - a) * (lb - la)
        return sign * jnp.exp(jnp.clip(log - chord, -600.0, 600.0))

    fa, fb = sa * 1.0, sb * 1.0
    straddle = fa * fb < 0
    state = _IllinoisState(
        a=a,
        b=b,
        fa=fa,
        fb=fb,
        side=jnp.asarray(0),
        n=jnp.asarray(0),
        ok=jnp.asarray(False),
        u=0.5 * (a + b),
        done=none | ~start | ~straddle,
    )
    body = functools.partial(_illinois_body, value, max_steps)
    final = jax.lax.while_loop(lambda s: ~s.done, body, state)
    return DetOutcome(
        speed=final.u,
        converged=final.ok & straddle & ~none,
        exhausted=none | ~straddle,
        solves=final.n + 2 * looked,
    )
