"""The spectrum of a linear system of the airspeed at one speed, with the two things a search
needs besides the eigenvalues: how fast each moves with the speed, and how well it is known.

A *probe* solves two eigenproblems: As(U) and the transpose of As(U + h), h = 1e-8 U. The
difference of each eigenvalue between the two is h dlambda/dU plus the eigen-solver's error,
which LAPACK makes independently in the two (a transposed matrix is reduced differently).
So one extra eigen-solve gives both the derivative (to about 1e-6, enough to place grid
intervals and take Newton steps) and a per-eigenvalue *resolution*: a real part smaller
than a few resolutions cannot be told from zero, whatever its size relative to other modes.
No eigenvectors are formed, so a batch of probes allocates no n x n complex buffers.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Complex, Float, PyTree

from .criteria import RESOLUTION_FACTOR, UNSTABLE_TOL, is_oscillatory

__all__ = ["Probe", "nearest", "noise", "probe", "probes"]

_REL_STEP = 1e-8
_EPS = float(jnp.finfo(jnp.float64).eps)


class Probe(eqx.Module):
    """The eigenvalues of a system at one speed, their speed derivatives and resolutions."""

    speed: Float[Array, ""]
    """m/s."""
    eigenvalues: Complex[Array, " n"]
    """1/s."""
    rates: Complex[Array, " n"]
    """d lambda / dU, 1/m."""
    resolution: Float[Array, " n"]
    """1/s: how far each eigenvalue is from being determined (an upper bound)."""

    @property
    def finite(self) -> Bool[Array, ""]:
        return jnp.all(jnp.isfinite(self.eigenvalues)) & jnp.all(jnp.isfinite(self.rates))

    @property
    def upper(self) -> Bool[Array, " n"]:
        """Oscillatory with Im > 0: one member of each pair."""
        e = self.eigenvalues
        return is_oscillatory(e) & (e.imag > 0)

    @property
    def real(self) -> Bool[Array, " n"]:
        return ~is_oscillatory(self.eigenvalues)

    @property
    def growing(self) -> Bool[Array, " n"]:
        """Re lambda resolvably positive (and not a roundoff-level fraction of |lambda|)."""
        e = self.eigenvalues
        return (e.real > RESOLUTION_FACTOR * self.resolution) & (
            e.real > UNSTABLE_TOL * jnp.abs(e)
        )


def nearest(values: Complex[Array, " n"], targets: Complex[Array, " m"]) -> Array:
    """For each target, the index of the nearest value."""
    return jnp.argmin(jnp.abs(targets[:, None] - values[None, :]), axis=1)


def probe(system: PyTree, speed: Float[Array, ""]) -> Probe:
    """Eigenvalues of ``system.state_matrix(speed)`` with rates and resolutions."""
    h = _REL_STEP * speed
    # Two unbatched LAPACK calls, not one on a stack of both: jaxlib spreads a batched call
    # over XLA's CPU thread pool and waits for it there, which deadlocks once every thread
    # of that pool is such a waiting call (members sharded over as many CPU devices as
    # cores, measured on 2 cores; see harwing_jax/__init__.py).
    e = jnp.linalg.eigvals(system.state_matrix(speed))
    # The second call after the first (the barrier joins them): under vmap both are
    # batched, and two batched calls in flight at once deadlock the pool the same way.
    e, later = jax.lax.optimization_barrier((e, system.state_matrix(speed + h)))
    shifted = jnp.linalg.eigvals(later.T)
    d = shifted[nearest(shifted, e)] - e
    return Probe(
        speed=speed,
        eigenvalues=e,
        rates=d / h,
        resolution=jnp.abs(d) + 4.0 * _EPS * jnp.abs(e),
    )


def noise(system: PyTree, speed: Float[Array, ""], lam: Complex[Array, ""]) -> Float[Array, ""]:
    """The eigen-solver's error in ``lam`` at ``speed``, estimated from three exact
    similarity transforms of As(U) (transposed, reversed, both), which LAPACK reduces along
    different paths: the largest distance from ``lam`` to its nearest eigenvalue of each.
    One transform alone can underestimate the error tenfold; the largest of three did not in
    the stiffness study of the tests."""
    A = system.state_matrix(speed)
    flipped = A[::-1, ::-1]
    # Unbatched calls one after another, as in :func:`probe`.
    others = []
    for B in (A.T, flipped, flipped.T):
        if others:
            others[-1], B = jax.lax.optimization_barrier((others[-1], B))
        others.append(jnp.linalg.eigvals(B))
    others = jnp.stack(others)
    spread = jnp.max(jnp.min(jnp.abs(others - lam), axis=1))
    return spread + 4.0 * _EPS * jnp.abs(lam)


def probes(system: PyTree, speeds: Float[Array, " k"]) -> Probe:
    """A probe at each speed, one at a time (memory of one eigen-solve, not k)."""
    return jax.lax.map(lambda U: probe(system, U), speeds)
