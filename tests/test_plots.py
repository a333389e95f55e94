"""Smoke tests of harwing_jax.edges.figures.sweeps on a small analytic sweep (no JAX, no model)."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from harwing_jax.edges.figures import sweeps as plots

SPEEDS = np.linspace(0.0, 10.0, 41)
SPLIT = 4.0  # below it mode B is a pair of real roots, above it oscillatory


def _sweep() -> np.ndarray:
    """Columns: A, conj A (crosses Re = 0 at U = 5), B+, B- (real for U <= 4), two lag poles."""
    u = SPEEDS
    a = 0.2 * (u - 5.0) + 2j * np.pi * (2.0 + 0.05 * u)
    root = np.sqrt((SPLIT - u) + 0j)  # real below SPLIT, +i sqrt(U - 4) above
    b_up, b_down = -1.0 + root, -1.0 - root
    lags = np.stack([-50.0 - 0.1 * u, np.full_like(u, -80.0)], axis=1)
    return np.column_stack([a, np.conj(a), b_up, b_down, lags])


def _line(fig: Figure, branch: int):
    lines = [ln for ln in fig.axes[0].get_lines() if ln.get_gid() == f"branch {branch}"]
    return lines[0] if lines else None


FIGURES = {
    "real_part": lambda u, e: plots.real_part_figure(u, e, flutter_speed=5.0, title="t"),
    "root_locus": lambda u, e: plots.root_locus_figure(u, e, title="t"),
    "vg": lambda u, e: plots.vg_figure(u, e, flutter_speed=5.0, title="t"),
    "vf": lambda u, e: plots.vf_figure(u, e, flutter_speed=5.0, title="t"),
}


@pytest.mark.parametrize("name", FIGURES)
def test_figure_has_labelled_axes(name):
    fig = FIGURES[name](SPEEDS, _sweep())
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    assert ax.get_xlabel() and ax.get_ylabel()
    assert ax.get_title() == "t"


def test_axis_labels_and_markers():
    e = _sweep()
    fig = plots.real_part_figure(SPEEDS, e, flutter_speed=5.0, divergence_speed=7.0)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "Flow velocity (m/s)"
    assert ax.get_ylabel() == "Real part of eigenvalue (1/s)"
    assert any("5.00 m/s" in t.get_text() for t in ax.texts)
    assert any("7.00 m/s" in t.get_text() for t in ax.texts)
    # The y range follows the oscillatory branches, not the lag poles at -50 and -80.
    lo, hi = ax.get_ylim()
    assert -10.0 < lo < -3.0 and hi > 1.0
    # Lag poles are thin grey; the conjugates of a mode share its colour.
    assert _line(fig, 4).get_color() == _line(fig, 5).get_color() != _line(fig, 0).get_color()
    assert _line(fig, 0).get_color() == _line(fig, 1).get_color()
    assert _line(fig, 2).get_color() == _line(fig, 3).get_color()
    assert "g = −2ζ" in plots.vg_figure(SPEEDS, e).axes[0].get_ylabel()
    assert plots.vf_figure(SPEEDS, e).axes[0].get_ylabel() == "Frequency (Hz)"


def test_no_marker_for_missing_speed():
    fig = plots.vg_figure(SPEEDS, _sweep(), flutter_speed=float("nan"))
    assert not fig.axes[0].texts


def test_root_locus_upper_half_plane_and_colorbar():
    fig = plots.root_locus_figure(SPEEDS, _sweep())
    ax, cbar = fig.axes
    assert cbar.get_ylabel() == "Flow velocity (m/s)"
    ys = ax.collections[0].get_offsets()[:, 1]
    assert np.all(ys >= 0.0)
    # both axes in rad/s: Im of the synthetic mode at the last speed, 2 pi (2 + 0.05 U)
    assert np.isclose(ys.max(), 2 * np.pi * (2.0 + 0.05 * SPEEDS[-1]), rtol=1e-12)
    assert ax.get_ylabel() == "Imaginary part (rad/s)"
    # the crossing into Re > 0 (the synthetic mode flutters at 5 m/s) is marked on Re = 0
    stars = [line for line in ax.lines if line.get_marker() == "*"]
    assert len(stars) == 1 and stars[0].get_xdata()[0] == 0.0
    assert any("U = 5 m/s" in t.get_text() for t in ax.texts), [t.get_text() for t in ax.texts]


@pytest.mark.parametrize("make", [plots.vg_figure, plots.vf_figure])
def test_real_segment_is_masked(make):
    fig = make(SPEEDS, _sweep())
    y = np.asarray(_line(fig, 2).get_ydata(), float)
    assert np.all(np.isnan(y[SPEEDS <= SPLIT]))
    assert np.all(np.isfinite(y[SPEEDS > SPLIT]))
    # Lower conjugate members and lag poles are not drawn at all.
    assert _line(fig, 1) is None and _line(fig, 3) is None and _line(fig, 4) is None


def test_vg_values():
    e = _sweep()
    y = np.asarray(_line(plots.vg_figure(SPEEDS, e), 0).get_ydata(), float)
    np.testing.assert_allclose(y, 2.0 * e[:, 0].real / np.abs(e[:, 0]))
    assert y[SPEEDS < 5.0].max() < 0.0 < y[SPEEDS > 5.0].min()  # stable -> flutter


def test_bad_shapes():
    with pytest.raises(ValueError):
        plots.vg_figure(SPEEDS, _sweep()[:-1])


def test_save_sweep_figures(tmp_path):
    out = tmp_path / "figs" / "nested"
    paths = plots.save_sweep_figures(
        out, SPEEDS, _sweep(), flutter_speed=5.0, title="synthetic", prefix="case_"
    )
    names = ["case_real_part.png", "case_root_locus.png", "case_vg.png", "case_vf.png"]
    assert [p.name for p in paths] == names
    for p in paths:
        assert p.parent == out
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert p.stat().st_size > 1000
    assert sorted(p.name for p in out.iterdir()) == sorted(names)  # no temporaries left
