"""What `harwing optimize` says of its result: one summary line at a sensible precision,
and a damper whose size the optimum drove to (nearly) zero reported as not needed."""

from __future__ import annotations

import types

from harwing_jax.edges.cli.design import _summary
from harwing_jax.edges.figures.design import layout_figure
from harwing_jax.services.design.report import NEGLIGIBLE_SIZE, DesignResult


def _design(sizes, speed):
    return DesignResult(
        damper_positions_m=[3.36, 4.0][: len(sizes)], viscous_size=list(sizes), lever_arm_m=0.2,
        flutter_speed_m_s=speed, flutter_reason="found", objective=speed,
    )  # fmt: skip


def test_a_damper_below_the_threshold_is_not_needed():
    total = 8.348
    d = _design([total, 0.5 * NEGLIGIBLE_SIZE * total], 18.43)
    assert d.damper_needed == [True, False]
    assert d.to_dict()["damper_needed"] == [True, False]
    assert _design([4.0, 2.0 * NEGLIGIBLE_SIZE * 4.0], 18.0).damper_needed == [True, True]
    assert _design([0.0, 0.0], 12.5).damper_needed == [False, False]


def test_the_summary_is_one_line_without_repeats_or_sixteen_digits():
    rep = types.SimpleNamespace(
        objective="flutter-speed", objective_unit="m/s", variables=("positions", "viscous_size"),
        initial=_design([4.174, 4.174], 12.958749619966405),
        optimized=_design([8.348, 1e-9], 18.428799275289325),
    )  # fmt: skip
    line = _summary(rep)
    assert "\n" not in line
    assert line.startswith("flutter-speed: 12.9587 m/s -> 18.4288 m/s")
    assert line.count("18.4288") == 1  # the objective is the flutter speed: said once
    assert "damper 2 not needed" in line
    assert "12.958749619966405" not in line


def test_an_unneeded_damper_is_drawn_as_a_cross_and_labelled():
    initial = _design([4.174, 4.174], 12.96).to_dict()
    optimized = _design([8.348, 1e-9], 18.43).to_dict()
    fig = layout_figure(4.0, initial, optimized)
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert "not needed" in texts
    assert "0.00" not in texts
