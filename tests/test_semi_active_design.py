"""The semi-active-speed objective: dampers placed for the MR wing's hard-law boundary.

One small search through the command line (soft aileron, 2 s runs, a 3 x 3 landscape, two
starts, two iterations) checked against boundaries computed independently, layout by
layout, by the semi-active bisection; the compass search's rules on their own; and the
requests it refuses, before any run."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from harwing_jax.config import load_config
from harwing_jax.design.semi_active import (
    INITIAL_STEP,
    SMALLEST_STEP,
    PatternStart,
    advance_start,
    polls,
)
from harwing_jax.services.design import optimize, semi_active_design
from harwing_jax.services.timedomain import BISECTION_TOLERANCE, semi_active_flutter

from helpers import assert_invalid, assert_png, harwing

SOFT = ["model.n_aileron=3", "wing.aileron_stiffness=14", "simulation.duration=2"]


def _sets(*extra):
    return [a for s in (*SOFT, *extra) for a in ("--set", s)]


@pytest.fixture(scope="module")
def search(tmp_path_factory):
    out = tmp_path_factory.mktemp("semi_active")
    run = harwing(
        "optimize", "--objective", "semi-active-speed", *_sets(), "--landscape", "3",
        "--starts", "2", "--steps", "2", "--out", str(out), "--json",
    )  # fmt: skip
    assert run.code == 0, run
    return run, out


def _layout(positions, lever):
    cfg = load_config(sets=SOFT)
    d = dataclasses.replace(
        cfg.dampers, positions=tuple(float(p) for p in positions), lever_arm=float(lever)
    )
    return dataclasses.replace(cfg, dampers=d)


def _bisected(result, positions, lever):
    speeds = result["speeds_m_s"]
    rep = semi_active_flutter(
        _layout(positions, lever), "mr-on", speed_min=speeds[0], speed_max=speeds[-1],
        n_grid=len(speeds),
    )  # fmt: skip
    return rep.flutter_speed_m_s if rep.found else None


def test_the_search_beats_the_brute_force_grid_and_reports_its_own_bisection(search):
    run, out = search
    result = run.json
    assert result["objective"] == "semi-active-speed" and result["control"] == "mr-on"
    land = result["landscape"]
    cells = np.array([[np.nan if v is None else v for v in row] for row in land["boundary_m_s"]])
    assert cells.shape == (3, 3)
    np.testing.assert_array_equal(cells, cells.T)  # the dampers are alike
    best = result["optimized"]
    # the optimum is at least the best cell of the brute-force grid it started from
    assert best["boundary_m_s"] >= np.nanmax(cells) - 1e-12
    # and at least the paper layout, which is always a start
    assert best["boundary_m_s"] >= result["paper"]["boundary_m_s"] - 1e-12
    # the reported boundary is the semi-active bisection of that design, independently
    alone = _bisected(result, best["damper_positions_m"], best["lever_arm_m"])
    assert alone is not None
    assert abs(alone - best["boundary_m_s"]) <= BISECTION_TOLERANCE
    assert result["verified"] is True
    assert abs(best["bisection_m_s"] - alone) < 1e-9
    # every move of every start raised its boundary by more than the tolerance
    for start in result["starts"]:
        values = [p["boundary_m_s"] for p in start["path"]]
        assert all(b > a + BISECTION_TOLERANCE for a, b in zip(values, values[1:]))
        lever = [p["lever_arm_m"] for p in start["path"]]
        assert all(0.1 <= r <= 0.3 for r in lever)


def test_landscape_cells_are_the_bisections_of_their_layouts(search):
    """Two cells, one off the diagonal, each against its own bisection."""
    result = search[0].json
    land = result["landscape"]
    y = land["y_m"]
    for i, j in ((0, 2), (1, 1)):
        alone = _bisected(result, (y[i], y[j]), land["lever_arm_m"])
        cell = land["boundary_m_s"][i][j]
        if land["outcome"][i][j] == "found":
            assert alone is not None and abs(alone - cell) <= BISECTION_TOLERANCE, (i, j)
        else:
            assert alone is None, (i, j, land["outcome"][i][j])


def test_robustness_and_outputs(search):
    run, out = search
    result = run.json
    rob = result["robustness"]
    assert rob["sizes"] == [3.0, 10.0, 20.0]
    assert rob["other_initial_mode"] == "at-speed"
    for name in ("paper", "optimized"):
        assert len(rob["boundary_m_s"][name]) == 3
        assert name in rob["other_mode_boundary_m_s"]
    assert rob["verdict"]
    # the size searched is one of the robustness sizes: the same boundary, the same runs
    k = rob["sizes"].index(10.0)
    b = rob["boundary_m_s"]["optimized"][k]
    assert b is not None and abs(b - result["optimized"]["boundary_m_s"]) <= BISECTION_TOLERANCE
    on_disk = json.loads((out / "result.json").read_text())
    assert on_disk["optimized"] == result["optimized"]
    assert_png(out / "semi_active_landscape.png")
    assert_png(out / "semi_active_robustness.png")
    arrays = np.load(out / "arrays.npz")
    assert arrays["landscape_boundary_m_s"].shape == (3, 3)
    assert any("semi-active-speed: iteration 1" in line for line in run.err_lines)
    assert any("-> optimised" in line for line in run.err_lines)


def test_compass_polls_stay_in_the_box_and_halve_on_failure():
    s = PatternStart(x=np.array([0.0, 0.5, 1.0]), value=10.0, step=INITIAL_STEP)
    p = polls(s)
    assert p.shape == (4, 3)  # the clip returns 2 of the 6 onto the incumbent
    assert np.all((p >= 0) & (p <= 1))
    worse = advance_start(s, p, np.full(4, 10.0 + BISECTION_TOLERANCE / 2), BISECTION_TOLERANCE)
    assert worse.step == INITIAL_STEP / 2 and not worse.done and worse.moves == 0
    better = advance_start(s, p, np.array([9.0, 12.0, np.nan, 11.0]), BISECTION_TOLERANCE)
    np.testing.assert_array_equal(better.x, p[1])
    assert better.value == 12.0 and better.step == INITIAL_STEP and better.moves == 1
    small = dataclasses.replace(s, step=SMALLEST_STEP)
    assert advance_start(small, p, np.zeros(4), BISECTION_TOLERANCE).done


@pytest.mark.parametrize(
    ("kwargs", "sets", "words"),
    [
        (dict(control="passive"), SOFT, "control"),
        (dict(control="lqg"), SOFT, "nonlinear scheme"),
        ({}, ["simulation.duration=2"], "model.n_aileron"),
        (dict(position_bounds=(0.0, 4.5)), SOFT, "position_bounds"),
        (dict(position_bounds=(-0.5, 3.0)), SOFT, "position_bounds"),
        (dict(position_bounds=(3.0, 1.0)), SOFT, "lowest < highest"),
        (dict(lever_bounds=(0.0, 0.3)), SOFT, "lever_bounds"),
        (dict(variables="viscous_size"), SOFT, "variables"),
        (dict(starts=0), SOFT, "starts"),
        (dict(landscape=1), SOFT, "landscape"),
    ],
    ids=["passive", "lqg", "rigid aileron", "beyond the tip", "before the root", "reversed",
         "no lever arm", "sizes", "no start", "one-point landscape"],
)  # fmt: skip
def test_requests_it_cannot_serve_are_refused(kwargs, sets, words):
    with pytest.raises(ValueError) as e:
        semi_active_design(load_config(sets=sets), **kwargs)
    assert words in str(e.value)


def test_optimize_hands_it_over_and_refuses_what_it_has_no_use_for():
    cfg = load_config(sets=SOFT)
    with pytest.raises(ValueError, match="budget"):
        optimize(cfg, objective="semi-active-speed", budget=3.0)
    with pytest.raises(ValueError, match="method"):
        optimize(cfg, objective="semi-active-speed", method="sqp")


@pytest.mark.parametrize(
    ("flags", "words"),
    [
        (["--objective", "semi-active-speed", "--budget", "3"], "--budget"),
        (["--objective", "semi-active-speed", "--method", "adam"], "--method"),
        (["--lever-bounds", "0.1", "0.3"], "semi-active-speed"),
        (["--objective", "semi-active-speed", "--control", "passive"], "nonlinear scheme"),
    ],
    ids=["budget", "method", "bounds for a gradient objective", "passive"],
)
def test_the_command_line_refuses_in_one_line(flags, words):
    assert_invalid(harwing("optimize", *flags, *_sets()), words)
