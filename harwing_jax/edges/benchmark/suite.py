"""`harwing benchmark`: this code against the NumPy/SciPy baseline, in one process.

The baseline (:mod:`.baseline_numpy`) is what a careful SciPy user would write on the
same matrices this code solves: the state matrix of the modal lag realization (4 n_dof
states, the same crossing eigenvalues as the paper's 2 (n_dof + n_strips); see
:mod:`harwing_jax.model.aeroelastic`) exported once as A0 + U A1 + U^2 A2,
``numpy.linalg.eigvals`` of the whole 0.5 m/s grid as one stacked call, the first sign change
of the largest oscillatory real part, then ``scipy.optimize.brentq`` to 1e-12. Rows ending in
``_strip_form`` run the same baseline on the paper's strip-lag matrices instead, so that the
gain of the realization shows apart from the rest. Every pair is checked to agree before its
ratio is reported. Every row is timed in pairs, baseline then this code, and reports the
median of the pairs' ratios beside the ratio of the least times; the machine's load average
is printed before and after. Matrix export is never charged to the baseline.

The ``optimize`` rows (:mod:`harwing_jax.edges.benchmark.optimize`) time the damper design
optimisation against SciPy's SLSQP, with finite differences (``optimize``) and driven by this
code's exact gradient (``optimize_exact_gradient``), on the same problem from the same start.
There each optimum's flutter speed must be the same by either side's flutter function, and
the optima must agree to 1e-6 in flutter speed; their pairs are timed in turn (baseline,
this code, baseline, ...), and their ratio is the median of the pairs' ratios, with the
ratio of the least times and the range of the pairs' ratios beside it (``paired``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ... import presets, programs
from ...analysis import critical_point
from ...config import flat_float_keys, get_value, validate
from ...control import build_loop, scheme_named
from ...model import compact_lag
from ...services import api
from ...services.batch import vary, with_value
from ...services.resources import grid_size
from ...services.sweep import sweep
from . import baseline_numpy
from . import optimize as benchmark_optimize
from .scale import members_row, sharded_grid_row
from .timing import (
    Paired,
    batched_time,
    closed_loop_run,
    load_average,
    median_time,
    paired,
)

__all__ = ["run"]

OLD_EIGEN_SOLVES = 261
"""Eigen-solves per flutter speed before the search of issue 6: a 200-point grid, 60
bisections, one solve at the end."""
ISSUE_24_EIGEN_SOLVES = 49
"""Before issue 24: two eigvals per probe, 20 grid probes, the noise estimate always."""

_build_loop = eqx.filter_jit(build_loop)

BASELINES = {
    "flutter_speed": "grid + brentq on the 4 n_dof-state modal matrices this code solves",
    "flutter_program": "grid + brentq on the modal matrices, against this code's compiled "
    "search given the same matrices (no configuration layer)",
    "flutter_speed_strip_form": "grid + brentq on the paper's 2 (n_dof + n_strips)-state matrices",
    "gradient": "central differences: the base grid once, then per step only brentq on the "
    "base bracket widened 5 % each side (modal matrices)",
    "eigen_sweep": "one stacked numpy.linalg.eigvals of 300 modal matrices (no mode tracking)",
    "eigen_sweep_strip_form": "one stacked numpy.linalg.eigvals of 300 strip-form matrices",
    "batched": "a loop of grid + brentq, one per configuration (modal matrices)",
    "large_model": "grid + brentq on the modal matrices of the large model",
    "large_model_strip_form": "grid + brentq on the large model's strip-form matrices",
    "batched_members": "a Python loop over the jitted single-design program (value and "
    "gradient), against the batch program (lax.map on the CPU), for random passive designs",
    "sharded_grid": "the same design grid (dampers.positions[0] x dampers.viscous_size[1], "
    "passive) on one CPU device",
    "closed_loop": "solve_ivp RK45 per sample period, NumPy right-hand side, LQG fixed beforehand",
    "batched_time": "this code's own single-speed program called once per speed",
    "cold_start": "a NumPy script (grid + brentq on saved matrices) launched as a process, "
    "against a second `harwing flutter --json` (warm cache)",
    **benchmark_optimize.BASELINES,
}


def _matrices(cfg, lag: str | None = None) -> np.ndarray:
    """A0, A1, A2 of ``cfg`` (uncontrolled): of the realization this code's analyses solve
    unless ``lag`` names one. ValueError where ``cfg`` is invalid."""
    validate(cfg)
    lag = compact_lag(cfg.model) if lag is None else lag
    loop = _build_loop(programs.as_arrays(cfg.parameters), scheme_named("none"), lag)
    return np.asarray(loop.plant.polynomial)


def _agree(what: str, a: float, b: float, rtol: float) -> None:
    if not abs(a - b) <= rtol * abs(b):
        raise FloatingPointError(f"benchmark: {what} disagree: {a!r} against {b!r}")


def _flutter_speed(cfg, repeats, lag=None):
    P = _matrices(cfg, lag)
    lo, hi = cfg.flutter.speed_min, cfg.flutter.speed_max
    ours = api.flutter(cfg).flutter_speed_m_s
    _agree("flutter speeds", ours, baseline_numpy.flutter_speed(P, lo, hi), 1e-9)
    times = paired(
        lambda: baseline_numpy.flutter_speed(P, lo, hi), lambda: api.flutter(cfg), repeats
    )
    return times, P.shape[-1]


class _Polynomial(eqx.Module):
    """A0 + U A1 + U^2 A2: the exported matrices as a system, for the program row."""

    polynomial: jax.Array

    def state_matrix(self, U):
        A0, A1, A2 = self.polynomial
        return A0 + U * A1 + U * U * A2


def _flutter_program(cfg, repeats):
    """The compiled search alone, matrices in, against the baseline on the same matrices:
    what the search costs without the configuration layer around it."""
    P = _matrices(cfg)
    lo, hi = cfg.flutter.speed_min, cfg.flutter.speed_max
    n = grid_size(cfg.flutter.n_speeds, lo, hi)
    program = jax.jit(lambda P: critical_point(_Polynomial(P), lo, hi, n))
    Pj = jnp.asarray(P)
    point = jax.device_get(program(Pj))
    reference = api.flutter(cfg).flutter_speed_m_s
    _agree("program flutter speeds", float(point.flutter_speed), reference, 1e-12)
    times = paired(
        lambda: baseline_numpy.flutter_speed(P, lo, hi),
        lambda: program(Pj).flutter_speed.block_until_ready(),
        repeats,
    )
    return times, P.shape[-1]


def _gradient(cfg, repeats):
    # Every key inside its range, so that central differences exist: a hinge spring (the
    # default 0 is the edge of its range, where the rigid aileron's frequency goes like the
    # square root of it) and the outer damper off the tip.
    cfg = with_value(with_value(cfg, "wing.hinge_stiffness", 50.0), "dampers.positions[1]", 3.6)
    keys = flat_float_keys(cfg)
    lo, hi = cfg.flutter.speed_min, cfg.flutter.speed_max
    base = _matrices(cfg)
    shifted = {}
    for key in keys:
        x = float(np.asarray(get_value(cfg, key)))
        h = 1e-6 * max(abs(x), 1e-3)
        sides = []
        for step in (h, -h):  # one-sided where a step would leave the key's range
            try:
                sides.append((step, _matrices(with_value(cfg, key, x + step))))
            except ValueError:
                sides.append((0.0, base))
        shifted[key] = sides

    def central():
        bracket = baseline_numpy.flutter_bracket(base, lo, hi)
        near = baseline_numpy.flutter_speed_near
        return {
            k: (near(p, bracket, lo, hi) - near(m, bracket, lo, hi)) / (sp - sm)
            for k, ((sp, p), (sm, m)) in shifted.items()
        }

    fd = central()
    _, grad = api.flutter_speed_gradient(cfg)
    scale = max(abs(v) for v in fd.values())
    for k in keys:
        ours = float(np.asarray(get_value(grad, k)))
        if not abs(ours - fd[k]) <= 1e-4 * abs(fd[k]) + 1e-6 * scale:
            raise FloatingPointError(f"benchmark: gradient {k} disagrees: {ours} vs {fd[k]}")
    times = paired(
        central, lambda: api.flutter_speed_gradient(cfg)[1].wing.mass.block_until_ready(), repeats
    )
    return times, base.shape[-1]


def _eigen_sweep(cfg, repeats, lag=None):
    speeds = np.linspace(cfg.flutter.speed_min, 2.4 * 12.5, 300)
    A0, A1, A2 = _matrices(cfg, lag)
    n = A0.shape[0]
    stack = np.stack([A0 + U * A1 + U * U * A2 for U in speeds])
    ref = np.linalg.eigvals(stack)
    # This code's sweep: the tracked eigenvalues of the modal matrices, then the lag poles
    # that realization leaves out (exact, -U p_k / b), which the strip form solves for.
    got = np.asarray(sweep(cfg, speeds).eigenvalues)
    got = got if got.shape[1] == n else got[:, :n]
    if not np.allclose(np.sort(got, axis=1), np.sort(ref, axis=1), rtol=1e-7, atol=1e-9):
        raise FloatingPointError("benchmark: sweep eigenvalues disagree with NumPy's")
    times = paired(lambda: np.linalg.eigvals(stack), lambda: sweep(cfg, speeds), repeats)
    return times, n


def _batched(cfg, n_values, repeats):
    values = np.linspace(1.0, 1.4, n_values)
    lo, hi = cfg.flutter.speed_min, cfg.flutter.speed_max
    mats = [_matrices(with_value(cfg, "air.density", v)) for v in values]

    def loop():
        return [baseline_numpy.flutter_speed(P, lo, hi) for P in mats]

    got = vary(cfg, "air.density", values).flutter_speed_m_s
    for a, b in zip(got, loop(), strict=True):
        _agree("batched flutter speeds", a, b, 1e-9)
    times = paired(loop, lambda: vary(cfg, "air.density", values), max(2, repeats // 5))
    return times, mats[0].shape[-1]


def _large(cfg, n_strips, repeats, lag=None):
    big = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, n_strips=n_strips))
    return _flutter_speed(big, repeats, lag)


def _eigen_floor(cfg, repeats: int = 200) -> dict:
    """Microseconds of one 16 x 16 eigen-solve of the modal state matrix: NumPy per call,
    and JAX's inside a compiled loop (the unit a flutter search is made of)."""
    A0, A1, A2 = _matrices(cfg)
    U = np.linspace(5.0, 40.0, repeats)
    stack = A0 + U[:, None, None] * A1 + (U * U)[:, None, None] * A2
    numpy_s = median_time(lambda: [np.linalg.eigvals(a) for a in stack[:50]], 5) / 50
    # The solve a probe makes: eigenvalues with left and right vectors.
    solves = jax.jit(lambda s: jax.lax.map(lambda a: jax.lax.linalg.eig(a)[0], s))
    arr = jnp.asarray(stack)
    jax_s = median_time(lambda: solves(arr).block_until_ready(), 5) / repeats
    return {"numpy_us": 1e6 * numpy_s, "jax_us": 1e6 * jax_s, "states": int(A0.shape[0])}


def _wall(cmd, env) -> tuple[float, str]:
    t = time.perf_counter()
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return time.perf_counter() - t, out.stdout


def _cold_start(repeats):
    """Whole-process wall times: ``harwing flutter --json`` with an empty cache, then (in
    pairs) with the cache it left, against :mod:`.baseline_numpy` run as a
    script on the exported matrices (the same modal ones). Each run's printed flutter
    speed is checked against the baseline's first before its time counts."""
    cfg = presets.hu_zhou_2007()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        A0, A1, A2 = _matrices(cfg)
        lo, hi = cfg.flutter.speed_min, cfg.flutter.speed_max
        np.savez(tmp / "m.npz", A0=A0, A1=A1, A2=A2, lo=lo, hi=hi)
        # A copy beside the matrices: run from the package folder, its modules (io.py)
        # would come first on the script's sys.path.
        script = shutil.copy(baseline_numpy.__file__, tmp / "baseline_numpy.py")
        env = dict(os.environ, HARWING_CACHE_DIR=str(tmp / "cache"))
        env.pop("HARWING_NO_CACHE", None)
        base_cmd = [sys.executable, str(script), str(tmp / "m.npz")]
        cmd = [sys.executable, "-m", "harwing_jax.edges.cli", "flutter", "--json"]

        def launch(command, check):
            t, out = _wall(command, env)
            result = json.loads(out)
            if result.get("imported_jax"):
                raise RuntimeError("benchmark: the NumPy baseline script imported JAX")
            if check is not None:
                _agree("cold-start flutter speeds", result["flutter_speed_m_s"], check, 1e-9)
            return t, result["flutter_speed_m_s"]

        _, theirs = launch(base_cmd, None)
        cold, _ = launch(cmd, theirs)
        launches = Paired([], [])
        for _ in range(repeats):  # in turn, as every other row
            launches.baseline.append(launch(base_cmd, theirs)[0])
            launches.ours.append(launch(cmd, theirs)[0])
    return cold, launches


def _vary_memory(n_values: int) -> float:
    """Peak resident memory (GiB) of ``harwing flutter --vary air.density 1 1.4 N`` run in a
    process of its own (the largest child this process has waited for)."""
    import resource

    cmd = [
        sys.executable,
        "-m",
        "harwing_jax.edges.cli",
        "flutter",
        "--vary",
        "air.density",
        "1.0",
        "1.4",
        str(n_values),
        "--json",
    ]
    subprocess.run(cmd, capture_output=True, check=True)
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024**2


def run(quick: bool = False, progress=lambda msg: None) -> dict:
    """Every benchmark; ``quick`` uses fewer repeats, 100 batched values and 160 strips.

    Every row is timed in pairs (baseline, this code, baseline, ...; :func:`paired`) and
    reports the median of the pairs' ratios and the ratio of the least times, so that a
    change of load during the run shows in the spread rather than in the verdict."""
    repeats = 5 if quick else 15
    cfg = presets.hu_zhou_2007()
    pairs: dict[str, dict] = {}
    states: dict[str, int] = {}
    load_before = load_average()

    def row(name, result):
        times, n = result
        pairs[name] = times.summary()
        states[name] = n

    progress("flutter speed (modal matrices, then the paper's strip form)")
    row("flutter_speed", _flutter_speed(cfg, repeats))
    row("flutter_program", _flutter_program(cfg, 4 * repeats))
    row("flutter_speed_strip_form", _flutter_speed(cfg, repeats, "strips"))
    progress("gradient against central differences on the base bracket")
    row("gradient", _gradient(cfg, repeats))
    progress("tracked eigen sweep of 300 speeds")
    row("eigen_sweep", _eigen_sweep(cfg, repeats))
    row("eigen_sweep_strip_form", _eigen_sweep(cfg, repeats, "strips"))
    n_values = 100 if quick else 1000
    progress(f"{n_values} configurations")
    row("batched", _batched(cfg, n_values, repeats))
    n_members = 64 if quick else 256
    progress(f"{n_members} random designs: vmapped, mapped, and a loop of calls")
    members = members_row(n_members)
    pairs["batched_members"] = members["paired"]
    n_grid = 256 if quick else 1024
    progress(f"a design grid of {n_grid} members on 4 CPU devices against one")
    grid = sharded_grid_row(n_grid)
    pairs["sharded_grid"] = grid["paired"]
    n_strips = 160 if quick else 320
    progress(f"large model ({n_strips} strips)")
    row("large_model", _large(cfg, n_strips, max(2, repeats // 5)))
    row("large_model_strip_form", _large(cfg, n_strips, 2, "strips"))
    progress(f"memory of --vary over {n_values} values")
    vary_gib = _vary_memory(n_values)
    progress("closed loop: an 8 s clipped-optimal run against solve_ivp")
    pairs["closed_loop"] = closed_loop_run(8.0).summary()
    n_time = 16 if quick else 64
    progress(f"{n_time} speeds: one vmapped call against {n_time} calls")
    pairs["batched_time"] = batched_time(n_time, 2.0).summary()
    optimize = benchmark_optimize.optimize_row(quick, progress)
    pairs.update({k: p.summary() for k, p in optimize["times"].items()})
    progress("cold start")
    cold, launches = _cold_start(3 if quick else 5)
    pairs["cold_start"] = launches.summary()
    return {
        "ratios": {k: p["ratio_median"] for k, p in pairs.items()},
        "ratios_of_least_times": {k: p["ratio_min"] for k, p in pairs.items()},
        "paired": pairs,
        "load_average": {"before": load_before, "after": load_average()},
        "baselines": {k: BASELINES[k] for k in pairs},
        "baseline_states": states,
        "cold_start_s": cold,
        "cold_start_cached_s": statistics.median(launches.ours),
        "numpy_script_s": statistics.median(launches.baseline),
        "cold_start_cached_over_numpy": 1.0 / launches.ratio_median,
        "eigen_solves_per_flutter_speed": {
            "before": OLD_EIGEN_SOLVES,
            "issue_24_before": ISSUE_24_EIGEN_SOLVES,
            "after": api.flutter(cfg).eigen_solves,
        },
        "batched_values": n_values,
        "batched_members": members,
        "sharded_grid": grid,
        "eigen_solve_floor": _eigen_floor(cfg),
        "batched_time_speeds": n_time,
        "vary_peak_memory_gib": vary_gib,
        "large_model_strips": n_strips,
        "optimize": optimize["details"],
        "machine": _machine(),
        "quick": quick,
    }


def _machine() -> str:
    import platform

    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
