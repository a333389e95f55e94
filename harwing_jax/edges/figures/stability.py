"""Figures of stability maps: the boundary curves of several schemes over (speed, initial
size), and each scheme's growth rates as a map. Figure objects, no pyplot (as
:mod:`harwing_jax.edges.figures.sweeps`)."""

from __future__ import annotations

import pathlib

import numpy as np
from matplotlib.colors import SymLogNorm
from matplotlib.figure import Figure

from ..io import write_figure

__all__ = [
    "SCHEME_STYLE",
    "boundary_figure",
    "growth_figure",
    "save_stability_figures",
    "scheme_words",
]

_LINEAR_STYLE = {
    "none": ("0.3", "--"),
    "passive": ("tab:brown", ":"),
    "active": ("tab:purple", "-."),
}
SCHEME_STYLE = {
    "clipped": ("tab:blue", "clipped-optimal (MR)"),
    "mr-off": ("tab:orange", "MR at 0 V"),
    "mr-on": ("tab:green", "MR at Vmax"),
    "none": ("0.3", "uncontrolled"),
    "passive": ("tab:brown", "passive viscous"),
    "active": ("tab:purple", "active LQG"),
}
"""Colour and words of each scheme on every stability figure: a scheme keeps its colour, and
the legend speaks of 0 V and Vmax, not of code names."""


def scheme_words(name: str) -> str:
    return SCHEME_STYLE.get(name, (None, name))[1]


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
    fig = Figure(figsize=(10.0, 5.0))
    ax = fig.subplots()
    by = maps[0]["by"]
    top = max(max(m["speeds_m_s"]) for m in maps)
    ticks = sorted({float(s) for m in maps for s in m["sizes"]})
    for k, m in enumerate(maps):
        colour, words = SCHEME_STYLE.get(m["control"], (None, m["control"]))
        sizes = np.asarray(m["sizes"], float)
        b = np.array([np.nan if v is None else v for v in m["boundary_m_s"]])
        line = ax.plot(b, sizes, "o-", lw=1.4, ms=5, color=colour, label=words)[0]
        beyond = [
            s for s, v, r in zip(sizes, m["boundary_m_s"], m["reason"], strict=True)
            if v is None and r.startswith("decaying")
        ]  # fmt: skip
        if beyond:
            ax.plot(
                np.full(len(beyond), top), beyond, ">", color=line.get_color(), ms=8,
                label=f"{words}: decays up to {top:g} m/s",
            )  # fmt: skip
        cells = [
            (u, size)
            for size, row in zip(sizes, m.get("held") or [], strict=False)
            for u, h in zip(m["speeds_m_s"], row, strict=True)
            if h
        ]
        if cells:  # runs that decayed to a friction-held static offset: not flutter
            u, size = zip(*cells, strict=True)
            # nested squares, one size per scheme: a cell several schemes hold shows them all
            ax.plot(u, size, "s", ms=5 + 3 * k, mfc="none", mew=0.9, color=line.get_color(),
                    label=f"{words}: run held (static offset, not flutter)")  # fmt: skip
    for label, (b, sizes) in (estimates or {}).items():
        name = label.split(",")[0]
        colour = SCHEME_STYLE.get(name, (None,))[0]
        b = np.array([np.nan if v is None else v for v in b], float)
        ax.plot(b, np.asarray(sizes, float), "x--", lw=0.9, ms=6, color=colour,
                label=f"{scheme_words(name)}, describing function")  # fmt: skip
    for name, speed in linear.items():
        if speed is not None:
            color, ls = _LINEAR_STYLE.get(name, ("0.5", "-."))
            ax.axvline(speed, color=color, ls=ls, lw=1.0,
                       label=f"{scheme_words(name)} (linear, {speed:.2f} m/s)")  # fmt: skip
    ax.set_yscale("log")
    ax.set_yticks(ticks, [f"{t:g}" for t in ticks])
    ax.minorticks_off()
    ax.set_xlabel("airspeed U (m/s)")
    ax.set_ylabel(_size_label(by))
    ax.grid(True, which="both", lw=0.4, alpha=0.5)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.set_title(title or "stability boundary: runs to the right of a curve do not decay",
                 fontsize=10)  # fmt: skip
    fig.tight_layout()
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
    ax.set_title(title or f"{scheme_words(m['control'])}: growth rate of the structural energy")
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
            m, title=f"{head}{scheme_words(m['control'])}, growth rate of the structural energy"
        )
    return [write_figure(out / name, fig, dpi) for name, fig in figures.items()]
