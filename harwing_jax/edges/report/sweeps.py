"""The report's eigenvalue sweeps (the paper's Fig. 3): real parts, root locus, V-g and V-f
of the configuration and of Table 1 read literally."""

from __future__ import annotations

import pathlib

import numpy as np

from ...params import Config
from ...services.api import FlutterReport
from ...services.sweep import mode_names, sweep

__all__ = ["stage_sweeps"]


def _sweep_range(rep: FlutterReport) -> tuple[float, float]:
    # The paper's Fig. 3 spans about 2.4 flutter speeds (0-30 m/s around 12.5 m/s).
    hi = 2.4 * rep.flutter_speed_m_s if rep.found else rep.speed_max
    return rep.speed_min, min(hi, rep.speed_max)


def stage_sweeps(cfg: Config, literal: Config, reports, out: pathlib.Path, quick=False):
    """Fig. 3 (real parts, root locus, V-g, V-f) for the configuration and the literal wing."""
    from ..figures.sweeps import save_sweep_figures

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
    return figs, arrays
