"""`harwing benchmark`: this code against the NumPy/SciPy baseline, in one process.

The baseline is what a careful SciPy user would write on the same matrices: the state
matrix exported once as A0 + U A1 + U^2 A2 (the paper's 2 (n_dof + n_strips) states),
``numpy.linalg.eigvals`` of the whole 0.5 m/s grid as one stacked call, the first sign change
of the largest oscillatory real part, then ``scipy.optimize.brentq`` to 1e-12. Every pair is
checked to agree before its ratio (baseline time / this code's time, medians after warm-up)
is reported. Matrix export is never charged to the baseline.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time

import numpy as np

from . import api, presets
from .batch import vary, with_value
from .config import flat_float_keys, get_value

__all__ = ["baseline_flutter", "run"]

OLD_EIGEN_SOLVES = 261
"""Eigen-solves per flutter speed before the search of issue 6: a 200-point grid, 60
bisections, one solve at the end."""


def baseline_flutter(polynomial: np.ndarray, lo: float, hi: float) -> float:
    """Flutter speed (m/s) from exported A0, A1, A2 the way a NumPy user would."""
    import scipy.optimize

    A0, A1, A2 = polynomial

    def margins(U):
        U = np.atleast_1d(U)
        e = np.linalg.eigvals(A0 + U[:, None, None] * A1 + (U * U)[:, None, None] * A2)
        osc = np.abs(e.imag) > 1e-9 * np.abs(e)
        return np.max(np.where(osc, e.real, -np.inf), axis=1)

    grid = np.arange(lo, hi + 1e-12, 0.5)
    g = margins(grid)
    k = np.flatnonzero((g[:-1] < 0) & (g[1:] >= 0))
    if not k.size:
        return float("nan")
    return scipy.optimize.brentq(
        lambda U: margins(U)[0], grid[k[0]], grid[k[0] + 1], xtol=1e-12, rtol=1e-14
    )


def _matrices(cfg) -> np.ndarray:
    return np.asarray(api.system(cfg).plant.polynomial)


def _median(fn, repeats: int) -> float:
    fn()  # warm-up (compilation, caches)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _agree(what: str, a: float, b: float, rtol: float) -> None:
    if not abs(a - b) <= rtol * abs(b):
        raise FloatingPointError(f"benchmark: {what} disagree: {a!r} against {b!r}")


def _flutter_speed(cfg, repeats):
    P = _matrices(cfg)
    lo, hi = cfg.flutter.speed_min, cfg.flutter.speed_max
    ours = api.flutter(cfg).flutter_speed_m_s
    _agree("flutter speeds", ours, baseline_flutter(P, lo, hi), 1e-9)
    t_base = _median(lambda: baseline_flutter(P, lo, hi), repeats)
    t_ours = _median(lambda: api.flutter(cfg), repeats)
    return t_base, t_ours


def _gradient(cfg, repeats):
    # Every key inside its range, so that central differences exist: a hinge spring (the
    # default 0 is the edge of its range, where the rigid aileron's frequency goes like the
    # square root of it) and the outer damper off the tip.
    cfg = with_value(with_value(cfg, "wing.hinge_stiffness", 50.0), "dampers.positions[1]", 3.6)
    keys = flat_float_keys(cfg)
    lo, hi = cfg.flutter.speed_min, cfg.flutter.speed_max
    shifted = {}
    for key in keys:
        x = float(np.asarray(get_value(cfg, key)))
        h = 1e-6 * max(abs(x), 1e-3)
        sides = []
        for step in (h, -h):  # one-sided where a step would leave the key's range
            try:
                sides.append((step, _matrices(with_value(cfg, key, x + step))))
            except ValueError:
                sides.append((0.0, _matrices(cfg)))
        shifted[key] = sides

    def central():
        return {
            k: (baseline_flutter(p, lo, hi) - baseline_flutter(m, lo, hi)) / (sp - sm)
            for k, ((sp, p), (sm, m)) in shifted.items()
        }

    _, grad = api.flutter_speed_gradient(cfg)
    fd = central()
    scale = max(abs(v) for v in fd.values())
    for k in keys:
        ours = float(np.asarray(get_value(grad, k)))
        if not abs(ours - fd[k]) <= 1e-4 * abs(fd[k]) + 1e-6 * scale:
            raise FloatingPointError(f"benchmark: gradient {k} disagrees: {ours} vs {fd[k]}")
    t_base = _median(central, max(1, repeats // 5))
    t_ours = _median(
        lambda: api.flutter_speed_gradient(cfg)[1].wing.mass.block_until_ready(), repeats
    )
    return t_base, t_ours


def _eigen_sweep(cfg, repeats):
    speeds = np.linspace(cfg.flutter.speed_min, 2.4 * 12.5, 300)
    A0, A1, A2 = _matrices(cfg)
    mats = [A0 + U * A1 + U * U * A2 for U in speeds]

    def loop():
        return [np.linalg.eigvals(a) for a in mats]

    ref = np.sort(np.array(loop()), axis=1)
    got = np.sort(np.asarray(api.sweep(cfg, speeds).eigenvalues), axis=1)
    if not np.allclose(got, ref, rtol=1e-7, atol=1e-9):
        raise FloatingPointError("benchmark: sweep eigenvalues disagree with NumPy's")
    t_base = _median(loop, repeats)
    t_ours = _median(lambda: api.sweep(cfg, speeds), repeats)
    return t_base, t_ours


def _batched(cfg, n_values, repeats):
    values = np.linspace(1.0, 1.4, n_values)
    lo, hi = cfg.flutter.speed_min, cfg.flutter.speed_max
    mats = [_matrices(with_value(cfg, "air.density", v)) for v in values]

    def loop():
        return [baseline_flutter(P, lo, hi) for P in mats]

    ref = loop()
    got = vary(cfg, "air.density", values).flutter_speed_m_s
    for a, b in zip(got, ref, strict=True):
        _agree("batched flutter speeds", a, b, 1e-9)
    t_base = _median(loop, 1)
    t_ours = _median(lambda: vary(cfg, "air.density", values), max(1, repeats // 5))
    return t_base, t_ours


def _large(cfg, n_strips, repeats):
    big = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, n_strips=n_strips))
    return _flutter_speed(big, max(1, repeats // 5)), 2 * (big.model.n_dof + n_strips)


_NUMPY_SCRIPT = textwrap.dedent(
    """
    import sys, numpy as np, scipy.optimize
    P = np.load(sys.argv[1])
    A0, A1, A2 = P["A0"], P["A1"], P["A2"]
    def margins(U):
        U = np.atleast_1d(U)
        e = np.linalg.eigvals(A0 + U[:, None, None] * A1 + (U * U)[:, None, None] * A2)
        osc = np.abs(e.imag) > 1e-9 * np.abs(e)
        return np.max(np.where(osc, e.real, -np.inf), axis=1)
    grid = np.arange(0.5, 40.0 + 1e-12, 0.5)
    g = margins(grid)
    k = np.flatnonzero((g[:-1] < 0) & (g[1:] >= 0))[0]
    U = scipy.optimize.brentq(lambda U: margins(U)[0], grid[k], grid[k + 1], xtol=1e-12)
    print('{"flutter_speed_m_s": %r}' % U)
    """
)


def _wall(cmd, env) -> tuple[float, str]:
    t = time.perf_counter()
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return time.perf_counter() - t, out.stdout


def _cold_start(repeats):
    """Whole-process wall times: ``harwing flutter --json`` with an empty cache, then with
    the cache it left, against a NumPy script on the exported matrices."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        P = _matrices(presets.hu_zhou_2007())
        np.savez(tmp / "m.npz", A0=P[0], A1=P[1], A2=P[2])
        (tmp / "baseline.py").write_text(_NUMPY_SCRIPT)
        env = dict(os.environ, HARWING_CACHE_DIR=str(tmp / "cache"))
        env.pop("HARWING_NO_CACHE", None)
        cmd = [sys.executable, "-m", "harwing_jax.cli", "flutter", "--json"]
        cold, _ = _wall(cmd, env)
        cached = statistics.median(_wall(cmd, env)[0] for _ in range(repeats))
        ours = json.loads(_wall(cmd, env)[1])["flutter_speed_m_s"]
        base_cmd = [sys.executable, str(tmp / "baseline.py"), str(tmp / "m.npz")]
        numpy_s = statistics.median(_wall(base_cmd, env)[0] for _ in range(repeats))
        theirs = json.loads(_wall(base_cmd, env)[1])["flutter_speed_m_s"]
        _agree("cold-start flutter speeds", ours, theirs, 1e-9)
    return cold, cached, numpy_s


def _vary_memory(n_values: int) -> float:
    """Peak resident memory (GiB) of ``harwing flutter --vary air.density 1 1.4 N`` run in a
    process of its own (the largest child this process has waited for)."""
    import resource

    cmd = [
        sys.executable,
        "-m",
        "harwing_jax.cli",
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
    """Every benchmark; ``quick`` uses fewer repeats, 100 batched values and 160 strips."""
    repeats = 5 if quick else 15
    cfg = presets.hu_zhou_2007()
    times: dict[str, dict[str, float]] = {}
    progress("flutter speed")
    times["flutter_speed"] = dict(zip(("baseline", "harwing"), _flutter_speed(cfg, repeats)))
    progress("gradient against central differences")
    times["gradient"] = dict(zip(("baseline", "harwing"), _gradient(cfg, repeats)))
    progress("tracked eigen sweep of 300 speeds")
    times["eigen_sweep"] = dict(zip(("baseline", "harwing"), _eigen_sweep(cfg, repeats)))
    n_values = 100 if quick else 1000
    progress(f"{n_values} configurations")
    times["batched"] = dict(zip(("baseline", "harwing"), _batched(cfg, n_values, repeats)))
    n_strips = 160 if quick else 320
    progress(f"large model ({n_strips} strips)")
    (large, n_states) = _large(cfg, n_strips, repeats)
    times["large_model"] = dict(zip(("baseline", "harwing"), large))
    progress(f"memory of --vary over {n_values} values")
    vary_gib = _vary_memory(n_values)
    from .benchmark_time import batched_time, closed_loop_run

    progress("closed loop: an 8 s clipped-optimal run against solve_ivp")
    times["closed_loop"] = dict(zip(("baseline", "harwing"), closed_loop_run(8.0)))
    progress("64 speeds: one vmapped call against 64 calls")
    times["batched_time"] = dict(
        zip(("baseline", "harwing"), batched_time(16 if quick else 64, 2.0))
    )
    progress("cold start")
    cold, cached, numpy_s = _cold_start(3 if quick else 5)
    return {
        "ratios": {k: v["baseline"] / v["harwing"] for k, v in times.items()},
        "times_s": times,
        "cold_start_s": cold,
        "cold_start_cached_s": cached,
        "numpy_script_s": numpy_s,
        "cold_start_cached_over_numpy": cached / numpy_s,
        "eigen_solves_per_flutter_speed": {
            "before": OLD_EIGEN_SOLVES,
            "after": api.flutter(cfg).eigen_solves,
        },
        "batched_values": n_values,
        "vary_peak_memory_gib": vary_gib,
        "large_model_states": n_states,
        "machine": _machine(),
        "quick": quick,
    }


def _machine() -> str:
    import platform

    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
