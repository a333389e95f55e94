"""The design optimiser in the design's own variables (issue 23): the active-set QP against
SciPy, the SQP against SciPy's SLSQP on this code's exact gradient, its multipliers against
the optimum's sensitivity to the budget, the edge starts on a wing whose best design sits
on an edge, the objective registry (a new objective in one class), requests checked whole
before any work, and problem (b) to 1e-4.

Every optimisation here is on the soft aileron with positions and sizes, so one compiled
design program per batch size serves them all."""

import dataclasses
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

import harwing_jax as hw
from harwing_jax.design import OptimizerSettings, begin, solve_qp
from harwing_jax.design.objectives import AbstractObjective, Evaluation
from harwing_jax.design.optimize import state_like
from harwing_jax.services.design import DesignRequest, optimize
from harwing_jax.services.design.search import problem_of
from harwing_jax.status import Status

from helpers import assert_invalid, harwing

SOFT = ["model.n_aileron=3", "wing.aileron_stiffness=14.0"]


@pytest.fixture(scope="module")
def soft():
    return hw.load_config("hu-zhou-2007", sets=SOFT)


# ------------------------------------------------------------------------- the QP


def test_active_set_qp_against_scipy_on_random_problems():
    """Random convex QPs with box rows, one budget row, rows absent and rows active at
    p = 0: the active-set solution is feasible, as low as SLSQP's at ftol 1e-14, and its
    multipliers make the KKT conditions hold."""
    rng = np.random.default_rng(1)
    solve = jax.jit(solve_qp)
    for trial in range(120):
        k = int(rng.integers(1, 7))
        m = 2 * k + 1
        a = rng.normal(size=(k, k))
        H = a @ a.T + 0.1 * np.eye(k)
        g = rng.normal(size=k) * 3
        C = np.concatenate([np.eye(k), -np.eye(k), rng.random((1, k))])
        r = np.concatenate([rng.random(k) * 2, rng.random(k) * 2, [rng.random()]])
        r[rng.random(m) < 0.3] = 0.0
        present = rng.random(m) > 0.2
        sol = solve(*map(jnp.asarray, (H, g, C, r, present)))
        p, lam = np.asarray(sol.step), np.asarray(sol.multipliers)
        rows = [i for i in range(m) if present[i]]
        ref = scipy.optimize.minimize(
            lambda p: g @ p + 0.5 * p @ H @ p,
            np.zeros(k),
            jac=lambda p: g + H @ p,
            constraints=[
                {
                    "type": "ineq",
                    "fun": lambda p, i=i: r[i] - C[i] @ p,
                    "jac": lambda p, i=i: -C[i],
                }
                for i in rows
            ],
            method="SLSQP",
            options={"ftol": 1e-14, "maxiter": 500},
        )
        assert bool(sol.converged), trial
        value = g @ p + 0.5 * p @ H @ p
        assert value <= ref.fun + 1e-9 * (1 + abs(ref.fun)), trial
        assert np.max(np.where(present, C @ p - r, -1.0)) <= 1e-12, trial
        assert np.all(lam >= 0) and np.all(lam[~present] == 0), trial
        np.testing.assert_allclose(g + H @ p + C.T @ lam, 0.0, atol=1e-10)
        np.testing.assert_allclose(lam * (r - C @ p), 0.0, atol=1e-10)


def test_the_state_placeholder_is_what_begin_returns(soft):
    """The exported program's result is rebuilt from :func:`state_like` without tracing:
    it must have begin's structure, shapes and dtypes exactly."""
    request = DesignRequest.build(soft, starts=1)
    problem = problem_of(request, request.budget)
    for method in ("sqp", "adam"):
        settings = dataclasses.replace(OptimizerSettings(), method=method, steps=7)
        shape = jax.eval_shape(lambda x: begin(problem, settings, x), jnp.zeros(4))
        like = state_like(settings, 4, 9)
        assert jax.tree.structure(like) == jax.tree.structure(shape)
        for a, b in zip(jax.tree.leaves(like), jax.tree.leaves(shape), strict=True):
            assert (np.shape(a), np.asarray(a).dtype) == (b.shape, b.dtype), method


# ------------------------------------------------------------------------ the SQP


@pytest.fixture(scope="module")
def one_start(soft):
    return optimize(soft, starts=1)


def test_one_start_reaches_the_slsqp_optimum_at_a_kkt_point(soft, one_start):
    """From the paper layout the SQP converges to the optimum SciPy's SLSQP reaches on this
    code's exact gradient (to 1e-6 in flutter speed), with the budget and the second size
    active and positive multipliers."""
    from harwing_jax.edges.benchmark.optimize import exact_gradient_slsqp

    rep = one_start
    start = rep.starts[0]
    assert start.status == Status.CONVERGED and start.kkt_residual <= 1e-6
    res, _ = exact_gradient_slsqp(soft)
    theirs = hw.flutter(_with(soft, res.x), "passive").flutter_speed_m_s
    assert rep.optimized.flutter_speed_m_s == pytest.approx(theirs, rel=1e-6)
    assert rep.optimized.flutter_speed_m_s >= theirs * (1 - 1e-9)
    budget_row = "sum of dampers.viscous_size <= budget"
    assert start.multipliers[budget_row] > 0
    assert sum(rep.optimized.viscous_size) == pytest.approx(rep.budget, rel=1e-12)


def _with(cfg, x):
    x = np.asarray(x, float)
    d = dataclasses.replace(cfg.dampers, positions=x[:2].copy(), viscous_size=x[2:].copy())
    return dataclasses.replace(cfg, dampers=d)


def test_the_budget_multiplier_is_the_optimum_s_sensitivity_to_the_budget(soft, one_start):
    """lambda = dU*/dB: the optimum re-found at B (1 +- 1e-3) from the optimum, central
    difference of the optimal flutter speeds."""
    rep = one_start
    lam = rep.starts[0].multipliers["sum of dampers.viscous_size <= budget"]
    at = _with(soft, rep.optimized.damper_positions_m + rep.optimized.viscous_size)
    B, h = rep.budget, 1e-3 * rep.budget
    up = optimize(at, starts=1, budget=B + h).optimized.flutter_speed_m_s
    down = optimize(at, starts=1, budget=B - h).optimized.flutter_speed_m_s
    assert lam == pytest.approx((up - down) / (2 * h), rel=1e-3)


def test_an_edge_start_finds_the_small_damper_at_a_span_end():
    """On the k_beta = 31.1 N m^2 wing the Latin hypercube's starts all end in one local
    optimum; the better design has a small damper at a span end, which an edge start (or
    the polish) finds."""
    cfg = hw.load_config("hu-zhou-2007", sets=["model.n_aileron=3", "wing.aileron_stiffness=31.1"])
    rep = optimize(cfg)
    spread = [s for s in rep.starts if s.kind in ("configured", "latin hypercube")]
    best_spread = max(s.best.objective or -np.inf for s in spread)
    winner = rep.winner
    assert not winner.kind.startswith(("configured", "latin"))
    assert rep.optimized.flutter_speed_m_s > best_spread + 1e-3
    y, c = np.asarray(rep.optimized.damper_positions_m), np.asarray(rep.optimized.viscous_size)
    small = int(np.argmin(c))
    assert 0 < c[small] < 0.05 * rep.budget
    assert min(y[small], cfg.wing.semispan - y[small]) <= 1e-9


# --------------------------------------------------------- a new objective in one class


class TipSizeShare(AbstractObjective):
    """A toy objective: the size of the tip-most damper (maximised), whose optimum puts
    the whole budget there."""

    scheme: object

    name: ClassVar[str] = "tip-share"
    unit: ClassVar[str] = "N m s/rad"
    maximise: ClassVar[bool] = True
    variables: ClassVar[tuple[str, ...]] = ("viscous_size",)
    default_variables: ClassVar[tuple[str, ...]] = ("viscous_size",)
    default_starts: ClassVar[int] = 1

    @classmethod
    def build(cls, scheme, search, speed):
        return cls(scheme)

    def __call__(self, parameters):
        d = parameters.dampers
        nan = jnp.full((), jnp.nan)
        return Evaluation(d.viscous_size[-1], jnp.asarray(Status.FOUND), nan, nan)


def test_a_new_objective_is_one_class(soft):
    rep = optimize(soft, objective=TipSizeShare)
    assert rep.objective == "tip-share" and rep.variables == ("viscous_size",)
    assert rep.optimized.objective == pytest.approx(rep.budget, rel=1e-12)
    assert rep.optimized.viscous_size[0] == pytest.approx(0.0, abs=1e-12 * rep.budget)
    assert rep.converged


# ------------------------------------------------------------ requests, checked whole


def test_the_python_api_takes_the_objective_s_defaults(soft):
    req = DesignRequest.build(soft, objective="time-energy")
    assert (req.control, req.variables, req.method) == (
        "clipped",
        ("positions", "lever_arm"),
        "adam",
    )
    assert (req.starts, req.steps) == (2, 25)
    assert req.speed == pytest.approx(1.1 * hw.flutter(soft, "none").flutter_speed_m_s)
    assert hw.optimize is optimize


def test_the_default_preset_optimises_the_sizes_and_says_why(soft):
    cfg = hw.load_config("hu-zhou-2007")
    req = DesignRequest.build(cfg)
    assert req.variables == ("viscous_size",)
    assert "positions left out" in req.notes[0] and "model.n_aileron = 1" in req.notes[0]
    with pytest.raises(ValueError, match="positions cannot change anything"):
        DesignRequest.build(cfg, variables="positions")


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"variables": "positions", "budget": 1.0}, "budget: it bounds the total viscous size"),
        ({"variables": ""}, "variables: (none) is invalid"),
        ({"speed": 12.0}, "speed: the flutter-speed objective takes no speed"),
        ({"objective": "margin", "speed": 1e6}, "must lie in (0.5, 40] m/s"),
        ({"objective": "margin", "speed": 0.4}, "must lie in (0.5, 40] m/s"),
        ({"target_speed": 18.0, "budget": 5.0}, "give --target-speed or --budget, not both"),
        ({"target_speed": 1e300}, "target_speed = 1e+300 is invalid"),
        ({"budget": float("inf")}, "budget = inf is invalid"),
        ({"method": "lbfgs"}, "method: 'lbfgs' (unknown) is invalid"),
        ({"objective": "time-energy", "method": "sqp"}, "allowed: adam"),
        ({"control": "clipped"}, "control: the flutter-speed objective closes the loop"),
        ({"starts": 0}, "starts = 0 is invalid"),
        ({"seed": -1}, "seed = -1 is invalid"),
    ],
)
def test_bad_requests_are_refused_naming_the_argument(soft, kwargs, needle):
    with pytest.raises(ValueError) as info:
        DesignRequest.build(soft, **kwargs)
    assert needle in str(info.value)


def test_memory_is_checked_before_any_work(soft, monkeypatch):
    monkeypatch.setenv("HARWING_MEMORY_LIMIT_GB", "1e-9")
    run = harwing("optimize", *sum((["--set", s] for s in SOFT), []))
    assert_invalid(run, "HARWING_MEMORY_LIMIT_GB")
    assert "starts stopped" not in run.err


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["--objective", "margin", "--speed", "1e6"], ["--speed", "(0.5, 40] m/s"]),
        (["--variables", "positions", "--budget", "1"], ["budget (--budget)"]),
        (["--variables", ""], ["variables (--variables)"]),
        (["--starts", "2", "--starts", "3"], ["--starts given twice"]),
    ],
)
def test_cli_refusals_are_one_line(argv, needles):
    assert_invalid(harwing("optimize", *sum((["--set", s] for s in SOFT), []), *argv), *needles)


def test_help_describes_the_default_optimiser():
    run = harwing("optimize", "--help")
    assert run.code == 0 and "An active-set SQP" in run.out and "Projected Adam" not in run.out


def test_a_target_below_the_bare_wing_s_flutter_speed_needs_no_damper():
    result = harwing("optimize", "--target-speed", "9", "--json")
    assert result.code == 0, result
    out = result.json
    assert out["budget"] == 0.0 and out["optimized"]["viscous_size"] == [0.0, 0.0]
    assert out["optimized"]["flutter_speed_m_s"] >= 9.0
    assert any("no damper needed" in n for n in out["notes"])


def test_a_huge_budget_starts_from_the_configured_design(soft):
    rep = optimize(soft, starts=1, budget=1e20)
    assert rep.initial.objective == pytest.approx(12.9587, abs=1e-3)
    assert rep.optimized.objective >= rep.initial.objective
    assert rep.starts[0].status in (Status.CONVERGED, Status.NO_DESCENT, Status.STEP_LIMIT)


def test_problem_b_closes_the_least_budget_to_1e4(soft):
    """The least total size with no flutter below 17.65 m/s: the reported design reaches
    it, and a trial within 2e-4 below the reported budget did not."""
    target = 17.65
    rep = optimize(soft, starts=1, target_speed=target)
    assert rep.optimized.flutter_speed_m_s >= target
    assert sum(rep.optimized.viscous_size) <= rep.budget * (1 + 1e-12)
    below = [b for b, u in rep.budget_trials if b < rep.budget and not u >= target]
    assert below and max(below) >= rep.budget * (1 - 2e-4)


# ----------------------------------------------------------------------- integrator


def test_one_integrator_sets_the_gradient_mode():
    import diffrax

    from harwing_jax.design import TimeEnergySettings
    from harwing_jax.simulate import Integrator

    assert TimeEnergySettings().mode == "forward"
    reverse = Integrator(adjoint=diffrax.RecursiveCheckpointAdjoint(checkpoints=64))
    assert TimeEnergySettings(integrator=reverse).mode == "reverse"
    scheme = hw.scheme_named("clipped")
    objective = hw.design.TimeEnergy(
        scheme, jnp.asarray(12.0), TimeEnergySettings(integrator=reverse)
    )
    assert objective.gradient_mode == "reverse"
    assert isinstance(Integrator(rtol=1e-6, atol=1e-9).controller(), diffrax.PIDController)
    assert eqx.tree_equal(Integrator(), Integrator())
