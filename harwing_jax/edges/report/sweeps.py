"""The report's eigenvalue sweeps (the paper's Fig. 3): real parts, root locus, V-g and V-f
of the configuration and of Table 1 read literally, and V-g and V-f of the wing closed by
the passive dampers and by the active LQG (its design fixed at the uncontrolled flutter
speed, as in the table's row)."""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from ...params import Config
from ...services.api import FlutterReport, flutter
from ...services.sweep import mode_names, sweep

__all__ = ["stage_sweeps"]


def _sweep_range(rep: FlutterReport) -> tuple[float, float]:
    # The paper's Fig. 3 spans about 2.4 flutter speeds (0-30 m/s around 12.5 m/s).
    hi = 2.4 * rep.flutter_speed_m_s if rep.found else rep.speed_max
    return rep.speed_min, min(hi, rep.speed_max)


def stage_sweeps(cfg: Config, literal: Config, reports, out: pathlib.Path, quick=False):
    """Fig. 3 (real parts, root locus, V-g, V-f) for the configuration and the literal wing,
    V-g and V-f with the passive dampers and the active LQG: (figures, arrays)."""
    from ..figures.sweeps import save_sweep_figures, vf_figure, vg_figure
    from ..io import write_figure

    main, lit = reports
    n = 100 if quick else 300
    sw = sweep(cfg, np.linspace(*_sweep_range(main), n))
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
    arrays = {
        "speeds": np.asarray(sw.speeds),
        "eigenvalues": np.asarray(sw.eigenvalues),
        "literal_speeds": np.asarray(lit_sw.speeds),
        "literal_eigenvalues": np.asarray(lit_sw.eigenvalues),
    }
    names = mode_names(cfg)
    for control, closed in _closed_loops(cfg, main).items():
        loop = sweep(closed, sw.speeds, control)
        u, lam = np.asarray(loop.speeds), np.asarray(loop.eigenvalues)
        at = flutter(closed, control).flutter_speed_m_s
        title = f"{cfg.name}: {_WORDS[control]}"
        for name, make in (("vg", vg_figure), ("vf", vf_figure)):
            fig = make(u, lam, flutter_speed=at, title=title, mode_names=names)
            figs.append(write_figure(out / f"sweep_{control}" / f"{name}.png", fig))
        arrays[f"{control}_eigenvalues"] = lam
    return figs, arrays


_WORDS = {"passive": "passive viscous dampers", "active": "active LQG, design fixed at U_F"}


def _closed_loops(cfg: Config, main: FlutterReport) -> dict[str, Config]:
    """The configurations of the closed-loop sweeps: passive as configured; active with its
    design fixed at the uncontrolled flutter speed (none without one)."""
    loops = {"passive": cfg}
    if main.found:
        design = dataclasses.replace(cfg.control, design_speed=main.flutter_speed_m_s)
        loops["active"] = dataclasses.replace(cfg, control=design)
    return loops
