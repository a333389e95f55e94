"""An independent NumPy/SciPy integration of the Bouc-Wen loop, to check
:func:`harwing_jax.simulate.damper_loop` against.

Deliberately unlike the library: physical time t (not the phase), unscaled states (z in m,
u in V, E in J) with per-component absolute tolerances, SciPy's own implicit method (Radau by
default), the run split into pieces between velocity reversals instead of a step-size
controller, and the peak force found by brentq on the analytic df/dt along the dense output.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

_FIELDS = ("c0a", "c0b", "alpha_a", "alpha_b", "gamma", "beta", "A", "eta")


def params_dict(mr) -> dict:
    """An MRDamper as plain floats (and the integer n)."""
    return {k: float(getattr(mr, k)) for k in _FIELDS} | {"n": int(mr.n)}


def _rhs(t, y, P, M, f, v):
    z, u, _ = y
    w = 2.0 * math.pi * f
    xdot = M * w * math.cos(w * t)
    n = P["n"]
    zdot = (
        -P["gamma"] * abs(xdot) * z * abs(z) ** (n - 1)
        - P["beta"] * xdot * abs(z) ** n
        + P["A"] * xdot
    )
    udot = -P["eta"] * (u - v)
    F = (P["c0a"] + P["c0b"] * u) * xdot + (P["alpha_a"] + P["alpha_b"] * u) * z
    return np.array([zdot, udot, F * xdot])


def _force(t, y, P, M, f):
    w = 2.0 * math.pi * f
    xdot = M * w * math.cos(w * t)
    return (P["c0a"] + P["c0b"] * y[1]) * xdot + (P["alpha_a"] + P["alpha_b"] * y[1]) * y[0]


def _dforce_dt(t, y, P, M, f, v):
    w = 2.0 * math.pi * f
    xdot = M * w * math.cos(w * t)
    xddot = -M * w * w * math.sin(w * t)
    zdot, udot, _ = _rhs(t, y, P, M, f, v)
    z, u = y[0], y[1]
    return (
        (P["c0a"] + P["c0b"] * u) * xddot
        + (P["alpha_a"] + P["alpha_b"] * u) * zdot
        + (P["c0b"] * xdot + P["alpha_b"] * z) * udot
    )


def scipy_loop(
    P: dict,
    M: float,
    f: float,
    v: float,
    cycles: int = 4,
    method: str = "Radau",
    rtol: float = 1e-10,
    n_grid: int = 4096,
) -> dict:
    """dict(peak_force, energy_per_cycle, nfev) of the last of ``cycles`` cycles, from z = 0
    and u = v."""
    T = 1.0 / f
    z_u = (P["A"] / (P["gamma"] + P["beta"])) ** (1.0 / P["n"])
    z_scale = min(z_u, P["A"] * M)
    F_scale = (P["alpha_a"] + P["alpha_b"] * v) * z_scale + (
        P["c0a"] + P["c0b"] * v
    ) * 2 * math.pi * f * M
    atol = np.array([1e-12 * z_scale, 1e-12, 1e-12 * F_scale * M])
    t_last = (cycles - 1) * T
    brk = sorted({0.0, t_last, cycles * T} | {(0.25 + 0.5 * k) * T for k in range(2 * cycles)})
    y = np.array([0.0, v, 0.0])
    pieces, nfev, E_start = [], 0, None
    for a, b in zip(brk[:-1], brk[1:]):
        if a == t_last:
            E_start = y[2]
        # A rejected trial stage of an explicit method may overflow on the stiff z equation;
        # the step is retried, so the warning is noise.
        with np.errstate(over="ignore", invalid="ignore"):
            s = solve_ivp(
                _rhs, (a, b), y, method=method, rtol=rtol, atol=atol, args=(P, M, f, v),
                dense_output=True,
            )  # fmt: skip
        if not s.success:
            raise RuntimeError(s.message)
        nfev += s.nfev
        y = s.y[:, -1]
        if a >= t_last:
            pieces.append((a, b, s.sol))

    def evaluate(t):
        for a, b, sol in pieces:
            if a - 1e-15 <= t <= b + 1e-15:
                return sol(t)
        raise ValueError(t)

    tg = np.linspace(t_last, cycles * T, n_grid + 1)
    Fg = np.array([_force(t, evaluate(t), P, M, f) for t in tg])
    k = int(np.argmax(np.abs(Fg)))
    peak = abs(Fg[k])
    lo, hi = tg[max(k - 1, 0)], tg[min(k + 1, n_grid)]

    def g(t):
        return _dforce_dt(t, evaluate(t), P, M, f, v)

    if g(lo) * g(hi) < 0:
        ts = brentq(g, lo, hi, xtol=1e-16, rtol=1e-15)
        peak = max(peak, abs(_force(ts, evaluate(ts), P, M, f)))
    return dict(peak_force=peak, energy_per_cycle=y[2] - E_start, nfev=nfev)
