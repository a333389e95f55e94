"""The spectrum of a linear system of the airspeed at one speed, with the two things a search
needs besides the eigenvalues: how fast each moves with the speed, and how well it is known.

A *probe* is one eigen-solve of As(U) with left and right eigenvectors (LAPACK ``geev``):

- the speed derivative of each eigenvalue is first-order perturbation theory,
  dlambda/dU = y^H As'(U) x / y^H x, with As'(U) from one JVP of the state matrix: exact to
  the eigen-solver's accuracy, where a difference quotient of two solves carries their
  errors divided by the step;
- its *resolution* bounds the eigen-solver's own error in it: the computed pair is exact
  for a nearby matrix As + E (backward stability), so the residual r = As x - lambda x is
  -E x and the first-order error -y^H E x / y^H x of lambda is at most
  |r| |y| / |y^H x|; plus the rounding of that residual (n eps |y|^T |As| |x| / |y^H x|, which is
  invariant under the diagonal scalings balancing applies) and a few ulps of |lambda|. Each
  eigenvalue gets its own, so a very stiff mode elsewhere does not blur a soft one, and a
  real part smaller than a few resolutions cannot be told from zero.

Where a decision rests on the resolution alone (a crossing placed to eight digits or not),
:func:`noise` measures the eigen-solver's actual error with three more solves.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Complex, Float, PyTree

from .criteria import RESOLUTION_FACTOR, UNSTABLE_TOL, is_oscillatory

__all__ = ["Probe", "noise", "probe", "probes"]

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


def probe(system: PyTree, speed: Float[Array, ""]) -> Probe:
    """Eigenvalues of ``system.state_matrix(speed)`` with rates and resolutions."""
    # Nothing downstream differentiates a probe: the crossing's derivative is implicit.
    A, dA = jax.lax.stop_gradient(jax.jvp(system.state_matrix, (speed,), (jnp.ones_like(speed),)))
    e, left, right = jax.lax.linalg.eig(A)
    # y_j^H x_j per column: LAPACK's left vectors satisfy y^H A = lambda y^H.
    overlap = jnp.sum(jnp.conj(left) * right, axis=0)
    rates = jnp.sum(jnp.conj(left) * (dA @ right), axis=0) / overlap
    # The computed pair is exact for a nearby As + E (backward stability), so the residual
    # r = As x - lambda x is -E x, and lambda's first-order error -y^H E x / y^H x is at
    # most |r| |y| / |y^H x|: a bound on this solve's error, not a chance projection of it.
    residual = A @ right - right * e[None, :]
    norms = jnp.linalg.norm(left, axis=0) * jnp.linalg.norm(residual, axis=0)
    error = norms / jnp.abs(overlap)
    # Forming that residual rounds too: an ulp of every entry of As, through the pair.
    size = jnp.sum(jnp.abs(left) * (jnp.abs(A) @ jnp.abs(right)), axis=0) / jnp.abs(overlap)
    return Probe(
        speed=speed,
        eigenvalues=e,
        rates=rates,
        resolution=error + A.shape[0] * _EPS * size + 4.0 * _EPS * jnp.abs(e),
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
