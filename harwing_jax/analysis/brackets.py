"""The grid of a critical-speed search and the intervals worth refining (:mod:`.search`
refines them).

1. **Grid.** Probes (eigenvalues, speed derivatives, resolutions: :mod:`.spectrum`) at speeds
   spaced geometrically between the bounds, so that a range of five decades costs what one
   decade does and the search looks the same at any scale of the parameters.
2. **Intervals.** Each oscillatory branch at the right end of an interval is matched to its
   predecessor at the left end by predicting both ways with the derivatives; the cubic
   Hermite interpolant of its real part then says whether it crosses zero inside (a sign
   change) or may do so between the grid points and come back (a hump, caught although both
   ends are stable). Real eigenvalues (divergence) are counted instead: a real eigenvalue
   passing through zero changes the parity of the negative ones, and a complex pair
   splitting into two real roots does not.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Complex, Float, Int

from .criteria import RESOLUTION_FACTOR
from .spectrum import Probe

__all__ = [
    "CROSSING",
    "HUMP",
    "NONE",
    "REFINE_TOL",
    "Candidates",
    "divergence_candidates",
    "flutter_candidates",
    "geometric",
    "hermite",
    "tangents_agree",
]

NONE, CROSSING, HUMP = 0, 1, 2
"""What an interval holds: nothing, a sign change, or a hump that may cross and return."""
REFINE_TOL = 1e-12
"""Relative step (or bracket width) at which a refinement stops."""


def geometric(lo: Float[Array, ""], hi: Float[Array, ""], n: int) -> Float[Array, " n"]:
    """n speeds from lo to hi with a constant ratio."""
    return lo * (hi / lo) ** (jnp.arange(n) / (n - 1))


def hermite(f0, m0, f1, m1, t):
    """Cubic Hermite interpolant on [0, 1] (m: derivatives times the interval length)."""
    t2, t3 = t * t, t * t * t
    return (
        (2 * t3 - 3 * t2 + 1) * f0
        + (t3 - 2 * t2 + t) * m0
        + (-2 * t3 + 3 * t2) * f1
        + (t3 - t2) * m1
    )


def _hermite_peak(f0, m0, f1, m1):
    """(t, value) of the interpolant's maximum on [0, 1]."""
    a = 6 * f0 + 3 * m0 - 6 * f1 + 3 * m1
    b = -6 * f0 - 4 * m0 + 6 * f1 - 2 * m1
    c = m0
    disc = jnp.sqrt(jnp.maximum(b * b - 4 * a * c, 0.0))
    safe_a = jnp.where(jnp.abs(a) > 0, a, 1.0)
    roots = jnp.stack(
        [
            jnp.where(jnp.abs(a) > 0, (-b - disc) / (2 * safe_a), -c / jnp.where(b != 0, b, 1.0)),
            jnp.where(jnp.abs(a) > 0, (-b + disc) / (2 * safe_a), 0.0),
        ]
    )
    ts = jnp.concatenate([jnp.clip(roots, 0.0, 1.0), jnp.array([0.0, 1.0])])
    vals = hermite(f0, m0, f1, m1, ts)
    k = jnp.argmax(vals)
    return ts[k], vals[k]


def _hermite_root(f0, m0, f1, m1):
    """The earliest root of the interpolant in [0, 1] when f0 <= 0 < f1: the first of 32
    sub-intervals where it turns positive, then bisection there. (A cubic may cross three
    times, as a branch whose window and main crossing share an interval does; bisection
    on the whole interval would find any of them.)"""
    ts = jnp.linspace(0.0, 1.0, _SUBINTERVALS + 1)
    k = jnp.argmax(hermite(f0, m0, f1, m1, ts) > 0)  # the first positive: f1 > 0 at t = 1
    lo, hi = ts[jnp.maximum(k - 1, 0)], ts[k]

    def body(_, ab):
        a, b = ab
        m = 0.5 * (a + b)
        neg = hermite(f0, m0, f1, m1, m) <= 0
        return jnp.where(neg, m, a), jnp.where(neg, b, m)

    # 25 halvings of a 1/32 sub-interval place the estimate to 1e-9 of the interval:
    # Newton takes it from there.
    a, b = jax.lax.fori_loop(0, 25, body, (lo, hi))
    return jnp.where(f0 > 0, 0.0, 0.5 * (a + b))


_SUBINTERVALS = 32


def tangents_agree(la, ma, lb, mb):
    """Each end's tangent (m: derivative times the interval) predicts the other end better
    than standing still does."""
    move = jnp.abs(lb - la)
    return (jnp.abs(la + ma - lb) < 0.5 * move) & (jnp.abs(lb - mb - la) < 0.5 * move)


class Candidates(eqx.Module):
    """Per grid interval: whether and where to look for a crossing, and the branch's value
    and derivative at both ends."""

    kind: Int[Array, " m"]
    t: Float[Array, " m"]
    """Estimated position in the interval, in [0, 1]: the root, or the hump's peak."""
    a: Float[Array, " m"]
    b: Float[Array, " m"]
    la: Complex[Array, " m"]
    dla: Complex[Array, " m"]
    lb: Complex[Array, " m"]
    dlb: Complex[Array, " m"]


def _flutter_interval(p0: Probe, p1: Probe):
    h = p1.speed - p0.speed
    e0, d0, e1, d1 = p0.eigenvalues, p0.rates, p1.eigenvalues, p1.rates
    u0, u1 = p0.upper, p1.upper
    # Each branch at the right end picks the predecessor that best agrees both ways; where
    # noise has spoilt the derivatives, the nearest one (plain distance, doubled).
    cost = jnp.minimum(
        jnp.abs((e0 + h * d0)[None, :] - e1[:, None])
        + jnp.abs(e0[None, :] - (e1 - h * d1)[:, None]),
        2.0 * jnp.abs(e0[None, :] - e1[:, None]),
    )
    i = jnp.argmin(jnp.where(u0[None, :], cost, jnp.inf), axis=1)
    has_pred = jnp.any(u0)
    la = jnp.where(has_pred, e0[i], e1 - h * d1)
    dla = jnp.where(has_pred, d0[i], d1)
    left_stable = ~jnp.where(has_pred, p0.growing[i], False)
    f0, m0 = la.real, h * dla.real
    f1, m1 = e1.real, h * d1.real
    t_peak, peak = jax.vmap(_hermite_peak)(f0, m0, f1, m1)
    t_root = jax.vmap(_hermite_root)(f0, m0, f1, m1)
    crossing = u1 & p1.growing & left_stable
    # A hump is read from the derivatives only where they describe the branch (eigen-solver
    # noise makes the difference quotient meaningless long before it spoils the values).
    agree = tangents_agree(la, h * dla, e1, h * d1)
    hump = (
        u1
        & ~p1.growing
        & left_stable
        & agree
        & (m0 > 0)
        & (m1 < 0)
        & (peak > -0.5 * jnp.minimum(jnp.abs(f0), jnp.abs(f1)))
    )
    t = jnp.where(crossing, t_root, jnp.where(hump, t_peak, jnp.inf))
    j = jnp.argmin(t)
    kind = jnp.where(crossing[j], CROSSING, jnp.where(hump[j], HUMP, NONE))
    return kind, jnp.where(kind == NONE, 0.0, t[j]), la[j], dla[j], e1[j], d1[j]


def _divergence_interval(p0: Probe, p1: Probe):
    def counts(p):
        r = p.real
        positive = r & (p.eigenvalues.real > RESOLUTION_FACTOR * p.resolution)
        # Neutral real roots (within their resolution of zero) count as negative, so that
        # roundoff flipping a near-zero pair does not read as a crossing.
        return jnp.sum(r & ~positive) % 2, jnp.sum(positive)

    (par0, pos0), (par1, pos1) = counts(p0), counts(p1)
    # A real root passing through zero flips the parity of the negative ones; a complex pair
    # splitting into two real roots of one sign does not.
    onset = (par0 != par1) & (pos1 > pos0)
    zero = jnp.zeros((), dtype=complex)
    return jnp.where(onset, CROSSING, NONE), jnp.zeros(()), zero, zero, zero, zero


def _candidates(grid: Probe, interval) -> Candidates:
    left = jax.tree.map(lambda x: x[:-1], grid)
    right = jax.tree.map(lambda x: x[1:], grid)
    # vmapped: the intervals' n x n matching matrices are small beside one eigen-solve.
    kind, t, la, dla, lb, dlb = jax.vmap(interval)(left, right)
    return Candidates(kind, t, left.speed, right.speed, la, dla, lb, dlb)


def flutter_candidates(grid: Probe) -> Candidates:
    return _candidates(grid, _flutter_interval)


def divergence_candidates(grid: Probe) -> Candidates:
    return _candidates(grid, _divergence_interval)
