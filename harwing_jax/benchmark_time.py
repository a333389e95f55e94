"""Time-domain benchmarks (issue 7): an 8 s clipped-optimal run against SciPy's solve_ivp on
the same right-hand side written in NumPy, and 64 speeds in one vmapped call against 64
sequential calls. Each pair is checked to agree before it is timed."""

from __future__ import annotations

import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import presets
from .control import closed_loop, control_named
from .simulate import replace_controller, run
from .timedomain import initial_state

__all__ = ["batched_time", "closed_loop_run"]


def _setup():
    cfg = presets.hu_zhou_2007()
    loop = closed_loop(cfg.parameters, control_named("clipped"), "modal")
    x0 = initial_state(cfg, loop)
    return cfg, loop, x0


def _numpy_clipped(loop, speed, x0, duration, fs, rtol, atol):
    """The clipped-optimal loop as a SciPy user writes it: matrices formed once, RK45 of
    solve_ivp over each sample period with the voltages held."""
    import scipy.integrate

    fixed = replace_controller(loop, jnp.asarray(speed))
    lqg = fixed.controller.lqg
    mr = loop.device.mr
    r = float(loop.device.lever_arm)
    A = np.asarray(loop.plant.state_matrix(speed))
    B = np.asarray(loop.plant.inputs)
    S = np.asarray(loop.plant.damper_shapes)
    C = np.asarray(loop.plant.measurement())
    K, L = np.asarray(lqg.gain), np.asarray(lqg.estimator_gain)
    Am, Bm, Cm = (
        np.asarray(lqg.model_state),
        np.asarray(lqg.model_input),
        np.asarray(lqg.model_output),
    )
    n, nd = A.shape[0], S.shape[0]
    nq = S.shape[1]
    c0a, c0b, aa, ab = (float(mr.c0a), float(mr.c0b), float(mr.alpha_a), float(mr.alpha_b))
    g, b, Ab, eta, vmax = (
        float(mr.gamma),
        float(mr.beta),
        float(mr.A),
        float(mr.eta),
        float(mr.v_max),
    )
    m = int(mr.n)

    def moment(y):
        x, z, u = y[:n], y[n : n + nd], y[n + nd : n + 2 * nd]
        xdot = r * (S @ x[nq : 2 * nq])
        return -r * ((c0a + c0b * u) * xdot + (aa + ab * u) * z)

    def rhs(t, y, v):
        x, z, u, xh = y[:n], y[n : n + nd], y[n + nd : n + 2 * nd], y[n + 2 * nd :]
        xdot = r * (S @ x[nq : 2 * nq])
        M = moment(y)
        dz = -g * np.abs(xdot) * z * np.abs(z) ** (m - 1) - b * xdot * np.abs(z) ** m + Ab * xdot
        du = -eta * (u - v)
        dxh = Am @ xh + Bm @ M + L @ (C @ x - Cm @ xh)
        return np.concatenate([A @ x + B @ M, dz, du, dxh])

    y = np.concatenate([x0, np.zeros(2 * nd), np.zeros(n)])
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


@eqx.filter_jit
def _jax_run(loop, speed, x0, duration, fs, rtol, atol):
    loop = replace_controller(loop, speed)
    return run(loop, speed, x0, duration=duration, sample_rate=fs, rtol=rtol, atol=atol).x[-1]


def _time(fn):
    fn()
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def closed_loop_run(duration: float = 8.0) -> tuple[float, float]:
    """(SciPy time, this code's time) of one clipped-optimal run at 15.5 m/s."""
    cfg, loop, x0 = _setup()
    sim = cfg.simulation
    args = (15.5, x0, duration, sim.sample_rate, sim.rtol, sim.atol)
    ref = _numpy_clipped(loop, *args)
    ours = np.asarray(_jax_run(loop, jnp.asarray(15.5), jnp.asarray(x0), *args[2:]))
    err = np.abs(ours - ref).max() / np.abs(ref).max()
    if not err < 1e-4:
        raise RuntimeError(f"benchmark closed_loop: runs disagree ({err:.2e} relative)")
    t_ref = time.perf_counter()
    _numpy_clipped(loop, *args)
    t_ref = time.perf_counter() - t_ref
    t_ours = _time(
        lambda: jax.block_until_ready(
            _jax_run(loop, jnp.asarray(15.5), jnp.asarray(x0), *args[2:])
        )
    )
    return t_ref, t_ours


@eqx.filter_jit
def _many(loop, speeds, x0, duration, fs, rtol, atol):
    loops = jax.lax.map(lambda u: replace_controller(loop, u), speeds)
    return jax.vmap(
        lambda lp, u: run(lp, u, x0, duration=duration, sample_rate=fs, rtol=rtol, atol=atol).x[-1]
    )(loops, speeds)


def batched_time(n: int = 64, duration: float = 2.0) -> tuple[float, float]:
    """(64 sequential calls, one vmapped call) of clipped-optimal runs at ``n`` speeds."""
    cfg, loop, x0 = _setup()
    sim = cfg.simulation
    speeds = np.linspace(10.0, 16.0, n)
    rest = (jnp.asarray(x0), duration, sim.sample_rate, sim.rtol, sim.atol)

    def sequential():
        return np.stack([np.asarray(_jax_run(loop, jnp.asarray(u), *rest)) for u in speeds])

    def batched():
        return np.asarray(_many(loop, jnp.asarray(speeds), *rest))

    a, b = sequential(), batched()
    err = np.abs(a - b).max() / np.abs(a).max()
    if not err < 1e-6:
        raise RuntimeError(f"benchmark batched_time: batched and sequential disagree ({err:.2e})")
    return _time(sequential), _time(batched)
