"""Publication-style figures of an eigenvalue sweep (Hu & Zhou 2007, Fig. 3; V-g and V-f).

Every function takes plain arrays, ``speeds`` (n,) in m/s and tracked ``eigenvalues``
(n, m) in 1/s with column j one branch (:func:`harwing_jax.analysis.eigen_sweep`), so the
plots need neither JAX nor a system object and can be drawn from saved sweeps.

A branch is *oscillatory* at a speed where |Im| > 1e-9 (1 + |lambda|), the same test as
the flutter analysis; a branch oscillatory anywhere is a structural mode, one that is
real everywhere is an aerodynamic lag pole. The two members of a conjugate pair share a colour
and one legend entry, numbered by frequency at the lowest speed.

Figures are :class:`matplotlib.figure.Figure` objects that pyplot never sees: returning
them leaks no global state, and drawing them needs no display and sets no backend (a Figure
renders itself to PNG with Agg). The test of "oscillatory" is shared with the analysis
(:mod:`harwing_jax.analysis.criteria`), which is plain array code: no JAX is imported here.
"""

from __future__ import annotations

import os
import pathlib

import matplotlib as mpl
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from ...analysis.criteria import is_oscillatory as _oscillatory
from ..io import write_figure

__all__ = [
    "real_part_figure",
    "root_locus_figure",
    "vg_figure",
    "vf_figure",
    "save_sweep_figures",
    "finish_axes",
    "save_grid_figure",
    "save_vary_figure",
    "vary_figure",
]

_FIGSIZE = (6.4, 4.0)
_THIN = dict(color="0.6", lw=0.6, zorder=1)


def _as_arrays(speeds: ArrayLike, eigenvalues: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Plain numpy copies (accepts JAX arrays), with the shapes checked once here."""
    u = np.asarray(speeds, dtype=float)
    lam = np.asarray(eigenvalues, dtype=complex)
    if u.ndim != 1 or u.size < 2 or lam.ndim != 2 or lam.shape[0] != u.size:
        raise ValueError(
            f"need speeds (n,), n >= 2, and eigenvalues (n, m); got {u.shape}, {lam.shape}"
        )
    return u, lam


def _conjugate_gap(lam: np.ndarray, osc: np.ndarray, j: int, k: int) -> float:
    """How far branch j is from the conjugate of branch k where both oscillate (inf: never)."""
    both = osc[:, j] & osc[:, k]
    return float(np.abs(lam[both, j] - np.conj(lam[both, k])).max()) if both.any() else np.inf


def _modes(u: np.ndarray, lam: np.ndarray, names=None) -> tuple[dict[int, str], dict[int, str]]:
    """Colour of every oscillatory branch and legend label of one member per pair.

    The upper members (Im > 0 where oscillatory) are numbered by their frequency at the
    first speed where they oscillate (the legend title's speed, unless the label says
    otherwise); a lower member takes the colour of the upper whose conjugate it tracks, so
    a pair reads as one mode even where it splits into two real roots. ``names``: the
    structural modes in order of frequency, (Hz, "bending 1", ...), matched to the upper
    members by rank where the counts agree (else the nearest frequency).
    """
    osc = _oscillatory(lam)
    branches = np.flatnonzero(osc.any(axis=0))
    start = {j: int(np.argmax(osc[:, j])) for j in branches}
    first = {j: lam[start[j], j] for j in branches}
    uppers = sorted((j for j in branches if first[j].imag > 0), key=lambda j: first[j].imag)
    cycle = mpl.rcParams["axes.prop_cycle"].by_key()["color"]
    colours = {j: cycle[k % len(cycle)] for k, j in enumerate(uppers)}
    labels = {}
    for k, j in enumerate(uppers):
        at = f" at {u[start[j]]:.3g} m/s" if start[j] else ""
        hz = first[j].imag / (2 * np.pi)
        name = f"mode {k + 1}"
        if names:
            if len(names) == len(uppers):
                name = names[k][1]
            else:
                name = min(names, key=lambda n: abs(n[0] - hz))[1]
        labels[j] = f"{name} ({hz:.3g} Hz{at})"
    for j in branches:
        if j not in colours:
            gap = {k: _conjugate_gap(lam, osc, j, k) for k in uppers}
            k = min(gap, key=gap.get, default=None)
            matched = k is not None and np.isfinite(gap[k])
            colours[j] = colours[k] if matched else cycle[len(colours) % len(cycle)]
    return colours, labels


def _legend_title(u: np.ndarray) -> str:
    return f"frequency at {u[0]:.3g} m/s"


def _upper(lam: np.ndarray) -> np.ndarray:
    """lam where oscillatory with Im > 0, NaN elsewhere: the conjugates add nothing."""
    # Both parts NaN: a bare np.nan would become nan + 0j and plot as zero frequency.
    return np.where(_oscillatory(lam) & (lam.imag > 0), lam, complex(np.nan, np.nan))


def _padded(lo: float, hi: float, frac: float = 0.08) -> tuple[float, float]:
    pad = frac * (hi - lo) if hi > lo else 1.0
    return lo - pad, hi + pad


def _mark_speed(ax: Axes, speed: float | None, name: str, ls: str) -> None:
    """Vertical line with a label at the top, skipped for None/NaN (no critical speed)."""
    if speed is None or not np.isfinite(speed):
        return
    ax.axvline(speed, color="k", ls=ls, lw=0.9, zorder=3)
    # Above the frame, like a tick label, so that it never hides a branch.
    ax.annotate(
        f"${name}$ = {speed:.2f} m/s",
        xy=(speed, 1.0),
        xycoords=("data", "axes fraction"),
        xytext=(0, 3),
        textcoords="offset points",
        ha="center",
        va="bottom",
        fontsize=8,
    )


def finish_axes(
    fig: Figure, ax: Axes, title: str, xlabel: str, ylabel: str, legend: str | None
) -> Figure:
    """Labels, grid, title and (outside the frame, so it covers no data) the mode legend."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, pad=16 if ax.texts else None)  # room for the markers' labels
    ax.grid(True, lw=0.4, alpha=0.5)
    if legend is not None and ax.get_legend_handles_labels()[0]:
        ax.legend(
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            fontsize=8,
            title=legend,
            title_fontsize=8,
            frameon=False,
        )
    return fig


def real_part_figure(
    speeds: ArrayLike,
    eigenvalues: ArrayLike,
    *,
    flutter_speed: float | None = None,
    divergence_speed: float | None = None,
    title: str = "",
    mode_names=None,
) -> Figure:
    """Re(lambda) of every branch against speed (Hu & Zhou Fig. 3(a)).

    Structural modes are coloured, lag poles thin grey; the y range follows the structural
    modes, because the fast lag poles would otherwise squash the crossing of zero.
    """
    u, lam = _as_arrays(speeds, eigenvalues)
    colours, labels = _modes(u, lam, mode_names)
    fig = Figure(figsize=_FIGSIZE)
    ax = fig.add_subplot()
    for j, c in colours.items():
        ax.plot(
            u, lam[:, j].real, color=c, lw=1.5, zorder=2, label=labels.get(j), gid=f"branch {j}"
        )
    lag = [j for j in range(lam.shape[1]) if j not in colours]
    for k, j in enumerate(lag):  # after the modes only so that the legend lists them last
        label = "aerodynamic lag" if k == 0 else None
        ax.plot(u, lam[:, j].real, **_THIN, label=label, gid=f"branch {j}")
    ax.axhline(0.0, color="k", lw=0.8, zorder=1.5)
    if colours:
        re = lam[:, list(colours)].real
        ax.set_ylim(*_padded(min(re.min(), 0.0), max(re.max(), 0.0)))
    ax.set_xlim(u[0], u[-1])
    _mark_speed(ax, flutter_speed, r"U_\mathrm{F}", "--")
    _mark_speed(ax, divergence_speed, r"U_\mathrm{D}", "-.")
    return finish_axes(
        fig, ax, title, "Flow velocity (m/s)", "Real part of eigenvalue (1/s)", _legend_title(u)
    )


def root_locus_figure(
    speeds: ArrayLike, eigenvalues: ArrayLike, *, title: str = "", mode_names=None
) -> Figure:
    """Upper-half-plane root locus (Hu & Zhou Fig. 3(b)), points coloured by speed, both axes
    in rad/s; every crossing of a branch into Re > 0 is marked with its speed (interpolated
    between the sweep's speeds). The x range is that of the structural modes, for the same
    reason as in :func:`real_part_figure`.
    """
    u, lam = _as_arrays(speeds, eigenvalues)
    osc = _oscillatory(lam)
    shown = ~osc | (lam.imag > 0)
    uu = np.broadcast_to(u[:, None], lam.shape)
    omega = np.where(osc, lam.imag, 0.0)
    fig = Figure(figsize=_FIGSIZE)
    ax = fig.add_subplot()
    colours, labels = _modes(u, lam, mode_names)
    for j in np.flatnonzero((osc & shown).any(axis=0)):
        ax.plot(lam[:, j].real, np.where(shown[:, j], omega[:, j], np.nan), **_THIN)
        if j in labels:  # the mode's name where it starts
            k = int(np.argmax(shown[:, j] & osc[:, j]))
            ax.annotate(labels[j].split(" (")[0], (lam[k, j].real, omega[k, j]), fontsize=7,
                        xytext=(4, 4), textcoords="offset points", color=colours[j])  # fmt: skip
    sc = ax.scatter(
        lam.real[shown], omega[shown], c=uu[shown], s=6, cmap="viridis", zorder=2, linewidths=0
    )
    fig.colorbar(sc, ax=ax, label="Flow velocity (m/s)")
    marked = False
    for j in range(lam.shape[1]):
        re = lam[:, j].real
        up = shown[:, j] & osc[:, j]
        for i in np.flatnonzero((re[:-1] < 0) & (re[1:] >= 0) & up[:-1] & up[1:]):
            t = -re[i] / (re[i + 1] - re[i])
            w = omega[i, j] + t * (omega[i + 1, j] - omega[i, j])
            speed = u[i] + t * (u[i + 1] - u[i])
            ax.plot(0.0, w, "*", color="red", ms=12, mec="k", zorder=3,
                    label=None if marked else "crossing into Re > 0")  # fmt: skip
            # left of the star and above the branches, so that the text stays in the axes
            ax.annotate(f"U = {speed:.3g} m/s, {w:.3g} rad/s", (0.0, w), fontsize=8,
                        xytext=(-10, 22), textcoords="offset points", ha="right",
                        bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="0.7", lw=0.5),
                        arrowprops=dict(arrowstyle="-", color="0.4", lw=0.6))  # fmt: skip
            marked = True
    ax.axvline(0.0, color="k", lw=0.8, zorder=1.5)
    if osc.any():
        re = lam.real[:, osc.any(axis=0)]
        ax.set_xlim(*_padded(min(re.min(), 0.0), max(re.max(), 0.0)))
    ax.axhline(0.0, color="k", lw=0.8, zorder=1.5)
    ax.set_ylim(bottom=-0.02 * ax.get_ylim()[1])  # whole markers for the real roots
    if marked:
        ax.legend(fontsize=8, loc="lower left")
    return finish_axes(
        fig, ax, title, "Real part of eigenvalue (1/s)", "Imaginary part (rad/s)", None
    )


def _upper_branch_figure(
    u: np.ndarray,
    lam: np.ndarray,
    values: np.ndarray,
    flutter_speed: float | None,
    title: str,
    ylabel: str,
    mode_names=None,
) -> Figure:
    """One line per mode of ``values`` (NaN off the upper oscillatory members)."""
    colours, labels = _modes(u, lam, mode_names)
    fig = Figure(figsize=_FIGSIZE)
    ax = fig.add_subplot()
    for j, c in colours.items():
        if np.isfinite(values[:, j]).any():
            ax.plot(u, values[:, j], color=c, lw=1.5, label=labels.get(j), gid=f"branch {j}")
    ax.set_xlim(u[0], u[-1])
    _mark_speed(ax, flutter_speed, r"U_\mathrm{F}", "--")
    return finish_axes(fig, ax, title, "Flow velocity (m/s)", ylabel, _legend_title(u))


def vg_figure(
    speeds: ArrayLike,
    eigenvalues: ArrayLike,
    *,
    flutter_speed: float | None = None,
    title: str = "",
    mode_names=None,
) -> Figure:
    """V-g diagram in the classical sign, g = 2 Re/|lambda| = -2 zeta: the structural damping
    a mode would need to be neutral, so flutter is where a mode's g rises through 0."""
    u, lam = _as_arrays(speeds, eigenvalues)
    up = _upper(lam)
    fig = _upper_branch_figure(
        u,
        lam,
        2.0 * up.real / np.abs(up),
        flutter_speed,
        title,
        "g = −2ζ (> 0: unstable)",
        mode_names,
    )
    fig.axes[0].axhline(0.0, color="k", lw=0.8, zorder=1.5)
    return fig


def vf_figure(
    speeds: ArrayLike,
    eigenvalues: ArrayLike,
    *,
    flutter_speed: float | None = None,
    title: str = "",
    mode_names=None,
) -> Figure:
    """V-f diagram: the mode frequencies Im/(2 pi), whose coalescence drives flutter."""
    u, lam = _as_arrays(speeds, eigenvalues)
    f = _upper(lam).imag / (2 * np.pi)
    fig = _upper_branch_figure(u, lam, f, flutter_speed, title, "Frequency (Hz)", mode_names)
    ax = fig.axes[0]
    if np.nanmax(f, initial=0.0) > 10.0 * np.nanmin(f, initial=np.inf):
        ax.set_yscale("log")  # else the coalescing low modes are squashed at the bottom
    else:
        ax.set_ylim(bottom=0.0)
    return fig


def save_sweep_figures(
    out_dir: str | os.PathLike,
    speeds: ArrayLike,
    eigenvalues: ArrayLike,
    *,
    flutter_speed: float | None = None,
    divergence_speed: float | None = None,
    title: str = "",
    prefix: str = "",
    dpi: int = 130,
    mode_names=None,
) -> list[pathlib.Path]:
    """Write the four sweep figures as ``{prefix}{real_part,root_locus,vg,vf}.png``;
    ``mode_names``: (Hz, name) of the structural modes, for the legends."""
    out = pathlib.Path(out_dir)
    figures = {
        "real_part": real_part_figure(
            speeds,
            eigenvalues,
            flutter_speed=flutter_speed,
            divergence_speed=divergence_speed,
            title=title,
            mode_names=mode_names,
        ),
        "root_locus": root_locus_figure(speeds, eigenvalues, title=title, mode_names=mode_names),
        "vg": vg_figure(
            speeds, eigenvalues, flutter_speed=flutter_speed, title=title, mode_names=mode_names
        ),
        "vf": vf_figure(
            speeds, eigenvalues, flutter_speed=flutter_speed, title=title, mode_names=mode_names
        ),
    }
    return [write_figure(out / f"{prefix}{name}.png", fig, dpi) for name, fig in figures.items()]


def vary_figure(
    key: str, values: ArrayLike, flutter_speed: ArrayLike, *, title: str = ""
) -> Figure:
    """Flutter speed against one parameter (``harwing flutter --vary``); gaps where no
    flutter point was found in the searched range."""
    x = np.asarray(values, dtype=float)
    u = np.asarray(flutter_speed, dtype=float)
    fig = Figure(figsize=_FIGSIZE)
    ax = fig.add_subplot()
    ax.plot(x, u, color=mpl.rcParams["axes.prop_cycle"].by_key()["color"][0], lw=1.5)
    missing = ~np.isfinite(u)
    if missing.any() and (~missing).any():
        ax.plot(
            x[missing],
            np.full(missing.sum(), np.nanmin(u)),
            "x",
            color="0.5",
            ms=4,
            label="no flutter point in the range",
        )
        ax.legend(fontsize=8, frameon=False)
    return finish_axes(fig, ax, title, key, "Flutter speed (m/s)", None)


def save_vary_figure(
    out_dir,
    key: str,
    values: ArrayLike,
    flutter_speed: ArrayLike,
    *,
    title: str = "",
    dpi: int = 130,
) -> pathlib.Path:
    """Write :func:`vary_figure` as ``vary.png``."""
    fig = vary_figure(key, values, flutter_speed, title=title)
    return write_figure(pathlib.Path(out_dir) / "vary.png", fig, dpi)


def save_grid_figure(
    out_dir, labels, x: ArrayLike, y: ArrayLike, flutter_speed: ArrayLike, *, title: str = ""
) -> pathlib.Path:
    """The flutter speed over a two-key design grid (``flutter_speed`` of shape (len(x),
    len(y)), NaN where none was found, shown blank) as ``grid.png``."""
    speeds = np.asarray(flutter_speed, dtype=float)
    fig = Figure(figsize=(6.4, 5.0), layout="constrained")
    ax = fig.subplots()
    mesh = ax.pcolormesh(np.asarray(x), np.asarray(y), speeds.T, shading="nearest")
    fig.colorbar(mesh, ax=ax, label="flutter speed (m/s)")
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_title(title)
    return write_figure(pathlib.Path(out_dir) / "grid.png", fig, 130)
