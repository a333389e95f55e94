"""Figures of stability maps: the boundary curves of several schemes over (speed, initial
size), and each scheme's growth rates as a map. Figure objects, no pyplot (as
:mod:`harwing_jax.edges.plots`)."""

from __future__ import annotations

import pathlib

import numpy as np
from matplotlib.colors import SymLogNorm
from matplotlib.figure import Figure

from .io import write_figure

__all__ = ["boundary_figure", "growth_figure", "save_stability_figures"]

_LINEAR_STYLE = {"none": ("0.3", "--"), "passive": ("tab:green", ":")}


def _size_label(by: str) -> str:
    return "initial tip aileron (deg)" if by == "aileron" else "initial structural energy (J)"


def boundary_figure(
    maps: list[dict], linear: dict, *, estimates: dict | None = None, title: str = ""
) -> Figure:
    """Per scheme, the boundary speed against the initial size: runs to the right of a
    curve do not decay. ``linear``: flutter speeds (m/s) of linear schemes, drawn as
    vertical lines since they do not depend on the size. A size whose runs decay at every
    speed mapped is marked at the right edge with an arrow. ``estimates``: label ->
    (boundary speeds, sizes) of other estimates (the describing function), drawn dashed."""
    fig = Figure(figsize=(7.0, 4.8))
    ax = fig.subplots()
    by = maps[0]["by"]
    top = max(max(m["speeds_m_s"]) for m in maps)
    for m in maps:
        sizes = np.asarray(m["sizes"], float)
        b = np.array([np.nan if v is None else v for v in m["boundary_m_s"]])
        line = ax.plot(b, sizes, "o-", lw=1.2, ms=4, label=m["control"])[0]
        beyond = [
            s for s, v, r in zip(sizes, m["boundary_m_s"], m["reason"], strict=True)
            if v is None and r.startswith("decaying")
        ]  # fmt: skip
        if beyond:
            ax.plot(
                np.full(len(beyond), top), beyond, ">", color=line.get_color(), ms=7,
                label=f"{m['control']}: decays up to {top:g} m/s",
            )  # fmt: skip
    for label, (b, sizes) in (estimates or {}).items():
        b = np.array([np.nan if v is None else v for v in b], float)
        ax.plot(b, np.asarray(sizes, float), "x--", lw=0.9, ms=5, label=label)
    for name, speed in linear.items():
        if speed is not None:
            color, ls = _LINEAR_STYLE.get(name, ("0.5", "-."))
            ax.axvline(speed, color=color, ls=ls, lw=1.0, label=f"{name} (linear)")
    ax.set_yscale("log")
    ax.set_xlabel("airspeed U (m/s)")
    ax.set_ylabel(_size_label(by))
    ax.grid(True, which="both", lw=0.4, alpha=0.5)
    ax.legend(fontsize=8, frameon=False)
    ax.set_title(title or "stability boundary: runs to the right of a curve do not decay")
    return fig


def growth_figure(m: dict, *, title: str = "") -> Figure:
    """Growth rate (1/s) over (speed, size) with the boundary drawn on it; red grows, blue
    decays, white marks runs the solver failed or that diverged too early to measure."""
    fig = Figure(figsize=(7.0, 4.5))
    ax = fig.subplots()
    speeds = np.asarray(m["speeds_m_s"], float)
    sizes = np.asarray(m["sizes"], float)
    g = np.array(
        [[np.nan if v is None else v for v in row] for row in m["growth_rate_per_s"]], float
    )
    g = np.where(np.isfinite(g), g, np.nan)
    span = float(np.nanmax(np.abs(g))) if np.isfinite(g).any() else 1.0
    norm = SymLogNorm(linthresh=1e-3, vmin=-span, vmax=span)
    rows = np.arange(sizes.shape[0])
    mesh = ax.pcolormesh(speeds, rows, g, cmap="coolwarm", norm=norm, shading="nearest")
    b = np.array([np.nan if v is None else v for v in m["boundary_m_s"]])
    ax.plot(b, rows, "k^-", ms=5, lw=1.0, label="boundary")
    ax.set_yticks(rows, [f"{s:g}" for s in sizes])
    ax.set_xlabel("airspeed U (m/s)")
    ax.set_ylabel(_size_label(m["by"]))
    fig.colorbar(mesh, ax=ax, label="energy growth rate (1/s)")
    ax.legend(fontsize=8, frameon=False, loc="upper right")
    ax.set_title(title or f"{m['control']}: growth rate of the structural energy")
    return fig


def save_stability_figures(
    out_dir,
    maps: list[dict],
    linear: dict,
    *,
    estimates: dict | None = None,
    title: str = "",
    dpi: int = 130,
) -> list[pathlib.Path]:
    """``stability_map.png`` and ``growth_<scheme>.png`` per scheme under ``out_dir``."""
    out = pathlib.Path(out_dir)
    head = f"{title}: " if title else ""
    figures = {
        "stability_map.png": boundary_figure(
            maps,
            linear,
            estimates=estimates,
            title=f"{head}where runs stop decaying" if title else "",
        )
    }
    for m in maps:
        figures[f"growth_{m['control']}.png"] = growth_figure(
            m, title=f"{head}{m['control']}, growth rate of the structural energy"
        )
    return [write_figure(out / name, fig, dpi) for name, fig in figures.items()]
