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
from ..config import check_speed_range
from ..params import Config
from ..programs import RunOptions
from ..rules import float_vector
from ..simulate import History
from ..status import Status
from .api import flutter
from .prepare import check_speed, raise_for, resolve_scheme

__all__ = [
    "BISECTION_TOLERANCE",
    "SemiActiveFlutter",
    "SimulationReport",
    "growth_rates",
    "initial_state",
    "semi_active_flutter",
    "simulate",
]

BISECTION_TOLERANCE = 0.05
"""m/s: the semi-active flutter speed is bracketed to this width (docs/conventions.md §8)."""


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
    return x0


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
    diverged: bool
    peak_tip_plunge_m: float
    peak_tip_pitch_deg: float
    peak_tip_aileron_deg: float
    peak_damper_force_n: list
    """Largest |hinge moment| / r_D per damper (N): the force of a damper on the lever arm."""
    solver_steps: int
    solver_status: str
    history: History

    def to_dict(self) -> dict:
        # Not dataclasses.asdict: it would deep-copy the histories only to drop them.
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        del out["history"]
        if out["growth_rate_per_s"] is not None and math.isinf(out["growth_rate_per_s"]):
            out["growth_rate_per_s"] = None  # JSON has no infinity; `diverged` says it
        return out


def simulate(
    cfg: Config, speed: float, control="none", *, duration=None, sample_rate=None
) -> SimulationReport:
    """Run ``cfg`` closed by ``control`` at ``speed`` (m/s) from the initial condition of
    docs/conventions.md §8 (:func:`initial_state`).

    FloatingPointError when the solver fails (its step limit or a non-finite state)."""
    scheme = resolve_scheme(cfg, control, linear=False)
    speed = check_speed(speed)
    options = _options(cfg, duration, sample_rate)
    x0 = initial_state(cfg)
    history, rate = _closed_loop_run(
        programs.as_arrays(cfg.parameters), scheme, np.float64(speed), jnp.asarray(x0), options
    )
    history, rate = jax.device_get((history, rate))
    if int(history.failed_segment) > 0:
        t = float(history.t[int(history.failed_segment) - 1])
        raise_for(
            history.status,
            f"at t = {t:.4g} s ({scheme.name}, {speed} m/s); loosen simulation.rtol/atol or "
            "shorten the run",
        )
    lever = float(cfg.dampers.lever_arm)
    return SimulationReport(
        control=scheme.name,
        speed_m_s=speed,
        growth_rate_per_s=float(rate),
        diverged=bool(history.diverged_segment > 0),
        peak_tip_plunge_m=float(np.abs(history.tip[:, 0]).max()),
        peak_tip_pitch_deg=float(np.rad2deg(np.abs(history.tip[:, 1]).max())),
        peak_tip_aileron_deg=float(np.rad2deg(np.abs(history.tip[:, 2]).max())),
        peak_damper_force_n=(np.abs(history.moment).max(axis=0) / lever).tolist(),
        solver_steps=int(history.steps),
        solver_status=_SOLVER_STATUS[Status(int(history.status))],
        history=history,
    )


_SOLVER_STATUS = {Status.FOUND: "successful", Status.DIVERGED: "diverged (stopped)"}
"""The ``solver_status`` a report gives (a failed run raises instead)."""


def _runner(cfg: Config, scheme, duration=None, reference: float | None = None):
    """speeds -> growth rates of ``cfg`` closed by ``scheme``: the initial state and the
    settings resolved once, so that a bisection pays only for its runs."""
    options = _options(cfg, duration)
    parameters = programs.as_arrays(cfg.parameters)
    x0 = jnp.asarray(initial_state(cfg, reference))

    def rates(speeds) -> np.ndarray:
        speeds = float_vector("speeds", speeds, "m/s")
        for u in speeds:
            check_speed(float(u), "speeds")
        out, _ = _growth_rates(parameters, scheme, jnp.asarray(speeds), x0, options)
        return np.asarray(out)

    return rates


def growth_rates(cfg: Config, speeds, control="none", *, duration=None) -> np.ndarray:
    """Energy growth rates (1/s) of runs at each speed, one vmapped call; NaN where a run
    failed, +inf where it diverged."""
    speeds = float_vector("speeds", speeds, "m/s")  # before the loop is built
    return _runner(cfg, resolve_scheme(cfg, control, linear=False), duration)(speeds)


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


def semi_active_flutter(
    cfg: Config, control, *, speed_min=None, speed_max=None, n_grid: int = 12, progress=None
) -> SemiActiveFlutter:
    """Growth rates on a vmapped grid of speeds, then bisection of the first bracket to
    BISECTION_TOLERANCE. The grid spans [0.8, 2.5] times the uncontrolled flutter speed
    unless given. A diverged run grows; a run whose solver failed counts as not decaying
    too (the conservative reading), and ``reason`` names the speeds where that happened."""
    scheme = resolve_scheme(cfg, control, linear=False)
    reference, found = reference_speed(cfg)  # the one uncontrolled search of this call
    ref = reference if found else reference / 2.5
    speed_min = 0.8 * ref if speed_min is None else speed_min
    speed_max = 2.5 * ref if speed_max is None else speed_max
    lo, hi = check_speed_range(speed_min, speed_max)
    grid = np.linspace(lo, hi, n_grid)
    growth = _runner(cfg, scheme, reference=reference)
    rates = growth(grid)
    if progress:
        progress(f"{scheme.name}: growth rates on {n_grid} speeds in [{lo:.3g}, {hi:.3g}] m/s")
    grows = ~(rates < 0)  # NaN (failure) counts as not decaying, conservatively
    if grows[0]:
        return SemiActiveFlutter(
            scheme.name,
            False,
            "not decaying at the lowest speed searched",
            None,
            None,
            grid.tolist(),
            rates.tolist(),
        )
    if not grows.any():
        return SemiActiveFlutter(
            scheme.name,
            False,
            "decaying at every speed searched",
            None,
            None,
            grid.tolist(),
            rates.tolist(),
        )
    k = int(np.argmax(grows))
    a, b = float(grid[k - 1]), float(grid[k])
    failed = [b] if np.isnan(rates[k]) else []
    if progress:
        progress(f"{scheme.name}: bisecting [{a:.4g}, {b:.4g}] m/s to {BISECTION_TOLERANCE} m/s")
    while b - a > BISECTION_TOLERANCE:
        mid = 0.5 * (a + b)
        r = growth(mid)[0]
        if np.isnan(r):
            failed.append(mid)
        a, b = (mid, b) if r < 0 else (a, mid)
    reason = "found"
    if failed:
        speeds = ", ".join(f"{u:.4g}" for u in failed)
        reason = f"found; the solver failed at {speeds} m/s, counted as not decaying"
    return SemiActiveFlutter(
        scheme.name, True, reason, 0.5 * (a + b), (a, b), grid.tolist(), rates.tolist()
    )
