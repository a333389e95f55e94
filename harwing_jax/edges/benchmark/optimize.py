"""The ``optimize`` rows of ``harwing benchmark``: the damper design optimisation
(:func:`harwing_jax.services.design.optimize`, the active-set SQP on exact gradients with
warm-started flutter searches) against ``scipy.optimize.minimize`` with SLSQP, the method
a SciPy user would choose here (the budget is a linear constraint that L-BFGS-B's bounds
cannot express).

The problem: the soft-aileron wing (:data:`SETS`), two dampers, positions and viscous sizes
moved, the passive flutter speed maximised with the total size within the configured total.

- ``optimize``: one start from the configured design, against SLSQP with SciPy's finite
  differences on the NumPy baseline of the same matrices
  (:func:`.baseline_numpy.design_slsqp`; the plant exported once, A0, A1, A2 without
  dampers and the aileron columns of M^-1, every design re-forming only the damper term,
  checked against this code's matrices to 1e-12 before any time counts);
- ``optimize_exact_gradient``: the same start, against SLSQP driven by this code's exact
  gradient (jitted :func:`harwing_jax.programs.flutter_value_and_grad`, a full search per
  evaluation);
- ``optimize_process``: whole processes, a warm ``harwing optimize --json`` (its default
  starts, the box's edges and the polish included) against
  :func:`.baseline_numpy.design_multistart` run as a script (8 SLSQP starts, finite
  differences) on the exported matrices.

Every pair is timed in turn (:func:`.timing.paired`), and each optimum is judged by
both sides' flutter speed functions; the optima must agree to 1e-6 in flutter speed.

:func:`optimize_row` runs the rows alone::

    python -c "import jax; jax.config.update('jax_enable_x64', True); \\
        from harwing_jax.edges.benchmark.optimize import optimize_row; \\
        print(optimize_row(quick=True))"
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ... import programs
from ...config import load_config
from ...control import scheme_named
from ...design import DesignSpace
from ...model import assemble, compact_lag, generalized_aero, structural_model
from ...services import api
from ...services.design import optimize
from ...services.prepare import resolve_scheme, resolve_search
from . import baseline_numpy
from .timing import paired

__all__ = ["BASELINES", "SETS", "exact_gradient_slsqp", "export", "optimize_row", "problem"]

SETS = ("model.n_aileron=3", "wing.aileron_stiffness=14.0")
"""The soft-aileron wing of issue 14, where the damper positions matter."""
VARIABLES = ("positions", "viscous_size")
OPTIMA_RTOL = 1e-6
"""How close the optimisers' flutter speeds must be."""
SAME_FUNCTION_RTOL = 1e-9
"""One design's flutter speed from this code and from the baseline: the same crossing."""
PROCESS_STARTS = 8
"""Starts of the SciPy script of the whole-process row."""

BASELINES = {
    "optimize": "scipy.optimize.minimize SLSQP, finite differences, on the NumPy "
    "grid + brentq flutter speed of the exported plant (positions through the aileron shapes)",
    "optimize_exact_gradient": "scipy.optimize.minimize SLSQP driven by this code's jitted "
    "flutter_value_and_grad (a full search per evaluation)",
    "optimize_process": "a Python process running 8 SLSQP starts (finite differences, NumPy "
    "flutter speed) on the exported plant, against a warm `harwing optimize --json`",
}


def problem():
    return load_config("hu-zhou-2007", sets=list(SETS))


def _space(cfg) -> DesignSpace:
    return DesignSpace(
        names=VARIABLES,
        n_dampers=cfg.dampers.n_dampers,
        semispan=jnp.asarray(float(cfg.wing.semispan)),
        budget=jnp.asarray(float(np.sum(cfg.dampers.viscous_size))),
        lever_bounds=jnp.asarray([0.0, 1.0]),  # unused: the lever arm does not move
    )


def _design(cfg, x):
    x = np.asarray(x, dtype=float)
    nd = x.shape[0] // 2
    d = dataclasses.replace(cfg.dampers, positions=x[:nd].copy(), viscous_size=x[nd:].copy())
    return dataclasses.replace(cfg, dampers=d)


CHECK_SPEEDS = (5.0, 20.0, 35.0)
"""m/s where the exported matrices are compared with this code's passive loop."""


@eqx.filter_jit
def _pieces(parameters, lag):
    # One program: the plant's polynomial (independent of the dampers), the mass the damper
    # moments are divided by, and the passive loop at the configured design to check with.
    plant = assemble(parameters, lag)
    mass = (
        structural_model(parameters.wing, parameters.model).mass
        + generalized_aero(parameters.wing, parameters.air, parameters.model, lag).mass
    )
    loop = scheme_named("passive").build(parameters, plant)
    check = jnp.stack([loop.state_matrix(jnp.asarray(U)) for U in CHECK_SPEEDS])
    return plant.polynomial, mass, check


def export(cfg) -> dict:
    """What the baseline needs, formed once: the plant's A0, A1, A2 (the modal lag
    realization the analyses solve) and the aileron columns of M^-1. Checked against this
    code's passive loop at the configured design to 1e-12."""
    p = programs.as_arrays(cfg.parameters)
    polynomial, M, check = (np.asarray(a) for a in _pieces(p, compact_lag(cfg.model)))
    n = M.shape[0]
    first = cfg.model.n_bending + cfg.model.n_torsion
    nb = cfg.model.n_aileron
    m = {
        "A0": polynomial[0],
        "A1": polynomial[1],
        "A2": polynomial[2],
        "minv_aileron": np.linalg.solve(M, np.eye(n)[:, first : first + nb]),
        "semispan": float(cfg.wing.semispan),
        "n_dof": n,
        "aileron_first": first,
    }
    P = baseline_numpy.design_polynomial(m, _x(cfg))
    for U, ours in zip(CHECK_SPEEDS, check, strict=True):
        theirs = P[0] + U * P[1] + U * U * P[2]
        if not np.max(np.abs(ours - theirs)) <= 1e-12 * np.max(np.abs(ours)):
            raise FloatingPointError("benchmark: the exported design matrices differ")
    return m


def _x(cfg) -> np.ndarray:
    return np.concatenate([cfg.dampers.positions, cfg.dampers.viscous_size]).astype(float)


def _agree(what, a, b, rtol):
    if not abs(a - b) <= rtol * abs(b):
        raise FloatingPointError(f"benchmark: {what} disagree: {a!r} against {b!r}")


def _speed_of(cfg, x) -> float:
    rep = api.flutter(_design(cfg, x), "passive")
    return rep.flutter_speed_m_s if rep.found else float("nan")


@eqx.filter_jit
def _value_and_grad(parameters, scheme, search, space, x):
    cp, g = programs.flutter_value_and_grad(
        space.set(parameters, x), scheme, search, wrt=lambda p: p.dampers
    )
    return cp.flutter_speed, cp.flutter_status, jnp.concatenate([g.positions, g.viscous_size])


def exact_gradient_slsqp(cfg, x0=None):
    """SLSQP (SciPy's defaults) on this code's exact value and gradient from x0 (default
    the configured design): (OptimizeResult, evaluations)."""
    scheme, search = resolve_scheme(cfg, "passive"), resolve_search(cfg)
    parameters = programs.as_arrays(cfg.parameters)
    space = _space(cfg)

    def exact(x):
        v, _, g = _value_and_grad(parameters, scheme, search, space, jnp.asarray(x))
        return float(v), np.asarray(g)

    x0 = _x(cfg) if x0 is None else np.asarray(x0, float)
    budget = float(np.sum(cfg.dampers.viscous_size))
    return baseline_numpy.design_slsqp(exact, x0, float(cfg.wing.semispan), budget, jac=True)


def optimize_row(quick: bool = False, progress=lambda msg: None) -> dict:
    """Paired times of the three rows and the details: each optimiser's design, its flutter
    speed as verified by the other side, and the evaluations."""
    repeats = 2 if quick else 5
    cfg = problem()
    x0 = _x(cfg)
    semispan, budget = float(cfg.wing.semispan), float(np.sum(cfg.dampers.viscous_size))
    lo, hi = cfg.flutter.speed_min, cfg.flutter.speed_max
    m = export(cfg)

    progress("optimize: harwing, one start (compiling first)")
    report = optimize(cfg, starts=1)
    ours = np.concatenate([report.optimized.damper_positions_m, report.optimized.viscous_size])
    _agree(
        "initial flutter speeds",
        baseline_numpy.design_flutter_speed(m, x0, lo, hi),
        report.initial.flutter_speed_m_s,
        SAME_FUNCTION_RTOL,
    )

    def fd_speed(x):
        return baseline_numpy.design_flutter_speed(m, x, lo, hi)

    progress("optimize: SciPy SLSQP with finite differences, and this code, in turn")
    fd, fd_evals = baseline_numpy.design_slsqp(fd_speed, x0, semispan, budget)
    fd_times = paired(
        lambda: baseline_numpy.design_slsqp(fd_speed, x0, semispan, budget),
        lambda: optimize(cfg, starts=1),
        repeats,
    )
    progress("optimize: SciPy SLSQP on this code's exact gradient, and this code, in turn")
    ex, ex_evals = exact_gradient_slsqp(cfg)  # compiled before any time counts
    ex_times = paired(lambda: exact_gradient_slsqp(cfg), lambda: optimize(cfg, starts=1), repeats)

    # Each optimum judged by the other side's flutter speed function (and its own).
    ours_speed = report.optimized.flutter_speed_m_s
    ours_by_numpy = baseline_numpy.design_flutter_speed(m, ours, lo, hi)
    _agree("this code's optimum by both sides", ours_by_numpy, ours_speed, SAME_FUNCTION_RTOL)
    optima = {"harwing": (ours, ours_speed)}
    for name, res in (("scipy_fd", fd), ("scipy_exact_gradient", ex)):
        by_harwing = _speed_of(cfg, res.x)
        by_numpy = baseline_numpy.design_flutter_speed(m, res.x, lo, hi)
        _agree(f"{name}'s optimum by both sides", by_harwing, by_numpy, SAME_FUNCTION_RTOL)
        optima[name] = (res.x, by_harwing)
    gaps = {k: v[1] / ours_speed - 1.0 for k, v in optima.items() if k != "harwing"}
    if not all(abs(g) <= OPTIMA_RTOL for g in gaps.values()):
        raise AssertionError(
            "optimize: the optima differ by more than 1e-6 in flutter speed ("
            + ", ".join(f"{k} {v[1]:.10g} m/s" for k, v in optima.items())
            + ")"
        )

    progress(f"optimize: whole processes, harwing optimize against {PROCESS_STARTS} SLSQP starts")
    process = _process_row(cfg, m, 1 if quick else 3)

    start = report.starts[0]
    return {
        "times": {
            "optimize": fd_times,
            "optimize_exact_gradient": ex_times,
            "optimize_process": process.pop("times"),
        },
        "details": {
            "problem": {
                "preset": "hu-zhou-2007",
                "sets": list(SETS),
                "variables": list(VARIABLES),
                "budget": budget,
                "start": x0.tolist(),
                "start_flutter_speed_m_s": report.initial.flutter_speed_m_s,
            },
            "optima": {
                k: {"x": np.asarray(x).tolist(), "flutter_speed_m_s": v}
                for k, (x, v) in optima.items()
            },
            "optima_relative_gap": gaps,
            "evaluations": {
                # Values with gradients, line searches included; the reported designs are
                # then verified by cold searches, which SLSQP does not do.
                "harwing": report.evaluations,
                "scipy_fd": fd_evals,
                "scipy_exact_gradient": ex_evals,
            },
            "harwing_steps": start.steps,
            "harwing_status": start.status.name.lower(),
            "harwing_kkt_residual": start.kkt_residual,
            "harwing_multipliers": start.multipliers,
            "scipy_status": {"fd": fd.message, "exact_gradient": ex.message},
            "scipy_iterations": {"fd": int(fd.nit), "exact_gradient": int(ex.nit)},
            "process": process,
        },
    }


def _process_row(cfg, m: dict, repeats: int) -> dict:
    """Whole-process times, in turn: a warm ``harwing optimize --json`` (its cache filled
    by one untimed run) and the SciPy script of :func:`.baseline_numpy.design_multistart`
    on the exported plant; both optima checked against each other."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        np.savez(
            tmp / "design.npz",
            **m,
            x0=_x(cfg),
            lo=cfg.flutter.speed_min,
            hi=cfg.flutter.speed_max,
            starts=PROCESS_STARTS,
        )
        script = shutil.copy(baseline_numpy.__file__, tmp / "baseline_numpy.py")
        sets = sum((["--set", s] for s in SETS), [])
        ours_cmd = [sys.executable, "-m", "harwing_jax.edges.cli", "optimize", *sets, "--json"]
        base_cmd = [sys.executable, str(script), "design", str(tmp / "design.npz")]
        env = dict(os.environ)
        env.pop("HARWING_NO_CACHE", None)
        results = {}

        def launch(name, cmd):
            def go():
                out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
                results[name] = json.loads(out.stdout)

            return go

        launch("harwing", ours_cmd)()  # fills the cache: the row is the warm command
        t = time.perf_counter()
        launch("harwing", ours_cmd)()
        warm_once = time.perf_counter() - t
        times = paired(launch("scipy", base_cmd), launch("harwing", ours_cmd), repeats)
    theirs = results["scipy"]
    if theirs["imported_jax"]:
        raise RuntimeError("benchmark: the NumPy design script imported JAX")
    mine = results["harwing"]["optimized"]["flutter_speed_m_s"]
    # The script's best design judged by this code's flutter function too.
    by_harwing = _speed_of(cfg, theirs["x"])
    _agree("the SciPy script's optimum by both sides", by_harwing, theirs["flutter_speed_m_s"],
           SAME_FUNCTION_RTOL)  # fmt: skip
    _agree("the whole processes' optima", by_harwing, mine, OPTIMA_RTOL)
    return {
        "times": times,
        "harwing_flutter_speed_m_s": mine,
        "scipy_flutter_speed_m_s": by_harwing,
        "relative_gap": by_harwing / mine - 1.0,
        "harwing_starts": len(results["harwing"]["starts"]),
        "harwing_evaluations": results["harwing"]["evaluations"],
        "scipy_starts": PROCESS_STARTS,
        "scipy_evaluations": theirs["evaluations"],
        "harwing_warm_check_s": warm_once,
    }
