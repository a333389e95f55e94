"""`harwing reproduce`: the paper's uncontrolled results and the benchmark validations.

Orchestration only: every number comes from the public API (flutter, sweep, calibrate).
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from . import params
from .flutter import calibrate_stiffness_factor, flutter, sweep
from .io import write_run, write_text
from .plots import save_sweep_figures

PAPER = {
    "flutter_speed_m_s": 12.5,
    "flutter_frequency_hz": 0.753,
    "clipped_flutter_speed_m_s": 17.6,
    "passive_flutter_speed_m_s": 16.5,
}
"""Hu & Zhou (2007) values, for comparison only (SPEC 9)."""
GOLAND = {"flutter_speed_m_s": 137.2, "flutter_frequency_rad_s": 70.7}
"""Goland (1945), as quoted by SPEC 5."""
HODGES_PIERCE_REDUCED_SPEED = 2.18
"""U/(b omega_theta) of Hodges & Pierce's typical section."""


def _pct(value, reference):
    return None if value is None else 100.0 * (value - reference) / reference


def _fmt(v, digits=4):
    if v is None:
        return "n/a"
    return f"{v:.{digits}g}" if abs(v) < 1e4 else f"{v:.6g}"


def _sweep_range(rep) -> tuple[float, float]:
    # The paper's Fig. 3 spans about 2.4 flutter speeds (0-30 m/s around 12.5 m/s).
    hi = 2.4 * rep.flutter_speed_m_s if rep.found else rep.speed_max
    return rep.speed_min, min(hi, rep.speed_max)


def _paper_pair(cfg):
    """(literal, calibrated) versions of ``cfg``: the user's overrides carry over to both."""
    F = params.CALIBRATED_STIFFNESS_FACTOR
    if cfg.name == "hu-zhou-2007":
        literal = params.scale_stiffness(cfg, 1.0 / F)
        search = params.hu_zhou_2007_literal().flutter
        return dataclasses.replace(literal, flutter=search, name="hu-zhou-2007-literal"), cfg
    if cfg.name == "hu-zhou-2007-literal":
        calibrated = params.scale_stiffness(cfg, F)
        search = params.hu_zhou_2007().flutter
        return cfg, dataclasses.replace(calibrated, flutter=search, name="hu-zhou-2007")
    raise ValueError(
        f"--preset = {cfg.name!r} is invalid for reproduce: it reproduces Hu & Zhou (2007); "
        "allowed: hu-zhou-2007, hu-zhou-2007-literal (Goland and the typical section are "
        "checked alongside)"
    )


def reproduce(args, cfg, progress=lambda msg: None) -> dict:
    out = pathlib.Path(args.out)
    literal, cfg = _paper_pair(cfg)

    progress("Table 1 read literally")
    lit = flutter(literal)

    progress("calibrating the stiffness factor F to 12.5 m/s")
    cal = calibrate_stiffness_factor(literal, PAPER["flutter_speed_m_s"])

    progress(f"uncontrolled flutter of {cfg.name}")
    main = flutter(cfg)
    progress("eigenvalue sweeps for Fig. 3")
    sw = sweep(cfg, np.linspace(*_sweep_range(main), 300))
    figs = save_sweep_figures(
        out / "fig3",
        np.asarray(sw.speeds),
        np.asarray(sw.eigenvalues),
        flutter_speed=main.flutter_speed_m_s,
        divergence_speed=main.divergence_speed_m_s,
        title=f"{cfg.name}: uncontrolled",
    )
    lit_sw = sweep(literal, np.linspace(*_sweep_range(lit), 300))
    figs += save_sweep_figures(
        out / "literal",
        np.asarray(lit_sw.speeds),
        np.asarray(lit_sw.eigenvalues),
        flutter_speed=lit.flutter_speed_m_s,
        title="Table 1 read literally",
    )
    on_target = main.found and abs(main.flutter_speed_m_s - PAPER["flutter_speed_m_s"]) < 1e-6
    lit_k = (
        2 * np.pi * lit.flutter_frequency_hz * literal.wing.semichord / lit.flutter_speed_m_s
        if lit.found
        else None
    )
    paper_k = (
        2
        * np.pi
        * PAPER["flutter_frequency_hz"]
        * literal.wing.semichord
        / PAPER["flutter_speed_m_s"]
    )

    progress("Goland wing and Hodges & Pierce typical section")
    gol = flutter(params.goland())
    sec = flutter(params.typical_section())
    sec_w = params.typical_section().wing
    omega_theta = np.sqrt(sec_w.torsion_stiffness / sec_w.inertia_pitch)
    sec_reduced = sec.flutter_speed_m_s / (sec_w.semichord * omega_theta)
    gol_omega = None if gol.flutter_frequency_hz is None else 2 * np.pi * gol.flutter_frequency_hz

    rows = [
        (
            "Uncontrolled flutter speed, Table 1 read literally (m/s)",
            PAPER["flutter_speed_m_s"],
            lit.flutter_speed_m_s,
            "Table 1's stiffnesses are about 2000 times too small for 12.5 m/s "
            "(see the README); the mechanism is the paper's",
        ),
        (
            "Uncontrolled flutter frequency, Table 1 read literally (Hz)",
            PAPER["flutter_frequency_hz"],
            lit.flutter_frequency_hz,
            f"same cause; reduced frequency k = {_fmt(lit_k, 3)} vs the paper's {paper_k:.3f}",
        ),
        (
            f"Uncontrolled flutter speed, {cfg.name} (m/s)",
            PAPER["flutter_speed_m_s"],
            main.flutter_speed_m_s,
            f"stiffnesses times the calibrated F = {params.CALIBRATED_STIFFNESS_FACTOR:.6g}: "
            "matches by construction"
            if on_target
            else f"stiffnesses times the stored F = {params.CALIBRATED_STIFFNESS_FACTOR:.6g}, "
            f"but this configuration's overrides move the flutter point (recalibrated: "
            f"F = {cal.factor:.6g})",
        ),
        (
            f"Uncontrolled flutter frequency, {cfg.name} (Hz)",
            PAPER["flutter_frequency_hz"],
            main.flutter_frequency_hz,
            "a prediction after calibration; sensitive to the density, which the paper "
            "does not give",
        ),
        (
            "Goland wing flutter speed (m/s)",
            GOLAND["flutter_speed_m_s"],
            gol.flutter_speed_m_s,
            "strip theory with Jones lag states vs Goland's exact-mode analysis",
        ),
        (
            "Goland wing flutter frequency (rad/s)",
            GOLAND["flutter_frequency_rad_s"],
            gol_omega,
            "as above",
        ),
        (
            "Typical section U/(b omega_theta) (Hodges & Pierce)",
            HODGES_PIERCE_REDUCED_SPEED,
            sec_reduced,
            "Jones' approximation of C(k) vs Theodorsen's exact function",
        ),
        (
            "Clipped-optimal MR flutter speed (m/s)",
            PAPER["clipped_flutter_speed_m_s"],
            None,
            "pending: arrives with the control and time-domain layer",
        ),
        (
            "Passive viscous flutter speed, Eq. 26 size (m/s)",
            PAPER["passive_flutter_speed_m_s"],
            None,
            "pending: the Eq. 26 damper-size fit arrives with the LQR design",
        ),
    ]
    table = [
        "| quantity | paper / benchmark | this code | difference | reason |",
        "|---|---|---|---|---|",
    ]
    for name, ref, val, why in rows:
        d = _pct(val, ref)
        diff = "n/a" if d is None else f"{d:+.2f} %"
        table.append(f"| {name} | {_fmt(ref)} | {_fmt(val, 6)} | {diff} | {why} |")
    report = "\n".join(
        [
            "# harwing reproduce",
            "",
            f"Configuration: `{cfg.name}` (resolved in `config.toml`).",
            "",
            *table,
            "",
            f"Calibrated stiffness factor F = {cal.factor:.10g} "
            f"({cal.newton_steps} Newton step(s) from {cal.initial_factor:.10g}); "
            f"F / ((2 pi)^2 m) = {cal.factor / (4 * np.pi**2 * literal.wing.mass):.5f}.",
            "",
            "Figures: " + ", ".join(str(p.relative_to(out)) for p in figs),
            "",
        ]
    )
    write_text(out / "report.md", report)
    result = {
        "preset": cfg.name,
        "uncontrolled": main.to_dict(),
        "literal": lit.to_dict(),
        "calibration": {
            "stiffness_factor": cal.factor,
            "flutter_speed_m_s": cal.flutter_speed_m_s,
            "flutter_frequency_hz": cal.flutter_frequency_hz,
            "stored_factor": params.CALIBRATED_STIFFNESS_FACTOR,
        },
        "goland": gol.to_dict(),
        "typical_section": {**sec.to_dict(), "reduced_flutter_speed": sec_reduced},
        "table": [
            {
                "quantity": n,
                "reference": r,
                "value": v,
                "difference_percent": _pct(v, r),
                "reason": w,
            }
            for n, r, v, w in rows
        ],
        "report": "report.md",
        "figures": [str(p.relative_to(out)) for p in figs],
    }
    write_run(
        out,
        cfg,
        result,
        speeds=np.asarray(sw.speeds),
        eigenvalues=np.asarray(sw.eigenvalues),
    )
    progress(f"wrote {out}/report.md")
    return result
