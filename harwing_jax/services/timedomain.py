"""The time-domain service: simulate a configuration, and the flutter speed of a nonlinear
(semi-active) scheme from the growth rate of its runs (docs/conventions.md §8).

Like :mod:`.api` it checks a configuration once and turns the programs' arrays
(:mod:`harwing_jax.programs.runs`) into reports. The initial condition's reference speed,
the uncontrolled flutter speed, comes from one flutter search per call.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import programs
from ..budget import size_text
from ..config import check_speed_range
from ..params import Config
from ..rules import float_vector
from ..simulate import History, at_rest, decaying, growth_rate, growth_window, held
from ..status import Status
from .initial_condition import RESOLVED_AMPLITUDE, initial_condition, reference_speed
from .prepare import (
    check_speed,
    host_only,
    raise_for,
    resolve_scheme,
)
from .runner import (
    CHECKED_RTOL,
    EXTENSION,
    MARGINAL_CHANGE,
    TIGHTENING,
    Runner,
    check_run_memory,
    marginal,
    needs_check,
    run_options,
    samples,
    tighter,
    unresolved,
)

__all__ = [
    "BISECTION_TOLERANCE",
    "Runner",
    "CHECKED_RTOL",
    "EXTENSION",
    "MARGINAL_CHANGE",
    "RESOLVED_AMPLITUDE",
    "SemiActiveFlutter",
    "SimulationReport",
    "check_run_memory",
    "growth_rates",
    "initial_state",
    "marginal",
    "run_options",
    "semi_active_flutter",
    "simulate",
]

BISECTION_TOLERANCE = 0.05
"""m/s: the semi-active flutter speed is bracketed to this width (docs/conventions.md §8)."""


@host_only
def initial_state(cfg: Config, speed: float | None = None) -> np.ndarray:
    """The initial plant state of a run of ``cfg`` at ``speed`` (m/s; needed only when
    ``simulation.initial_mode`` is "at-speed"), docs/conventions.md §8: see
    :class:`.initial_condition.InitialCondition`."""
    initial = initial_condition(cfg)
    if initial.mode == "at-speed" and speed is None:
        raise ValueError("speed: needed, since simulation.initial_mode is 'at-speed'")
    return initial.states([0.0 if speed is None else speed])[0][0]


_closed_loop_run = eqx.filter_jit(programs.closed_loop_run)


@dataclasses.dataclass(frozen=True)
class SimulationReport:
    """One run: the summary `harwing simulate` prints (docs/conventions.md §9) and the
    histories."""

    control: str
    speed_m_s: float
    growth_rate_per_s: float | None
    """d ln E / dt of the structural-energy envelope over ``growth_window_s`` (per energy;
    twice the amplitude's rate), diverged runs included (measured up to the stop); +inf
    (None in JSON) only for a run that diverged too early to hold two samples."""
    growth_window_s: tuple[float, float]
    """(start, end) s: the last half of the run, up to the stop for a diverged run."""
    verdict: str
    """"decaying", "at rest" (decaying: the energy no longer changes, whatever the sign of
    a round-off growth rate), "held" (decaying, to a static offset with more energy than
    the run started with: not flutter), "not decaying" or "diverged" (docs/conventions.md
    §8)."""
    verdict_from: str
    """The run that gave the verdict: this one, or for a marginal run (its envelope moving
    by less than MARGINAL_CHANGE) the same run EXTENSION times longer."""
    diverged: bool
    peak_tip_plunge_m: float
    peak_tip_pitch_deg: float
    peak_tip_aileron_deg: float
    peak_damper_force_n: list
    """Largest |hinge moment| / r_D per damper (N): the force of a damper on the lever arm."""
    initial_mode: str
    """``simulation.initial_mode``."""
    initial_condition: str
    """Which eigenvector, how large (:meth:`.InitialCondition.describe`)."""
    initial_energy_j: float
    """Structural energy of the initial state, J."""
    initial_aileron_deg: float
    """Tip aileron deflection of the initial state, deg."""
    solver_steps: int
    solver_status: str
    convergence: str
    """"not checked" at tolerances tighter than CHECKED_RTOL, else "verdict unchanged at
    100 times tighter tolerances" (a run whose verdict changes raises instead)."""
    history: History

    def to_dict(self) -> dict:
        # Not dataclasses.asdict: it would deep-copy the histories only to drop them.
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        del out["history"]
        if out["growth_rate_per_s"] is not None and math.isinf(out["growth_rate_per_s"]):
            out["growth_rate_per_s"] = None  # JSON has no infinity; `diverged` says it
        return out


def _decided(runner: Runner, history: History, speed, x0, options, progress=None):
    """(verdict, what decided it): the run's own verdict, or for a marginal run
    (:func:`.runner.marginal`) that of the same run EXTENSION times longer."""
    one = {
        "rates": np.array([float(growth_rate(history))]),
        "windows": np.array([[float(x) for x in growth_window(history)]]),
        "status": np.array([int(history.status)]),
        "rest": np.array([bool(at_rest(history.energy))]),
    }
    if not marginal(one)[0]:
        return _verdict(history), f"the {options.duration:g} s run"
    longer = dataclasses.replace(options, duration=EXTENSION * options.duration)
    if progress:
        progress(f"simulate: marginal over {options.duration:g} s; deciding by a "
                 f"{longer.duration:g} s run")  # fmt: skip
    out = runner.runs(np.array([speed]), np.asarray(x0)[None], longer)
    if int(out["status"][0]) == int(Status.DIVERGED):
        verdict = "diverged"
    elif out["held"][0]:
        verdict = "held"
    elif out["rest"][0]:
        verdict = "at rest"
    else:
        verdict = "decaying" if out["decays"][0] else "not decaying"
    return verdict, (
        f"a {longer.duration:g} s run (over {options.duration:g} s the energy envelope "
        f"changed by less than {MARGINAL_CHANGE:g} in ln E)"
    )


def _verdict(history: History) -> str:
    if int(history.diverged_segment) > 0:
        return "diverged"
    if not bool(decaying(history)):
        return "not decaying"
    if bool(held(history)):
        return "held"
    return "at rest" if bool(at_rest(history.energy)) else "decaying"


@host_only
def simulate(
    cfg: Config, speed: float, control="none", *, duration=None, sample_rate=None, progress=None
) -> SimulationReport:
    """Run ``cfg`` closed by ``control`` at ``speed`` (m/s) from the initial condition of
    docs/conventions.md §8 (:func:`initial_state`).

    The memory of the run is estimated first (ValueError over HARWING_MEMORY_LIMIT_GB).
    At tolerances looser than CHECKED_RTOL the run is repeated 100 times tighter and its
    verdict must not change (NumericalFailure, status NOT_CONVERGED, if it does).
    FloatingPointError when the solver fails (its step limit or a non-finite state)."""
    scheme = resolve_scheme(cfg, control, linear=False)
    speed = check_speed(speed)
    options = run_options(cfg, duration, sample_rate)
    need = check_run_memory(cfg, scheme, options, 1, states=True)
    initial = initial_condition(cfg)
    (x0,), (e0,) = initial.states([speed])
    if progress:
        progress(
            f"simulate: {scheme.name} at {speed:g} m/s, {options.duration:g} s, "
            f"{samples(options)} samples (about {size_text(need)}); from the "
            f"{initial.describe()}, E0 = {e0:.4g} J"
        )
    parameters = programs.as_arrays(cfg.parameters)
    history, rate = _closed_loop_run(
        parameters, scheme, np.float64(speed), jnp.asarray(x0), options
    )
    history, rate = jax.device_get((history, rate))
    if int(history.failed_segment) > 0:
        t = float(history.t[int(history.failed_segment) - 1])
        raise_for(
            history.status,
            f"at t = {t:.4g} s ({scheme.name}, {speed} m/s); loosen simulation.rtol/atol or "
            "shorten the run",
        )
    runner = Runner(cfg, scheme, options, initial.reference_m_s)
    verdict, decided_by = _decided(runner, history, speed, x0, options, progress)
    convergence = "not checked"
    if needs_check(cfg, x0):
        if progress:
            progress(f"simulate: convergence check at {TIGHTENING:g} times tighter tolerances")
        tight, _ = jax.device_get(
            _closed_loop_run(
                parameters, scheme, np.float64(speed), jnp.asarray(x0), tighter(options)
            )
        )
        failed = int(tight.failed_segment) > 0
        if failed or _decided(runner, tight, speed, x0, tighter(options))[0] != verdict:
            raise unresolved(cfg, f"{speed:g}")
        convergence = f"verdict unchanged at {TIGHTENING:g} times tighter tolerances"
    lever = float(cfg.dampers.lever_arm)
    return SimulationReport(
        control=scheme.name,
        speed_m_s=speed,
        growth_rate_per_s=float(rate),
        growth_window_s=tuple(float(x) for x in growth_window(history)),
        verdict=verdict,
        verdict_from=decided_by,
        diverged=bool(history.diverged_segment > 0),
        peak_tip_plunge_m=float(np.abs(history.tip[:, 0]).max()),
        peak_tip_pitch_deg=float(np.rad2deg(np.abs(history.tip[:, 1]).max())),
        peak_tip_aileron_deg=float(np.rad2deg(np.abs(history.tip[:, 2]).max())),
        peak_damper_force_n=(np.abs(history.moment).max(axis=0) / lever).tolist(),
        initial_mode=initial.mode,
        initial_condition=initial.describe(),
        initial_energy_j=float(e0),
        initial_aileron_deg=float(np.rad2deg(history.tip[0, 2])),
        solver_steps=int(history.steps),
        solver_status=_SOLVER_STATUS[Status(int(history.status))],
        convergence=convergence,
        history=history,
    )


_SOLVER_STATUS = {Status.FOUND: "successful", Status.DIVERGED: "diverged (stopped)"}
"""The ``solver_status`` a report gives (a failed run raises instead)."""


@host_only
def growth_rates(cfg: Config, speeds, control="none", *, duration=None) -> np.ndarray:
    """Energy growth rates (1/s) of runs at each speed, one vmapped call; NaN where a run
    failed, +inf where it diverged. (A run at rest has a round-off rate of either sign:
    :func:`semi_active_flutter` and :func:`simulate` give the verdict.)"""
    speeds = float_vector("speeds", speeds, "m/s")  # before the loop is built
    scheme = resolve_scheme(cfg, control, linear=False)
    return Runner(cfg, scheme, run_options(cfg, duration))(speeds)["rates"]


@dataclasses.dataclass(frozen=True)
class SemiActiveFlutter:
    """The lowest speed whose run does not decay (growth rate >= 0), docs/conventions.md §8."""

    control: str
    found: bool
    reason: str
    flutter_speed_m_s: float | None
    bracket_m_s: tuple[float, float] | None
    grid_m_s: list
    growth_rates_per_s: list
    initial_condition: str = ""
    """Which eigenvector the runs start from and how large (docs/conventions.md §8)."""


@host_only
def semi_active_flutter(
    cfg: Config, control, *, speed_min=None, speed_max=None, n_grid: int = 12, progress=None
) -> SemiActiveFlutter:
    """Verdicts on a vmapped grid of speeds, then bisection of the first bracket to
    BISECTION_TOLERANCE. The grid spans [0.8, 2.5] times the uncontrolled flutter speed
    unless given. A run decays when its energy envelope falls or it has come to rest
    (:func:`harwing_jax.simulate.decaying`); a diverged run grows; a run whose solver
    failed counts as not decaying too (the conservative reading), and ``reason`` names the
    speeds where that happened. At loose tolerances (CHECKED_RTOL) the verdicts that
    decide the answer are rerun tighter and must agree (NumericalFailure otherwise)."""
    scheme = resolve_scheme(cfg, control, linear=False)
    options = run_options(cfg)
    check_run_memory(cfg, scheme, options, n_grid, states=False)
    reference, found = reference_speed(cfg)  # the one uncontrolled search of this call
    ref = reference if found else reference / 2.5
    speed_min = 0.8 * ref if speed_min is None else speed_min
    speed_max = 2.5 * ref if speed_max is None else speed_max
    lo, hi = check_speed_range(speed_min, speed_max)
    grid = np.linspace(lo, hi, n_grid)
    growth = Runner(cfg, scheme, options, reference)
    growth.initial.states(grid)  # an initial state it cannot use is refused before any run
    start = growth.initial.describe()
    if progress:
        halvings = math.ceil(math.log2((hi - lo) / (n_grid - 1) / BISECTION_TOLERANCE))
        progress(
            f"{scheme.name}: {n_grid} runs of {options.duration:g} s on [{lo:.3g}, {hi:.3g}] "
            f"m/s, then about {max(halvings, 0)} bisection runs"
        )
    first = growth(grid)
    rates, decays = first["rates"], first["decays"]
    grows = ~decays  # a failed run (NaN) counts as not decaying, conservatively

    def unfound(reason: str, deciding) -> SemiActiveFlutter:
        growth.confirm(grid[deciding], decays[deciding])
        return SemiActiveFlutter(
            scheme.name, False, reason, None, None, grid.tolist(), rates.tolist(), start
        )

    if grows[0]:
        return unfound("not decaying at the lowest speed searched", [0])
    if not grows.any():
        return unfound("decaying at every speed searched", [n_grid - 1])
    k = int(np.argmax(grows))
    a, b = float(grid[k - 1]), float(grid[k])
    failed = [b] if np.isnan(rates[k]) else []
    if progress:
        progress(f"{scheme.name}: bisecting [{a:.4g}, {b:.4g}] m/s to {BISECTION_TOLERANCE} m/s")
    while b - a > BISECTION_TOLERANCE:
        mid = 0.5 * (a + b)
        step = growth([mid])
        r, d = step["rates"][0], step["decays"][0]
        if np.isnan(r):
            failed.append(mid)
        if progress:
            progress(f"{scheme.name}: {mid:.4g} m/s {'decays' if d else 'does not decay'}")
        a, b = (mid, b) if d else (a, mid)
    growth.confirm([a, b], [True, False])
    reason = "found"
    if failed:
        speeds = ", ".join(f"{u:.4g}" for u in failed)
        reason = f"found; the solver failed at {speeds} m/s, counted as not decaying"
    return SemiActiveFlutter(
        scheme.name, True, reason, 0.5 * (a + b), (a, b), grid.tolist(), rates.tolist(), start
    )
