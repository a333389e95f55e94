"""Time-domain benchmarks: an 8 s clipped-optimal run against SciPy's solve_ivp on the same
right-hand side written in NumPy (:func:`.baseline_numpy.clipped_optimal_run`, the matrices
and the LQG design formed once, before timing), and 64 speeds in one vmapped
call against 64 sequential calls. Each pair is checked to agree before it is timed. This
code's side is the time domain's own programs (:mod:`harwing_jax.programs.runs`), which fix
the controller's design at the speed inside the timed call."""

from __future__ import annotations

import dataclasses
import os
import statistics
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ... import presets, programs
from ...control import build_loop, scheme_named
from ...programs import RunOptions
from ...services.timedomain import initial_state
from ...simulate import Integrator, replace_controller
from . import baseline_numpy

__all__ = [
    "Paired",
    "load_average",
    "paired",
    "batched_time",
    "closed_loop_run",
    "median_time",
]

_closed_loop_run = eqx.filter_jit(programs.closed_loop_run)
_growth_rates = eqx.filter_jit(programs.growth_rates)


def _times(fn, repeats: int, warm_up: bool) -> list[float]:
    """Seconds of ``repeats`` calls of ``fn``, after one untimed call unless the caller has
    just made one (the agreement check, which compiled it)."""
    if warm_up:
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return times


def median_time(fn, repeats: int, warm_up: bool = True) -> float:
    """Median seconds of ``repeats`` calls of ``fn`` (:func:`_times`)."""
    return statistics.median(_times(fn, repeats, warm_up))


def best_time(fn, repeats: int, warm_up: bool = True) -> float:
    """The least seconds of ``repeats`` calls of ``fn`` (:func:`_times`): for rows of whole
    batches, timed a few times each."""
    return min(_times(fn, repeats, warm_up))


@dataclasses.dataclass(frozen=True)
class Paired:
    """Seconds of a baseline and of this code, timed in turn (baseline, ours, baseline,
    ours, ...), so that a change of the machine's load falls on both sides of a pair and
    shows in the spread of the ratios rather than in their verdict."""

    baseline: list
    ours: list

    @property
    def ratios(self) -> list:
        """Baseline over this code, pair by pair."""
        return [b / o for b, o in zip(self.baseline, self.ours, strict=True)]

    @property
    def ratio_min(self) -> float:
        """The ratio of the two sides' least times (each at its best)."""
        return min(self.baseline) / min(self.ours)

    @property
    def ratio_median(self) -> float:
        """The median of the pairs' ratios."""
        return statistics.median(self.ratios)

    def summary(self) -> dict:
        return {
            "baseline_min_s": min(self.baseline),
            "baseline_median_s": statistics.median(self.baseline),
            "harwing_min_s": min(self.ours),
            "harwing_median_s": statistics.median(self.ours),
            "ratio_min": self.ratio_min,
            "ratio_median": self.ratio_median,
            "ratio_range": [min(self.ratios), max(self.ratios)],
            "pairs": len(self.ours),
        }


def paired(baseline, ours, repeats: int) -> Paired:
    """``repeats`` interleaved pairs of calls of ``baseline`` and ``ours`` (both already
    warm: nothing here compiles)."""
    base, mine = [], []
    for _ in range(repeats):
        for fn, into in ((baseline, base), (ours, mine)):
            t = time.perf_counter()
            fn()
            into.append(time.perf_counter() - t)
    return Paired(base, mine)


def load_average() -> list:
    """The machine's 1, 5 and 15 minute load averages (empty where the OS has none)."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover
        return []


def _setup():
    cfg = presets.hu_zhou_2007()
    loop = build_loop(cfg.parameters, scheme_named("clipped"), "modal")
    return cfg, loop, initial_state(cfg)


def _clipped_matrices(loop, speed: float) -> dict:
    """What the SciPy user exports once: the plant at ``speed``, the LQG design fixed there
    (one jitted call), the MR device's constants."""
    fixed = eqx.filter_jit(replace_controller)(loop, jnp.asarray(speed))
    lqg, mr = fixed.controller.lqg, loop.device.mr
    p = loop.plant
    m = {
        "A": p.state_matrix(speed),
        "B": p.inputs,
        "S": p.damper_shapes,
        "C": p.measurement(),
        "K": lqg.gain,
        "L": lqg.estimator_gain,
        "Am": lqg.model_state,
        "Bm": lqg.model_input,
        "Cm": lqg.model_output,
        "r": loop.device.lever_arm,
        "A_bw": mr.A,
    }
    for k in ("c0a", "c0b", "alpha_a", "alpha_b", "gamma", "beta", "eta", "v_max", "n"):
        m[k] = getattr(mr, k)
    return {k: np.asarray(v) for k, v in m.items()}


def closed_loop_run(duration: float = 8.0, repeats: int = 3) -> Paired:
    """SciPy's and this code's times of one clipped-optimal run at 15.5 m/s, paired."""
    cfg, loop, x0 = _setup()
    sim = cfg.simulation
    speed = 15.5
    rest = (duration, sim.sample_rate, sim.rtol, sim.atol)
    m = _clipped_matrices(loop, speed)
    ref = baseline_numpy.clipped_optimal_run(m, x0, *rest)

    parameters = programs.as_arrays(cfg.parameters)
    options = RunOptions(duration, sim.sample_rate, Integrator(rtol=sim.rtol, atol=sim.atol))
    scheme = scheme_named("clipped")

    def ours():
        return jax.block_until_ready(
            _closed_loop_run(parameters, scheme, jnp.asarray(speed), jnp.asarray(x0), options)
        )

    got = np.asarray(ours()[0].x[-1])
    err = np.abs(got - ref).max() / np.abs(ref).max()
    if not err < 1e-4:
        raise RuntimeError(f"benchmark closed_loop: runs disagree ({err:.2e} relative)")
    return paired(lambda: baseline_numpy.clipped_optimal_run(m, x0, *rest), ours, repeats)


def batched_time(n: int = 64, duration: float = 2.0, repeats: int = 2) -> Paired:
    """``n`` sequential calls against one vmapped call, paired: growth rates of clipped-
    optimal runs at ``n`` speeds."""
    cfg, loop, x0 = _setup()
    sim = cfg.simulation
    speeds = np.linspace(10.0, 16.0, n)
    parameters = programs.as_arrays(cfg.parameters)
    options = RunOptions(duration, sim.sample_rate, Integrator(rtol=sim.rtol, atol=sim.atol))
    scheme, x0 = scheme_named("clipped"), jnp.asarray(x0)
    x0s = jnp.broadcast_to(x0, (n, x0.shape[0]))  # one initial state per member, all equal

    def sequential(statuses=None):
        rates = []
        for u in speeds:
            history, rate = _closed_loop_run(parameters, scheme, jnp.asarray(u), x0, options)
            rates.append(float(rate))
            if statuses is not None:  # the check's call only: the timed calls read the rate
                statuses.append(int(history.status))
        return np.array(rates)

    def batched(statuses=None):
        out = _growth_rates(parameters, scheme, jnp.asarray(speeds), x0s, options)
        if statuses is not None:
            statuses.extend(np.asarray(out[2]).tolist())
        return np.asarray(out[0])

    status_a, status_b = [], []
    a, b = sequential(status_a), batched(status_b)
    finite = np.isfinite(a)
    err = np.abs(a - b)[finite].max() / np.abs(a[finite]).max()
    if not (np.array_equal(finite, np.isfinite(b)) and np.array_equal(a[~finite], b[~finite])):
        raise RuntimeError("benchmark batched_time: batched and sequential runs diverge apart")
    if status_a != status_b:
        raise RuntimeError("benchmark batched_time: batched and sequential statuses differ")
    if not err < 1e-6:
        raise RuntimeError(f"benchmark batched_time: batched and sequential disagree ({err:.2e})")
    return paired(sequential, batched, repeats)
