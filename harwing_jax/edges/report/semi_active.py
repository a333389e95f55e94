"""The semi-active design stage of ``harwing reproduce``: the MR dampers placed for the
hard-law boundary of MR Vmax and clipped-optimal on the soft, flexible aileron, the paper
layout against the optimised one (boundaries, robustness, the landscape) and the runs at a
speed between the two boundaries, where one layout decays and the other does not."""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from ...params import Config

__all__ = ["DESIGN_WING", "SCHEMES", "SEARCH", "soft_wing", "stage_semi_active"]

SCHEMES = ("mr-on", "clipped")
"""MR dampers at Vmax, and Dyke's clipped-optimal law."""

SEARCH = {"landscape": 5, "starts": 3, "steps": 12}
"""Smaller than ``harwing optimize``'s defaults (7, 4, 30), so that the stage fits the
report's time: a 5 x 5 landscape (15 layouts), three starts, at most 12 iterations."""


DESIGN_WING = {"n_aileron": 3, "aileron_stiffness": 14.0}
"""The soft, flexible aileron on which damper positions matter (README, "Damper design"):
with the paper's single aileron shape every station sees the same motion."""


def soft_wing(cfg: Config) -> Config:
    """``cfg`` on the soft, flexible aileron of DESIGN_WING."""
    return dataclasses.replace(
        cfg,
        model=dataclasses.replace(cfg.model, n_aileron=DESIGN_WING["n_aileron"]),
        wing=dataclasses.replace(cfg.wing, aileron_stiffness=DESIGN_WING["aileron_stiffness"]),
    )


def _layout_cell(d: dict) -> str:
    where = ", ".join(f"{p:.3f}" for p in d["damper_positions_m"])
    return f"({where}) m, {d['lever_arm_m']:.3f} m"


def _speed_cell(b, outcome: str, speeds) -> str:
    if b is not None:
        return f"{b:.2f}"
    if outcome == "stable everywhere":
        return f"none to {speeds[-1]:.1f}"
    if outcome.startswith("unstable"):
        return f"below {speeds[0]:.2f}"
    return outcome


QUICK = {"landscape": 3, "starts": 2, "steps": 3}
"""--quick: MR Vmax only, a 3 x 3 landscape, two starts, three iterations."""


def stage_semi_active(cfg: Config, out: pathlib.Path, progress, quick: bool = False):
    """(results, figures, markdown, arrays) of the semi-active design for each of SCHEMES
    (MR Vmax alone with ``quick``); the arrays are the figures' (``semi_active_<scheme>_*``)."""
    search = QUICK if quick else SEARCH
    schemes = SCHEMES[:1] if quick else SCHEMES
    from ...services.design import semi_active_design
    from ...services.design.semi_active_request import with_layout
    from ...services.timedomain import simulate
    from ...simulate import end_index
    from ..figures.semi_active import histories_figure, save_semi_active_figures
    from ..io import write_figure

    if cfg.dampers.n_dampers != 2:
        return {"skipped": "the semi-active design section needs two dampers"}, [], "", {}
    soft = soft_wing(cfg)
    results, figs, arrays = {}, [], {}
    lines = [
        "## Dampers placed for the semi-active boundary",
        "",
        "MR dampers on the soft, flexible aileron, placed (and their lever arm sized within "
        "[0.1, 0.3] m) to raise the hard-law stability boundary at "
        f"{soft.simulation.initial_aileron_deg:g} deg by a batched compass search "
        f"(landscape {search['landscape']} x {search['landscape']}, {search['starts']} starts, "
        f"at most {search['steps']} iterations). Boundaries in m/s.",
        "",
        "| scheme | layout | positions, lever arm | 3 deg | 10 deg | 20 deg | 10 deg, the "
        "other initial mode |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in schemes:
        progress(f"semi-active design for {name}")
        rep = semi_active_design(soft, control=name, progress=progress, **search)
        result = rep.to_dict()
        result.pop("wall_time_s", None)  # the report's times are in its provenance
        figs += save_semi_active_figures(out / f"semi_active_{name}", result)
        key = f"semi_active_{name.replace('-', '_')}"
        rob = rep.robustness
        if result.get("landscape"):
            land = result["landscape"]
            arrays[f"{key}_landscape_y_m"] = np.asarray(land["y_m"], float)
            arrays[f"{key}_landscape_m_s"] = np.array(land["boundary_m_s"], dtype=float)
        arrays[f"{key}_robustness_sizes"] = np.asarray(rob["sizes"], float)
        for which in ("paper", "optimized"):
            arrays[f"{key}_robustness_{which}_m_s"] = np.array(
                rob["boundary_m_s"][which], dtype=float
            )
        for which in ("paper", "optimized"):
            d = result[which]
            speeds = result["speeds_m_s"]
            cells = " | ".join(
                _speed_cell(b, o, speeds)
                for b, o in zip(rob["boundary_m_s"][which], rob["outcome"][which], strict=True)
            )
            other = _speed_cell(
                rob["other_mode_boundary_m_s"][which], rob["other_mode_outcome"][which], speeds
            )
            lines.append(f"| {name} | {which} | {_layout_cell(d)} | {cells} | {other} |")
        a, b = rep.paper["boundary_m_s"], rep.optimized["boundary_m_s"]
        if a is not None and b is not None and b > a:
            speed = 0.5 * (a + b)  # between the boundaries: one layout decays, one does not
            runs = {}
            for which, label in (("paper", "paper layout"), ("optimized", "optimised layout")):
                d = result[which]
                r = simulate(
                    with_layout(soft, d["damper_positions_m"], d["lever_arm_m"]), speed, name
                )
                h = r.history
                end = int(end_index(h)) + 1  # a diverged run's held states are not drawn
                runs[label] = (np.asarray(h.t)[:end], np.asarray(h.energy)[:end],
                               np.asarray(h.tip[:end, 2]), r.verdict)  # fmt: skip
                for field, v in zip(("t", "energy", "aileron"), runs[label][:3], strict=True):
                    arrays[f"{key}_histories_{which}_{field}"] = v
                result[f"{which}_at_{speed:.3f}_m_s"] = r.verdict
            figs.append(
                write_figure(
                    out / f"semi_active_{name}" / "histories.png",
                    histories_figure(speed, name, runs),
                )
            )
            result["between_speed_m_s"] = speed
        result["verdict"] = rob.get("verdict")
        results[name] = result
    lines += [""] + [f"- {name}: {results[name]['verdict']}." for name in schemes] + [""]
    return results, figs, "\n".join(lines) + "\n", arrays
