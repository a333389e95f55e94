"""The stability map of a closed loop: growth rates over (speed, initial size), and per size
the boundary speed where runs stop decaying (docs/conventions.md §8).

A friction device (the MR damper) makes stability depend on how large the motion is, so
one flutter speed is one point of a curve. The members of the map, every (size, speed)
pair, run side by side in chunks of one compiled shape; then the brackets of all sizes are
narrowed together, several points each per batched call, to the semi-active search's
tolerance.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ..params import Config
from ..rules import float_vector
from ..status import Status
from .api import flutter
from .prepare import NumericalFailure, check_speeds, host_only, resolve_scheme
from .timedomain import BISECTION_TOLERANCE, Runner, check_run_memory, run_options

__all__ = [
    "CHUNK",
    "MAX_SIZES",
    "OUTCOMES",
    "StabilityMap",
    "check_designs",
    "check_sizes",
    "linear_flutter_speeds",
    "stability_map",
]

CHUNK = 8
"""Runs per batched call of the map's grid and its k-section (the last chunk padded): one
compiled shape whatever the grid, and progress between chunks. Small, because on the CPU a
vmapped batch costs in proportion to its members (they share one core and wait for the
slowest), so padding and extra k-section points are paid in full: MR at 0 V over 2 x 7
runs took 2.57 s in chunks of 32, 1.53 s in 16 and 1.07 s in 8 (2 cores, warm)."""

MAX_RUNS = 20_000
"""Most runs one map may ask for (grid and refinement together)."""

MAX_SIZES = 64
"""Most sizes (rows) of one map."""

OUTCOMES = (
    "found",
    "stable everywhere",
    "unstable everywhere",
    "unstable at the lowest speed",
    "failed",
)
"""What a row's grid says (``StabilityMap.outcome``): a boundary found; every run decays;
no run decays; the lowest speed's run does not decay but a higher one's does (no boundary
to narrow from below); the solver failed at every speed. Only "found" has a boundary."""


@dataclasses.dataclass(frozen=True)
class StabilityMap:
    """One scheme's map. Rows are sizes (amplitudes or energies), columns speeds."""

    control: str
    initial_mode: str
    by: str
    """"aileron" (sizes in deg of tip aileron) or "energy" (sizes in J)."""
    sizes: list
    speeds_m_s: list
    growth_rate_per_s: list
    """Rows x speeds, 1/s: d ln E/dt over each run's growth window; NaN where the solver
    failed, +inf where a run diverged too early to measure."""
    decaying: list
    """Rows x speeds: the verdict of each run (docs/conventions.md §8)."""
    held: list
    """Rows x speeds: whether the run decayed to a static offset with more energy than it
    started with (:func:`harwing_jax.simulate.held`; the friction holding the aileron):
    decaying, not flutter, although its energy rose."""
    initial_energy_j: list
    """Rows x speeds: the structural energy each run starts with, J."""
    boundary_m_s: list
    """Per row: the lowest speed (to BISECTION_TOLERANCE) whose run does not decay; None
    if none in range (or the lowest speed already does not decay: see ``reason``)."""
    bracket_m_s: list
    reason: list
    """Per row: the outcome in words ("decaying at every speed mapped", ...), and where the
    solver failed."""
    outcome: list
    """Per row: one of OUTCOMES."""
    runs: int

    def to_dict(self) -> dict:
        def finite(rows):
            return [[float(g) if math.isfinite(g) else None for g in row] for row in rows]

        key = "amplitudes_deg" if self.by == "aileron" else "energies_j"
        return {
            "control": self.control,
            "initial_mode": self.initial_mode,
            key: self.sizes,
            "speeds_m_s": self.speeds_m_s,
            "growth_rate_per_s": finite(self.growth_rate_per_s),
            "decaying": self.decaying,
            "held": self.held,
            "initial_energy_j": self.initial_energy_j,
            "boundary_m_s": self.boundary_m_s,
            "bracket_m_s": self.bracket_m_s,
            "reason": self.reason,
            "outcome": self.outcome,
            "runs": self.runs,
        }


def check_sizes(values, by: str) -> np.ndarray:
    """Initial amplitudes (deg of tip aileron, 0 < a < 90) or energies (J, > 0): ValueError
    naming --amplitudes or --energies."""
    name, unit = ("amplitudes", "deg") if by == "aileron" else ("energies", "J")
    sizes = float_vector(name, values, unit)
    if not 1 <= sizes.shape[0] <= MAX_SIZES:
        raise ValueError(f"{name}: give between 1 and {MAX_SIZES} values, got {sizes.shape[0]}")
    if not np.all(np.isfinite(sizes)):
        raise ValueError(f"{name}: every value must be a finite number ({unit})")
    if by == "aileron" and not np.all((sizes > 0) & (sizes < 90)):
        raise ValueError("amplitudes: every amplitude must satisfy 0 < value < 90 (deg)")
    if by == "energy" and not np.all((sizes > 0) & (sizes <= 1e9)):
        raise ValueError("energies: every energy must satisfy 0 < value <= 1e9 (J)")
    return sizes


@host_only
def linear_flutter_speeds(cfg: Config) -> dict:
    """Flutter speeds (m/s; None where none in range) of the linear schemes a map draws as
    vertical lines, since they do not depend on the amplitude."""
    out = {}
    for name in ("none", "passive"):
        rep = flutter(cfg, name)
        out[name] = rep.flutter_speed_m_s if rep.found else None
    return out


def _halvings(speeds: np.ndarray) -> int:
    widest = float(np.max(np.diff(speeds)))
    return max(0, math.ceil(math.log2(widest / BISECTION_TOLERANCE)))


@host_only
def stability_map(
    cfg: Config,
    control,
    speeds,
    sizes,
    *,
    by: str = "aileron",
    chunk: int = CHUNK,
    designs=None,
    progress=None,
) -> StabilityMap:
    """The growth rate of runs of ``cfg`` closed by ``control`` at every (size, speed)
    pair, and per size the boundary speed: the first grid interval where the runs stop decaying,
    narrowed to BISECTION_TOLERANCE by k-section (the lowest point that does not decay,
    each step).

    ``speeds``: increasing speeds (m/s); ``sizes``: initial tip aileron amplitudes in deg
    (``by="aileron"``) or structural energies in J (``by="energy"``); the eigenvector is
    ``simulation.initial_mode``'s. The same verdict as :func:`.timedomain.semi_active_flutter`
    (a failed run counts as not decaying; loose tolerances are checked by a rerun); a row
    without a boundary says why in ``outcome`` (OUTCOMES), and a grid whose every run
    failed raises NumericalFailure. ``chunk``: runs per batched call (a new value compiles
    anew). ``progress`` is told, before each batch (the grid, each refinement step), its
    runs and their estimated solver steps (:func:`.runner.estimated_steps`), and after
    each batched call how far it got.

    ``designs``: (positions (rows, n_dampers) m, lever arms (rows,) m), a layout of the
    dampers for each row in place of the configured one (:func:`check_designs`), so that
    one map gives the boundaries of many layouts (the semi-active design search)."""
    scheme = resolve_scheme(cfg, control, linear=False)
    if by not in ("aileron", "energy"):
        raise ValueError(f"by = {by!r} is invalid: must be 'aileron' or 'energy'")
    speeds = check_speeds(speeds, positive_because="a run needs a speed > 0")
    if not np.all(np.diff(speeds) > 0):
        raise ValueError("speeds: must increase")
    sizes = check_sizes(sizes, by)
    if designs is not None:
        designs = check_designs(cfg, designs, sizes.shape[0])
    options = run_options(cfg)
    n_rows, n_speeds = sizes.shape[0], speeds.shape[0]
    halvings = _halvings(speeds)
    if isinstance(chunk, bool) or not isinstance(chunk, int) or not 1 <= chunk <= 1024:
        raise ValueError(f"chunk = {chunk!r} is invalid: must be an integer in [1, 1024]")
    total = n_rows * n_speeds + max(n_rows, chunk) * halvings  # at most
    if total > MAX_RUNS:
        raise ValueError(
            f"speeds, {'amplitudes' if by == 'aileron' else 'energies'}: the map would take "
            f"{total} runs, more than {MAX_RUNS}; map fewer points"
        )
    check_run_memory(cfg, scheme, options, chunk, states=False)
    sized = _sized(cfg, by)
    say = progress or (lambda _: None)
    runner = Runner(sized, scheme, options, progress=say)
    row, col = np.divmod(np.arange(n_rows * n_speeds), n_speeds)
    x0, _ = runner.initial.states(speeds[col], sizes[row])  # a size it cannot use: refused
    work = runner.estimated_steps(speeds[col], x0).reshape(n_rows, n_speeds)
    say(
        f"stability-map: {scheme.name}, {n_rows} x {n_speeds} runs of {options.duration:g} s "
        f"from the {runner.initial.eigenvector()}, then each boundary refined to "
        f"{BISECTION_TOLERANCE} m/s; the grid: {_work(work.ravel(), chunk, options)}"
    )

    started = time.perf_counter()

    def design(rows):
        return None if designs is None else tuple(d[rows] for d in designs)

    grid = _chunked(
        runner, speeds[col], sizes[row], chunk, say, f"{scheme.name}, grid", design(row)
    )
    say(
        f"stability-map: {scheme.name}, grid: {n_rows * n_speeds} runs done in "
        f"{time.perf_counter() - started:.0f} s"
    )
    rates = grid["rates"].reshape(n_rows, n_speeds)
    decays = grid["decays"].reshape(n_rows, n_speeds)
    holds = grid["held"].reshape(n_rows, n_speeds)
    ran = ~np.isnan(rates)
    if not ran.any():
        raise _all_failed(scheme.name, grid["status"], speeds, sizes, by)
    failed = [list(speeds[~ran[i]]) for i in range(n_rows)]

    grows = ~decays  # a failed run counts as not decaying, conservatively
    first = np.where(grows.any(axis=1), np.argmax(grows, axis=1), -1)
    live = np.flatnonzero(first > 0)
    lo = np.where(first > 0, speeds[np.maximum(first - 1, 0)], np.nan)
    hi = np.where(first > 0, speeds[np.maximum(first, 0)], np.nan)
    # a row's runs inside its bracket take about what its runs at the bracket's ends take
    cols = np.stack([np.maximum(first - 1, 0), np.maximum(first, 0)])
    bracket_work = np.max(work[np.arange(n_rows), cols], axis=0)
    refine_runs, step = 0, 0
    while True:
        open_ = [int(i) for i in live if hi[i] - lo[i] > BISECTION_TOLERANCE]
        if not open_:
            break
        # Several points per bracket (a k-section) fill the compiled chunk that a bisection
        # of a few rows would leave mostly empty: about two steps instead of six.
        k = max(1, chunk // len(open_))
        frac = np.arange(1, k + 1) / (k + 1)
        pts = np.concatenate([lo[i] + frac * (hi[i] - lo[i]) for i in open_])
        rows = np.repeat(open_, k)
        step += 1
        label = f"{scheme.name}, refinement step {step}"
        say(
            f"stability-map: {label}: {len(open_)} bracket(s), widest "
            f"{max(hi[i] - lo[i] for i in open_):.3g} m/s; "
            f"{_work(bracket_work[rows], chunk, options)}"
        )
        started = time.perf_counter()
        out = _chunked(runner, pts, sizes[rows], chunk, say, label, design(rows))
        refine_runs += pts.shape[0]
        for j, i in enumerate(open_):
            p = pts[j * k : (j + 1) * k]
            d = out["decays"][j * k : (j + 1) * k]
            failed[i] += list(p[np.isnan(out["rates"][j * k : (j + 1) * k])])
            if d.all():
                lo[i] = p[-1]
            else:
                m = int(np.argmin(d))  # the first point that does not decay
                hi[i], lo[i] = p[m], (p[m - 1] if m > 0 else lo[i])
        widest = max(hi[i] - lo[i] for i in open_)
        say(
            f"stability-map: {label}: {pts.shape[0]} runs done in "
            f"{time.perf_counter() - started:.0f} s, widest bracket {widest:.3g} m/s"
        )
    if live.size:
        ends = np.concatenate([lo[live], hi[live]])
        verdicts = np.concatenate([np.ones(live.size, bool), np.zeros(live.size, bool)])
        both = np.concatenate([live, live])
        runner.confirm(ends, verdicts, sizes[both], design(both))

    boundary, bracket, reason, outcome = [], [], [], []
    for i in range(n_rows):
        if first[i] > 0:
            boundary.append(0.5 * (lo[i] + hi[i]))
            bracket.append([float(lo[i]), float(hi[i])])
        else:
            boundary.append(None)
            bracket.append(None)
        kind, text = _outcome(first[i], decays[i], ran[i])
        if holds[i].any():
            text += (
                "; held (decaying to a static offset above the initial energy, not "
                f"flutter) at {_speeds_text(speeds[holds[i]])} m/s"
            )
        if failed[i] and kind != "failed":
            text += "; the solver failed at " + ", ".join(f"{u:.4g}" for u in failed[i])
            text += " m/s, counted as not decaying"
        outcome.append(kind)
        reason.append(text)
    return StabilityMap(
        control=scheme.name,
        initial_mode=runner.initial.mode,
        by=by,
        sizes=sizes.tolist(),
        speeds_m_s=speeds.tolist(),
        growth_rate_per_s=rates.tolist(),
        decaying=decays.tolist(),
        held=holds.tolist(),
        initial_energy_j=grid["energies"].reshape(n_rows, n_speeds).tolist(),
        boundary_m_s=[None if b is None else float(b) for b in boundary],
        bracket_m_s=bracket,
        reason=reason,
        outcome=outcome,
        runs=n_rows * n_speeds + refine_runs,
    )


def check_designs(cfg: Config, designs, rows: int) -> tuple[np.ndarray, np.ndarray]:
    """(positions, lever arms) as float arrays of ``rows`` layouts, each position within
    the span and each lever arm > 0; ValueError naming what is wrong otherwise."""
    try:
        positions, levers = designs
    except (TypeError, ValueError):
        raise ValueError("designs: give (positions, lever_arms)") from None
    positions = np.asarray(positions, dtype=np.float64)
    levers = np.asarray(levers, dtype=np.float64)
    n_dampers = int(np.atleast_1d(np.asarray(cfg.dampers.positions)).shape[0])
    if positions.shape != (rows, n_dampers) or levers.shape != (rows,):
        raise ValueError(
            f"designs: positions must be ({rows}, {n_dampers}) and lever arms ({rows},) "
            f"for {rows} rows and {n_dampers} dampers; got {positions.shape} and "
            f"{levers.shape}"
        )
    span = float(cfg.wing.semispan)
    if not np.all(np.isfinite(positions) & (positions >= 0) & (positions <= span)):
        raise ValueError(f"designs: every damper position must lie in [0, {span:g}] m")
    if not np.all(np.isfinite(levers) & (levers > 0) & (levers <= 10)):
        raise ValueError("designs: every lever arm must lie in (0, 10] m")
    if int(cfg.model.n_aileron) < 2:
        raise ValueError(
            "designs: with model.n_aileron = 1 every damper station sees the same aileron "
            "motion, so a layout changes nothing; set model.n_aileron >= 2"
        )
    return positions, levers


def _speeds_text(speeds) -> str:
    """A list of speeds in words: up to three as they are, more as their count and
    extremes."""
    speeds = [float(u) for u in speeds]
    if len(speeds) <= 3:
        return ", ".join(f"{u:.4g}" for u in speeds)
    return f"{len(speeds)} speeds from {speeds[0]:.4g} to {speeds[-1]:.4g}"


def _outcome(first: int, decays: np.ndarray, ran: np.ndarray) -> tuple[str, str]:
    """A row's OUTCOMES entry and its reason, from its grid: ``first`` the index of the first
    speed whose run does not decay (-1 if none), ``decays`` and ``ran`` (did not fail) per
    speed."""
    if first > 0:
        return "found", "found"
    if not ran.any():
        return "failed", "the solver failed at every speed mapped"
    if first < 0:
        return "stable everywhere", "decaying at every speed mapped"
    if decays.any():
        return (
            "unstable at the lowest speed",
            "not decaying at the lowest speed mapped, decaying at a higher one",
        )
    return "unstable everywhere", "not decaying at any speed mapped"


def _all_failed(name: str, status, speeds, sizes, by: str) -> NumericalFailure:
    # a map of failures only would read as a map with no boundary: refuse it instead
    codes = [Status(int(s)) for s in np.asarray(status)]
    cause = next((s for s in codes if s.is_failure), Status.SOLVER_FAILED)
    unit, what = ("deg", "amplitudes") if by == "aileron" else ("J", "energies")
    shown = ", ".join(f"{s:g}" for s in sizes)
    return NumericalFailure(
        cause,
        f"{cause.message} in every run of the {name} map ({len(codes)} runs, "
        f"{speeds[0]:g} to {speeds[-1]:g} m/s, {shown} {unit}); map smaller {what}, or "
        "loosen simulation.rtol/atol",
    )


def _work(steps: np.ndarray, chunk: int, options) -> str:
    """The runs of a batch and their estimated solver steps, in words. The runs of one
    batched call step together, as long as its longest, so "in all" counts each call as
    ``chunk`` times its longest run."""
    steps = np.asarray(steps, dtype=np.float64)
    calls = math.ceil(steps.shape[0] / chunk)
    total = sum(chunk * float(np.max(steps[c * chunk : (c + 1) * chunk])) for c in range(calls))
    text = (
        f"{steps.shape[0]} runs in {calls} batched call(s) of {chunk}, about "
        f"{np.max(steps):.2g} solver steps in the longest run and {total:.2g} in all"
    )
    bound = options.integrator.max_steps
    if np.max(steps) > bound * options.duration * options.sample_rate:
        text += f" (over the solver's {bound} a sample period: the largest will likely fail)"
    return text


def _sized(cfg: Config, by: str) -> Config:
    """``cfg`` whose initial condition is sized the way the map's rows are."""
    sim = cfg.simulation
    if by == "aileron" and sim.initial_energy is not None:
        sim = dataclasses.replace(sim, initial_energy=None)
    if by == "energy" and sim.initial_energy is None:
        sim = dataclasses.replace(sim, initial_energy=1.0)  # every row gives its own size
    return dataclasses.replace(cfg, simulation=sim)


def _chunked(
    runner: Runner, speeds, sizes, chunk, say, label, designs=None
) -> dict[str, np.ndarray]:
    """``runner`` over members in chunks of ``chunk``, the last padded with its last
    member; ``say`` told after each chunk but the last (whose end the caller says)."""
    n = speeds.shape[0]
    parts = []
    for start in range(0, n, chunk):
        idx = np.minimum(np.arange(start, start + chunk), n - 1)
        design = None if designs is None else tuple(d[idx] for d in designs)
        out = runner(speeds[idx], sizes[idx], designs=design)
        parts.append({k: v[: min(chunk, n - start)] for k, v in out.items()})
        if start + chunk < n:
            say(f"stability-map: {label}: {start + chunk} of {n} runs done")
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
