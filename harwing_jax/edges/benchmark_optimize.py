"""The ``optimize`` rows of ``harwing benchmark``: the design optimisation
(:func:`harwing_jax.services.design.optimize`, projected Adam on exact gradients with
warm-started flutter searches) against ``scipy.optimize.minimize`` with SLSQP on the NumPy
baseline of the same matrices (:func:`.baseline_numpy.design_slsqp`).

The problem: the soft-aileron wing (:data:`SETS`), two dampers, positions and viscous sizes
moved, the passive flutter speed maximised with the total size within the configured total,
from the configured design (one start). SLSQP, because the budget is a linear constraint
that L-BFGS-B's bounds cannot express.

The baseline's plant is exported once (A0, A1, A2 without dampers, the aileron columns of
M^-1); every design re-forms only the damper term, with the aileron shapes evaluated in
NumPy, so it solves exactly the matrices this code solves (checked to 1e-12 before any
time counts). Two baselines: SciPy's finite differences, and SLSQP driven by this code's
exact gradient (jitted :func:`harwing_jax.programs.flutter_value_and_grad`). Each optimum is
verified by the other side's flutter speed function, then the optima are compared.

Also the per-step cost of the warm start: :meth:`FlutterSpeed.evaluate` from the previous
step's evaluation against a cold :meth:`FlutterSpeed.__call__`, on the optimiser's own path.

:func:`optimize_row` runs this row alone::

    python -c "import jax; jax.config.update('jax_enable_x64', True); \\
        from harwing_jax.edges.benchmark_optimize import optimize_row; \\
        print(optimize_row(quick=True))"
"""

from __future__ import annotations

import dataclasses
import statistics

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .. import programs
from ..analysis.flutter import no_grad
from ..config import load_config
from ..control import scheme_named
from ..design import DesignSpace, FlutterSpeed
from ..model import assemble, compact_lag, generalized_aero, structural_model
from ..services import api
from ..services.design import optimize
from ..services.prepare import resolve_scheme, resolve_search
from ..status import Status
from . import baseline_numpy
from .benchmark_time import median_time, timed

__all__ = ["BASELINES", "SETS", "export", "optimize_row", "problem"]

SETS = ("model.n_aileron=3", "wing.aileron_stiffness=14.0")
"""The soft-aileron wing of issue 14, where the damper positions matter."""
VARIABLES = ("positions", "viscous_size")
OPTIMA_RTOL = 1e-3
"""How close the two optimisers' flutter speeds must be."""
SAME_FUNCTION_RTOL = 1e-9
"""One design's flutter speed from this code and from the baseline: the same crossing."""

BASELINES = {
    "optimize": "scipy.optimize.minimize SLSQP, finite differences, on the NumPy "
    "grid + brentq flutter speed of the exported plant (positions through the aileron shapes)",
    "optimize_exact_gradient": "scipy.optimize.minimize SLSQP driven by this code's jitted "
    "flutter_value_and_grad (a full search per evaluation)",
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


_cold = eqx.filter_jit(lambda objective, parameters: objective(parameters))
_warm = eqx.filter_jit(lambda objective, parameters, hint: objective.evaluate(parameters, hint))


@eqx.filter_jit
def _warm_accepted(objective, parameters, hint):
    # The evaluation's value is the same whichever branch ran; only the warm start's own
    # test says whether a timed warm step was a warm step and not the full search again.
    loop = programs.flutter_loop(parameters, objective.scheme)
    return objective.warm_start(no_grad(loop), hint)[2]


def _warm_steps(cfg, path, repeats):
    """Median seconds per warm evaluation and per cold search over consecutive designs of
    ``path`` (each warm-started from its predecessor's cold evaluation), and how many warm
    starts were accepted rather than falling back to the full search."""
    objective = FlutterSpeed(resolve_scheme(cfg, "passive"), resolve_search(cfg))
    base = programs.as_arrays(cfg.parameters)
    space = _space(cfg)
    params = [space.set(base, jnp.asarray(x)) for x in path]
    colds = [_cold(objective, p) for p in params]
    warm_s, cold_s, accepted = [], [], 0
    for k in range(1, len(params)):
        p, hint = params[k], colds[k - 1]
        ev = _warm(objective, p, hint)
        if int(ev.status) != Status.FOUND or int(colds[k].status) != Status.FOUND:
            raise FloatingPointError(f"benchmark: no flutter point at step {k} of the path")
        _agree("warm and cold flutter speeds", float(ev.value), float(colds[k].value), 1e-9)
        accepted += bool(_warm_accepted(objective, p, hint))
        warm_s.append(
            median_time(lambda: _warm(objective, p, hint).value.block_until_ready(), repeats)
        )
        cold_s.append(median_time(lambda: _cold(objective, p).value.block_until_ready(), repeats))
    return statistics.median(warm_s), statistics.median(cold_s), accepted, len(warm_s)


def optimize_row(quick: bool = False, progress=lambda msg: None) -> dict:
    """Times (``{"optimize": ..., "optimize_exact_gradient": ...}``, each baseline and
    harwing seconds) and the details: each optimiser's design, flutter speed as verified by
    the other side, evaluations, and the warm start's cost against a cold search."""
    repeats = 3 if quick else 9
    base_repeats = 1 if quick else 3
    cfg = problem()
    space = _space(cfg)
    x0 = _x(cfg)
    semispan, budget = float(cfg.wing.semispan), float(np.sum(cfg.dampers.viscous_size))
    lo, hi = cfg.flutter.speed_min, cfg.flutter.speed_max
    m = export(cfg)

    progress("optimize: harwing (compiling first)")
    report = optimize(cfg, starts=1)
    ours = np.concatenate([report.optimized.damper_positions_m, report.optimized.viscous_size])
    t_ours = median_time(lambda: optimize(cfg, starts=1), repeats, warm_up=False)
    _agree(
        "initial flutter speeds",
        baseline_numpy.design_flutter_speed(m, x0, lo, hi),
        report.initial.flutter_speed_m_s,
        SAME_FUNCTION_RTOL,
    )

    progress("optimize: SciPy SLSQP with finite differences")

    def fd_speed(x):
        return baseline_numpy.design_flutter_speed(m, x, lo, hi)

    (fd, fd_evals), t_fd = timed(
        lambda: baseline_numpy.design_slsqp(fd_speed, x0, semispan, budget), base_repeats
    )

    progress("optimize: SciPy SLSQP on this code's exact gradient")
    scheme, search = resolve_scheme(cfg, "passive"), resolve_search(cfg)
    parameters = programs.as_arrays(cfg.parameters)

    def exact(x):
        v, status, g = _value_and_grad(parameters, scheme, search, space, jnp.asarray(x))
        return float(v), np.asarray(g)

    exact(x0)  # compiled before any time counts, as this code's side is
    (ex, ex_evals), t_ex = timed(
        lambda: baseline_numpy.design_slsqp(exact, x0, semispan, budget, jac=True),
        base_repeats,
    )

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
    agree = all(abs(g) <= OPTIMA_RTOL for g in gaps.values())
    higher = max(optima, key=lambda k: optima[k][1])
    if not agree:
        raise AssertionError(
            "optimize: the optima differ by more than 0.1 % in flutter speed ("
            + ", ".join(f"{k} {v[1]:.6g} m/s" for k, v in optima.items())
            + f"); {higher} is higher"
        )

    progress("optimize: warm-started flutter evaluations against cold searches")
    h = report.history
    path = np.asarray(h["variables"][0])[np.asarray(h["accepted"][0], bool)]
    path = path[: 8 if quick else len(path)]
    t_warm, t_cold, accepted, pairs = _warm_steps(cfg, path, repeats)

    evaluations = report.evaluations
    return {
        "times": {
            "optimize": {"baseline": t_fd, "harwing": t_ours},
            "optimize_exact_gradient": {"baseline": t_ex, "harwing": t_ours},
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
            "optima_agree": agree,
            "higher": higher,
            "evaluations": {
                # Values and gradients, L-BFGS's line searches included; the report's designs
                # are verified after by 2 cold searches and 2 full flutter analyses.
                "harwing": evaluations,
                "harwing_verification": 4,
                "scipy_fd": fd_evals,
                "scipy_exact_gradient": ex_evals,
            },
            "scipy_status": {"fd": fd.message, "exact_gradient": ex.message},
            "scipy_iterations": {"fd": int(fd.nit), "exact_gradient": int(ex.nit)},
            "harwing_converged": report.converged,
            "harwing_stopped": report.starts[0]["stopped"],
            # Per objective evaluation, the whole call (its verification included) shared out.
            "harwing_evaluation_s": t_ours / evaluations,
            "scipy_fd_evaluation_s": t_fd / fd_evals,
            "scipy_exact_gradient_evaluation_s": t_ex / ex_evals,
            "warm_evaluation_s": t_warm,
            "cold_search_s": t_cold,
            "warm_over_cold": t_warm / t_cold,
            "warm_accepted": f"{accepted}/{pairs}",
        },
    }
