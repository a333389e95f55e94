"""What counts as an oscillatory, an unstable or an unresolved eigenvalue: one definition for
the analyses and the plots.

Every decision is relative to the eigenvalue it is about, never to the rest of the spectrum:
one very stiff mode (a huge eigenvalue) must not hide or fake the crossing of a soft one.
Written against the array API that NumPy and jax.numpy share, so the plots apply the same
test to saved NumPy sweeps; this module imports nothing (its package imports JAX).
"""

from __future__ import annotations

__all__ = ["OSCILLATORY_TOL", "UNSTABLE_TOL", "RESOLUTION_FACTOR", "is_oscillatory"]

# LAPACK returns real eigenvalues of a real matrix with an imaginary part of exactly zero;
# this relative threshold only keeps the two members of a barely split pair apart.
OSCILLATORY_TOL = 1e-9
# Smallest Re(lambda) / |lambda| read as a growing oscillation, whatever the resolution.
UNSTABLE_TOL = 1e-9
# A real part counts as positive or negative only beyond this many times its resolution
# (the spread of the eigenvalue between two independent eigen-solves, see analysis.spectrum).
RESOLUTION_FACTOR = 3.0


def is_oscillatory(eigs):
    """True where |Im lambda| > OSCILLATORY_TOL |lambda|."""
    return abs(eigs.imag) > OSCILLATORY_TOL * abs(eigs)
