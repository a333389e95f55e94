"""Eigenvalues of a linear system over a speed grid, followed branch by branch (Fig. 3).

Like :mod:`.flutter`, this works on any pytree with ``state_matrix(speed)``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Complex, Float, Int, PyTree

from .criteria import is_oscillatory

__all__ = ["Sweep", "eigenvalues_over", "eigen_sweep", "track_modes"]


def _greedy_match(previous: Array, current: Array) -> Int[Array, " n"]:
    """perm with current[perm] closest to previous, pairs taken closest first.

    Greedy global-minimum matching rather than an optimal assignment: it is exact whenever
    branches are resolved by the speed step, runs under vmap/scan, and needs no scipy.
    """
    n = previous.shape[0]
    d = jnp.abs(previous[:, None] - current[None, :])

    def body(_, carry):
        d, perm = carry
        flat = jnp.argmin(d)
        i, j = flat // n, flat % n
        perm = perm.at[i].set(j)
        d = d.at[i, :].set(jnp.inf).at[:, j].set(jnp.inf)
        return d, perm

    _, perm = jax.lax.fori_loop(0, n, body, (d, jnp.zeros(n, dtype=int)))
    return perm


def _match(previous: Array, current: Array) -> Int[Array, " n"]:
    """perm with current[perm] close to previous, in O(n^2).

    Each predicted value takes its nearest eigenvalue. Where several take the same one (the
    near-repeated lag poles, all on the real axis), those predictions and the eigenvalues
    they contest or leave over are paired in sorted order, which on a line is the closest
    pairing there is. Should that leave a pair further apart than the greedy matching's
    worst pair could be, the greedy matching (O(n^3)) decides the row.
    """
    n = previous.shape[0]
    d = jnp.abs(previous[:, None] - current[None, :])
    nearest = jnp.argmin(d, axis=1)
    count = jnp.zeros((n,), int).at[nearest].add(1)
    contested_guess = count[nearest] > 1
    open_row = count != 1

    def sorted_open(values, is_open):
        key = jnp.where(is_open, 0, 1)
        return jnp.lexsort((values.imag, values.real, key))

    g_order = sorted_open(previous, contested_guess)
    r_order = sorted_open(current, open_row)
    resolved = jnp.zeros((n,), int).at[g_order].set(r_order)
    perm = jnp.where(contested_guess, resolved, nearest)
    valid = jnp.all(jnp.sort(perm) == jnp.arange(n))
    # Nearest-neighbour distances bound what any matching can achieve per row; a resolved
    # pair far beyond the largest of them means the sorted pairing crossed two branches.
    far = jnp.max(d[jnp.arange(n), perm]) > 2.0 * jnp.max(d[jnp.arange(n), nearest]) + 1e-300
    return jax.lax.cond(valid & ~far, lambda: perm, lambda: _greedy_match(previous, current))


def track_modes(eigs: Complex[Array, "n_speeds n"]) -> Complex[Array, "n_speeds n"]:
    """Reorder each row so that column j follows one branch across the speeds.

    The first row is sorted by frequency; each later row is matched to a linear prediction
    from the two rows before it, so that crossing branches keep their identity.
    """
    first = eigs[0][jnp.lexsort((eigs[0].real, eigs[0].imag))]

    def step(carry, row):
        prev2, prev = carry
        guess = 2.0 * prev - prev2
        row = row[_match(guess, row)]
        return (prev, row), row

    _, rest = jax.lax.scan(step, (first, first), eigs[1:])
    return jnp.concatenate([first[None], rest], axis=0)


class Sweep(eqx.Module):
    """Eigenvalues over a speed grid, branch by branch."""

    speeds: Float[Array, " n_speeds"]
    """m/s."""
    eigenvalues: Complex[Array, "n_speeds n_states"]
    """1/s, tracked: column j is one branch."""

    @property
    def frequency_hz(self) -> Float[Array, "n_speeds n_states"]:
        return jnp.abs(self.eigenvalues.imag) / (2.0 * jnp.pi)

    @property
    def damping_ratio(self) -> Float[Array, "n_speeds n_states"]:
        """zeta = -Re(lambda)/|lambda| (the V-g plots show g = -2 zeta)."""
        return -self.eigenvalues.real / jnp.maximum(jnp.abs(self.eigenvalues), 1e-300)

    @property
    def oscillatory(self) -> Bool[Array, "n_speeds n_states"]:
        return is_oscillatory(self.eigenvalues)


def eigenvalues_over(
    system: PyTree, speeds: Float[Array, " n_speeds"]
) -> Complex[Array, "n_speeds n"]:
    """Untracked eigenvalues of ``system.state_matrix(U)`` for every U, vmapped (a sharded
    ``speeds`` array spreads the eigen-solves over its devices)."""
    return jax.vmap(lambda U: jnp.linalg.eigvals(system.state_matrix(U)))(speeds)


def eigen_sweep(system: PyTree, speeds: Float[Array, " n_speeds"]) -> Sweep:
    """Eigenvalues of ``system.state_matrix(U)`` for every U, vmapped, then tracked."""
    speeds = jnp.asarray(speeds, float)
    return Sweep(speeds=speeds, eigenvalues=track_modes(eigenvalues_over(system, speeds)))
