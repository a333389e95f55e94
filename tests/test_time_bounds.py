"""The time domain's verdicts and bounds (issue 13): no verdict from round-off, a run with
nothing to measure or tolerances that cannot resolve it refused or checked, memory and
work estimated before the work, and the configuration-level calls refused under JAX
transformations with a pointer to the programs."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import harwing_jax as hw
from harwing_jax import presets, programs
from harwing_jax.budget import size_text
from harwing_jax.config import load_config
from harwing_jax.control import build_loop, scheme_named
from harwing_jax.services import batch, runner, timedomain
from harwing_jax.services.prepare import NumericalFailure
from harwing_jax.simulate import (
    REST_RESOLUTION,
    EnergyTrace,
    Integrator,
    at_rest,
    decaying,
    growth_rate,
    replace_controller,
    run_energy,
)
from harwing_jax.simulate.loop_inputs import check_damper_loop_inputs
from harwing_jax.status import Status

from helpers import assert_invalid, harwing

# ------------------------------------------------------------------- the verdict of a run


def _trace(energy, *, failed=0, diverged=0, duration=200.0):
    energy = np.asarray(energy, dtype=float)
    t = np.linspace(0.0, duration, energy.shape[0])
    i32 = np.int32
    return EnergyTrace(t, energy, i32(0), i32(failed), i32(diverged))


T = np.linspace(0.0, 200.0, 2001)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_wing_at_rest_decays_whatever_the_sign_of_its_round_off(sign):
    """A wing held at a static offset: its energy constant to round-off, so its growth
    rate is +-1e-33; it has come to rest, and that is decaying."""
    energy = 0.1066 * (1.0 + sign * 1e-17 * T / T[-1])
    trace = _trace(energy)
    assert bool(at_rest(trace.energy)) and bool(decaying(trace))
    assert bool(decaying(_trace(np.zeros_like(T))))  # motion decayed below the tiniest float


def test_a_neutral_oscillation_and_a_growing_one_do_not_decay():
    """Constant amplitude (the energy ripples at twice the frequency): not at rest and not
    falling, so not decaying; a growth of just above REST_RESOLUTION is resolved."""
    neutral = 1.0 + 0.5 * np.cos(2 * np.pi * 2.0 * T)
    assert not bool(at_rest(jnp.asarray(neutral))) and not bool(decaying(_trace(neutral)))
    creeping = np.exp(1e3 * REST_RESOLUTION * T / T[-1])
    assert not bool(decaying(_trace(creeping)))
    assert bool(decaying(_trace(np.exp(-0.01 * T))))


def test_a_failed_or_diverged_run_does_not_decay():
    falling = np.exp(-0.1 * T)
    assert not bool(decaying(_trace(falling, failed=3)))
    assert not bool(decaying(_trace(falling, diverged=3)))


@pytest.fixture(scope="module")
def clipped_traces():
    """Energy traces of the clipped-optimal loop at 10 and 25 m/s (below and above its
    flutter speed, 20.7 m/s) over 200 s, sampled at 100 Hz to keep it cheap. A run of d
    seconds is the first d seconds of it: every segment is its own solve from the state
    the last one left, on the same grid."""
    cfg = presets.hu_zhou_2007()
    x0 = jnp.asarray(timedomain.initial_state(cfg))
    parameters = programs.as_arrays(cfg.parameters)

    @eqx.filter_jit
    def traces(parameters, speeds):
        loop = build_loop(parameters, scheme_named("clipped"), "modal")
        settings = dict(
            duration=200.0, sample_rate=100.0, integrator=Integrator(rtol=1e-8, atol=1e-10)
        )
        return jax.lax.map(
            lambda u: run_energy(replace_controller(loop, u), u, x0, **settings), speeds
        )

    return jax.device_get(traces(parameters, jnp.array([10.0, 25.0])))


def _first(trace: EnergyTrace, member: int, duration: float) -> EnergyTrace:
    n = int(round(duration * 100.0))  # segments of the d-second run
    diverged = int(trace.diverged_segment[member])
    return EnergyTrace(
        trace.t[member, : n + 1],
        trace.energy[member, : n + 1],
        trace.steps[member],
        trace.failed_segment[member],
        np.int32(diverged if diverged <= n else 0),
    )


def test_the_semi_active_verdict_does_not_change_with_the_duration(clipped_traces):
    """Before issue 13 the 200 s run at 10 m/s, come to rest against the dampers'
    friction, had a growth rate of +6e-33 and was called flutter."""
    assert int(clipped_traces.failed_segment.max()) == 0
    for duration in (8.0, 16.0, 40.0, 200.0):
        below, above = (_first(clipped_traces, k, duration) for k in (0, 1))
        assert bool(decaying(below)) and not bool(decaying(above)), duration
    at_200 = _first(clipped_traces, 0, 200.0)
    assert bool(at_rest(at_200.energy))  # held still: its growth rate is round-off
    assert abs(float(growth_rate(at_200))) < 1e-12


def test_a_run_with_nothing_to_measure_is_refused():
    for value in ("0", "1e-300"):
        run = harwing("simulate", "--speed", "10", "--control", "clipped", "--set",
                      f"simulation.initial_aileron_deg={value}")  # fmt: skip
        assert_invalid(run, "simulation.initial_aileron_deg", "nothing to measure")
    run = harwing("flutter", "--control", "mr-off", "--set", "simulation.initial_aileron_deg=0")
    assert_invalid(run, "simulation.initial_aileron_deg", "simulation.atol")


@pytest.mark.parametrize("key", ["simulation.rtol", "simulation.atol"])
def test_tolerances_too_loose_for_any_run_are_refused(key):
    run = harwing("simulate", "--speed", "15", "--control", "clipped", "--set", f"{key}=1e-2")
    assert_invalid(run, f"{key} = 0.01 is invalid", "0.001")


# ------------------------------------------------------------------- memory and work


def test_a_run_too_large_for_the_memory_limit_is_refused_naming_the_duration(monkeypatch):
    monkeypatch.setenv("HARWING_MEMORY_LIMIT_GB", "0.01")
    run = harwing("simulate", "--speed", "10", "--duration", "2000")
    assert_invalid(run, "simulation.duration", "10.2 MiB", "HARWING_MEMORY_LIMIT_GB")
    run = harwing("flutter", "--control", "clipped", "--set", "simulation.duration=2000")
    assert_invalid(run, "simulation.duration", "12 run(s)", "HARWING_MEMORY_LIMIT_GB")


def test_a_semi_active_search_keeps_only_energies():
    """64 damper stations and a 2000 s run: 6.1 GB before issue 13 (every state of 12
    runs); the estimate is now 12 x 2e6 samples x one float, three times."""
    cfg = presets.hu_zhou_2007()
    options = timedomain.run_options(cfg, duration=2000.0)
    scheme = scheme_named("clipped")
    need = timedomain.check_run_memory(cfg, scheme, options, 12, states=False)
    assert need == 3 * 8 * 2_000_001 * 12


def test_memory_sizes_are_never_printed_as_zero():
    assert size_text(107) == "107 bytes" and size_text(3 * 1024**2) == "3 MiB"
    assert size_text(float("inf")) == "more than any machine has"


def test_the_memory_refusal_blames_the_speed_count_when_it_dominates(monkeypatch):
    monkeypatch.setenv("HARWING_MEMORY_LIMIT_GB", "0.05")
    run = harwing("sweep", "--speeds", "1", "30", "100000")
    assert_invalid(run, "speeds (--speeds)", "a sweep of 100000 speeds")
    monkeypatch.setenv("HARWING_MEMORY_LIMIT_GB", "1e-7")
    run = harwing("flutter")
    assert_invalid(run, "model.n_strips", "bytes")


@pytest.mark.parametrize(
    "stroke",
    [["--amplitude", "1e6", "--frequency", "2"], ["--amplitude", "1e300", "--frequency", "1e300"]],
)
def test_a_damper_loop_beyond_any_step_bound_is_refused(stroke):
    """Before issue 13: out of memory allocating 13.4 GB (2^26 dense steps)."""
    run = harwing("damper-loop", *stroke, "--voltage", "4")
    assert_invalid(run, "amplitude (--amplitude)", "solver steps", "per cycle")


def test_the_damper_loop_step_bound_is_per_cycle_and_does_not_grow_with_cycles():
    mr = presets.hu_zhou_2007().mr
    _, _, few = check_damper_loop_inputs(mr, 0.01, 2.0, 1.0, 4)
    _, _, many = check_damper_loop_inputs(mr, 0.01, 2.0, 1.0, 100_000)
    assert few == many == 1 << 14


def test_a_long_batch_runs_in_chunks_with_progress(monkeypatch):
    """Members in chunks of CHUNK, the last padded to the same shape and cut back: every
    member's result comes back once, in order, and progress hears of each chunk. (The
    program is replaced by one that hands its members back, to keep the test cheap.)"""
    calls: list[int] = []

    def members_back(fn, stacked, shared, devices):
        calls.append(int(stacked["member"].shape[0]))
        return stacked, None

    monkeypatch.setattr(batch, "over_members", members_back)
    monkeypatch.setattr(batch, "CHUNK", 2)
    heard: list[str] = []
    stacked = {"member": np.arange(5.0)}
    out, _ = batch._in_chunks(stacked, 5, None, 1, heard.append)
    np.testing.assert_array_equal(out["member"], np.arange(5.0))
    assert calls == [2, 2, 2]  # one shape, one compiled program
    assert heard == [f"batch: {k} of 5 members done" for k in (2, 4, 5)]
    calls.clear()
    small, _ = batch._in_chunks({"member": np.arange(2.0)}, 2, None, 1, heard.append)
    assert calls == [2] and len(heard) == 3  # at most CHUNK members: one call, no progress


# ------------------------------------------------------------------- transformations


def _cfg_with_mass(cfg, m):
    return dataclasses.replace(cfg, wing=dataclasses.replace(cfg.wing, mass=m))


@pytest.mark.parametrize(
    "transform",
    [
        lambda cfg: jax.grad(lambda m: hw.flutter_speed_gradient(_cfg_with_mass(cfg, m))[0])(2.0),
        lambda cfg: jax.grad(lambda u: hw.flutter_speed_gradient(cfg, speed_max=u)[0])(40.0),
        lambda cfg: jax.jit(lambda m: hw.flutter(_cfg_with_mass(cfg, m)).flutter_speed_m_s)(2.0),
        lambda cfg: jax.vmap(lambda u: timedomain.simulate(cfg, u).growth_rate_per_s)(
            jnp.array([10.0, 11.0])
        ),
        lambda cfg: jax.jit(lambda m: batch.with_value(cfg, "wing.mass", m))(2.0),
        # constant inputs: nothing traced comes in, but the call runs inside a trace
        lambda cfg: jax.jit(lambda: hw.flutter(cfg).flutter_speed_m_s)(),
        lambda cfg: jax.jit(lambda: timedomain.simulate(cfg, 10.0).growth_rate_per_s)(),
    ],
)
def test_configuration_level_calls_refuse_transformations_and_name_the_programs(transform):
    """Before issue 13 the speed returned by flutter_speed_gradient had an exact 0 gradient
    (a traced bound read as its value), and jit and vmap raised ConcretizationTypeError."""
    cfg = presets.hu_zhou_2007()
    with pytest.raises(TypeError, match=r"carries no gradient.*harwing_jax\.programs"):
        transform(cfg)


def test_loose_tolerances_whose_verdict_changes_when_tightened_are_reported(monkeypatch):
    """The convergence check of CHECKED_RTOL: runs whose verdict moves with the tolerance
    (faked here: the loose runs flutter at 20 m/s, the tight ones at 15) are not
    believed; at tight tolerances no check runs."""

    def fake(parameters, scheme, speeds, x0, options):
        onset = 20.0 if options.rtol > timedomain.CHECKED_RTOL else 15.0
        rates = np.asarray(speeds) - onset
        window = np.broadcast_to([4.0, 8.0], rates.shape + (2,))
        zeros = np.zeros(rates.shape, np.int32)
        return rates, rates < 0, zeros, window, rates == 0, zeros.astype(bool)

    monkeypatch.setattr(runner, "_growth_rates", fake)
    loose = load_config("hu-zhou-2007", None, ["simulation.rtol=1e-4", "simulation.atol=1e-6"])
    with pytest.raises(NumericalFailure, match=r"^simulation\.rtol = 0\.0001.*tighter") as info:
        timedomain.semi_active_flutter(loose, "clipped")
    assert info.value.status == Status.NOT_CONVERGED
    found = timedomain.semi_active_flutter(presets.hu_zhou_2007(), "clipped")
    assert found.found and abs(found.flutter_speed_m_s - 15.0) <= timedomain.BISECTION_TOLERANCE
