"""Figures of a damper design optimisation: the history per start, the layout on the span,
and for two dampers the objective over (y1, y2) with the optimiser's paths.

Plain arrays in, :class:`matplotlib.figure.Figure` out (no pyplot state), as in
:mod:`.sweeps`.
"""

from __future__ import annotations

import pathlib

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..io import write_figure

__all__ = ["history_figure", "layout_figure", "map_figure", "save_design_figures"]


def history_figure(
    objective: np.ndarray, kkt_residual: np.ndarray, *, name: str, unit: str, labels=None
):
    """objective, kkt_residual: (starts, steps + 1), NaN after a start stopped."""
    fig = Figure(figsize=(6.4, 5.2))
    top, bottom = fig.subplots(2, 1, sharex=True)
    for j in range(objective.shape[0]):
        label = labels[j] if labels else ("configured design" if j == 0 else f"start {j}")
        top.plot(objective[j], lw=1.4 if j == 0 else 0.9, label=label)
        bottom.semilogy(np.abs(kkt_residual[j]), lw=1.4 if j == 0 else 0.9)
    top.set_ylabel(name.replace("-", " ") + (f" ({unit})" if unit else ""))
    top.legend(fontsize=6, ncol=2)
    top.grid(alpha=0.3)
    bottom.set_ylabel("KKT residual")
    bottom.set_xlabel("step")
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def layout_figure(semispan: float, initial: dict, optimized: dict, *, title: str = ""):
    """The damper stations on the span, marker area proportional to the viscous size; a
    damper the design does not need (``damper_needed`` false: a size below NEGLIGIBLE_SIZE
    of the total) is drawn as an open cross, labelled "not needed"."""
    fig = Figure(figsize=(6.4, 2.8))
    ax = fig.subplots()
    ax.axhline(0, color="0.5", lw=6, alpha=0.25, solid_capstyle="butt")
    biggest = max(max(initial["viscous_size"] or [1.0]), max(optimized["viscous_size"] or [1.0]))
    for row, design, colour, label in (
        (0.5, initial, "tab:gray", "configured"),
        (-0.5, optimized, "tab:red", "optimised"),
    ):
        y = np.asarray(design["damper_positions_m"], float)
        c = np.asarray(design["viscous_size"], float)
        needed = np.asarray(design.get("damper_needed", [True] * len(c)), bool)
        # dampers at one station (within 1 mm) are one marker of their total size
        stations = {}
        for yy, cc, need in zip(y, c, needed, strict=True):
            stations.setdefault(round(float(yy), 3), []).append((cc, need))
        for yy, parts in stations.items():
            sizes = [cc for cc, need in parts if need]
            if sizes:
                ax.scatter([yy], [row], s=20 + 400 * sum(sizes) / biggest, color=colour,
                           alpha=0.7)  # fmt: skip
                text = " + ".join(f"{cc:.2f}" for cc in sizes)
            else:
                ax.scatter([yy], [row], marker="x", color=colour, s=30)
                text = "not needed"
            ax.annotate(text, (yy, row), textcoords="offset points", xytext=(0, 9),
                        ha="center", fontsize=7)  # fmt: skip
        speed = design.get("flutter_speed_m_s")
        tail = f", flutter {speed:.2f} m/s" if speed else ""
        ax.text(0.0, row + 0.38, f"{label}{tail}", ha="left", va="center", fontsize=8)
    ax.set_xlim(-0.05 * semispan, 1.05 * semispan)
    ax.set_ylim(-1.2, 1.2)
    ax.set_yticks([])
    ax.set_xlabel(f"span station y (m); root at 0, tip at {semispan:.3g} m")
    ax.set_title(title or "damper layout (marker area: viscous size, N m s/rad)", fontsize=9)
    fig.tight_layout()
    return fig


def map_figure(y1, y2, values, paths, *, name: str, unit: str, best=None):
    """values (n1, n2) over the grid y1 x y2 (NaN where undefined); paths: list of (steps, 2)."""
    fig = Figure(figsize=(5.6, 4.8))
    ax = fig.subplots()
    mesh = ax.pcolormesh(y1, y2, np.asarray(values).T, shading="auto", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=name.replace("-", " ") + (f" ({unit})" if unit else ""))
    for j, p in enumerate(paths):
        p = np.asarray(p)
        p = p[np.all(np.isfinite(p), axis=1)]
        if p.size:
            colour, z = ("w", 2) if j else ("r", 3)  # the configured start on top
            ax.plot(p[:, 0], p[:, 1], "-", color=colour, lw=0.9, zorder=z)
            ax.plot(p[0, 0], p[0, 1], "o", color=colour, ms=3, zorder=z)
            ax.plot(p[-1, 0], p[-1, 1], "x", color=colour, ms=5, zorder=z)
    if best is not None:
        ax.plot(*best, "*", color="gold", ms=12, mec="k", zorder=4)
    # proxies: the white paths would be invisible on the white page below the map
    handles = [
        Line2D([], [], color="r", lw=0.9, label="configured start"),
        Line2D([], [], color="0.55", lw=0.9, label="other starts (white)"),
        Line2D([], [], color="k", marker="o", ms=3, ls="", label="start"),
        Line2D([], [], color="k", marker="x", ms=5, ls="", label="end"),
    ]
    if best is not None:
        handles.append(
            Line2D([], [], color="gold", marker="*", ms=10, mec="k", ls="", label="optimum")
        )
    ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14),
              ncol=5, frameon=False)  # fmt: skip
    ax.set_xlabel("y1 (m)")
    ax.set_ylabel("y2 (m)")
    ax.set_title(
        "objective with the optimised total shared evenly; paths of every start", fontsize=9
    )
    fig.tight_layout()
    return fig


def save_design_figures(out, result: dict, history, semispan: float, grid=None):
    """Write the figures into ``out`` (``history``: an OptimizeHistory); returns their
    paths."""
    out = pathlib.Path(out)
    labels = [s["kind"] for s in result.get("starts", [])] or None
    paths = [
        write_figure(
            out / "optimize_history.png",
            history_figure(
                history.objective,
                history.kkt_residual,
                name=result["objective"],
                unit=result["objective_unit"],
                labels=labels,
            ),
        ),
        write_figure(
            out / "damper_layout.png",
            layout_figure(semispan, result["initial"], result["optimized"]),
        ),
    ]
    if grid is not None:
        y1, y2, values, paths_xy = grid
        best = result["optimized"]["damper_positions_m"]
        paths.append(
            write_figure(
                out / "objective_map.png",
                map_figure(
                    y1,
                    y2,
                    values,
                    paths_xy,
                    name=result["objective"],
                    unit=result["objective_unit"],
                    best=best,
                ),
            )
        )
    return paths
