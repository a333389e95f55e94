"""Flutter and divergence of a linear system of the airspeed (SPEC 8).

This module knows nothing of wings: a *system* is any pytree with a method
``state_matrix(speed) -> (n, n)``, such as :class:`~harwing_jax.control.ClosedLoop`.

The flutter speed is the lowest speed at which an oscillatory eigenvalue crosses into
Re > 0; divergence is the lowest at which a real eigenvalue does. Both are bracketed on one
speed grid, refined by bisection to machine precision, and the flutter point is
differentiated by the implicit function theorem on Re lambda(U, theta) = 0:

    dU*/dtheta = -Re(w^H A_theta v) / Re(w^H A_U v),   (w^H v = 1)

with the left and right eigenvectors w, v of the critical eigenvalue, so gradients cost one
extra pair of matrix JVPs and never differentiate through the eigen-solver or the search.
"""

from __future__ import annotations

import enum

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
from jaxtyping import Array, Bool, Complex, Float, Int, PyTree

from .criteria import is_oscillatory

__all__ = [
    "CriticalPoint",
    "FlutterStatus",
    "critical_point",
    "divergence_margin",
    "flutter_margin",
]

# A crossing must rise above roundoff: Re(lambda) of a neutral mode is ~1e-16 |A| of noise.
_NOISE = 1e-10
# At a genuine crossing the critical eigenvalue's real part is zero to roundoff; a larger
# residual means the margin jumped (an unstable real pair turning complex), not a crossing.
_CROSSING_TOL = 1e-8
# Fixed-count bisection halves the bracketing grid interval down to below machine precision
# (2^-60 of it). A fixed count keeps it vmappable with no runtime error branch; optimistix's
# Bisection also demands |f| < atol, which roundoff in Re(lambda) cannot always meet.
_BISECTIONS = 60


class FlutterStatus(enum.IntEnum):
    """Outcome of a search for a critical speed; :attr:`message` says it in words."""

    FOUND = 0
    STABLE_IN_RANGE = 1
    UNSTABLE_AT_MIN = 2
    NON_FINITE = 3
    NO_CROSSING = 4

    @property
    def message(self) -> str:
        return _MESSAGES[self]

    @property
    def is_failure(self) -> bool:
        """A numerical failure, as opposed to an answer such as "stable in range"."""
        return self is FlutterStatus.NON_FINITE


_MESSAGES = {
    FlutterStatus.FOUND: "found",
    FlutterStatus.STABLE_IN_RANGE: "no crossing into Re > 0 in the searched speed range",
    FlutterStatus.UNSTABLE_AT_MIN: "already unstable at the lowest searched speed",
    FlutterStatus.NON_FINITE: "non-finite eigenvalues in the searched speed range",
    FlutterStatus.NO_CROSSING: "the largest oscillatory real part jumps through zero without a "
    "crossing (an unstable real pair turning complex), so no flutter point is defined",
}


def flutter_margin(eigs: Complex[Array, " n"]) -> Float[Array, ""]:
    """Largest real part among the oscillatory eigenvalues (1/s)."""
    return jnp.max(jnp.where(is_oscillatory(eigs), eigs.real, -jnp.inf))


def divergence_margin(eigs: Complex[Array, " n"]) -> Float[Array, ""]:
    """Largest real part among the real eigenvalues (1/s)."""
    return jnp.max(jnp.where(is_oscillatory(eigs), -jnp.inf, eigs.real))


def _no_grad(tree: PyTree) -> PyTree:
    return jtu.tree_map(lambda x: jax.lax.stop_gradient(x) if eqx.is_inexact_array(x) else x, tree)


def _eigvals(system, speed):
    return jnp.linalg.eigvals(system.state_matrix(speed))


def _first_crossing(speeds, g, scale, finite):
    """First grid interval [a, b] with g(a) < 0 <= g(b) (above the noise floor), and a
    status."""
    unstable = g > _NOISE * scale
    crossing = unstable[1:] & ~unstable[:-1]
    k = jnp.argmax(crossing)
    status = jnp.where(
        ~jnp.all(finite),
        FlutterStatus.NON_FINITE,
        jnp.where(
            unstable[0],
            FlutterStatus.UNSTABLE_AT_MIN,
            jnp.where(jnp.any(crossing), FlutterStatus.FOUND, FlutterStatus.STABLE_IN_RANGE),
        ),
    )
    return speeds[k], speeds[k + 1], status


def _bracket(system, lo, hi, n_grid: int):
    """One scan of the grid, bracketing the flutter and the divergence crossing together."""
    speeds = jnp.linspace(lo, hi, n_grid)

    def at(U):
        eigs = _eigvals(system, U)
        scale = 1.0 + jnp.max(jnp.abs(eigs))
        finite = jnp.all(jnp.isfinite(eigs))
        return flutter_margin(eigs), divergence_margin(eigs), finite, scale

    gf, gd, finite, scale = jax.vmap(at)(speeds)
    return (
        _first_crossing(speeds, gf, scale, finite),
        _first_crossing(speeds, gd, scale, finite),
    )


def _bisect(system, a, b, margin):
    def body(_, ab):
        a, b = ab
        m = 0.5 * (a + b)
        neg = margin(_eigvals(system, m)) < 0.0
        return jnp.where(neg, m, a), jnp.where(neg, b, m)

    a, b = jax.lax.fori_loop(0, _BISECTIONS, body, (a, b))
    return 0.5 * (a + b)


def _critical_index(eigs):
    # The upper member (Im > 0) of the pair that crossed.
    upper = is_oscillatory(eigs) & (eigs.imag > 0)
    return jnp.argmax(jnp.where(upper, eigs.real, -jnp.inf))


def _solve_crossing(system, a, b, bracketed):
    """Bisected speed, its state matrix and critical eigenvalue, and whether it is genuine."""
    U = _bisect(system, a, b, flutter_margin)
    A = system.state_matrix(U)
    eigs = jnp.linalg.eigvals(A)
    lam = eigs[_critical_index(eigs)]
    ok = (
        bracketed
        & is_oscillatory(lam)
        & (jnp.abs(lam.real) <= _CROSSING_TOL * (1.0 + jnp.max(jnp.abs(eigs))))
    )
    return U, A, lam, ok


@eqx.filter_custom_jvp
def _refine(system, a, b, bracketed):
    """Flutter speed (m/s) and frequency (rad/s) inside the bracket [a, b]; NaN (and NaN
    tangents) unless ``bracketed`` and the bisection ends on a genuine crossing."""
    U, _, lam, ok = _solve_crossing(system, a, b, bracketed)
    return jnp.where(ok, U, jnp.nan), jnp.where(ok, lam.imag, jnp.nan)


def _eigen_pair(A, lam):
    # Left and right null vectors of A - lam I from one SVD: robust even where other
    # eigenvalues (the Na copies of each lag pole) are nearly repeated.
    u, _, vh = jnp.linalg.svd(A - lam * jnp.eye(A.shape[0]))
    return u[:, -1], jnp.conj(vh[-1])


@_refine.def_jvp
def _refine_jvp(primals, tangents):
    system, a, b, bracketed = primals
    t_system = tangents[0]
    U, A, lam, ok = _solve_crossing(system, a, b, bracketed)
    # Off a genuine crossing the outputs are NaN, and so are their tangents.
    U = jnp.where(ok, U, jnp.nan)
    omega = jnp.where(ok, lam.imag, jnp.nan)
    w, v = _eigen_pair(A, lam)
    scale = jnp.vdot(w, v)

    def rayleigh(dA):
        return jnp.vdot(w, dA @ v) / scale

    dA_U = jax.jvp(system.state_matrix, (U,), (jnp.ones_like(U),))[1]
    dlam_U = rayleigh(dA_U)
    if t_system is None:
        return (U, omega), (jnp.zeros_like(U), jnp.zeros_like(omega))
    dA_p = eqx.filter_jvp(lambda s: s.state_matrix(U), (system,), (t_system,))[1]
    dlam_p = rayleigh(dA_p)
    dU = -dlam_p.real / dlam_U.real
    domega = dlam_p.imag + dlam_U.imag * dU
    return (U, omega), (dU, domega)


class CriticalPoint(eqx.Module):
    """Flutter and divergence of one linear system over one speed range."""

    flutter_speed: Float[Array, ""]
    """m/s; NaN unless ``flutter_status`` is FOUND. Differentiable (NaN gradient if not)."""
    flutter_frequency: Float[Array, ""]
    """rad/s at the flutter speed; NaN unless found. Differentiable."""
    flutter_status: Int[Array, ""]
    divergence_speed: Float[Array, ""]
    """m/s; NaN unless ``divergence_status`` is FOUND. Not differentiated (zero gradient)."""
    divergence_status: Int[Array, ""]

    @property
    def found(self) -> Bool[Array, ""]:
        return self.flutter_status == FlutterStatus.FOUND


def critical_point(
    system: PyTree,
    speed_min: Float[Array, ""],
    speed_max: Float[Array, ""],
    n_speeds: int = 200,
    *,
    throw: bool = False,
) -> CriticalPoint:
    """Flutter (oscillatory crossing) and divergence (real crossing) in [min, max] (m/s).

    With ``throw`` a numerical failure (non-finite eigenvalues) raises at run time; without
    it, as suits a batch, the statuses report it per member and the speeds are NaN.
    """
    lo = jnp.asarray(speed_min, float)
    hi = jnp.asarray(speed_max, float)
    frozen = _no_grad(system)
    (a, b, f_status), (da, db, d_status) = _bracket(frozen, lo, hi, n_speeds)
    bracketed = f_status == FlutterStatus.FOUND
    U, omega = _refine(system, jax.lax.stop_gradient(a), jax.lax.stop_gradient(b), bracketed)
    f_status = jnp.where(bracketed & jnp.isnan(U), FlutterStatus.NO_CROSSING, f_status)
    diverges = d_status == FlutterStatus.FOUND
    Ud = jax.lax.cond(
        diverges, lambda: _bisect(frozen, da, db, divergence_margin), lambda: jnp.nan * da
    )
    if throw:
        U = eqx.error_if(U, f_status == FlutterStatus.NON_FINITE, FlutterStatus.NON_FINITE.message)
    return CriticalPoint(
        flutter_speed=U,
        flutter_frequency=omega,
        flutter_status=f_status,
        divergence_speed=Ud,
        divergence_status=d_status,
    )
