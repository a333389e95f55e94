"""The steady hysteresis loops of one MR damper (``harwing damper-loop``)."""

from __future__ import annotations

import pathlib

import numpy as np
from matplotlib.figure import Figure

from ..io import write_figure
from .sweeps import finish_axes

__all__ = ["damper_loop_figure", "save_damper_loop_figure"]


def damper_loop_figure(results_by_voltage, *, title: str = "") -> Figure:
    """Steady hysteresis loops of one MR damper (``harwing damper-loop``): force against
    stroke and against stroke rate, one line per command voltage.

    ``results_by_voltage`` maps a voltage (V) to a loop with the last cycle's ``x`` (m),
    ``xdot`` (m/s), ``f`` (N) and its ``energy_per_cycle_j`` and ``peak_force_n``
    (:class:`harwing_jax.simulate.DamperLoop`, or anything with those attributes).
    """
    if not results_by_voltage:
        raise ValueError("results_by_voltage is empty: need at least one loop")
    fig = Figure(figsize=(11.0, 4.4), layout="constrained")
    ax_x, ax_v = fig.subplots(1, 2)
    for v, r in sorted(results_by_voltage.items()):
        x, xdot, f = (np.asarray(a, dtype=float) for a in (r.x, r.xdot, r.f))
        energy, peak = float(r.energy_per_cycle_j), float(r.peak_force_n)
        label = f"{float(v):g} V: {energy:.4g} J/cycle, peak |f| {peak:.2f} N"
        (line,) = ax_x.plot(1e3 * x, f, lw=1.3, label=label, gid=f"{float(v):g} V")
        ax_v.plot(xdot, f, lw=1.3, color=line.get_color(), gid=f"{float(v):g} V")
    for ax in (ax_x, ax_v):
        ax.axhline(0.0, color="k", lw=0.5, zorder=1)
        ax.axvline(0.0, color="k", lw=0.5, zorder=1)
    finish_axes(fig, ax_x, "", "Stroke x (mm)", "Damper force f (N)", None)
    finish_axes(fig, ax_v, "", "Stroke rate dx/dt (m/s)", "Damper force f (N)", None)
    # Below both panels: a small-stroke loop is a thin line through the middle of a panel.
    fig.legend(
        *ax_x.get_legend_handles_labels(),
        loc="outside lower center",
        ncol=min(3, len(results_by_voltage)),
        fontsize=8,
        frameon=False,
        title="command voltage",
        title_fontsize=8,
    )
    ax_x.set_title("force-displacement", fontsize=10)
    ax_v.set_title("force-velocity", fontsize=10)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def save_damper_loop_figure(
    out_dir, results_by_voltage, *, title: str = "", dpi: int = 130
) -> pathlib.Path:
    """Write :func:`damper_loop_figure` as ``damper_loop.png``."""
    fig = damper_loop_figure(results_by_voltage, title=title)
    return write_figure(pathlib.Path(out_dir) / "damper_loop.png", fig, dpi)
