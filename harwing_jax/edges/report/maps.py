"""The stability-map stage of ``harwing reproduce``: the boundary over initial amplitude of
the semi-active schemes, and the paper's 10 degrees under both eigenvector readings."""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from ...control import NONLINEAR_NAMES
from ...params import INITIAL_MODES, Config

__all__ = ["AMPLITUDES", "SPEEDS", "stage_maps"]

SCHEMES = NONLINEAR_NAMES
"""The semi-active schemes: clipped-optimal, MR at 0 V and at Vmax."""
AMPLITUDES = (1.0, 3.0, 10.0, 20.0)
"""deg of initial tip aileron; 10 is the paper's Fig. 4."""
SPEEDS = (10.0, 34.0, 13)
"""m/s: MIN, MAX, N of the map's grid (2 m/s apart; each boundary then narrowed)."""


def _cell(b) -> str:
    return "none" if b is None else f"{b:.2f}"


QUICK = {"amplitudes": (3.0, 10.0), "speeds": (10.0, 34.0, 7)}
"""--quick: two amplitudes on a grid 4 m/s apart (the boundaries then narrowed as ever)."""


def stage_maps(cfg: Config, out: pathlib.Path, progress, quick: bool = False):
    """(results, figures, markdown): the maps of SCHEMES under ``cfg``'s reading, and the
    boundary at 10 deg under the other reading."""
    from ...services.stability_map import linear_flutter_speeds, stability_map
    from ..figures.stability import save_stability_figures

    speeds = np.linspace(*(QUICK["speeds"] if quick else SPEEDS))
    amplitudes = QUICK["amplitudes"] if quick else AMPLITUDES
    maps = {}
    for name in SCHEMES:
        progress(f"stability map of {name} over {len(amplitudes)} amplitudes")
        maps[name] = stability_map(cfg, name, speeds, list(amplitudes), progress=progress)
    mode = cfg.simulation.initial_mode
    other = next(m for m in INITIAL_MODES if m != mode)
    other_cfg = dataclasses.replace(
        cfg, simulation=dataclasses.replace(cfg.simulation, initial_mode=other)
    )
    at_ten = {}
    for name in SCHEMES:
        progress(f"{name} at 10 deg, eigenvector {other}")
        at_ten[name] = stability_map(other_cfg, name, speeds, [10.0], progress=progress)
    linear = linear_flutter_speeds(cfg)
    # the describing function's estimate of the MR dampers at constant voltage, for the figure
    from ...services.describing import describing_boundary

    described = {s: describing_boundary(cfg, s, list(amplitudes)) for s in ("mr-off", "mr-on")}
    estimates = {
        f"{s}, describing function": (d.boundary_m_s, list(amplitudes))
        for s, d in described.items()
    }
    figs = save_stability_figures(
        out / "stability", [dataclasses.asdict(m) for m in maps.values()], linear,
        estimates=estimates, title=cfg.name,
    )  # fmt: skip
    head = "| scheme | " + " | ".join(f"{a:g} deg" for a in amplitudes)
    lines = [
        f"## Stability boundary over the initial amplitude (eigenvector {mode})",
        "",
        "The lowest speed (m/s) whose run does not decay, per initial tip aileron amplitude; "
        f"at 10 deg with the eigenvector {other}: the last column.",
        "",
        head + f" | 10 deg, {other} |",
        "|---|" + "---|" * (len(amplitudes) + 1),
    ]
    for name, m in maps.items():
        cells = " | ".join(_cell(b) for b in m.boundary_m_s)
        lines.append(f"| {name} | {cells} | {_cell(at_ten[name].boundary_m_s[0])} |")
    lines.append("")
    results = {
        "initial_mode": mode,
        "maps": {k: m.to_dict() for k, m in maps.items()},
        f"at_10_deg_{other.replace('-', '_')}": {k: m.boundary_m_s[0] for k, m in at_ten.items()},
        "linear_flutter_m_s": linear,
        "describing_function_m_s": {s: d.boundary_m_s for s, d in described.items()},
    }
    return results, figs, "\n".join(lines) + "\n"
