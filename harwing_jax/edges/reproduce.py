"""`harwing reproduce`: the paper's uncontrolled results and the benchmark validations.

Orchestration only: every number comes from the public API (:mod:`harwing_jax.services`). Each
stage computes one group of results; :func:`reproduce` runs them in order, builds the
comparison table and writes the report. The row "Table 1 read literally" is always the
``hu-zhou-2007-literal`` preset (that is what the row means); the other rows use the
configuration given.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import time
from collections.abc import Callable

import numpy as np

from .. import presets
from ..config import to_toml
from ..control import NONLINEAR_NAMES
from ..params import Config
from ..services.api import FlutterReport, flutter
from ..services.calibration import calibrate
from ..services.sweep import sweep
from .io import write_json, write_run
from .report_writer import provenance, write_report
from .reproduce_semi_active import DESIGN_WING, soft_wing
from .reproduce_table import Row, fmt, table_lines

__all__ = ["PAPER", "STAGES", "reproduce"]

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


def _sweep_range(rep: FlutterReport) -> tuple[float, float]:
    # The paper's Fig. 3 spans about 2.4 flutter speeds (0-30 m/s around 12.5 m/s).
    hi = 2.4 * rep.flutter_speed_m_s if rep.found else rep.speed_max
    return rep.speed_min, min(hi, rep.speed_max)


def _reduced_frequency(rep: FlutterReport, semichord: float) -> float | None:
    if not rep.found:
        return None
    return 2 * math.pi * rep.flutter_frequency_hz * semichord / rep.flutter_speed_m_s


def _stage_maps(cfg: Config, out: pathlib.Path, progress, quick: bool = False):
    from .reproduce_maps import stage_maps

    return stage_maps(cfg, out, progress, quick)


def _stage_semi_active(cfg: Config, out: pathlib.Path, progress, quick: bool = False):
    from .reproduce_semi_active import stage_semi_active

    return stage_semi_active(cfg, out, progress, quick)


def _stage_paper(cfg: Config, literal: Config):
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


def _stage_benchmarks() -> tuple[dict, list[Row]]:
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


def _stage_control(cfg: Config, main: FlutterReport, progress) -> tuple[dict, list[Row]]:
    """Flutter speeds with control (docs/conventions.md §8): linear schemes from closed-loop
    eigenvalues, the MR schemes from the growth rate of runs; ``main`` is the uncontrolled
    report."""
    from ..services.timedomain import semi_active_flutter

    u0 = main.flutter_speed_m_s
    passive = flutter(cfg, "passive")
    active = flutter(cfg, "active")
    active_fixed = None  # without an uncontrolled flutter point there is no speed to fix
    if u0 is not None:
        design = dataclasses.replace(cfg.control, design_speed=u0)
        active_fixed = flutter(dataclasses.replace(cfg, control=design), "active")
    semi = {}
    for name in NONLINEAR_NAMES:
        progress(f"{name}: growth rates of time-domain runs, then bisection")
        semi[name] = semi_active_flutter(cfg, name)
    size = float(np.asarray(cfg.dampers.viscous_size)[0])

    def gain(v):
        if v is None or u0 is None:
            return ""
        return f" ({100 * (v / u0 - 1):+.1f} % over {u0:.4g} m/s)"

    rows = [
        Row(
            "Passive viscous flutter speed, Eq. 26 size (m/s)",
            PAPER["passive_flutter_speed_m_s"],
            passive.flutter_speed_m_s,
            f"C_D = {size:.4g} N m s/rad per damper from the LQR gain at {fmt(u0)} m/s with "
            f"Bryson's-rule weights{gain(passive.flutter_speed_m_s)}; the paper's weights are "
            "not given and C_D (so this row) scales with them",
        ),
        Row(
            "Clipped-optimal MR flutter speed (m/s)",
            PAPER["clipped_flutter_speed_m_s"],
            semi["clipped"].flutter_speed_m_s,
            f"lowest non-decaying {cfg.simulation.duration:g} s run from 10 deg, "
            f"r_D = {float(cfg.dampers.lever_arm):g} m"
            f"{gain(semi['clipped'].flutter_speed_m_s)}; MR at 0 V: "
            f"{fmt(semi['mr-off'].flutter_speed_m_s)}, at Vmax: "
            f"{fmt(semi['mr-on'].flutter_speed_m_s)} m/s; depends on amplitude and r_D",
        ),
        Row(
            "Active LQG flutter speed, design fixed at the uncontrolled U_F (m/s)",
            PAPER["clipped_flutter_speed_m_s"],
            None if active_fixed is None else active_fixed.flutter_speed_m_s,
            "ideal actuators, the upper bound (no paper value; compared with the clipped row); "
            f"scheduled on the airspeed: {active.reason}",
        ),
    ]
    results = {
        "passive": passive.to_dict(),
        "active_fixed_design": None if active_fixed is None else active_fixed.to_dict(),
        "active_scheduled": active.to_dict(),
        **{k: dataclasses.asdict(v) for k, v in semi.items()},
    }
    return results, rows


def _stage_time_figures(cfg: Config, out: pathlib.Path, arrays: dict | None = None):
    from .reproduce_time import stage_time_figures

    return stage_time_figures(cfg, out, arrays)


def _stage_design(cfg: Config, out: pathlib.Path, progress, quick: bool = False):
    """The optimised passive design against the paper's layout, same total size."""
    from ..services.design import objective_map, optimize
    from .plots_design import save_design_figures

    if cfg.dampers.n_dampers != 2:
        return {"skipped": "the optimised-design section needs two dampers"}, [], ""
    soft = soft_wing(cfg)
    rep = optimize(soft, progress=progress, starts=2 if quick else None)
    result = rep.to_dict()
    grid = objective_map(soft, rep)
    figs = save_design_figures(
        out / "design", result, rep.history, float(soft.wing.semispan), grid
    )
    a, b = rep.initial, rep.optimized

    def cells(d):
        y = ", ".join(f"{v:.3f}" for v in d.damper_positions_m)
        c = ", ".join(
            f"{v:.3f}" if need else "not needed"
            for v, need in zip(d.viscous_size, d.damper_needed, strict=True)
        )
        return f"{y} | {c} | {fmt(d.flutter_speed_m_s, 6)}"

    text = "\n".join(
        [
            "## Optimised design",
            "",
            f"Passive viscous dampers on the soft, flexible aileron (`model.n_aileron = "
            f"{DESIGN_WING['n_aileron']}`, `wing.aileron_stiffness = "
            f"{DESIGN_WING['aileron_stiffness']}` N m^2), flutter speed maximised over "
            f"positions and sizes with the paper layout's total size ({rep.budget:.4f} "
            f"N m s/rad) as budget; {len(rep.starts)} starts, {rep.steps} steps in all.",
            "",
            "| design | positions (m) | sizes (N m s/rad) | flutter speed (m/s) |",
            "|---|---|---|---|",
            f"| paper layout (l/3, l; Eq. 26) | {cells(a)} |",
            f"| optimised | {cells(b)} |",
            "",
        ]
    )
    return result, figs, text


def _stage_figures(cfg: Config, literal: Config, reports, out: pathlib.Path, quick=False):
    """Fig. 3 (real parts, root locus, V-g, V-f) for the configuration and the literal wing."""
    from .plots import save_sweep_figures

    main, lit = reports
    n = 100 if quick else 300
    sw = sweep(cfg, np.linspace(*_sweep_range(main), n))
    from ..services.sweep import mode_names

    figs = save_sweep_figures(
        out / "fig3",
        np.asarray(sw.speeds),
        np.asarray(sw.eigenvalues),
        mode_names=mode_names(cfg),
        flutter_speed=main.flutter_speed_m_s,
        divergence_speed=main.divergence_speed_m_s,
        title=f"{cfg.name}: uncontrolled",
    )
    lit_sw = sweep(literal, np.linspace(*_sweep_range(lit), n))
    figs += save_sweep_figures(
        out / "literal",
        np.asarray(lit_sw.speeds),
        np.asarray(lit_sw.eigenvalues),
        mode_names=mode_names(literal),
        flutter_speed=lit.flutter_speed_m_s,
        title="Table 1 read literally",
    )
    return figs, {"speeds": np.asarray(sw.speeds), "eigenvalues": np.asarray(sw.eigenvalues)}


STAGES = (
    ("uncontrolled flutter, Table 1 read literally, calibration", 10),
    ("Goland wing and Hodges & Pierce typical section", 5),
    ("linear and semi-active control (the paper's Table 2)", 90),
    ("eigenvalue sweeps (Fig. 3)", 10),
    ("time histories (Figs. 4 and 6-10)", 40),
    ("stability maps over the initial amplitude", 120),
    ("optimised passive design (soft flexible aileron)", 20),
    ("MR dampers placed for the semi-active boundary (soft flexible aileron)", 420),
)
"""The stages in order, with their usual seconds on 2 cores (full run, warm cache): what
the progress estimates from."""

QUICK_SECONDS = 0.25
"""About how much of a stage's time --quick takes (smaller grids, fewer starts)."""


def reproduce(
    cfg: Config,
    out: str | pathlib.Path,
    progress: Callable[[str], None] = lambda msg: None,
    quick: bool = False,
) -> dict:
    """Run every stage, write ``report.md``, ``report.html``, ``results.json`` (also as
    ``result.json``), ``config.toml``, ``arrays.npz`` and the figures into ``out``, and
    return the results. ``quick``: the same report on smaller grids."""
    out = pathlib.Path(out)
    began = time.perf_counter()
    literal = presets.hu_zhou_2007_literal()
    scale = QUICK_SECONDS if quick else 1.0
    left = [scale * t for _, t in STAGES]

    def stage(k: int):
        name = STAGES[k][0]
        progress(
            f"stage {k + 1} of {len(STAGES)}: {name} (about {sum(left[k:]):.0f} s left, "
            f"{time.perf_counter() - began:.0f} s so far)"
        )

    stage(0)
    reports, results, rows = _stage_paper(cfg, literal)
    stage(1)
    bench, bench_rows = _stage_benchmarks()
    results.update(bench)
    stage(2)
    control, control_rows = _stage_control(cfg, reports[0], progress)
    results["control"] = control
    rows += bench_rows + control_rows
    stage(3)
    figs, arrays = _stage_figures(cfg, literal, reports, out, quick)
    stage(4)
    figs += _stage_time_figures(cfg, out, arrays)
    stage(5)
    maps, map_figs, map_text = _stage_maps(cfg, out, progress, quick)
    results["stability_maps"] = maps
    for name, m in (maps.get("maps") or {}).items():
        key = name.replace("-", "_")
        arrays[f"map_{key}_growth_rate_per_s"] = np.array(m["growth_rate_per_s"], float)
        arrays[f"map_{key}_speeds_m_s"] = np.asarray(m["speeds_m_s"], float)
        arrays[f"map_{key}_amplitudes_deg"] = np.asarray(m["amplitudes_deg"], float)
    stage(6)
    design, design_figs, design_text = _stage_design(cfg, out, progress, quick)
    results["design"] = design
    stage(7)
    semi, semi_figs, semi_text = _stage_semi_active(cfg, out, progress, quick)
    results["semi_active_design"] = semi
    for name, r in semi.items():
        if isinstance(r, dict) and r.get("landscape"):
            key = name.replace("-", "_")
            land = r["landscape"]["boundary_m_s"]
            arrays[f"semi_active_{key}_landscape_y_m"] = np.asarray(r["landscape"]["y_m"])
            arrays[f"semi_active_{key}_landscape_m_s"] = np.array(
                [[np.nan if v is None else v for v in row] for row in land], float
            )
    figs += map_figs + design_figs + semi_figs
    cal = results["calibration"]
    sections = [
        f"Configuration: `{cfg.name}` (resolved in `config.toml`)"
        + (", quick run: smaller grids and searches than the full report" if quick else "")
        + ".",
        "",
        "## The paper's numbers and the benchmarks",
        "",
        *table_lines(rows),
        "",
        f"Calibrated stiffness factor F = {cal['stiffness_factor']:.10g}: every stiffness "
        "of Table 1 times F, so that the wing flutters at the paper's 12.5 m/s. The flutter "
        "speed scales exactly as sqrt(F) (all stiffnesses scaled together, no structural "
        "damping), so the scaling estimate (12.5 / U_literal)^2 = "
        f"{cal['initial_factor']:.10g} is the answer already; the Newton iteration on the "
        f"flutter speed confirms it in {cal['newton_steps']} step(s). "
        f"F / ((2 pi)^2 m) = {cal['factor_over_4pi2_mass']:.5f}.",
        "",
        map_text,
        design_text,
        semi_text,
    ]
    result = {
        "preset": cfg.name,
        "quick": quick,
        **results,
        "table": [
            {
                "quantity": r.quantity,
                "reference": r.reference,
                "value": r.value,
                "difference_percent": r.difference_percent,
                "reason": r.reason,
            }
            for r in rows
        ],
        "report": "report.html",
        "figures": [str(p.relative_to(out)) for p in figs],
    }
    prov = provenance(time.perf_counter() - began)
    write_report(out, "harwing reproduce: Hu & Zhou (2007) and beyond", sections, figs, prov)
    result["provenance"] = prov
    write_run(out, result, to_toml(cfg), **arrays)
    write_json(out / "results.json", {"harwing_version": prov["harwing_version"], **result})
    progress(f"report.html and report.md written ({prov['run_time_s']:.0f} s)")
    return result
