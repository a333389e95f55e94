"""The report's first section: the paper's uncontrolled numbers, Table 1 read literally and
its calibration, and the two published benchmarks (Goland's wing, Hodges & Pierce's typical
section). The row "Table 1 read literally" is always the ``hu-zhou-2007-literal`` preset
(that is what the row means); the other rows use the configuration given."""

from __future__ import annotations

import math

from ... import presets
from ...params import Config
from ...services.api import FlutterReport, flutter
from ...services.calibration import calibrate
from .table import Row, fmt

__all__ = [
    "GOLAND",
    "HODGES_PIERCE_REDUCED_SPEED",
    "PAPER",
    "calibration_text",
    "stage_benchmarks",
    "stage_paper",
]

PAPER = {
    "flutter_speed_m_s": 12.5,
    "flutter_frequency_hz": 0.753,
    "clipped_flutter_speed_m_s": 17.6,
    "passive_flutter_speed_m_s": 16.5,
}
"""Hu & Zhou (2007) values, (Sec. 3, 4.3; Figs. 3-10), for comparison only."""
GOLAND = {"flutter_speed_m_s": 137.2, "flutter_frequency_rad_s": 70.7}
"""Goland (1945) (docs/conventions.md §5)."""
HODGES_PIERCE_REDUCED_SPEED = 2.18
"""U/(b omega_theta) of Hodges & Pierce's typical section."""


def _reduced_frequency(rep: FlutterReport, semichord: float) -> float | None:
    if not rep.found:
        return None
    return 2 * math.pi * rep.flutter_frequency_hz * semichord / rep.flutter_speed_m_s


def stage_paper(cfg: Config, literal: Config):
    """Uncontrolled flutter of the configuration and of Table 1 read literally: the two
    reports, the results and the table rows."""
    main, lit = flutter(cfg), flutter(literal)
    cal = calibrate(literal, PAPER["flutter_speed_m_s"])
    paper_k = 2 * math.pi * PAPER["flutter_frequency_hz"] * 0.5 / PAPER["flutter_speed_m_s"]
    on_target = main.found and abs(main.flutter_speed_m_s - PAPER["flutter_speed_m_s"]) < 1e-6
    F = presets.CALIBRATED_STIFFNESS_FACTOR
    rows = [
        Row(
            "Uncontrolled flutter speed, Table 1 read literally (m/s)",
            PAPER["flutter_speed_m_s"],
            lit.flutter_speed_m_s,
            "Table 1's stiffnesses, read as printed, are about 2000 times too small for "
            "12.5 m/s (the calibration below); the flutter mechanism (bending-torsion "
            "coalescence) is the paper's",
        ),
        Row(
            "Uncontrolled flutter frequency, Table 1 read literally (Hz)",
            PAPER["flutter_frequency_hz"],
            lit.flutter_frequency_hz,
            f"same cause; reduced frequency k = "
            f"{fmt(_reduced_frequency(lit, literal.wing.semichord), 3)} vs the paper's "
            f"{paper_k:.3f}",
        ),
        Row(
            f"Uncontrolled flutter speed, {cfg.name} (m/s)",
            PAPER["flutter_speed_m_s"],
            main.flutter_speed_m_s,
            f"stiffnesses times the calibrated F = {F:.6g}: matches by construction"
            if on_target
            else f"this configuration is not the calibrated wing (the literal wing "
            f"recalibrates to F = {cal.factor:.6g})",
        ),
        Row(
            f"Uncontrolled flutter frequency, {cfg.name} (Hz)",
            PAPER["flutter_frequency_hz"],
            main.flutter_frequency_hz,
            "a prediction after calibration; sensitive to the density, which the paper "
            "does not give",
        ),
    ]
    results = {
        "uncontrolled": main.to_dict(),
        "literal": lit.to_dict(),
        "calibration": {
            "stiffness_factor": cal.factor,
            "initial_factor": cal.initial_factor,
            "newton_steps": cal.newton_steps,
            "flutter_speed_m_s": cal.flutter_speed_m_s,
            "flutter_frequency_hz": cal.flutter_frequency_hz,
            "stored_factor": F,
            "factor_over_4pi2_mass": cal.factor / (4 * math.pi**2 * literal.wing.mass),
        },
    }
    return (main, lit), results, rows


def stage_benchmarks() -> tuple[dict, list[Row]]:
    """The Goland wing and Hodges & Pierce's typical section."""
    gol = flutter(presets.goland())
    section = presets.typical_section()
    sec = flutter(section)
    w = section.wing
    reduced = sec.flutter_speed_m_s / (
        w.semichord * math.sqrt(w.torsion_stiffness / w.inertia_pitch)
    )
    gol_omega = (
        None if gol.flutter_frequency_hz is None else 2 * math.pi * gol.flutter_frequency_hz
    )
    rows = [
        Row(
            "Goland wing flutter speed (m/s)",
            GOLAND["flutter_speed_m_s"],
            gol.flutter_speed_m_s,
            "strip theory with Jones lag states vs Goland's exact-mode analysis",
        ),
        Row(
            "Goland wing flutter frequency (rad/s)",
            GOLAND["flutter_frequency_rad_s"],
            gol_omega,
            "as above",
        ),
        Row(
            "Typical section U/(b omega_theta) (Hodges & Pierce)",
            HODGES_PIERCE_REDUCED_SPEED,
            reduced,
            "Jones' approximation of C(k) vs Theodorsen's exact function",
        ),
    ]
    return {
        "goland": gol.to_dict(),
        "typical_section": {**sec.to_dict(), "reduced_flutter_speed": reduced},
    }, rows


def calibration_text(cal: dict) -> str:
    """The paragraph under the table: the calibrated factor and why one Newton step is all
    the calibration needs."""
    return (
        f"Calibrated stiffness factor F = {cal['stiffness_factor']:.10g}: every stiffness "
        "of Table 1 times F, so that the wing flutters at the paper's 12.5 m/s. The flutter "
        "speed scales exactly as sqrt(F) (all stiffnesses scaled together, no structural "
        "damping), so the scaling estimate (12.5 / U_literal)^2 = "
        f"{cal['initial_factor']:.10g} is the answer already; the Newton iteration on the "
        f"flutter speed confirms it in {cal['newton_steps']} step(s). "
        f"F / ((2 pi)^2 m) = {cal['factor_over_4pi2_mass']:.5f}."
    )
