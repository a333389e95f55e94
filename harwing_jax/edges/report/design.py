"""The report's optimised passive design: viscous dampers on the soft, flexible aileron,
placed and sized for the flutter speed within the paper layout's total size."""

from __future__ import annotations

import pathlib

import numpy as np

from ...params import Config
from .semi_active import DESIGN_WING, soft_wing
from .table import fmt

__all__ = ["stage_design"]


def stage_design(cfg: Config, out: pathlib.Path, progress, quick: bool = False):
    """(results, figures, markdown, arrays) of the optimised passive design against the
    paper's layout, same total size; the arrays are the figures' (``design_*``)."""
    from ...services.design import objective_map, optimize
    from ..figures.design import save_design_figures

    if cfg.dampers.n_dampers != 2:
        return {"skipped": "the optimised-design section needs two dampers"}, [], "", {}
    soft = soft_wing(cfg)
    rep = optimize(soft, progress=progress, starts=2 if quick else None)
    result = rep.to_dict()
    grid = objective_map(soft, rep)
    figs = save_design_figures(
        out / "design", result, rep.history, float(soft.wing.semispan), grid
    )
    y1, y2, values, _ = grid  # the paths are in the results' starts
    arrays = {
        "design_history_objective": np.asarray(rep.history.objective, float),
        "design_history_kkt_residual": np.asarray(rep.history.kkt_residual, float),
        "design_map_y1_m": np.asarray(y1, float),
        "design_map_y2_m": np.asarray(y2, float),
        "design_map_objective": np.asarray(values, float),
    }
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
    return result, figs, text, arrays
