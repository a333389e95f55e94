"""Many damper layouts in one map (the building block of the semi-active design search):
each row's boundary is the semi-active bisection of that layout on its own, to the
bisection tolerance, and layouts the map cannot use are refused naming what is wrong."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from harwing_jax.config import load_config
from harwing_jax.services.stability_map import stability_map
from harwing_jax.services.timedomain import BISECTION_TOLERANCE, semi_active_flutter

# 2 s runs: at 1 s the transient of the start decides the verdicts of this wing
SOFT = ["model.n_aileron=3", "wing.aileron_stiffness=14", "simulation.duration=2"]
LAYOUTS = np.array([[4.0 / 3.0, 4.0], [3.0, 3.0]])  # the paper's, and both at 0.75 l
LEVERS = np.array([0.2, 0.2])
GRID = (8.0, 30.0, 12)


def _layout(cfg, positions, lever):
    dampers = dataclasses.replace(
        cfg.dampers, positions=tuple(float(p) for p in positions), lever_arm=float(lever)
    )
    return dataclasses.replace(cfg, dampers=dampers)


def test_each_layouts_boundary_is_its_own_bisection():
    cfg = load_config(sets=SOFT)
    speeds = np.linspace(*GRID[:2], GRID[2])
    m = stability_map(
        cfg, "mr-on", speeds, [10.0] * len(LAYOUTS), designs=(LAYOUTS, LEVERS), chunk=8
    )
    assert m.outcome == ["found", "found"], m.reason
    for i, (positions, lever) in enumerate(zip(LAYOUTS, LEVERS, strict=True)):
        alone = semi_active_flutter(
            _layout(cfg, positions, lever), "mr-on", speed_min=GRID[0], speed_max=GRID[1],
            n_grid=GRID[2],
        )  # fmt: skip
        if alone.found:
            assert m.outcome[i] == "found", (i, m.reason[i])
            assert abs(m.boundary_m_s[i] - alone.flutter_speed_m_s) <= BISECTION_TOLERANCE
        else:
            assert m.boundary_m_s[i] is None, (i, m.reason[i], alone.reason)
    # the layouts differ: a map of one design repeated would not pass this
    found = [b for b in m.boundary_m_s if b is not None]
    assert max(found) - min(found) > 4 * BISECTION_TOLERANCE


@pytest.mark.parametrize(
    ("sets", "designs", "words"),
    [
        (SOFT, (np.array([[1.0, 4.5]]), np.array([0.2])), "[0, 4] m"),
        (SOFT, (np.array([[1.0, -0.1]]), np.array([0.2])), "[0, 4] m"),
        (SOFT, (np.array([[1.0, 2.0]]), np.array([0.0])), "lever arm"),
        (SOFT, (np.array([[1.0, 2.0, 3.0]]), np.array([0.2])), "dampers"),
        (["simulation.duration=1"], (np.array([[1.0, 2.0]]), np.array([0.2])), "n_aileron"),
    ],
    ids=["beyond the tip", "before the root", "no lever arm", "a damper too many",
         "a rigid aileron"],
)  # fmt: skip
def test_layouts_it_cannot_use_are_refused(sets, designs, words):
    with pytest.raises(ValueError, match="designs") as e:
        stability_map(load_config(sets=sets), "mr-on", [10.0, 20.0], [10.0], designs=designs)
    assert words in str(e.value)
