"""Figures of the semi-active design search: the boundary over (y1, y2) with every start's
path, and the paper and optimised layouts compared at other initial sizes and modes.

The report's dictionary in (:meth:`SemiActiveDesignReport.to_dict`), figures out.
"""

from __future__ import annotations

import pathlib

import numpy as np
from matplotlib.figure import Figure

from ..io import write_figure
from .stability import scheme_words

__all__ = [
    "histories_figure",
    "landscape_figure",
    "robustness_figure",
    "save_semi_active_figures",
]

_START_COLOURS = ("tab:red", "white", "tab:cyan", "tab:orange", "tab:pink", "tab:olive")


def landscape_figure(result: dict) -> Figure:
    land = result["landscape"]
    y = np.asarray(land["y_m"], float)
    values = np.array(
        [[np.nan if v is None else v for v in row] for row in land["boundary_m_s"]], float
    )
    fig = Figure(figsize=(6.4, 6.4))
    ax = fig.subplots()
    # a cell around each grid point, cut at the bounds: a table of bisections, not a surface
    edges = np.concatenate([y[:1], (y[1:] + y[:-1]) / 2, y[-1:]])
    mesh = ax.pcolormesh(edges, edges, values.T, cmap="viridis", shading="flat")
    fig.colorbar(mesh, ax=ax, label=f"{scheme_words(result['control'])} boundary (m/s)")
    top = result["speeds_m_s"][-1]
    for i in range(y.size):
        for j in range(y.size):
            outcome = land["outcome"][i][j]
            if outcome == "stable everywhere":
                ax.text(y[i], y[j], "+", ha="center", va="center", color="k", fontsize=9)
    for k, start in enumerate(result["starts"]):
        path = np.array([p["damper_positions_m"] for p in start["path"]], float)
        colour = _START_COLOURS[k % len(_START_COLOURS)]
        ax.plot(path[:, 0], path[:, 1], "-", color=colour, lw=1.2)
        ax.plot(path[0, 0], path[0, 1], "o", color=colour, ms=4, mec="k", mew=0.5,
                label=f"start {k + 1}: {start['kind']}")  # fmt: skip
        ax.plot(path[-1, 0], path[-1, 1], "x", color=colour, ms=6)
    paper = result["paper"]["damper_positions_m"]
    best = result["optimized"]["damper_positions_m"]
    ax.plot(*paper, "s", color="none", mec="r", ms=10, mew=1.5, label="paper layout")
    ax.plot(*best, "*", color="gold", ms=14, mec="k", label="optimised layout")
    ax.set_xlabel("damper 1 position y1 (m)")
    ax.set_ylabel("damper 2 position y2 (m)")
    pad = 0.04 * (y[-1] - y[0])  # markers on the bounds (a damper at the tip) stay whole
    ax.set_xlim(y[0] - pad, y[-1] + pad)
    ax.set_ylim(y[0] - pad, y[-1] + pad)
    ax.set_aspect("equal")
    ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)
    size = result["initial_size"]
    ax.set_title(
        f"{scheme_words(result['control'])} boundary at {size['value']:g} {size['unit']}, "
        f"lever arm {land['lever_arm_m']:g} m (symmetric: the dampers are alike)\n"
        f"search paths (o start, x end; the lever arm moves too); + : decays up to {top:.3g} m/s",
        fontsize=8,
    )
    fig.tight_layout()
    return fig


def robustness_figure(result: dict) -> Figure:
    rob = result["robustness"]
    sizes = np.asarray(rob["sizes"], float)
    unit = result["initial_size"]["unit"]
    top = result["speeds_m_s"][-1]
    fig = Figure(figsize=(6.4, 4.2))
    ax = fig.subplots()
    for name, colour, label, ms in (("paper", "tab:blue", "paper layout", 12),
                                    ("optimized", "tab:red", "optimised layout", 7)):  # fmt: skip
        b = rob["boundary_m_s"][name]
        outcome = rob["outcome"][name]
        found = np.array([np.nan if v is None else v for v in b], float)
        ax.plot(sizes, found, "o-", color=colour, label=f"{label}, {rob['initial_mode']}")
        above = [s for s, o in zip(sizes, outcome, strict=True) if o == "stable everywhere"]
        if above:
            ax.plot(above, [top] * len(above), "^", color=colour, ms=ms, mfc="none")
        other = rob["other_mode_boundary_m_s"][name]
        if other is not None:
            ax.plot([result["initial_size"]["value"]], [other], "D", color=colour, mfc="none",
                    ms=8, label=f"{label}, {rob['other_initial_mode']}")  # fmt: skip
    ax.set_xscale("log")
    ax.set_xticks(sizes)
    ax.set_xticklabels([f"{s:g}" for s in sizes])
    ax.minorticks_off()
    ax.set_xlabel(f"initial tip aileron amplitude ({unit})" if unit == "deg" else
                  f"initial structural energy ({unit})")  # fmt: skip
    ax.set_ylabel(f"{scheme_words(result['control'])} boundary (m/s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"robust or lucky: triangles decay up to {top:.3g} m/s (no boundary below)",
                 fontsize=9)  # fmt: skip
    fig.tight_layout()
    return fig


def save_semi_active_figures(out, result: dict) -> list[pathlib.Path]:
    out = pathlib.Path(out)
    paths = [write_figure(out / "semi_active_robustness.png", robustness_figure(result))]
    if result.get("landscape"):
        paths.insert(0, write_figure(out / "semi_active_landscape.png", landscape_figure(result)))
    return paths


def histories_figure(speed: float, control: str, runs: dict) -> Figure:
    """``runs``: label -> (t s, energy J, tip aileron rad, verdict) of the layouts at one
    speed between their boundaries."""
    fig = Figure(figsize=(6.4, 5.2))
    top, bottom = fig.subplots(2, 1, sharex=True)
    for (label, (t, energy, aileron, verdict)), colour in zip(
        runs.items(), ("tab:blue", "tab:red"), strict=False
    ):
        if verdict == "diverged":  # the run stopped there; nothing after it was computed
            verdict = f"diverged at {t[-1]:.2f} s (stopped)"
        top.semilogy(t, energy / energy[0], color=colour, lw=1.0, label=f"{label}: {verdict}")
        bottom.plot(t, np.rad2deg(aileron), color=colour, lw=0.8)
        if verdict.startswith("diverged"):
            top.plot(t[-1], energy[-1] / energy[0], "x", color=colour, ms=8)
            bottom.plot(t[-1], np.rad2deg(aileron[-1]), "x", color=colour, ms=8)
    top.set_ylabel("structural energy / initial")
    top.grid(alpha=0.3)
    top.legend(fontsize=7)
    top.set_title(
        f"{scheme_words(control)} at {speed:.2f} m/s, between the two layouts' boundaries",
        fontsize=9,
    )
    bottom.set_ylabel("tip aileron (deg)")
    bottom.set_xlabel("time (s)")
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    return fig
