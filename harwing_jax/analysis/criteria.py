"""What counts as an oscillatory eigenvalue: one definition for the analysis and the plots.

Written against the array API that NumPy and jax.numpy share, so the plotting code can use it
on saved sweeps without importing JAX.
"""

from __future__ import annotations

__all__ = ["OSCILLATORY_TOL", "is_oscillatory"]

# LAPACK returns real eigenvalues of a real matrix with an imaginary part of exactly zero;
# this relative threshold only keeps the two members of a barely split pair apart.
OSCILLATORY_TOL = 1e-9


def is_oscillatory(eigs):
    """True where |Im lambda| > OSCILLATORY_TOL (1 + |lambda|)."""
    return abs(eigs.imag) > OSCILLATORY_TOL * (1.0 + abs(eigs))
