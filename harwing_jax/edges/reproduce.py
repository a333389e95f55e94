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
from collections.abc import Callable

import numpy as np

from .. import presets
from ..config import to_toml
from ..control import NONLINEAR_NAMES
from ..params import Config
from ..services.api import FlutterReport, flutter
from ..services.calibration import calibrate
from ..services.sweep import sweep
from .io import write_run, write_text
from .reproduce_semi_active import DESIGN_WING, soft_wing

__all__ = ["PAPER", "reproduce", "summary_text"]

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


@dataclasses.dataclass(frozen=True)
class Row:
    quantity: str
    reference: float
    value: float | None
    reason: str

    @property
    def difference_percent(self) -> float | None:
        if self.value is None:
            return None
        return 100.0 * (self.value - self.reference) / self.reference


def _fmt(v, digits=4):
    if v is None:
        return "n/a"
    return f"{v:.{digits}g}" if abs(v) < 1e4 else f"{v:.6g}"


def _sweep_range(rep: FlutterReport) -> tuple[float, float]:
    # The paper's Fig. 3 spans about 2.4 flutter speeds (0-30 m/s around 12.5 m/s).
    hi = 2.4 * rep.flutter_speed_m_s if rep.found else rep.speed_max
    return rep.speed_min, min(hi, rep.speed_max)


def _reduced_frequency(rep: FlutterReport, semichord: float) -> float | None:
    if not rep.found:
        return None
    return 2 * math.pi * rep.flutter_frequency_hz * semichord / rep.flutter_speed_m_s


def _stage_maps(cfg: Config, out: pathlib.Path, progress):
    from .reproduce_maps import stage_maps

    return stage_maps(cfg, out, progress)


def _stage_semi_active(cfg: Config, out: pathlib.Path, progress):
    from .reproduce_semi_active import stage_semi_active

    return stage_semi_active(cfg, out, progress)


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
            "Table 1's stiffnesses are about 2000 times too small for 12.5 m/s "
            "(see the README); the mechanism is the paper's",
        ),
        Row(
            "Uncontrolled flutter frequency, Table 1 read literally (Hz)",
            PAPER["flutter_frequency_hz"],
            lit.flutter_frequency_hz,
            f"same cause; reduced frequency k = "
            f"{_fmt(_reduced_frequency(lit, literal.wing.semichord), 3)} vs the paper's "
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
            f"C_D = {size:.4g} N m s/rad per damper from the LQR gain at {_fmt(u0)} m/s with "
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
            f"{_fmt(semi['mr-off'].flutter_speed_m_s)}, at Vmax: "
            f"{_fmt(semi['mr-on'].flutter_speed_m_s)} m/s; depends on amplitude and r_D",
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


def _stage_time_figures(cfg: Config, out: pathlib.Path):
    """Figs. 4 and 6-10: tip histories at 12.5 and 15.5 m/s, uncontrolled beneath."""
    from ..services.timedomain import simulate
    from .plots_time import save_time_figures

    figs = []
    for speed in (12.5, 15.5):
        base = simulate(cfg, speed, "none").history
        for name in ("clipped", "passive"):
            run = simulate(cfg, speed, name)
            figs += save_time_figures(
                out / f"time_{name}_{speed:g}",
                run.history,
                base,
                control=name,
                speed=speed,
                lever_arm=float(cfg.dampers.lever_arm),
                title=cfg.name,
            )
    return figs


def _stage_design(cfg: Config, out: pathlib.Path, progress):
    """The optimised passive design against the paper's layout, same total size."""
    from ..services.design import objective_map, optimize
    from .plots_design import save_design_figures

    if cfg.dampers.n_dampers != 2:
        return {"skipped": "the optimised-design section needs two dampers"}, [], ""
    soft = soft_wing(cfg)
    rep = optimize(soft, progress=progress)
    result = rep.to_dict()
    grid = objective_map(soft, rep)
    figs = save_design_figures(
        out / "design", result, rep.history, float(soft.wing.semispan), grid
    )
    a, b = rep.initial, rep.optimized

    def cells(d):
        y = ", ".join(f"{v:.3f}" for v in d.damper_positions_m)
        c = ", ".join(f"{v:.3f}" for v in d.viscous_size)
        return f"{y} | {c} | {_fmt(d.flutter_speed_m_s, 6)}"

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


def _stage_figures(cfg: Config, literal: Config, reports, out: pathlib.Path):
    """Fig. 3 (real parts, root locus, V-g, V-f) for the configuration and the literal wing."""
    from .plots import save_sweep_figures

    main, lit = reports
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
    return figs, {"speeds": np.asarray(sw.speeds), "eigenvalues": np.asarray(sw.eigenvalues)}


def _table(rows: list[Row]) -> list[str]:
    lines = [
        "| quantity | paper / benchmark | this code | difference | reason |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        d = r.difference_percent
        diff = "n/a" if d is None else f"{d:+.2f} %"
        lines.append(
            f"| {r.quantity} | {_fmt(r.reference)} | {_fmt(r.value, 6)} | {diff} | {r.reason} |"
        )
    return lines


def reproduce(
    cfg: Config, out: str | pathlib.Path, progress: Callable[[str], None] = lambda msg: None
) -> dict:
    """Run every stage, write ``report.md``, ``result.json``, ``config.toml``,
    ``arrays.npz`` and the figures into ``out``, and return the results."""
    out = pathlib.Path(out)
    literal = presets.hu_zhou_2007_literal()
    progress(f"uncontrolled flutter of {cfg.name}, Table 1 read literally, calibration")
    reports, results, rows = _stage_paper(cfg, literal)
    progress("Goland wing and Hodges & Pierce typical section")
    bench, bench_rows = _stage_benchmarks()
    results.update(bench)
    control, control_rows = _stage_control(cfg, reports[0], progress)
    results["control"] = control
    rows += bench_rows + control_rows
    progress("eigenvalue sweeps for Fig. 3")
    figs, arrays = _stage_figures(cfg, literal, reports, out)
    progress("time histories for Figs. 4 and 6-10")
    figs += _stage_time_figures(cfg, out)
    progress("stability maps over the initial amplitude")
    maps, map_figs, map_text = _stage_maps(cfg, out, progress)
    results["stability_maps"] = maps
    figs += map_figs
    progress("optimised damper design (soft flexible aileron)")
    design, design_figs, design_text = _stage_design(cfg, out, progress)
    results["design"] = design
    figs += design_figs
    progress("MR dampers placed for the semi-active boundary (soft flexible aileron)")
    semi, semi_figs, semi_text = _stage_semi_active(cfg, out, progress)
    results["semi_active_design"] = semi
    figs += semi_figs
    cal = results["calibration"]
    report = [
        "# harwing reproduce",
        "",
        f"Configuration: `{cfg.name}` (resolved in `config.toml`).",
        "",
        *_table(rows),
        "",
        f"Calibrated stiffness factor F = {cal['stiffness_factor']:.10g} "
        f"({cal['newton_steps']} Newton step(s) from {cal['initial_factor']:.10g}); "
        f"F / ((2 pi)^2 m) = {cal['factor_over_4pi2_mass']:.5f}.",
        "",
        map_text,
        design_text,
        semi_text,
        "Figures: " + ", ".join(str(p.relative_to(out)) for p in figs),
        "",
    ]
    write_text(out / "report.md", "\n".join(report))
    result = {
        "preset": cfg.name,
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
        "report": "report.md",
        "figures": [str(p.relative_to(out)) for p in figs],
    }
    write_run(out, result, to_toml(cfg), **arrays)
    progress("report.md written")
    return result


def summary_text(result: dict) -> str:
    """The comparison table of a :func:`reproduce` result as aligned plain text."""
    head = ("quantity", "paper", "this code", "difference")
    body = [
        (
            row["quantity"],
            _fmt(row["reference"]),
            _fmt(row["value"], 6),
            "n/a" if row["difference_percent"] is None else f"{row['difference_percent']:+.2f} %",
        )
        for row in result["table"]
    ]
    widths = [max(len(r[i]) for r in (head, *body)) for i in range(4)]

    def line(r):
        return "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        )

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(head), rule, *map(line, body), "", f"report: {result['report']}"])
