"""Held is not flutter: at the cells the stability map used to star (the paper's wing, 1
and 3 deg, 31-33 m/s), the friction of the MR dampers holds the aileron and the air loads
the wing statically at that offset. Its structural energy passes 100 E(0) within 0.3 s and
settles; the old stop on the structural energy called that a divergence. The stop on the
kinetic energy lets the run end, and the verdict says "held"; a growing oscillation still
diverges."""

from __future__ import annotations

import equinox as eqx
import numpy as np
import pytest

from harwing_jax import programs
from harwing_jax.config import load_config
from harwing_jax.programs.runs import uncontrolled_plant
from harwing_jax.services.stability_map import stability_map
from harwing_jax.services.timedomain import simulate
from harwing_jax.simulate import DIVERGED_ENERGY_RATIO


def _energies(cfg, history):
    plant = eqx.filter_jit(uncontrolled_plant)(programs.as_arrays(cfg.parameters))
    W = np.asarray(plant.structural_energy_weight())
    x = np.asarray(history.x)
    qdot = np.arange(W.shape[0])[plant.qdot]
    v = x[:, qdot]
    M = W[np.ix_(qdot, qdot)]
    structural = 0.5 * np.einsum("ti,ij,tj->t", x, W, x)
    kinetic = 0.5 * np.einsum("ti,ij,tj->t", v, M, v)
    return structural, kinetic


@pytest.fixture(scope="module")
def runs():
    out = {}
    for deg, speed in ((1, 32.0), (3, 32.0), (10, 23.0)):
        cfg = load_config(sets=[f"simulation.initial_aileron_deg={deg}"])
        out[deg] = cfg, simulate(cfg, speed, "mr-on")
    return out


@pytest.mark.parametrize("deg", [1, 3])
def test_a_friction_held_aileron_is_held_not_diverged(runs, deg):
    cfg, r = runs[deg]
    assert r.verdict == "held", r.verdict
    assert not r.diverged and r.solver_status == "successful"
    structural, kinetic = _energies(cfg, r.history)
    e0 = structural[0]
    # what the old criterion stopped on: the structural energy passes the ceiling ...
    assert structural.max() > DIVERGED_ENERGY_RATIO * e0
    # ... and the run decays to a static offset with more energy than it started with,
    # no oscillation left in it, and the aileron still (held by the friction)
    assert e0 < structural[-1] < structural.max()
    assert kinetic.max() < DIVERGED_ENERGY_RATIO * e0
    assert kinetic[-1] < 1e-5 * structural[-1]
    aileron = np.rad2deg(np.asarray(r.history.tip[:, 2]))
    tail = aileron[aileron.shape[0] // 2 :]
    assert np.ptp(tail) < 1e-3


def test_a_growing_oscillation_still_diverges(runs):
    cfg, r = runs[10]
    assert r.verdict == "diverged" and r.diverged
    structural, kinetic = _energies(cfg, r.history)
    stop = int(r.history.diverged_segment)
    assert kinetic[stop] > DIVERGED_ENERGY_RATIO * structural[0]
    assert r.growth_rate_per_s > 1.0


def test_the_map_says_held_where_it_said_flutter():
    """Before: 31.35 m/s at 1 deg for MR Vmax, a boundary that was a static overshoot."""
    m = stability_map(load_config(), "mr-on", [31.5, 33.0], [1.0], chunk=2)
    assert m.outcome == ["stable everywhere"], m.reason
    assert m.boundary_m_s == [None]
    assert m.held == [[True, True]]
    assert "held" in m.reason[0] and "not flutter" in m.reason[0]
