"""Finding the first speed at which an eigenvalue crosses zero: the grid, the intervals worth
refining, and the refinement.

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
3. **Refinement.** Safeguarded Newton on the real part of the tracked branch, with the probe's
   derivative, inside the bracket (bisection when a step leaves it), to 1e-12 relative. A
   hump costs one probe at the interpolant's peak: if the branch is resolvably unstable
   there the bracket is split, else the interval is passed.

Every iteration of the refinement loop is one probe, whatever it is doing (probing a hump,
taking a Newton step, moving to the next interval), so that the loop vmaps over a batch of
systems without running both sides of a branch.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Complex, Float, Int, PyTree

from .criteria import RESOLUTION_FACTOR
from .spectrum import Probe, probe

__all__ = [
    "Candidates",
    "divergence_candidates",
    "flutter_candidates",
    "geometric",
    "refine",
    "refine_determinant",
]

NONE, CROSSING, HUMP = 0, 1, 2
_TOL = 1e-12
"""Relative step at which the refinement stops."""


def geometric(lo: Float[Array, ""], hi: Float[Array, ""], n: int) -> Float[Array, " n"]:
    """n speeds from lo to hi with a constant ratio."""
    return lo * (hi / lo) ** (jnp.arange(n) / (n - 1))


def _hermite(f0, m0, f1, m1, t):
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
    vals = _hermite(f0, m0, f1, m1, ts)
    k = jnp.argmax(vals)
    return ts[k], vals[k]


def _hermite_root(f0, m0, f1, m1):
    """A root of the interpolant in [0, 1] when f0 <= 0 < f1 (bisection on the cubic)."""

    def body(_, ab):
        a, b = ab
        m = 0.5 * (a + b)
        neg = _hermite(f0, m0, f1, m1, m) <= 0
        return jnp.where(neg, m, a), jnp.where(neg, b, m)

    # 30 halvings place the estimate to 1e-9 of the interval: Newton takes it from there.
    a, b = jax.lax.fori_loop(0, 30, body, (jnp.zeros_like(f0), jnp.ones_like(f0)))
    return jnp.where(f0 > 0, 0.0, 0.5 * (a + b))


def _tangents_agree(la, ma, lb, mb):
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
    tangents_agree = _tangents_agree(la, h * dla, e1, h * d1)
    hump = (
        u1
        & ~p1.growing
        & left_stable
        & tangents_agree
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
    m = cands.kind.shape[0]
    idx = jnp.arange(m)

    def first_from(c):
        return jnp.min(jnp.where((cands.kind > NONE) & (idx >= c), idx, m))

    def load(c):
        c = jnp.minimum(c, m - 1)
        a, b = cands.a[c], cands.b[c]
        return dict(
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

    c0 = first_from(0)
    none = c0 >= m
    zero = jnp.zeros((), dtype=complex)
    first = load(c0)
    state = dict(
        first,
        done=none | ~start,
        crossed=jnp.array(False),
        genuine=jnp.array(False),
        exhausted=none,
        lam=zero,
        rate=zero,
        res=jnp.zeros(()),
        at=first["u"],
        n=jnp.zeros((), dtype=int),
    )

    def predict(s, u):
        # The branch inside the bracket: Hermite where the end derivatives are sound, else
        # the chord (the bracket only shrinks, so the chord becomes exact).
        h = s["b"] - s["a"]
        t = jnp.clip((u - s["a"]) / h, 0.0, 1.0)
        ma, mb = h * s["dla"], h * s["dlb"]
        cubic = _hermite(s["la"], ma, s["lb"], mb, t)
        chord = s["la"] + t * (s["lb"] - s["la"])
        return jnp.where(_tangents_agree(s["la"], ma, s["lb"], mb), cubic, chord)

    def body(s):
        p = probe(system, s["u"])
        mask = select(p)
        k = jnp.argmin(jnp.where(mask, jnp.abs(p.eigenvalues - predict(s, s["u"])), jnp.inf))
        lam, rate, res = p.eigenvalues[k], p.rates[k], p.resolution[k]
        f, fp = lam.real, rate.real
        hump = s["stage"] == HUMP
        # A hump probe that finds the branch unstable splits the interval; else go on.
        moved = hump & ~(f > RESOLUTION_FACTOR * res)
        no_next = first_from(s["c"] + 1) >= m
        # Refinement: shrink the bracket, then a Newton step kept inside it.
        to_b = hump | (f >= 0)
        a = jnp.where(to_b, s["a"], s["u"])
        b = jnp.where(to_b, s["u"], s["b"])
        newton = s["u"] - f / fp
        inside = jnp.isfinite(newton) & (newton >= a) & (newton <= b)
        step = jnp.abs(newton - s["u"])
        small = step <= _TOL * s["u"]
        # Outside the bracket, regula falsi on it (kept off its ends), else bisection.
        fa = jnp.where(to_b, s["la"].real, f)
        fb = jnp.where(to_b, f, s["lb"].real)
        falsi = a - fa * (b - a) / (fb - fa)
        margin = 0.05 * (b - a)
        falsi_ok = jnp.isfinite(falsi) & (falsi > a + margin) & (falsi < b - margin)
        fallback = jnp.where(falsi_ok, falsi, 0.5 * (a + b))
        # Newton steps that stop shrinking inside the branch's resolution mean the eigen-
        # solver's noise, not the method, limits the answer: stop and let the caller judge.
        stalled = (
            (s["steps"] >= 3) & (step >= 0.5 * s["step"]) & (jnp.abs(f) <= RESOLUTION_FACTOR * res)
        )
        u_new = jnp.where(inside | small, newton, fallback)
        crossed = (~hump) & (small | stalled | (b - a <= _TOL * b) | (f == 0))
        refined = dict(
            c=s["c"],
            stage=jnp.asarray(CROSSING),
            slope=jnp.where(hump, (f - s["la"].real) / (s["u"] - s["a"]), s["slope"]),
            step=jnp.where(hump, jnp.inf, step),
            steps=jnp.where(hump, 0, s["steps"] + 1),
            a=a,
            b=b,
            la=jnp.where(to_b, s["la"], lam),
            dla=jnp.where(to_b, s["dla"], rate),
            lb=jnp.where(to_b, lam, s["lb"]),
            dlb=jnp.where(to_b, rate, s["dlb"]),
            u=u_new,
        )
        nxt = load(first_from(s["c"] + 1))
        out = jax.tree.map(lambda x, y: jnp.where(moved, x, y), nxt, refined)
        exhausted = moved & no_next
        n = s["n"] + 1
        return dict(
            out,
            done=crossed | exhausted | (n >= max_probes),
            crossed=crossed,
            genuine=crossed & (jnp.abs(f) <= RESOLUTION_FACTOR * res) & jnp.any(mask),
            exhausted=exhausted,
            # Where a crossing is found the last Newton step is below 1e-12 relative: take
            # it, and move the eigenvalue along with it to first order.
            lam=jnp.where(crossed, lam + (u_new - s["u"]) * rate, lam),
            rate=rate,
            res=res,
            at=jnp.where(crossed, u_new, s["u"]),
            n=n,
        )

    final = jax.lax.while_loop(lambda s: ~s["done"], body, state)
    return Outcome(
        speed=final["at"],
        eigenvalue=final["lam"],
        rate=final["rate"],
        resolution=final["res"],
        slope=final["slope"],
        crossed=final["crossed"],
        genuine=final["genuine"],
        exhausted=final["exhausted"],
        probes=final["n"],
    )


class DetOutcome(eqx.Module):
    speed: Float[Array, ""]
    converged: Bool[Array, ""]
    exhausted: Bool[Array, ""]
    """No candidate interval."""
    solves: Int[Array, ""]
    """LU factorisations (no eigen-solves)."""


def refine_determinant(
    system: PyTree, cands: Candidates, *, start: Bool[Array, ""], max_steps: int = 100
) -> DetOutcome:
    """Divergence: the root of det As(U) in the first candidate interval whose ends the
    determinant confirms (opposite signs), by the Illinois method on det As(U) / |det As(a)|
    (log-determinants, so nothing overflows). A real eigenvalue passing through zero is
    exactly a sign change of the determinant, and a determinant costs one LU factorisation,
    not an eigen-solve."""
    m = cands.kind.shape[0]
    idx = jnp.arange(m)

    def logdet(u):
        sign, log = jnp.linalg.slogdet(system.state_matrix(u))
        return sign, log

    def after(c):
        return jnp.min(jnp.where((cands.kind > NONE) & (idx > c), idx, m))

    def ends(c):
        c = jnp.minimum(c, m - 1)
        return (*logdet(cands.a[c]), *logdet(cands.b[c]))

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
    none = c >= m
    c = jnp.minimum(c, m - 1)
    a, b = cands.a[c], cands.b[c]
    a0, b0 = a, b

    def value(u):
        # det / exp(chord of log|det|): +-1 at the ends, linear through the root, O(1) in
        # between, however many decades |det| itself spans across the interval.
        sign, log = logdet(u)
        chord = la + (u - a0) / (b0 - a0) * (lb - la)
        return sign * jnp.exp(jnp.clip(log - chord, -600.0, 600.0))

    fa, fb = sa * 1.0, sb * 1.0
    straddle = fa * fb < 0

    def body(s):
        a, b, fa, fb, side, n = s["a"], s["b"], s["fa"], s["fb"], s["side"], s["n"]
        u = (a * fb - b * fa) / (fb - fa)
        u = jnp.where((u > a) & (u < b), u, 0.5 * (a + b))
        f = value(u)
        left = f * fa > 0  # the root lies in [u, b]
        # Illinois: halve the value kept twice in a row, so the bracket shrinks from both ends.
        fb_new = jnp.where(left & (side == 1), 0.5 * fb, fb)
        fa_new = jnp.where(~left & (side == -1), 0.5 * fa, fa)
        out = dict(
            a=jnp.where(left, u, a),
            b=jnp.where(left, b, u),
            fa=jnp.where(left, f, fa_new),
            fb=jnp.where(left, fb_new, f),
            side=jnp.where(left, 1, -1),
            n=n + 1,
        )
        out["ok"] = (out["b"] - out["a"] <= _TOL * out["b"]) | (f == 0)
        out["u"] = jnp.where(f == 0, u, 0.5 * (out["a"] + out["b"]))
        out["done"] = out["ok"] | (n + 1 >= max_steps)
        return out

    state = dict(a=a, b=b, fa=fa, fb=fb, side=jnp.asarray(0), n=jnp.asarray(0))
    state.update(ok=jnp.asarray(False), u=0.5 * (a + b), done=none | ~start | ~straddle)
    final = jax.lax.while_loop(lambda s: ~s["done"], body, state)
    return DetOutcome(
        speed=final["u"],
        converged=final["ok"] & straddle & ~none,
        exhausted=none | ~straddle,
        solves=final["n"] + 2 * looked,
    )
