"""Figures of time-domain runs, laid out as the paper's Figs. 4, 6, 7, 9 and 10 (tip plunge,
pitch and aileron against time, controlled over uncontrolled) and Fig. 8 (damper forces,
desired forces and voltages). Like :mod:`harwing_jax.edges.plots`: Figure objects, no pyplot."""

from __future__ import annotations

import pathlib

import numpy as np
from matplotlib.figure import Figure

from .io import write_figure

__all__ = ["computed", "damper_figure", "save_time_figures", "tip_history_figure"]


def computed(history) -> int:
    """Samples of ``history`` that were computed: a run stopped for divergence holds its
    state after the stop, and a line drawn on would read as a physical freeze."""
    stop = int(history.diverged_segment)
    return stop + 1 if stop > 0 else np.asarray(history.t).shape[0]


def tip_history_figure(history, baseline=None, *, label: str = "", title: str = "") -> Figure:
    """Tip plunge (m), pitch (deg) and aileron deflection (deg) against time; ``baseline``
    (the uncontrolled run) drawn beneath in grey."""
    fig = Figure(figsize=(7.0, 6.5))
    axes = fig.subplots(3, 1, sharex=True)
    rows = [
        ("tip plunge (m)", 1.0),
        ("tip pitch (deg)", 180 / np.pi),
        ("aileron (deg)", 180 / np.pi),
    ]
    n = computed(history)
    nb = computed(baseline) if baseline is not None else 0
    for i, (ax, (name, scale)) in enumerate(zip(axes, rows, strict=True)):
        if baseline is not None:
            ax.plot(
                np.asarray(baseline.t)[:nb],
                np.asarray(baseline.tip)[:nb, i] * scale,
                color="0.6",
                lw=0.8,
                label="uncontrolled",
            )
        ax.plot(
            np.asarray(history.t)[:n],
            np.asarray(history.tip)[:n, i] * scale,
            lw=0.9,
            label=label or None,
        )
        ax.set_ylabel(name)
        ax.grid(True, lw=0.4, alpha=0.5)
    axes[-1].set_xlabel("time (s)")
    if baseline is not None or label:
        axes[0].legend(fontsize=8, frameon=False, loc="upper right")
    if title:
        axes[0].set_title(title)
    return fig


def damper_figure(history, *, lever_arm: float, title: str = "") -> Figure:
    """Each damper's force (hinge moment / r_D, N) with the LQG's desired force, and the
    command (V for MR dampers)."""
    fig = Figure(figsize=(7.0, 5.0))
    top, bottom = fig.subplots(2, 1, sharex=True)
    n = computed(history)
    t = np.asarray(history.t)[:n]
    for j in range(np.asarray(history.moment).shape[1]):
        line = top.plot(
            t, np.asarray(history.moment)[:n, j] / lever_arm, lw=0.8, label=f"damper {j + 1}"
        )[0]
        top.plot(
            t,
            np.asarray(history.desired_moment)[:n, j] / lever_arm,
            lw=0.6,
            ls="--",
            color=line.get_color(),
            label=f"desired {j + 1}",
        )
        bottom.plot(t, np.asarray(history.command)[:n, j], lw=0.8, color=line.get_color())
    top.set_ylabel("force (N)")
    bottom.set_ylabel("command (V or N m)")
    bottom.set_xlabel("time (s)")
    for ax in (top, bottom):
        ax.grid(True, lw=0.4, alpha=0.5)
    top.legend(fontsize=7, frameon=False, ncol=2, loc="upper right")
    if title:
        top.set_title(title)
    return fig


def save_time_figures(
    out_dir,
    history,
    baseline,
    *,
    control: str,
    speed: float,
    lever_arm: float,
    title: str = "",
    dpi: int = 130,
) -> list[pathlib.Path]:
    """``tip_histories.png`` and, with dampers, ``damper_forces.png`` under ``out_dir``."""
    out = pathlib.Path(out_dir)
    head = f"{title}: {control} at {speed:g} m/s" if title else f"{control} at {speed:g} m/s"
    figures = {
        "tip_histories.png": tip_history_figure(history, baseline, label=control, title=head)
    }
    if np.asarray(history.moment).shape[1] and control != "none":
        figures["damper_forces.png"] = damper_figure(history, lever_arm=lever_arm, title=head)
    return [write_figure(out / name, fig, dpi) for name, fig in figures.items()]
