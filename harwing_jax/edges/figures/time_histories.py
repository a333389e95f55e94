"""Figures of time-domain runs, laid out as the paper's Figs. 4, 6, 7, 9 and 10 (tip plunge,
pitch and aileron against time, controlled over uncontrolled) and Fig. 8 (damper forces,
desired forces and voltages). Like :mod:`.sweeps`:
Figure objects, no pyplot."""

from __future__ import annotations

import pathlib

import numpy as np
from matplotlib.figure import Figure

from ..io import write_figure

__all__ = ["computed", "damper_figure", "save_time_figures", "tip_history_figure"]


def computed(history) -> int:
    """Samples of ``history`` that were computed: a run stopped for divergence holds its
    state after the stop, and a line drawn on would read as a physical freeze."""
    stop = int(history.diverged_segment)
    return stop + 1 if stop > 0 else np.asarray(history.t).shape[0]


def tip_history_figure(
    history, baseline=None, *, label: str = "", title: str = "", held_note: str = ""
) -> Figure:
    """Tip plunge (m), pitch (deg) and aileron deflection (deg) against time; ``baseline``
    (the uncontrolled run) drawn beneath in grey. A run stopped for divergence ends where
    it stopped, marked and said in the legend; ``held_note`` explains a friction-held
    aileron under the aileron panel."""
    fig = Figure(figsize=(7.0, 6.5))
    axes = fig.subplots(3, 1, sharex=True)
    rows = [
        ("tip plunge (m)", 1.0),
        ("tip pitch (deg)", 180 / np.pi),
        ("aileron (deg)", 180 / np.pi),
    ]
    n = computed(history)
    nb = computed(baseline) if baseline is not None else 0
    t_run = np.asarray(history.t)
    for i, (ax, (name, scale)) in enumerate(zip(axes, rows, strict=True)):
        if baseline is not None:
            tb = np.asarray(baseline.t)
            stopped = nb < tb.shape[0]
            ax.plot(tb[:nb], np.asarray(baseline.tip)[:nb, i] * scale, color="0.6", lw=0.8,
                    label="uncontrolled" + (f": diverged, stopped at {tb[nb - 1]:.2f} s"
                                            if stopped else ""))  # fmt: skip
            if stopped:
                ax.plot(tb[nb - 1], np.asarray(baseline.tip)[nb - 1, i] * scale, "x",
                        color="0.4", ms=7)  # fmt: skip
        stopped = n < t_run.shape[0]
        (line,) = ax.plot(t_run[:n], np.asarray(history.tip)[:n, i] * scale, lw=0.9,
                          label=(label or "run") + (f": diverged, stopped at {t_run[n - 1]:.2f} s"
                                                    if stopped else ""))  # fmt: skip
        if stopped:
            ax.plot(t_run[n - 1], np.asarray(history.tip)[n - 1, i] * scale, "x",
                    color=line.get_color(), ms=7)  # fmt: skip
        ax.set_ylabel(name)
        ax.grid(True, lw=0.4, alpha=0.5)
    axes[-1].set_xlabel("time (s)")
    if held_note:
        axes[2].text(0.99, 0.04, held_note, transform=axes[2].transAxes, ha="right",
                     va="bottom", fontsize=7, color="0.25")  # fmt: skip
    if baseline is not None or label:
        axes[0].legend(fontsize=8, frameon=False, loc="upper left", bbox_to_anchor=(0, 1.32),
                       ncol=2)  # fmt: skip
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def damper_figure(history, *, lever_arm: float, title: str = "", unit: str = "V") -> Figure:
    """One panel per damper: its force (hinge moment / r_D, N) and the LQG's desired force,
    the scale set by the delivered force (a desired force beyond it is clipped at the edge
    of the panel: an MR damper cannot deliver it), and beneath each the command (``unit``:
    V for an MR damper, N m for an ideal actuator) where there is one."""
    moment = np.asarray(history.moment)
    desired = np.asarray(history.desired_moment)
    command = np.asarray(history.command)
    n_d = moment.shape[1]
    n = computed(history)
    t = np.asarray(history.t)[:n]
    has_command = bool(np.any(command[:n] != 0))
    has_desired = bool(np.any(desired[:n] != 0))
    rows = 2 if has_command else 1
    fig = Figure(figsize=(7.0, 2.2 * rows * max(n_d, 1) / 1.4 + 0.8))
    axes = np.atleast_2d(fig.subplots(rows * n_d, 1, sharex=True)).reshape(n_d, rows)
    cycle = ("tab:blue", "tab:red", "tab:green", "tab:purple")
    for j in range(n_d):
        colour = cycle[j % len(cycle)]
        ax = axes[j, 0]
        force = moment[:n, j] / lever_arm
        ax.plot(t, force, lw=0.8, color=colour, label="delivered")
        if has_desired:
            ax.plot(t, desired[:n, j] / lever_arm, lw=0.6, ls="--", color="0.3", label="desired")
        peak = float(np.max(np.abs(force))) if force.size else 1.0
        ax.set_ylim(-1.3 * peak or -1, 1.3 * peak or 1)
        ax.set_ylabel(f"damper {j + 1}\nforce (N)")
        ax.grid(True, lw=0.4, alpha=0.5)
        if has_command:
            axes[j, 1].plot(t, command[:n, j], lw=0.8, color=colour)
            axes[j, 1].set_ylabel(f"damper {j + 1}\ncommand ({unit})")
            axes[j, 1].grid(True, lw=0.4, alpha=0.5)
    axes[0, 0].legend(fontsize=7, frameon=False, ncol=2, loc="lower left",
                      bbox_to_anchor=(0.0, 1.0))  # fmt: skip
    axes[-1, -1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


MR_SCHEMES = ("clipped", "mr-off", "mr-on")
"""The schemes whose dampers are friction devices (Bouc-Wen): they can hold the aileron.
``harwing_jax.control.NONLINEAR_NAMES`` by name (a test keeps them equal), written out
because the figures import nothing that imports JAX."""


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
    verdict: str = "",
) -> list[pathlib.Path]:
    """``tip_histories.png`` and, with dampers, ``damper_forces.png`` under ``out_dir``."""
    from .stability import scheme_words

    out = pathlib.Path(out_dir)
    words = scheme_words(control)
    head = f"{title}: {words} at {speed:g} m/s" if title else f"{words} at {speed:g} m/s"
    note = ""
    n = computed(history)
    rest_deg = float(np.degrees(np.asarray(history.tip)[n - 1, 2]))
    if verdict == "held":
        note = ("held: the MR friction holds the aileron at an offset; the run decays to it "
                "(not flutter)")  # fmt: skip
    elif control in MR_SCHEMES and n == np.asarray(history.t).shape[0] and abs(rest_deg) > 0.5:
        # friction, not a steady deflection of the wing: a reader would ask why it stays
        note = (
            f"the MR friction holds the aileron at {rest_deg:.1f} deg once the motion has decayed"
        )
    figures = {
        "tip_histories.png": tip_history_figure(
            history, baseline, label=words, title=head, held_note=note
        )
    }
    if np.asarray(history.moment).shape[1] and control != "none":
        unit = "N m" if control == "active" else "V"
        figures["damper_forces.png"] = damper_figure(
            history, lever_arm=lever_arm, title=head, unit=unit
        )
    return [write_figure(out / name, fig, dpi) for name, fig in figures.items()]
