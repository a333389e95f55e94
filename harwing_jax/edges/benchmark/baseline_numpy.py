"""The NumPy/SciPy baselines of ``harwing benchmark``: what a careful SciPy user writes on
matrices exported once. NumPy and SciPy only (no JAX, nothing of this package), so that the
cold-start row can run this very file as a script::

    python baseline_numpy.py matrices.npz     # arrays A0, A1, A2, lo, hi

prints ``{"flutter_speed_m_s": ..., "imported_jax": false}``; and ::

    python baseline_numpy.py design design.npz  # the exported plant, x0, lo, hi, starts

runs the multi-start SLSQP damper design (:func:`design_multistart`) and prints its best
flutter speed, design and evaluation count.

The flutter speed: ``numpy.linalg.eigvals`` of the state matrix A0 + U A1 + U^2 A2 on the
whole 0.5 m/s grid as one stacked call, the first sign change of the largest oscillatory
real part, then ``scipy.optimize.brentq`` to 1e-12 m/s.

The damper design (``harwing benchmark``'s optimize row): the passive closed loop is
A0 + U A1 + U^2 A2 - [0; M^-1 S^T] diag(C_D) [0, S, 0], where S holds the aileron shapes
at the damper stations. Positions enter only through S, whose shapes (cos(k pi y / l), Eq. 7)
are evaluated here exactly, so the plant is exported once for every design; the design term
does not depend on U, so each design only changes A0. ``scipy.optimize.minimize`` with SLSQP
then moves the positions and sizes under the linear budget sum(C_D) <= B, which L-BFGS-B's
bounds cannot express.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import scipy.integrate
import scipy.optimize

__all__ = [
    "GRID_STEP",
    "aileron_rows",
    "clipped_optimal_run",
    "design_flutter_speed",
    "design_multistart",
    "design_polynomial",
    "design_slsqp",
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


def aileron_rows(m: dict, positions) -> np.ndarray:
    """beta(y_j) on q at each station: psi_k(y) = cos(k pi y / l), k = 0 .. n_aileron - 1,
    in the aileron columns from ``m["aileron_first"]`` of ``m["n_dof"]``."""
    y = np.asarray(positions, dtype=float)
    nb = m["minv_aileron"].shape[1]
    k0 = int(m["aileron_first"])
    S = np.zeros((y.shape[0], int(m["n_dof"])))
    S[:, k0 : k0 + nb] = np.cos(np.arange(nb)[None, :] * np.pi * y[:, None] / m["semispan"])
    return S


def design_polynomial(m: dict, x) -> np.ndarray:
    """A0, A1, A2 of the passive loop at design x = (positions, viscous sizes) from the plant
    ``m`` exported once (``A0, A1, A2`` of the plant without dampers; ``minv_aileron``:
    the aileron columns of M^-1, M with the apparent mass; ``semispan``, ``n_dof``,
    ``aileron_first``)."""
    x = np.asarray(x, dtype=float)
    nd = x.shape[0] // 2
    S = aileron_rows(m, x[:nd])
    k0, nb, n = int(m["aileron_first"]), m["minv_aileron"].shape[1], int(m["n_dof"])
    Sa = S[:, k0 : k0 + nb]
    A0 = m["A0"].copy()
    # M^-1 S^T diag(C_D) S, nonzero only in the aileron columns of the qdot block.
    A0[n : 2 * n, n + k0 : n + k0 + nb] -= m["minv_aileron"] @ (Sa.T * x[nd:]) @ Sa
    return np.stack([A0, m["A1"], m["A2"]])


def design_flutter_speed(m: dict, x, lo: float, hi: float) -> float:
    """:func:`flutter_speed` of the passive loop at design x (NaN when nothing crosses)."""
    return flutter_speed(design_polynomial(m, x), lo, hi)


def design_slsqp(fun, x0, semispan: float, budget: float, jac=None):
    """Maximise ``fun`` (the flutter speed of x = (positions, sizes)) by SLSQP: positions in
    [0, semispan], sizes >= 0, sum(sizes) <= budget. ``jac=None``: SciPy's finite
    differences (2-point, one-sided at a bound); ``jac=True``: ``fun`` returns (value,
    gradient). SciPy's defaults otherwise. Returns (OptimizeResult, evaluations of fun)."""
    x0 = np.asarray(x0, dtype=float)
    nd = x0.shape[0] // 2
    calls = [0]

    def negated(x):
        calls[0] += 1
        if jac:
            v, g = fun(x)
            return -v, -np.asarray(g, dtype=float)
        return -fun(x)

    a = np.concatenate([np.zeros(nd), -np.ones(nd)])
    budget_row = {"type": "ineq", "fun": lambda x: budget + a @ x, "jac": lambda x: a}
    res = scipy.optimize.minimize(
        negated,
        x0,
        method="SLSQP",
        jac=True if jac else None,
        bounds=[(0.0, semispan)] * nd + [(0.0, None)] * nd,
        constraints=[budget_row],
    )
    return res, calls[0]


def design_multistart(m: dict, x0, lo: float, hi: float, starts: int = 8, seed: int = 0):
    """The multi-start script a SciPy user writes for the damper design: SLSQP with finite
    differences (:func:`design_slsqp`) from the configured design x0 and ``starts - 1``
    designs drawn at random (positions uniform on the span, the budget split at random),
    the best kept. Returns (best OptimizeResult, its flutter speed m/s, evaluations)."""
    x0 = np.asarray(x0, dtype=float)
    nd = x0.shape[0] // 2
    semispan, budget = float(m["semispan"]), float(np.sum(x0[nd:]))
    rng = np.random.default_rng(seed)

    def speed(x):
        return design_flutter_speed(m, x, lo, hi)

    best, calls = None, 0
    for k in range(starts):
        if k == 0:
            start = x0
        else:
            start = np.concatenate(
                [rng.random(nd) * semispan, rng.dirichlet(np.ones(nd)) * budget]
            )
        res, n = design_slsqp(speed, start, semispan, budget)
        calls += n
        if np.isfinite(res.fun) and (best is None or res.fun < best.fun):
            best = res
    return best, -float(best.fun), calls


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
    if argv and argv[0] == "design":
        data = dict(np.load(argv[1]))
        lo, hi = float(data["lo"]), float(data["hi"])
        res, speed, calls = design_multistart(data, data["x0"], lo, hi, int(data["starts"]))
        out = {
            "flutter_speed_m_s": speed,
            "x": res.x.tolist(),
            "evaluations": calls,
            "imported_jax": "jax" in sys.modules,
        }
        print(json.dumps(out))
        return
    data = np.load(argv[0])
    P = np.stack([data["A0"], data["A1"], data["A2"]])
    U = flutter_speed(P, float(data["lo"]), float(data["hi"]))
    print(json.dumps({"flutter_speed_m_s": U, "imported_jax": "jax" in sys.modules}))


if __name__ == "__main__":
    main(sys.argv[1:])
