"""The time-domain service: simulate a configuration, and the flutter speed of a nonlinear
(semi-active) scheme from the growth rate of its runs (docs/conventions.md §8).

Like :mod:`.api` it checks a configuration once and turns the programs' arrays
(:mod:`harwing_jax.programs.runs`) into reports. The initial condition's reference speed,
the uncontrolled flutter speed, comes from one flutter search per call.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import programs
from ..budget import check_bytes, size_text
from ..config import check_speed_range
from ..params import Config
from ..programs import RunOptions
from ..rules import float_vector
from ..simulate import History, at_rest, decaying
from ..status import Status
from .api import flutter
from .prepare import (
    NumericalFailure,
    check_speed,
    host_only,
    raise_for,
    resolve_scheme,
    state_count,
)
from .resources import run_memory

__all__ = [
    "BISECTION_TOLERANCE",
    "CHECKED_RTOL",
    "RESOLVED_AMPLITUDE",
    "SemiActiveFlutter",
    "SimulationReport",
    "growth_rates",
    "initial_state",
    "semi_active_flutter",
    "simulate",
]

BISECTION_TOLERANCE = 0.05
"""m/s: the semi-active flutter speed is bracketed to this width (docs/conventions.md §8)."""

RESOLVED_AMPLITUDE = 1e4
"""The initial state's largest entry must exceed simulation.atol this many times: below
that the solver's error control is absolute, and a verdict measures round-off."""

CHECKED_RTOL = 1e-6
"""Runs at a looser simulation.rtol (or an atol looser than CHECKED_RTOL times the initial
state) are believed only after a convergence check: the verdicts that decide the answer
are rerun at tolerances 100 times tighter and must agree. The default tolerances (1e-8,
1e-10) are tighter; the test suite checks them by halving."""

TIGHTENING = 100.0
"""How much tighter the convergence check's rerun is."""


def _check_duration(duration, sample_rate) -> tuple[float, float]:
    for key, value in (("simulation.duration", duration), ("simulation.sample_rate", sample_rate)):
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not value > 0:
            raise ValueError(f"{key} = {value!r} is invalid: must be a number > 0")
    if duration * sample_rate > 2e6:
        raise ValueError(
            f"simulation.duration = {duration} s at simulation.sample_rate = {sample_rate} Hz "
            "keeps more than 2e6 samples; shorten the run or lower the rate"
        )
    if duration * sample_rate < 8:
        raise ValueError(
            f"simulation.duration = {duration} s is invalid: it must span at least 8 samples "
            f"at simulation.sample_rate = {sample_rate} Hz"
        )
    return float(duration), float(sample_rate)


def _options(cfg: Config, duration=None, sample_rate=None) -> RunOptions:
    sim = cfg.simulation
    duration, sample_rate = _check_duration(
        sim.duration if duration is None else duration,
        sim.sample_rate if sample_rate is None else sample_rate,
    )
    return RunOptions(duration=duration, sample_rate=sample_rate, rtol=sim.rtol, atol=sim.atol)


def _tighter(options: RunOptions) -> RunOptions:
    return dataclasses.replace(
        options, rtol=options.rtol / TIGHTENING, atol=options.atol / TIGHTENING
    )


def _samples(options: RunOptions) -> int:
    return int(round(options.duration * options.sample_rate)) + 1


def _check_run_memory(cfg: Config, scheme, options: RunOptions, members: int, states: bool):
    """The memory estimate of ``members`` runs side by side, before any is traced: a run
    that keeps its histories (``states``) keeps every state, command and moment at each
    sample; a grid of runs keeps only the energy (run_energy)."""
    n_dampers = len(np.atleast_1d(np.asarray(cfg.dampers.positions)))
    per_sample = state_count(cfg, scheme, "modal") + 3 * n_dampers + 5 if states else 1
    need = run_memory(_samples(options), per_sample, members)
    what = (
        f"{members} run(s) of {options.duration:g} s at {options.sample_rate:g} Hz "
        f"({_samples(options)} samples{f' of {per_sample} values' if states else ''})"
    )
    check_bytes(
        need,
        what=what,
        cause="simulation.duration",
        remedy="shorten the run or lower simulation.sample_rate",
    )
    return need


@host_only
def reference_speed(cfg: Config) -> tuple[float, bool]:
    """(speed, found): the uncontrolled flutter speed of ``cfg`` (m/s), or its
    ``flutter.speed_max`` where it does not flutter in its range."""
    base = flutter(cfg)
    if base.found:
        return base.flutter_speed_m_s, True
    return float(cfg.flutter.speed_max), False


@eqx.filter_jit
def _initial(parameters, speed, aileron):
    return programs.initial_state(programs.uncontrolled_plant(parameters), speed, aileron)


@host_only
def initial_state(cfg: Config, speed: float | None = None) -> np.ndarray:
    """The initial plant state of every run (docs/conventions.md §8): the critical
    eigenvector of the uncontrolled wing at ``speed`` (default: its flutter speed, see
    :func:`reference_speed`), scaled to ``simulation.initial_aileron_deg`` of tip aileron."""
    if speed is None:
        speed, _ = reference_speed(cfg)
    aileron = np.deg2rad(cfg.simulation.initial_aileron_deg)
    x0 = np.asarray(
        _initial(programs.as_arrays(cfg.parameters), np.float64(speed), np.float64(aileron))
    )
    if not np.all(np.isfinite(x0)):
        raise ValueError(
            "simulation.initial_aileron_deg: the critical mode does not move the tip aileron, "
            "so the initial condition cannot be scaled by it"
        )
    _check_resolved(cfg, x0)
    return x0


def _check_resolved(cfg: Config, x0: np.ndarray) -> None:
    sim = cfg.simulation
    size = float(np.max(np.abs(x0)))
    if not size > RESOLVED_AMPLITUDE * sim.atol:
        deg = sim.initial_aileron_deg
        need = RESOLVED_AMPLITUDE * sim.atol / size * abs(deg) if size > 0 else math.inf
        raise ValueError(
            f"simulation.initial_aileron_deg = {deg!r} with simulation.atol = {sim.atol!r}: "
            f"the run would have nothing to measure; its largest initial state ({size:.3g}) "
            "must exceed "
            f"{RESOLVED_AMPLITUDE:g} x simulation.atol"
            + (f", i.e. |initial_aileron_deg| > {need:.3g}" if math.isfinite(need) else "")
            + ", or lower simulation.atol"
        )


_closed_loop_run = eqx.filter_jit(programs.closed_loop_run)
_growth_rates = eqx.filter_jit(programs.growth_rates)


@dataclasses.dataclass(frozen=True)
class SimulationReport:
    """One run: the summary `harwing simulate` prints (docs/conventions.md §9) and the
    histories."""

    control: str
    speed_m_s: float
    growth_rate_per_s: float | None
    """d ln E / dt of the structural-energy envelope over the last half (per energy; twice
    the amplitude's rate); +inf when the run diverged past 100 times its initial energy."""
    verdict: str
    """"decaying", "at rest" (decaying: the energy no longer changes, whatever the sign of
    a round-off growth rate), "not decaying" or "diverged" (docs/conventions.md §8)."""
    diverged: bool
    peak_tip_plunge_m: float
    peak_tip_pitch_deg: float
    peak_tip_aileron_deg: float
    peak_damper_force_n: list
    """Largest |hinge moment| / r_D per damper (N): the force of a damper on the lever arm."""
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


def _verdict(history: History) -> str:
    if int(history.diverged_segment) > 0:
        return "diverged"
    if not bool(decaying(history)):
        return "not decaying"
    return "at rest" if bool(at_rest(history.energy)) else "decaying"


def _needs_check(cfg: Config, x0) -> bool:
    sim = cfg.simulation
    return sim.rtol > CHECKED_RTOL or sim.atol > CHECKED_RTOL * float(np.max(np.abs(x0)))


def _unresolved(cfg: Config, speeds: str) -> NumericalFailure:
    sim = cfg.simulation
    return NumericalFailure(
        Status.NOT_CONVERGED,
        f"simulation.rtol = {sim.rtol:g}, simulation.atol = {sim.atol:g} do not resolve the "
        f"run: its verdict at {speeds} m/s changes when both are {TIGHTENING:g} times "
        "tighter; tighten them",
    )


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
    options = _options(cfg, duration, sample_rate)
    need = _check_run_memory(cfg, scheme, options, 1, states=True)
    x0 = initial_state(cfg)
    if progress:
        progress(
            f"simulate: {scheme.name} at {speed:g} m/s, {options.duration:g} s, "
            f"{_samples(options)} samples (about {size_text(need)})"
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
    verdict = _verdict(history)
    convergence = "not checked"
    if _needs_check(cfg, x0):
        if progress:
            progress(f"simulate: convergence check at {TIGHTENING:g} times tighter tolerances")
        tight, _ = jax.device_get(
            _closed_loop_run(
                parameters, scheme, np.float64(speed), jnp.asarray(x0), _tighter(options)
            )
        )
        if int(tight.failed_segment) > 0 or _verdict(tight) != verdict:
            raise _unresolved(cfg, f"{speed:g}")
        convergence = f"verdict unchanged at {TIGHTENING:g} times tighter tolerances"
    lever = float(cfg.dampers.lever_arm)
    return SimulationReport(
        control=scheme.name,
        speed_m_s=speed,
        growth_rate_per_s=float(rate),
        verdict=verdict,
        diverged=bool(history.diverged_segment > 0),
        peak_tip_plunge_m=float(np.abs(history.tip[:, 0]).max()),
        peak_tip_pitch_deg=float(np.rad2deg(np.abs(history.tip[:, 1]).max())),
        peak_tip_aileron_deg=float(np.rad2deg(np.abs(history.tip[:, 2]).max())),
        peak_damper_force_n=(np.abs(history.moment).max(axis=0) / lever).tolist(),
        solver_steps=int(history.steps),
        solver_status=_SOLVER_STATUS[Status(int(history.status))],
        convergence=convergence,
        history=history,
    )


_SOLVER_STATUS = {Status.FOUND: "successful", Status.DIVERGED: "diverged (stopped)"}
"""The ``solver_status`` a report gives (a failed run raises instead)."""


class _Runner:
    """speeds -> (growth rates, decaying) of ``cfg`` closed by ``scheme``: the initial
    state and the settings resolved once, so that a bisection pays only for its runs."""

    def __init__(self, cfg: Config, scheme, options: RunOptions, reference=None):
        self.cfg, self.scheme, self.options = cfg, scheme, options
        self.parameters = programs.as_arrays(cfg.parameters)
        self.x0 = initial_state(cfg, reference)
        self.checked = _needs_check(cfg, self.x0)

    def __call__(self, speeds, tight: bool = False) -> tuple[np.ndarray, np.ndarray]:
        speeds = float_vector("speeds", speeds, "m/s")
        for u in speeds:
            check_speed(float(u), "speeds")
        options = _tighter(self.options) if tight else self.options
        _check_run_memory(self.cfg, self.scheme, options, speeds.shape[0], states=False)
        rates, decays, _ = _growth_rates(
            self.parameters, self.scheme, jnp.asarray(speeds), jnp.asarray(self.x0), options
        )
        return np.asarray(rates), np.asarray(decays)

    def confirm(self, speeds, decays) -> None:
        """The convergence check of loose tolerances (CHECKED_RTOL): the verdicts at
        ``speeds`` rerun tighter must equal ``decays``."""
        if not self.checked:
            return
        _, tight = self(speeds, tight=True)
        changed = [u for u, a, b in zip(speeds, decays, tight, strict=True) if a != b]
        if changed:
            raise _unresolved(self.cfg, ", ".join(f"{u:.4g}" for u in changed))


@host_only
def growth_rates(cfg: Config, speeds, control="none", *, duration=None) -> np.ndarray:
    """Energy growth rates (1/s) of runs at each speed, one vmapped call; NaN where a run
    failed, +inf where it diverged. (A run at rest has a round-off rate of either sign:
    :func:`semi_active_flutter` and :func:`simulate` give the verdict.)"""
    speeds = float_vector("speeds", speeds, "m/s")  # before the loop is built
    scheme = resolve_scheme(cfg, control, linear=False)
    return _Runner(cfg, scheme, _options(cfg, duration))(speeds)[0]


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
    options = _options(cfg)
    _check_run_memory(cfg, scheme, options, n_grid, states=False)
    reference, found = reference_speed(cfg)  # the one uncontrolled search of this call
    ref = reference if found else reference / 2.5
    speed_min = 0.8 * ref if speed_min is None else speed_min
    speed_max = 2.5 * ref if speed_max is None else speed_max
    lo, hi = check_speed_range(speed_min, speed_max)
    grid = np.linspace(lo, hi, n_grid)
    growth = _Runner(cfg, scheme, options, reference)
    if progress:
        halvings = math.ceil(math.log2((hi - lo) / (n_grid - 1) / BISECTION_TOLERANCE))
        progress(
            f"{scheme.name}: {n_grid} runs of {options.duration:g} s on [{lo:.3g}, {hi:.3g}] "
            f"m/s, then about {max(halvings, 0)} bisection runs"
        )
    rates, decays = growth(grid)
    grows = ~decays  # a failed run (NaN) counts as not decaying, conservatively

    def unfound(reason: str, deciding) -> SemiActiveFlutter:
        growth.confirm(grid[deciding], decays[deciding])
        return SemiActiveFlutter(
            scheme.name, False, reason, None, None, grid.tolist(), rates.tolist()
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
        r, d = (x[0] for x in growth(mid))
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
        scheme.name, True, reason, 0.5 * (a + b), (a, b), grid.tolist(), rates.tolist()
    )
