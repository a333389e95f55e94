"""Refining the first crossing of a critical-speed search (the intervals come from
:mod:`.brackets`).

Safeguarded Newton on the largest real part of the oscillatory eigenvalues, with the
probe's derivative of that eigenvalue, inside the bracket (regula falsi or bisection when a
step leaves it), to 1e-12 relative. Not on one branch tracked by prediction: where two
branches veer past each other next to the crossing (a soft, flexible aileron) the
prediction picks the wrong one, whereas the largest real part is continuous and its first
zero is the crossing by definition. A hump costs one probe at the interpolant's peak: if a
branch is resolvably unstable there the bracket is split, else the interval is passed.

Every iteration of the refinement loop is one probe, whatever it is doing (probing a hump,
taking a Newton step, moving to the next interval), so that the loop vmaps over a batch of
systems without running both sides of a branch. Divergence is refined on the determinant
instead (:mod:`.determinant`).
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Complex, Float, Int, PyTree

from .brackets import CROSSING, HUMP, NONE, REFINE_TOL, Candidates
from .criteria import RESOLUTION_FACTOR
from .spectrum import probe

__all__ = ["Outcome", "refine"]


class Outcome(eqx.Module):
    """Where the refinement ended."""

    speed: Float[Array, ""]
    eigenvalue: Complex[Array, ""]
    rate: Complex[Array, ""]
    resolution: Float[Array, ""]
    slope: Float[Array, ""]
    """d Re(lambda)/dU as the chord of the bracketing interval: unlike the probe's
    derivative, not spoilt by eigen-solver noise."""
    crossed: Bool[Array, ""]
    """The refinement converged on a zero of the branch's real part, or on a jump."""
    genuine: Bool[Array, ""]
    """The real part vanishes there to within its resolution (a crossing, not a jump)."""
    exhausted: Bool[Array, ""]
    """Every candidate interval was looked at and none holds a crossing."""
    probes: Int[Array, ""]


class _Bracket(eqx.Module):
    """The candidate interval under refinement: its bracket, the branch at both ends, and
    the next speed to probe."""

    c: Int[Array, ""]
    """Index of the candidate interval."""
    stage: Int[Array, ""]
    """HUMP (one probe at the peak pending) or CROSSING (Newton inside the bracket)."""
    a: Float[Array, ""]
    """Lower end of the bracket, m/s."""
    b: Float[Array, ""]
    """Upper end of the bracket, m/s."""
    la: Complex[Array, ""]
    """The branch's eigenvalue at a, 1/s."""
    dla: Complex[Array, ""]
    """Its speed derivative at a, 1/m."""
    lb: Complex[Array, ""]
    """The branch's eigenvalue at b, 1/s."""
    dlb: Complex[Array, ""]
    """Its speed derivative at b, 1/m."""
    u: Float[Array, ""]
    """The next speed to probe, m/s."""
    slope: Float[Array, ""]
    """d Re(lambda)/dU as the chord of the interval, 1/m."""
    step: Float[Array, ""]
    """The last Newton step, m/s (inf before the first)."""
    steps: Int[Array, ""]
    """Newton steps taken in this bracket."""


class _RefineState(eqx.Module):
    """The refinement loop's state: the bracket and what the last probe found."""

    bracket: _Bracket
    done: Bool[Array, ""]
    crossed: Bool[Array, ""]
    genuine: Bool[Array, ""]
    exhausted: Bool[Array, ""]
    lam: Complex[Array, ""]
    """The tracked eigenvalue at the last probe (moved to ``at`` on a crossing), 1/s."""
    rate: Complex[Array, ""]
    """Its speed derivative, 1/m."""
    res: Float[Array, ""]
    """Its resolution, 1/s."""
    at: Float[Array, ""]
    """The speed the outcome reports, m/s."""
    n: Int[Array, ""]
    """Probes taken."""


def _first_from(cands: Candidates, c: Int[Array, ""]) -> Int[Array, ""]:
    """The first candidate interval at or after c (m, the number of intervals, if none)."""
    m = cands.kind.shape[0]
    idx = jnp.arange(m)
    return jnp.min(jnp.where((cands.kind > NONE) & (idx >= c), idx, m))


def _load(cands: Candidates, c: Int[Array, ""]) -> _Bracket:
    """The bracket of candidate interval c, to be probed first at its estimated position."""
    c = jnp.minimum(c, cands.kind.shape[0] - 1)
    a, b = cands.a[c], cands.b[c]
    return _Bracket(
        c=c,
        stage=cands.kind[c],
        a=a,
        b=b,
        la=cands.la[c],
        dla=cands.dla[c],
        lb=cands.lb[c],
        dlb=cands.dlb[c],
        u=a + cands.t[c] * (b - a),
        slope=(cands.lb[c].real - cands.la[c].real) / (b - a),
        step=jnp.asarray(jnp.inf),
        steps=jnp.zeros((), dtype=int),
    )


def _newton_step(
    s: _Bracket,
    lam: Complex[Array, ""],
    rate: Complex[Array, ""],
    res: Float[Array, ""],
    hump: Bool[Array, ""],
) -> tuple[_Bracket, Bool[Array, ""], Bool[Array, ""]]:
    """The bracket shrunk by the probe at s.u (lam, rate, res: the branch there), the next
    speed a Newton step kept inside it, whether that ends the refinement, and whether it
    ends on a converged Newton step (a zero, not a jump)."""
    f, fp = lam.real, rate.real
    to_b = hump | (f >= 0)
    a = jnp.where(to_b, s.a, s.u)
    b = jnp.where(to_b, s.u, s.b)
    newton = s.u - f / fp
    inside = jnp.isfinite(newton) & (newton >= a) & (newton <= b)
    step = jnp.abs(newton - s.u)
    # Newton converges quadratically near a simple zero: where the last two steps show it
    # (this one at most a tenth of the last, and both small), the step after this would be
    # about step^3 / last^2, and once that is below the tolerance this step is taken
    # without probing its end (a probe saved, the answer unchanged to REFINE_TOL).
    contracting = (s.steps >= 1) & (step <= 0.1 * s.step) & (s.step <= 1e-3 * s.u)
    predicted = step * (step / jnp.where(s.step > 0, s.step, 1.0)) ** 2
    small = (step <= REFINE_TOL * s.u) | (contracting & (predicted <= REFINE_TOL * s.u))
    # Outside the bracket, regula falsi on it (kept off its ends), else bisection.
    fa = jnp.where(to_b, s.la.real, f)
    fb = jnp.where(to_b, f, s.lb.real)
    falsi = a - fa * (b - a) / (fb - fa)
    margin = 0.05 * (b - a)
    falsi_ok = jnp.isfinite(falsi) & (falsi > a + margin) & (falsi < b - margin)
    fallback = jnp.where(falsi_ok, falsi, 0.5 * (a + b))
    # Newton steps that stop shrinking inside the branch's resolution mean the eigen-
    # solver's noise, not the method, limits the answer: stop and let the caller judge.
    stalled = (s.steps >= 3) & (step >= 0.5 * s.step) & (jnp.abs(f) <= RESOLUTION_FACTOR * res)
    u_new = jnp.where(inside | small, newton, fallback)
    crossed = (~hump) & (small | stalled | (b - a <= REFINE_TOL * b) | (f == 0))
    refined = _Bracket(
        c=s.c,
        stage=jnp.asarray(CROSSING),
        slope=jnp.where(hump, (f - s.la.real) / (s.u - s.a), s.slope),
        step=jnp.where(hump, jnp.inf, step),
        steps=jnp.where(hump, 0, s.steps + 1),
        a=a,
        b=b,
        la=jnp.where(to_b, s.la, lam),
        dla=jnp.where(to_b, s.dla, rate),
        lb=jnp.where(to_b, lam, s.lb),
        dlb=jnp.where(to_b, rate, s.dlb),
        u=u_new,
    )
    return refined, crossed, (~hump) & small & inside


def _refine_body(system, cands: Candidates, select, max_probes: int, state: _RefineState):
    """One probe: at a hump's peak, or a Newton step, or the first of the next interval."""
    s = state.bracket
    p = probe(system, s.u)
    mask = select(p)
    # The largest real part of the selectable eigenvalues, not the branch nearest a
    # prediction: it is continuous in the speed where two branches veer past each other
    # (there, tracking by prediction jumps between them and the bracket closes on the jump
    # instead of the crossing), and its first zero is the crossing by definition.
    k = jnp.argmax(jnp.where(mask, p.eigenvalues.real, -jnp.inf))
    lam, rate, res = p.eigenvalues[k], p.rates[k], p.resolution[k]
    f = lam.real
    hump = s.stage == HUMP
    # A hump probe that finds the branch unstable splits the interval; else go on.
    moved = hump & ~(f > RESOLUTION_FACTOR * res)
    c_next = _first_from(cands, s.c + 1)
    no_next = c_next >= cands.kind.shape[0]
    # Refinement: shrink the bracket, then a Newton step kept inside it.
    refined, crossed, converged = _newton_step(s, lam, rate, res, hump)
    nxt = _load(cands, c_next)
    bracket = jax.tree.map(lambda x, y: jnp.where(moved, x, y), nxt, refined)
    exhausted = moved & no_next
    n = state.n + 1
    return _RefineState(
        bracket=bracket,
        done=crossed | exhausted | (n >= max_probes),
        crossed=crossed,
        # A zero rather than a jump: the real part is within its resolution of zero, or
        # Newton's last step inside the bracket was below the tolerance (so |f| is below
        # REFINE_TOL u |f'|, however sharp the eigen-solver).
        genuine=crossed & ((jnp.abs(f) <= RESOLUTION_FACTOR * res) | converged) & jnp.any(mask),
        exhausted=exhausted,
        # Where a crossing is found the last Newton step is below 1e-12 relative: take
        # it, and move the eigenvalue along with it to first order.
        lam=jnp.where(crossed, lam + (refined.u - s.u) * rate, lam),
        rate=rate,
        res=res,
        at=jnp.where(crossed, refined.u, s.u),
        n=n,
    )


def refine(
    system: PyTree,
    cands: Candidates,
    select,
    *,
    start: Bool[Array, ""],
    max_probes: int = 40,
) -> Outcome:
    """Refine the first candidate interval that holds a crossing; ``select(probe)`` masks the
    eigenvalues the branch may be (upper oscillatory, or real). Nothing is probed unless
    ``start``."""
    c0 = _first_from(cands, jnp.asarray(0))
    none = c0 >= cands.kind.shape[0]
    zero = jnp.zeros((), dtype=complex)
    first = _load(cands, c0)
    state = _RefineState(
        bracket=first,
        done=none | ~start,
        crossed=jnp.array(False),
        genuine=jnp.array(False),
        exhausted=none,
        lam=zero,
        rate=zero,
        res=jnp.zeros(()),
        at=first.u,
        n=jnp.zeros((), dtype=int),
    )
    body = functools.partial(_refine_body, system, cands, select, max_probes)
    final = jax.lax.while_loop(lambda s: ~s.done, body, state)
    return Outcome(
        speed=final.at,
        eigenvalue=final.lam,
        rate=final.rate,
        resolution=final.res,
        slope=final.bracket.slope,
        crossed=final.crossed,
        genuine=final.genuine,
        exhausted=final.exhausted,
        probes=final.n,
    )
