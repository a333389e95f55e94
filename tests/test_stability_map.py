"""The initial condition as a setting, the growth of every run (diverged ones included), and
the stability map over (speed, initial amplitude) (docs/conventions.md §8).

Independent computations: NumPy's eigenvalues of the same state matrix for the growth rate
and the eigenvector readings; the semi-active bisection of :mod:`.timedomain` for the map's
boundary; the linear flutter search for the uncontrolled map. Runs are short or few, and the
map uses a chunk of 8 runs (shared with the semi-active search's grid), so that the
file stays cheap.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from harwing_jax import presets, programs
from harwing_jax.config import load_config
from harwing_jax.edges.figures.time_histories import computed
from harwing_jax.services import api, timedomain
from harwing_jax.services.describing import describing_boundary
from harwing_jax.services.initial_condition import initial_condition
from harwing_jax.services.stability_map import stability_map

from helpers import assert_invalid, assert_png, harwing, harwing_ok

TOL = timedomain.BISECTION_TOLERANCE


def _cfg(mode="at-flutter-speed", **simulation):
    cfg = presets.hu_zhou_2007()
    sim = dataclasses.replace(cfg.simulation, initial_mode=mode, **simulation)
    return dataclasses.replace(cfg, simulation=sim)


def _state_matrix(cfg, speed):
    plant = programs.uncontrolled_plant(programs.as_arrays(cfg.parameters))
    return plant, np.asarray(plant.state_matrix(speed))


def _critical(A):
    lam = np.linalg.eigvals(A)
    lam = lam[np.abs(lam.imag) > 1e-9 * np.abs(lam)]
    return lam[np.argmax(lam.real)]


# --------------------------------------------------------------- the initial condition


@pytest.mark.parametrize("mode", ["at-flutter-speed", "at-speed"])
@pytest.mark.parametrize("by", ["aileron", "energy"])
def test_each_reading_has_its_defining_property(mode, by):
    sizes = {"aileron": dict(initial_aileron_deg=7.0), "energy": dict(initial_energy=2.5)}
    cfg = _cfg(mode, **sizes[by])
    initial = initial_condition(cfg)
    speeds = np.array([11.0, 17.0])
    x0, e0 = initial.states(speeds)
    plant, _ = _state_matrix(cfg, 1.0)
    W = np.asarray(plant.structural_energy_weight())
    tip = x0[:, plant.q] @ np.asarray(plant.tip_aileron)
    energy = 0.5 * np.einsum("ni,ij,nj->n", x0, W, x0)
    np.testing.assert_allclose(e0, energy, rtol=1e-12)
    if by == "aileron":
        np.testing.assert_allclose(tip, np.deg2rad(7.0), rtol=1e-12)
    else:
        np.testing.assert_allclose(energy, 2.5, rtol=1e-12)
        assert np.all(tip > 0)  # phased so that the tip aileron starts positive
    # Each state lies in the real invariant plane of its critical pair: that of the
    # simulated speed (at-speed) or of the uncontrolled flutter speed (the same state).
    at = speeds if mode == "at-speed" else [initial.reference_m_s] * 2
    for x, u in zip(x0, at, strict=True):
        A = _state_matrix(cfg, u)[1]
        lam = _critical(A)
        r = A @ (A @ x) - 2 * lam.real * (A @ x) + abs(lam) ** 2 * x
        assert np.linalg.norm(r) < 1e-9 * abs(lam) ** 2 * np.linalg.norm(x)
    if mode == "at-flutter-speed":
        np.testing.assert_array_equal(x0[0], x0[1])
    else:
        assert not np.allclose(x0[0], x0[1], rtol=1e-3)


def test_an_unresolvable_energy_is_refused():
    cfg = _cfg(initial_energy=1e-30)
    with pytest.raises(
        ValueError, match=r"simulation.initial_energy = 1e-30 .*initial_energy\| >"
    ):
        initial_condition(cfg).states([12.0])


# --------------------------------------------------------------- growth of every run


@pytest.fixture(scope="module")
def uncontrolled_runs():
    cfg = _cfg("at-speed")
    return cfg, {u: timedomain.simulate(cfg, u, "none") for u in (11.0, 14.0)}


def test_growth_of_an_uncontrolled_run_is_twice_the_real_part(uncontrolled_runs):
    cfg, runs = uncontrolled_runs
    for u, rep in runs.items():
        expected = 2 * _critical(_state_matrix(cfg, u)[1]).real
        assert abs(rep.growth_rate_per_s - expected) < 0.02 * abs(expected), (u, rep)
    assert runs[14.0].diverged and runs[14.0].verdict == "diverged"
    assert not runs[11.0].diverged and runs[11.0].verdict == "decaying"


def test_a_diverged_run_is_measured_and_drawn_up_to_its_stop(uncontrolled_runs):
    _, runs = uncontrolled_runs
    rep = runs[14.0]
    h = rep.history
    stop = int(h.diverged_segment)
    start, end = rep.growth_window_s
    assert end == pytest.approx(float(h.t[stop])) and end < float(h.t[-1])
    assert start == pytest.approx(float(h.t[(stop + 1) // 2]))
    assert computed(h) == stop + 1 < h.t.shape[0]
    assert json.dumps(rep.to_dict())  # a finite rate, valid JSON
    assert rep.initial_energy_j > 0 and rep.initial_aileron_deg == pytest.approx(10.0)


# --------------------------------------------------------------- the map


MAP_AMPLITUDES = [10.0, 45.0]
CHUNK = 8  # the 2 x 4 grid in one call, shared with the semi-active search's 8-speed grid


@pytest.fixture(scope="module")
def mr_off_map():
    cfg = presets.hu_zhou_2007()
    speeds = np.linspace(11.0, 23.0, 4)
    return cfg, stability_map(cfg, "mr-off", speeds, MAP_AMPLITUDES, chunk=CHUNK)


def test_map_boundary_equals_the_bisected_flutter_speed(mr_off_map):
    cfg, m = mr_off_map
    assert m.reason == ["found"] * 2
    for (lo, hi), b in zip(m.bracket_m_s, m.boundary_m_s, strict=True):
        assert hi - lo <= TOL and lo <= b <= hi
    # The same verdict by the semi-active search's own bisection, on another grid.
    ten = dataclasses.replace(cfg.simulation, initial_aileron_deg=10.0)
    ref = timedomain.semi_active_flutter(
        dataclasses.replace(cfg, simulation=ten), "mr-off", speed_min=11.5, speed_max=18.5,
        n_grid=CHUNK,
    )  # fmt: skip
    assert ref.found
    assert abs(m.boundary_m_s[0] - ref.flutter_speed_m_s) <= TOL
    # Friction: the smaller start is held more firmly, so its boundary is higher.
    assert m.boundary_m_s[0] > m.boundary_m_s[1] + 0.5
    rates = np.asarray(m.growth_rate_per_s)
    assert rates[:, 0].max() < 0 < rates[:, -1].min()
    energy = np.asarray(m.initial_energy_j)  # one state per row, energy as amplitude^2
    np.testing.assert_allclose(energy[1] / energy[0], (45.0 / 10.0) ** 2, rtol=1e-12)


def test_map_against_the_describing_function(mr_off_map):
    """The equivalent-linear estimate (friction as a dashpot 4 F_f / (pi w X), sliding
    throughout) against the map for MR at 0 V.

    At 45 deg the aileron slides throughout, as the describing function assumes: the map
    must lie within 0.15 m/s (1 %) of U_DF(45). The tolerance: the map's amplitude is the
    initial one of the uncontrolled eigenvector at 12.5 m/s, not a pure mode of the damped
    wing; projected on the describing function's critical mode that state has a tip
    amplitude of about 60 deg, and U_DF(60) - U_DF(45) = -0.15 m/s. A friction level off
    by a factor 2 would miss by more than 0.3 m/s. At 10 deg the friction catches the
    aileron and holds it (the locked-aileron wing does not flutter below 100 m/s), which
    the describing function cannot know: there it must be conservative, below the map
    (at 3 deg by 5 m/s: README)."""
    cfg, m = mr_off_map
    df = describing_boundary(cfg, "mr-off", MAP_AMPLITUDES).boundary_m_s
    assert abs(m.boundary_m_s[1] - df[1]) <= 0.15, (m.boundary_m_s, df)
    assert m.boundary_m_s[0] > df[0] + 0.2, (m.boundary_m_s, df)


def test_the_uncontrolled_map_is_the_linear_flutter_speed_at_every_amplitude(tmp_path):
    out = tmp_path / "map"
    res = harwing_ok(
        "stability-map", "--control", "none", "--speeds", "11.5", "13.5", "3",
        "--amplitudes", "1,20", "--set", "simulation.duration=4", "--json", "--out", str(out),
    )  # fmt: skip
    linear = api.flutter(presets.hu_zhou_2007()).flutter_speed_m_s
    assert res["linear_flutter_m_s"]["none"] == pytest.approx(linear, rel=1e-9)
    for b in res["boundary_m_s"]:
        assert abs(b - linear) <= TOL
    assert res["amplitudes_deg"] == [1.0, 20.0] and len(res["growth_rate_per_s"]) == 2
    assert [m["control"] for m in res["maps"]] == ["none"]
    for name in ("stability_map.png", "growth_none.png"):
        assert_png(out / name)
    arrays = np.load(out / "arrays.npz")
    assert arrays["growth_rate_per_s_none"].shape == (2, 3)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--control", "clipped", "--amplitudes", "0,10"], "--amplitudes"),
        (["--control", "clipped", "--amplitudes", "ten"], "--amplitudes"),
        (["--control", "clipped", "--energies", "-1"], "--energies"),
        (["--control", "nope"], "--control"),
        (["--control", "clipped", "--speeds", "20", "10", "5"], "--speeds"),
        (["--control", "clipped", "--speeds", "10", "20", "1"], "--speeds"),
    ],
)
def test_bad_map_requests_are_refused(argv, needle):
    assert_invalid(harwing("stability-map", *argv), needle)


def test_initial_mode_is_refused_unless_known():
    with pytest.raises(ValueError, match="simulation.initial_mode"):
        load_config(sets=["simulation.initial_mode='at-rest'"])


def test_a_marginal_verdict_is_decided_by_a_longer_run_and_does_not_change_with_duration():
    """MR at Vmax, 10 m/s, eigenvector at-speed: friction settling the held wing raises the
    energy envelope by about 2e-3 over the last 4 s of 8 (growth +4.7e-4 1/s), which the
    sign alone would call flutter; the same run 4 times longer settles."""
    cfg = _cfg("at-speed")
    short = timedomain.simulate(cfg, 10.0, "mr-on")
    start, end = short.growth_window_s
    assert 0 < short.growth_rate_per_s * (end - start) < timedomain.MARGINAL_CHANGE
    # held: it settles at a static offset with more energy than it started with
    assert short.verdict in ("decaying", "at rest", "held") and "32 s run" in short.verdict_from


def test_the_reproduce_stage_maps_and_tabulates_both_readings(monkeypatch, tmp_path):
    """The stage of `harwing reproduce` on a cheap problem (the linear scheme, 4 s runs,
    the grid of the command-line test above): a map under the configured reading, the
    other reading at 10 deg, a table row per scheme and the figures."""
    from harwing_jax.edges.report import maps as reproduce_maps

    monkeypatch.setattr(reproduce_maps, "SCHEMES", ("none",))
    monkeypatch.setattr(reproduce_maps, "AMPLITUDES", (1.0, 20.0))
    monkeypatch.setattr(reproduce_maps, "SPEEDS", (11.5, 13.5, 3))
    cfg = _cfg(duration=4.0)
    results, figs, text = reproduce_maps.stage_maps(cfg, tmp_path, lambda _: None)
    linear = results["linear_flutter_m_s"]["none"]
    for b in results["maps"]["none"]["boundary_m_s"]:
        assert abs(b - linear) <= TOL
    assert abs(results["at_10_deg_at_speed"]["none"] - linear) <= TOL
    assert "| none |" in text and "10 deg, at-speed" in text
    for f in figs:
        assert_png(f)


# --------------------------------------------------------------- the map's edges (issue 25)
# MR at 0 V in the map's chunk of 8 and 8 s runs (the compiled shape of mr_off_map): 1 J at
# 30 and 36 m/s diverges within a second, at 8 and 9 m/s it decays; 1e9 J needs more
# solver steps a sample period than the solver's bound and fails in its first sample.


def _map_cli(monkeypatch, *argv):
    import functools

    from harwing_jax.services import stability_map as service

    monkeypatch.setattr(service, "stability_map", functools.partial(stability_map, chunk=CHUNK))
    return harwing("stability-map", "--control", "mr-off", *argv)


def _summary(run) -> str:
    lines = [line for line in run.err_lines if "boundary (m/s) per" in line]
    assert len(lines) == 1, run
    return lines[0]


@pytest.fixture(scope="module")
def unstable_and_failed():
    """A row that decays at no speed (1 J at 30 and 36 m/s) and one whose runs all fail."""
    with pytest.MonkeyPatch.context() as mp:
        return _map_cli(mp, "--speeds", "30", "36", "2", "--energies", "1,1e9", "--json")


def test_rows_without_a_boundary_say_whether_they_were_unstable_or_failed(unstable_and_failed):
    run = unstable_and_failed
    assert run.code == 0, run
    res = run.json
    assert res["boundary_m_s"] == [None, None]
    assert res["outcome"] == ["unstable everywhere", "failed"]
    assert res["maps"][0]["outcome"] == res["outcome"]
    assert res["reason"] == [
        "not decaying at any speed mapped",
        "the solver failed at every speed mapped",
    ]
    assert _summary(run).endswith("per J: 1: unstable everywhere, 1e+09: failed"), run


def test_a_row_stable_everywhere_is_not_labelled_like_an_unstable_one(monkeypatch):
    run = _map_cli(monkeypatch, "--speeds", "8", "9", "2", "--energies", "1", "--json")
    assert run.code == 0, run
    assert run.json["boundary_m_s"] == [None]
    assert run.json["outcome"] == ["stable everywhere"]
    assert _summary(run).endswith("per J: 1: stable everywhere"), run


def test_a_map_whose_every_run_failed_exits_3_with_one_line(monkeypatch):
    run = _map_cli(monkeypatch, "--speeds", "30", "36", "2", "--energies", "1e9", "--json")
    assert run.code == 3 and run.out == "", run
    errors = [line for line in run.err_lines if not line.startswith("[harwing]")]
    assert errors == [
        "harwing stability-map: numerical failure: the ODE solver failed (its step limit or "
        "a non-finite state) in every run of the mr-off map (2 runs, 30 to 36 m/s, 1e+09 J); "
        "map smaller energies, or loosen simulation.rtol/atol"
    ], run


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--amplitudes", ""], "--amplitudes: the list is empty"),
        (["--amplitudes", " , "], "--amplitudes: the list is empty"),
        (["--energies", ""], "--energies: the list is empty"),
        (["--amplitudes", "1,,3"], "--amplitudes: '1,,3' has an empty item"),
        (["--energies", "1,"], "--energies: '1,' has an empty item"),
        (["--control", "mr-off,", "--amplitudes", "1"], "--control: 'mr-off,' has an empty"),
    ],
)
def test_an_empty_list_or_item_is_refused_not_replaced_by_the_default(argv, needle, monkeypatch):
    from harwing_jax.services import stability_map as service

    def no_map(*args, **kwargs):
        raise AssertionError("the map ran")

    monkeypatch.setattr(service, "stability_map", no_map)
    assert_invalid(harwing("stability-map", "--control", "mr-off", *argv), needle)


@pytest.mark.parametrize("n", ["1", "1001"])
def test_the_speed_count_message_states_the_limit_that_is_enforced(n):
    import argparse

    from harwing_jax.edges.cli.ranges import MAP_POINTS, map_speeds

    assert MAP_POINTS == 1000
    run = harwing("stability-map", "--control", "mr-off", "--speeds", "10", "20", n)
    assert_invalid(run, f"--speeds: N = {n} is invalid: must be an integer in [2, 1000]")
    assert map_speeds(argparse.Namespace(speeds=["10", "20", "1000"])) == (10.0, 20.0, 1000)


def test_each_batch_is_announced_with_its_runs_and_estimated_solver_steps(monkeypatch):
    """The shape of the issue's map (1e3 and 1e5 J, whose refinement went silent for
    minutes) with the runs faked: below 20 m/s they decay. Before the grid and before each
    refinement step a line gives the runs and the estimated solver steps: the 1e5 J run's
    within a factor of 3 of the 6.7e5 a second measured (timedomain.simulate, 0.25 s at
    23 m/s: 167881 steps, where the dampers slide throughout)."""
    from harwing_jax.services.runner import Runner
    from harwing_jax.status import Status

    events = []

    def fake_runs(self, speeds, x0, options, designs=None):
        events.append(("runs", speeds.shape[0]))
        n, decays = speeds.shape[0], speeds < 20.0
        return {
            "rates": np.where(decays, -1.0, 1.0),
            "decays": decays,
            "status": np.full(n, int(Status.FOUND)),
            "windows": np.tile([0.0, options.duration], (n, 1)),
            "rest": np.zeros(n, bool),
            "held": np.zeros(n, bool),
        }

    monkeypatch.setattr(Runner, "runs", fake_runs)
    m = stability_map(
        presets.hu_zhou_2007(), "mr-off", [10.0, 23.0, 36.0], [1e3, 1e5], by="energy",
        chunk=CHUNK, progress=lambda text: events.append(("say", text)),
    )  # fmt: skip
    said = [e[1] for e in events if e[0] == "say"]
    steps = [t for t in said if "solver steps in the longest run" in t]
    assert "the grid: 6 runs in 1 batched call(s) of 8" in steps[0], said
    batches = 0  # every batch of runs is preceded by its announcement
    for i, (kind, _) in enumerate(events):
        if kind == "runs" and (i == 0 or events[i - 1][0] == "say"):
            assert "solver steps" in events[i - 1][1], events[: i + 1]
            batches += 1
    assert batches >= 3 and len(steps) == batches, said
    assert "refinement step 1: 2 bracket(s)" in steps[1], said
    longest = float(steps[1].split("about ")[1].split(" solver steps")[0])
    assert 8 * 6.7e5 / 3 < longest < 8 * 6.7e5 * 3, steps[1]  # 8 s runs at 1e5 J
    assert m.outcome == ["found", "found"]
