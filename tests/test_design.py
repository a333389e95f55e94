"""The damper design layer: objectives and their gradients (finite differences, SciPy),
the feasible set and its projections, the optimiser (improves, stays feasible, agrees with
a brute-force grid, stays at an optimum) and ``harwing optimize``.

One configuration throughout (the soft, flexible aileron of issue 14, where positions
matter), so that the compiled programs are shared by every test of this module."""

import dataclasses
import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

import harwing_jax as hw
from harwing_jax import programs
from harwing_jax.control import scheme_named
from harwing_jax.design import (
    DesignSpace,
    FlutterMargin,
    FlutterSpeed,
    LyapunovEnergy,
    project_budget,
)
from harwing_jax.design.objectives import equal_energy_covariance
from harwing_jax.services.design import optimize
from harwing_jax.status import Status

from helpers import assert_invalid, harwing, harwing_ok

SOFT = ["model.n_aileron=3", "wing.aileron_stiffness=14.0"]
DESIGN = np.array([2.9, 3.7, 3.0, 5.0])
"""Positions (m) and sizes (N m s/rad) away from a switch of the critical branch."""


@pytest.fixture(scope="module")
def soft():
    return hw.load_config("hu-zhou-2007", sets=SOFT)


@pytest.fixture(scope="module")
def parameters(soft):
    return programs.as_arrays(soft.parameters)


@pytest.fixture(scope="module")
def space(soft):
    return DesignSpace(
        ("positions", "viscous_size"),
        2,
        jnp.asarray(soft.wing.semispan),
        jnp.asarray(float(np.sum(soft.dampers.viscous_size))),
        jnp.array([0.02, 2.0]),
    )


PASSIVE = scheme_named("passive")
SEARCH = programs.SearchRange(np.float64(0.5), np.float64(40.0), 20)


@eqx.filter_jit
def _value_and_grad(objective, space, parameters, x):
    def f(x):
        return objective(space.set(parameters, x)).value

    return jax.value_and_grad(f)(x)


@eqx.filter_jit
def _values(objective, space, parameters, xs):
    return jax.lax.map(lambda x: objective(space.set(parameters, x)).value, xs)


def _central(objective, space, parameters, x, h):
    """Central differences of every variable, one program for all 2k points."""
    k = x.shape[0]
    steps = np.eye(k) * h
    points = np.concatenate([x + steps, x - steps])
    values = np.asarray(_values(objective, space, parameters, jnp.asarray(points)))
    return (values[:k] - values[k:]) / (2 * h)


# ------------------------------------------------------------------------- feasible set


def test_budget_projection_is_the_nearest_feasible_point():
    rng = np.random.default_rng(3)
    for _ in range(40):
        c = rng.normal(2.0, 4.0, size=3)
        budget = rng.uniform(0.5, 10.0)
        p = np.asarray(project_budget(jnp.asarray(c), jnp.asarray(budget)))
        assert np.all(p >= 0) and p.sum() <= budget * (1 + 1e-12)
        ref = scipy.optimize.minimize(
            lambda z: np.sum((z - c) ** 2),
            np.full(3, budget / 6),
            jac=lambda z: 2 * (z - c),
            bounds=[(0, None)] * 3,
            constraints=[{"type": "ineq", "fun": lambda z: budget - z.sum()}],
            method="SLSQP",
            options={"ftol": 1e-14},
        )
        np.testing.assert_allclose(p, ref.x, atol=1e-6)


def test_projection_keeps_bounds_and_budget_to_1e12(space):
    rng = np.random.default_rng(4)
    xs = rng.normal(0.0, 10.0, size=(200, 4))
    for x in xs:
        p = np.asarray(space.project(jnp.asarray(x)))
        assert np.all(p[:2] >= 0) and np.all(p[:2] <= float(space.semispan))
        assert np.all(p[2:] >= 0)
        assert p[2:].sum() <= float(space.budget) * (1 + 1e-12)
        np.testing.assert_allclose(np.asarray(space.project(jnp.asarray(p))), p, atol=1e-14)


def test_unknown_variables_are_refused(space):
    with pytest.raises(ValueError, match="variables: .*invalid"):
        DesignSpace(("position",), 2, space.semispan, space.budget, space.lever_bounds)


# ------------------------------------------------------------------------ objectives


def test_flutter_speed_gradient_matches_central_differences(space, parameters):
    obj = FlutterSpeed(PASSIVE, SEARCH)
    U, g = _value_and_grad(obj, space, parameters, jnp.asarray(DESIGN))
    fd = _central(obj, space, parameters, DESIGN, 1e-6)
    assert 12.0 < float(U) < 20.0
    np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-6, atol=1e-6 * float(U))


def test_warm_start_gives_the_cold_point_and_gradient(space, parameters):
    obj = FlutterSpeed(PASSIVE, SEARCH)
    x0 = jnp.asarray(DESIGN)
    hint = eqx.filter_jit(lambda o, p: o(p))(obj, space.set(parameters, x0))
    x1 = x0 + jnp.array([0.02, -0.03, 0.1, -0.1])

    @eqx.filter_jit
    def warm(obj, parameters, x, hint):
        def f(x):
            ev = obj.evaluate(space.set(parameters, x), hint)
            return ev.value, ev

        return jax.value_and_grad(f, has_aux=True)(x)

    (U_warm, ev), g_warm = warm(obj, parameters, x1, hint)
    U_cold, g_cold = _value_and_grad(obj, space, parameters, x1)
    assert int(ev.status) == Status.FOUND
    assert float(U_warm) == pytest.approx(float(U_cold), rel=1e-10)
    np.testing.assert_allclose(np.asarray(g_warm), np.asarray(g_cold), rtol=1e-7)


def test_margin_gradient_and_meaning(space, parameters, soft):
    U_f = hw.flutter(soft, "passive").flutter_speed_m_s
    below = FlutterMargin(PASSIVE, jnp.asarray(0.5), jnp.asarray(0.9 * U_f), jnp.asarray(200.0))
    above = FlutterMargin(PASSIVE, jnp.asarray(0.5), jnp.asarray(1.1 * U_f), jnp.asarray(200.0))
    x = space.get(parameters)
    m_below, g = _value_and_grad(below, space, parameters, x)
    m_above, _ = _value_and_grad(above, space, parameters, x)
    # A lower bound of the least damping ratio: positive with no flutter on the grid,
    # negative once the grid passes the flutter speed.
    assert float(m_below) > 0 > float(m_above)
    fd = _central(below, space, parameters, np.asarray(x), 1e-6)
    np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-6, atol=1e-8)


def test_lyapunov_energy_against_scipy_and_finite_differences(space, parameters):
    obj = LyapunovEnergy(PASSIVE, jnp.asarray(11.0))
    x = jnp.asarray(DESIGN)
    J, g = _value_and_grad(obj, space, parameters, x)
    loop = programs.flutter_loop(space.set(parameters, x), PASSIVE)
    A = np.asarray(loop.state_matrix(jnp.asarray(11.0)))
    W = np.asarray(loop.plant.structural_energy_weight())
    X0 = np.asarray(equal_energy_covariance(loop.plant, 0))
    P = scipy.linalg.solve_continuous_lyapunov(A.T, -W)
    assert float(J) == pytest.approx(np.trace(P @ X0) / np.trace(W @ X0), rel=1e-10)
    fd = _central(obj, space, parameters, DESIGN, 1e-5)
    np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-7, atol=1e-9 * float(J))


def test_lyapunov_energy_of_an_unstable_loop_is_a_status(space, parameters):
    obj = LyapunovEnergy(PASSIVE, jnp.asarray(30.0))  # far above every flutter speed here
    ev = eqx.filter_jit(lambda o, p: o(p))(obj, space.set(parameters, jnp.asarray(DESIGN)))
    assert int(ev.status) == Status.UNSTABLE_AT_MIN and np.isinf(float(ev.value))


# ------------------------------------------------------------------------- optimiser


STARTS, STEPS = 8, 100  # the defaults of optimize and of harwing optimize
"""One shape of start batch and one step count for every run here: one compiled program."""


@pytest.fixture(scope="module")
def optimised(soft):
    return optimize(soft, starts=STARTS, steps=STEPS)


def test_optimiser_improves_the_paper_design_and_stays_feasible(optimised, space):
    rep = optimised
    assert rep.initial.flutter_speed_m_s == pytest.approx(12.9587, abs=1e-3)
    assert rep.optimized.flutter_speed_m_s > rep.initial.flutter_speed_m_s + 4.0
    # The reported objective is the verified, cold flutter speed of the reported design.
    assert rep.optimized.objective == pytest.approx(rep.optimized.flutter_speed_m_s, rel=1e-12)
    xs = rep.history.variables.reshape(-1, 4)
    xs = xs[np.all(np.isfinite(xs), axis=1)]
    for x in xs:
        assert bool(space.feasible(jnp.asarray(x), 1e-12)), x
    assert sum(rep.optimized.viscous_size) <= rep.budget * (1 + 1e-12)


def test_the_optimum_agrees_with_a_brute_force_grid(optimised, space, parameters):
    """Two grids of the same problem: the whole budget on one station y (41 stations), and
    the budget split evenly over (y1, y2) (9 x 9). No grid design beats the optimiser's, and
    the best of the first, refined by golden section, is the optimiser's to 1e-4."""
    B = float(space.budget)
    obj = FlutterSpeed(PASSIVE, SEARCH)
    y = np.linspace(0.0, float(space.semispan), 41)
    single = np.column_stack([np.zeros_like(y), y, np.zeros_like(y), np.full_like(y, B)])
    g = np.linspace(0.0, float(space.semispan), 9)
    y1, y2 = (a.ravel() for a in np.meshgrid(g, g))
    even = np.column_stack([y1, y2, np.full_like(y1, B / 2), np.full_like(y1, B / 2)])
    values = np.asarray(_values(obj, space, parameters, jnp.asarray(np.vstack([single, even]))))
    best = optimised.optimized.flutter_speed_m_s
    assert np.nanmax(values) <= best + 1e-9
    k = int(np.nanargmax(values[: y.size]))

    def at(yy):
        x = np.array([[0.0, yy, 0.0, B]])
        return float(np.asarray(_values(obj, space, parameters, jnp.asarray(x)))[0])

    top = scipy.optimize.minimize_scalar(
        lambda yy: -at(yy),
        bounds=(y[max(k - 1, 0)], y[min(k + 1, y.size - 1)]),
        method="bounded",
        options={"xatol": 1e-5},
    )
    assert best == pytest.approx(-top.fun, rel=1e-4)


def test_a_design_at_the_optimum_stays_put(optimised, soft):
    best = optimised.optimized
    d = dataclasses.replace(
        soft.dampers,
        positions=np.asarray(best.damper_positions_m),
        viscous_size=np.asarray(best.viscous_size),
    )
    again = optimize(dataclasses.replace(soft, dampers=d), starts=STARTS, steps=STEPS)
    start = again.starts[0]  # the configured design, here the optimum
    assert start.kind == "configured" and start.status == Status.CONVERGED
    # The SQP works in the design's own variables: a start on the optimum is a KKT point
    # at once and stays there.
    assert start.steps <= 2
    assert start.best.flutter_speed_m_s == pytest.approx(best.flutter_speed_m_s, rel=1e-9)
    np.testing.assert_allclose(start.best.damper_positions_m, best.damper_positions_m, atol=1e-6)


# ----------------------------------------------------------------------- command line


def test_optimize_command_end_to_end(tmp_path):
    out = tmp_path / "opt"
    sets = sum((["--set", s] for s in SOFT), [])
    result = harwing_ok(
        "optimize",
        *sets,
        "--starts",
        str(STARTS),
        "--steps",
        str(STEPS),
        "--json",
        "--out",
        str(out),
    )
    for key in ("initial", "optimized", "budget", "converged", "steps", "starts"):
        assert key in result, key
    assert result["optimized"]["flutter_speed_m_s"] > result["initial"]["flutter_speed_m_s"]
    kinds = [s["kind"] for s in result["starts"]]
    assert kinds[0] == "configured" and kinds.count("latin hypercube") == STARTS - 1
    assert any(k.startswith("edge: ") for k in kinds)
    assert result["method"] == "sqp" and result["converged"]
    assert {"optimize_history.png", "damper_layout.png", "objective_map.png"} <= set(
        result["figures"]
    )
    saved = json.loads((out / "result.json").read_text())
    assert saved["optimized"] == result["optimized"]
    with np.load(out / "arrays.npz") as arrays:
        assert arrays["history_objective"].shape == (len(kinds), STEPS + 1)


def test_positions_with_a_rigid_aileron_exit_2_with_one_line():
    run = harwing("optimize", "--set", "model.n_aileron=1", "--variables", "positions")
    assert_invalid(run, "positions cannot change anything with model.n_aileron = 1")


def test_a_first_try_with_no_options_runs_the_sizes_and_says_so():
    run = harwing("optimize", "--json")
    assert run.code == 0, run
    assert run.json["variables"] == ["viscous_size"]
    assert "positions left out" in run.json["notes"][0]
    assert "positions left out" in run.err


def test_reproduce_design_section(soft, tmp_path):
    from harwing_jax.edges.report import design

    cfg = hw.load_config("hu-zhou-2007")
    result, figures, text, arrays = design.stage_design(cfg, tmp_path, None)
    assert result["optimized"]["flutter_speed_m_s"] > result["initial"]["flutter_speed_m_s"]
    assert "## Optimised design" in text and "| optimised |" in text
    assert {f.name for f in figures} == {
        "optimize_history.png",
        "damper_layout.png",
        "objective_map.png",
    }
    # arrays.npz holds what the figures draw: the history per start, the objective map
    starts = len(result["starts"])
    assert arrays["design_history_objective"].shape[0] == starts
    history = arrays["design_history_objective"]
    assert arrays["design_history_kkt_residual"].shape == history.shape
    n1, n2 = arrays["design_map_y1_m"].size, arrays["design_map_y2_m"].size
    assert arrays["design_map_objective"].shape == (n1, n2)


@pytest.mark.parametrize("smooth", [False, True])
def test_least_budget_brackets_and_closes_a_known_threshold(smooth):
    """Problem (b)'s outer loop on stand-ins whose best flutter speed reaches the target
    at a budget of exactly 21.7: a jump (regula falsi must fall back to bisection) and a
    smooth rise (Illinois converges fast). Doubling from 5 brackets it, the bracket closes
    to BUDGET_RTOL, and every trial is recorded once."""
    from harwing_jax.services.design import BUDGET_RTOL, least_budget

    def best_speed(b):
        if smooth:
            return 18.0 + 2.0 * np.tanh((b - 21.7) / 10.0), b
        return (20.0 if b >= 21.7 else 15.0), b

    found, trials, budget = least_budget(best_speed, 12.0, 5.0, 18.0)
    assert 21.7 <= budget <= 21.7 * (1 + BUDGET_RTOL)
    assert found == budget
    tried = [t[0] for t in trials]
    assert tried[:5] == [0.0, 5.0, 10.0, 20.0, 40.0] and len(set(tried)) == len(tried)
    assert len(tried) <= (12 if smooth else 25)


def test_least_budget_is_zero_where_the_bare_wing_reaches_the_target():
    from harwing_jax.services.design import least_budget

    found, trials, budget = least_budget(lambda b: (30.0, b), 18.5, 5.0, 18.0)
    assert found is None and budget == 0.0 and trials == [[0.0, 18.5]]
