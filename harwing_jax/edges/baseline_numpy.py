"""The NumPy/SciPy baselines of ``harwing benchmark``: what a careful SciPy user writes on
matrices exported once. NumPy and SciPy only (no JAX, nothing of this package), so that the
cold-start row can run this very file as a script::

    python baseline_numpy.py matrices.npz     # arrays A0, A1, A2, lo, hi

prints ``{"flutter_speed_m_s": ..., "imported_jax": false}``.

The flutter speed: ``numpy.linalg.eigvals`` of the state matrix A0 + U A1 + U^2 A2 on the
whole 0.5 m/s grid as one stacked call, the first sign change of the largest oscillatory
real part, then ``scipy.optimize.brentq`` to 1e-12 m/s.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import scipy.integrate
import scipy.optimize

__all__ = [
    "GRID_STEP",
    "clipped_optimal_run",
    "flutter_bracket",
    "flutter_speed",
    "flutter_speed_near",
    "margins",
    "refine",
]

GRID_STEP = 0.5
"""m/s between the speeds of the search grid."""


def margins(polynomial, speeds) -> np.ndarray:
    """Largest real part of the oscillatory eigenvalues at each speed (one stacked call)."""
    A0, A1, A2 = polynomial
    U = np.atleast_1d(np.asarray(speeds, dtype=float))
    e = np.linalg.eigvals(A0 + U[:, None, None] * A1 + (U * U)[:, None, None] * A2)
    osc = np.abs(e.imag) > 1e-9 * np.abs(e)
    return np.max(np.where(osc, e.real, -np.inf), axis=1)


def flutter_bracket(polynomial, lo: float, hi: float):
    """(a, b): the grid interval of the first crossing in [lo, hi], or None."""
    grid = np.arange(lo, hi + 1e-12, GRID_STEP)
    g = margins(polynomial, grid)
    k = np.flatnonzero((g[:-1] < 0) & (g[1:] >= 0))
    return (float(grid[k[0]]), float(grid[k[0] + 1])) if k.size else None


def refine(polynomial, a: float, b: float) -> float:
    """The crossing inside [a, b] by brentq (ValueError when the ends do not bracket it)."""
    return scipy.optimize.brentq(lambda U: margins(polynomial, U)[0], a, b, xtol=1e-12, rtol=1e-14)


def flutter_speed(polynomial, lo: float, hi: float) -> float:
    """Flutter speed (m/s) in [lo, hi]: the grid, then brentq; NaN when nothing crosses."""
    bracket = flutter_bracket(polynomial, lo, hi)
    return float("nan") if bracket is None else refine(polynomial, *bracket)


def flutter_speed_near(polynomial, bracket, lo: float, hi: float, widen: float = 0.05) -> float:
    """Flutter speed of a slightly changed system from the bracket of the unchanged one: only
    the brentq refinement, on the bracket widened by ``widen`` of its width each side; the
    full search where the widened ends do not bracket a crossing."""
    a, b = bracket
    w = widen * (b - a)
    try:
        return refine(polynomial, max(lo, a - w), min(hi, b + w))
    except ValueError:
        return flutter_speed(polynomial, lo, hi)


def clipped_optimal_run(m: dict, x0, duration: float, fs: float, rtol: float, atol: float):
    """The clipped-optimal loop on matrices formed once (``m``: the plant's A, B, damper
    shapes S and sensors C, the LQG design fixed at the speed, the MR device's constants):
    RK45 of solve_ivp over each sample period with the voltages held. The final plant state."""
    A, B, S, C, K, L = (m[k] for k in ("A", "B", "S", "C", "K", "L"))
    Am, Bm, Cm = m["Am"], m["Bm"], m["Cm"]
    r, c0a, c0b, aa, ab = (float(m[k]) for k in ("r", "c0a", "c0b", "alpha_a", "alpha_b"))
    g, b, Ab, eta, vmax = (float(m[k]) for k in ("gamma", "beta", "A_bw", "eta", "v_max"))
    mexp = int(m["n"])
    n, nd = A.shape[0], S.shape[0]
    nq = S.shape[1]

    def moment(y):
        x, z, u = y[:n], y[n : n + nd], y[n + nd : n + 2 * nd]
        xdot = r * (S @ x[nq : 2 * nq])
        return -r * ((c0a + c0b * u) * xdot + (aa + ab * u) * z)

    def rhs(t, y, v):
        x, z, u, xh = y[:n], y[n : n + nd], y[n + nd : n + 2 * nd], y[n + 2 * nd :]
        xdot = r * (S @ x[nq : 2 * nq])
        M = moment(y)
        az = np.abs(z)
        dz = -g * np.abs(xdot) * z * az ** (mexp - 1) - b * xdot * az**mexp + Ab * xdot
        du = -eta * (u - v)
        dxh = Am @ xh + Bm @ M + L @ (C @ x - Cm @ xh)
        return np.concatenate([A @ x + B @ M, dz, du, dxh])

    y = np.concatenate([np.asarray(x0, dtype=float), np.zeros(2 * nd), np.zeros(n)])
    n_seg = int(round(duration * fs))
    dt = duration / n_seg
    for k in range(n_seg):
        f = moment(y)
        fc = -K @ y[n + 2 * nd :]
        v = np.where((fc - f) * f > 0, vmax, 0.0)
        sol = scipy.integrate.solve_ivp(
            rhs, (k * dt, (k + 1) * dt), y, args=(v,), rtol=rtol, atol=atol
        )
        y = sol.y[:, -1]
    return y[:n]


def main(argv) -> None:
    data = np.load(argv[0])
    P = np.stack([data["A0"], data["A1"], data["A2"]])
    U = flutter_speed(P, float(data["lo"]), float(data["hi"]))
    print(json.dumps({"flutter_speed_m_s": U, "imported_jax": "jax" in sys.modules}))


if __name__ == "__main__":
    main(sys.argv[1:])
