"""Flutter and divergence of a linear system of the airspeed (docs/conventions.md §8).

This module knows nothing of wings: a *system* is any pytree with a method
``state_matrix(speed) -> (n, n)``, such as :class:`~harwing_jax.control.ClosedLoop`.

The flutter speed is the lowest speed at which an oscillatory eigenvalue crosses into
Re > 0; divergence the lowest at which a real eigenvalue passes through zero (det As = 0). The
search (:mod:`.search`) probes a geometric grid, refines the first crossing by Newton, and
judges every eigenvalue against its own resolution (:mod:`.spectrum`), never against the
rest of the spectrum. A crossing that float64 eigen-analysis cannot place to eight digits is
reported as unresolved rather than found.

The flutter point is differentiated by the implicit function theorem on Re lambda(U, p) = 0:

    dU*/dp = -Re(w^H A_p v) / Re(w^H A_U v),   (w^H v = 1)

with the left and right eigenvectors w, v of the critical eigenvalue, so gradients cost one
SVD and a pair of matrix JVPs and never differentiate through the eigen-solver or the search.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
from jaxtyping import Array, Bool, Float, Int, PyTree

from ..status import RESOLVED_DIGITS, Status, error_if
from .brackets import divergence_candidates, flutter_candidates, geometric
from .determinant import refine_determinant
from .search import refine
from .spectrum import noise, probe, probes

__all__ = ["CriticalPoint", "critical_point"]

NOISE_MARGIN = 1e3
"""How much the condition bound of an eigenvalue may underestimate the eigen-solver's error
before a crossing judged resolved by it alone would be judged wrongly: far beyond the
tenfold that :func:`~.spectrum.noise` guards against."""


def no_grad(tree: PyTree) -> PyTree:
    """``tree`` with every float array cut from differentiation (the search's inputs)."""
    return jtu.tree_map(lambda x: jax.lax.stop_gradient(x) if eqx.is_inexact_array(x) else x, tree)


def _eigen_pair(A, lam):
    # Left and right null vectors of A - lam I from one SVD: robust even where other
    # eigenvalues (the Na copies of each lag pole) are nearly repeated.
    u, _, vh = jnp.linalg.svd(A - lam * jnp.eye(A.shape[0]))
    return u[:, -1], jnp.conj(vh[-1])


@eqx.filter_custom_jvp
def _implicit(system, speed, lam):
    """The flutter speed and frequency (rad/s) of a crossing found by the search, made
    differentiable in ``system`` by the implicit function theorem (NaN in, NaN out)."""
    return speed, lam.imag


@_implicit.def_jvp
def _implicit_jvp(primals, tangents):
    system, speed, lam = primals
    t_system = tangents[0]
    A = system.state_matrix(speed)
    w, v = _eigen_pair(A, lam)
    scale = jnp.vdot(w, v)

    def rayleigh(dA):
        return jnp.vdot(w, dA @ v) / scale

    dlam_U = rayleigh(jax.jvp(system.state_matrix, (speed,), (jnp.ones_like(speed),))[1])
    if t_system is None:
        return (speed, lam.imag), (jnp.zeros_like(speed), jnp.zeros_like(speed))
    dlam_p = rayleigh(eqx.filter_jvp(lambda s: s.state_matrix(speed), (system,), (t_system,))[1])
    dU = -dlam_p.real / dlam_U.real
    return (speed, lam.imag), (dU, dlam_p.imag + dlam_U.imag * dU)


def implicit_crossing(system: PyTree, speed: Float[Array, ""], lam) -> tuple[Array, Array]:
    """(flutter speed m/s, frequency rad/s) of a crossing found at ``speed`` with eigenvalue
    ``lam`` by any search, differentiable in ``system`` by the implicit function theorem."""
    return _implicit(system, jax.lax.stop_gradient(speed), jax.lax.stop_gradient(lam))


class CriticalPoint(eqx.Module):
    """Flutter and divergence of one linear system over one speed range."""

    flutter_speed: Float[Array, ""]
    """m/s; NaN unless ``flutter_status`` is FOUND. Differentiable (NaN gradient if not)."""
    flutter_frequency: Float[Array, ""]
    """rad/s at the flutter speed; NaN unless found. Differentiable."""
    flutter_status: Int[Array, ""]
    flutter_uncertainty: Float[Array, ""]
    """m/s: how far the eigen-solver's own error could move the flutter speed."""
    divergence_speed: Float[Array, ""]
    """m/s; NaN unless ``divergence_status`` is FOUND. Not differentiated (zero gradient)."""
    divergence_status: Int[Array, ""]
    invalid_field: Int[Array, ""]
    """-1, or where a program was given inputs outside its domain, the index of the first
    rule they break (:func:`harwing_jax.programs.invalid_field` names it); the search
    itself knows no domain and sets -1."""
    eigen_solves: Int[Array, ""]
    """Eigenvalue problems solved by the whole search (one per probe, three more where the
    eigen-solver's error is measured; the divergence refinement takes determinants, LU
    factorisations, instead)."""

    @property
    def found(self) -> Bool[Array, ""]:
        return self.flutter_status == Status.FOUND


def _status(start_unstable, finite, out, lo):
    status = jnp.where(
        out.exhausted,
        Status.STABLE_IN_RANGE,
        jnp.where(
            out.crossed,
            jnp.where(out.genuine, Status.FOUND, Status.NO_CROSSING),
            Status.NOT_CONVERGED,
        ),
    )
    # A crossing at the lowest speed itself means the system was unstable there.
    at_min = out.genuine & (out.speed <= lo * (1.0 + 1e-12))
    status = jnp.where(start_unstable | at_min, Status.UNSTABLE_AT_MIN, status)
    return jnp.where(finite, status, Status.NON_FINITE)


def _flutter(frozen: PyTree, grid, finite, upper_growing, lo):
    """The refined flutter crossing, its status, how far the eigen-solver's error could
    move it (m/s), and whether that error had to be measured."""
    flut = refine(
        frozen, flutter_candidates(grid), lambda p: p.upper, start=finite & ~upper_growing
    )
    f_status = _status(upper_growing, finite, flut, lo)
    slope = jnp.minimum(jnp.abs(flut.rate.real), jnp.abs(flut.slope))
    # The condition bound of the probe decides alone where even NOISE_MARGIN times it
    # places the crossing to RESOLVED_DIGITS; only nearer the limit are three more solves
    # spent measuring the eigen-solver's actual error.
    limit = 10.0 ** (-RESOLVED_DIGITS) * flut.speed
    measure = (flut.probes > 0) & ~(NOISE_MARGIN * flut.resolution <= limit * slope)
    spread = jax.lax.cond(
        measure,
        noise,
        lambda _, __, ___: jnp.where(flut.probes > 0, flut.resolution, jnp.inf),
        frozen,
        flut.speed,
        flut.eigenvalue,
    )
    uncertainty = spread / slope
    resolved = uncertainty <= limit
    # A crossing placed too loosely, or a refinement that ran out of steps amid the noise,
    # is beyond what float64 eigen-analysis can resolve.
    vague = (f_status == Status.FOUND) | (f_status == Status.NOT_CONVERGED)
    f_status = jnp.where(vague & ~resolved, Status.UNRESOLVED, f_status)
    return flut, f_status, uncertainty, measure


def _divergence(frozen: PyTree, grid, finite, real_growing):
    """(speed, status, converged) of the first upward passage of a real root through zero."""
    div = refine_determinant(frozen, divergence_candidates(grid), start=finite & ~real_growing)
    d_status = jnp.where(
        div.exhausted,
        Status.STABLE_IN_RANGE,
        jnp.where(div.converged, Status.FOUND, Status.NOT_CONVERGED),
    )

    # The determinant vanishes whichever way the real root passes zero; only an upward
    # passage starts a divergence (one probe at the root says which way it went).
    def direction(u):
        at_root = probe(frozen, u)
        k = jnp.argmin(jnp.where(at_root.real, jnp.abs(at_root.eigenvalues), jnp.inf))
        return at_root.rates[k].real > 0

    upward = jax.lax.cond(div.converged, direction, lambda u: jnp.array(False), div.speed)
    d_status = jnp.where((d_status == Status.FOUND) & ~upward, Status.NO_CROSSING, d_status)
    d_status = jnp.where(real_growing, Status.UNSTABLE_AT_MIN, d_status)
    d_status = jnp.where(finite, d_status, Status.NON_FINITE)
    return jnp.where(d_status == Status.FOUND, div.speed, jnp.nan), d_status, div.converged


def critical_point(
    system: PyTree,
    speed_min: Float[Array, ""],
    speed_max: Float[Array, ""],
    n_speeds: int = 16,
    *,
    throw: bool = False,
) -> CriticalPoint:
    """Flutter (oscillatory crossing) and divergence (real crossing) in [min, max] (m/s).

    ``n_speeds`` probes on a geometric grid bracket the crossings. With ``throw`` a numerical
    failure raises at run time; without it, as suits a batch, the statuses report it per
    member and the speeds are NaN.
    """
    lo = jnp.asarray(speed_min, float)
    hi = jnp.asarray(speed_max, float)
    frozen = no_grad(system)
    grid = probes(frozen, geometric(lo, hi, n_speeds))
    finite = jnp.all(jax.vmap(lambda p: p.finite)(grid))
    at_lo = jax.tree.map(lambda x: x[0], grid)
    upper_growing = jnp.any(at_lo.upper & at_lo.growing)
    real_growing = jnp.any(at_lo.real & (at_lo.eigenvalues.real > 0) & at_lo.growing)

    flut, f_status, uncertainty, measured = _flutter(frozen, grid, finite, upper_growing, lo)
    found = f_status == Status.FOUND
    speed = jnp.where(found, flut.speed, jnp.nan)
    lam = jnp.where(found, flut.eigenvalue, jnp.nan)
    U, omega = _implicit(system, jax.lax.stop_gradient(speed), jax.lax.stop_gradient(lam))

    # Sequenced after the flutter refinement (the barrier joins them): two LAPACK-calling
    # loops running side by side can deadlock XLA's CPU thread pool when batched.
    grid_after, _ = jax.lax.optimization_barrier((grid, uncertainty))
    Ud, d_status, div_converged = _divergence(frozen, grid_after, finite, real_growing)
    if throw:
        U = error_if(U, f_status)
    solves = n_speeds + flut.probes + 3 * measured + div_converged
    return CriticalPoint(
        flutter_speed=U,
        flutter_frequency=omega,
        flutter_status=f_status,
        flutter_uncertainty=jnp.where(found, uncertainty, jnp.nan),
        divergence_speed=jax.lax.stop_gradient(Ud),
        divergence_status=d_status,
        invalid_field=jnp.asarray(-1),
        eigen_solves=solves,
    )
