"""The time domain at the level of a run: simulate a configuration, and the flutter speed of
a nonlinear (semi-active) scheme from the growth rate of its runs (SPEC 8).

Like :mod:`harwing_jax.api` this layer validates once, builds the closed loop on the modal
lag realization (the same motion as the paper's strip lag states, from 4 n_dof instead of
2 (n_dof + n_strips) states; see :mod:`harwing_jax.model.aeroelastic`), fixes the controller's
design at the speed, and turns arrays into reports.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .api import _arrays, _closed_loop, _prepare, flutter
from ..config import check_speed_range
from ..control.loop import ClosedLoop
from ..params import Config
from ..rules import Real, float_vector
from ..simulate import History, growth_rate, replace_controller, run

__all__ = [
    "SemiActiveFlutter",
    "SimulationReport",
    "growth_rates",
    "semi_active_flutter",
    "simulate",
]

BISECTION_TOLERANCE = 0.05
"""m/s: the semi-active flutter speed is bracketed to this width (SPEC 8)."""


def _check_speed(speed, name: str = "speed") -> float:
    return float(Real(gt=0).check(name, speed, "m/s"))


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


def initial_state(cfg: Config, loop: ClosedLoop) -> np.ndarray:
    """SPEC 8's initial condition: the critical (flutter) eigenvector of the uncontrolled
    wing at its flutter speed, real part with the phase that makes the tip aileron deflection
    real, scaled to ``simulation.initial_aileron_deg`` there. Plant state only; devices and
    controller start at rest."""
    base = flutter(cfg)
    speed = base.flutter_speed_m_s if base.found else float(cfg.flutter.speed_max)
    open_loop = loop.plant  # the same plant whatever closes it
    A = np.asarray(open_loop.state_matrix(speed))
    lam, vectors = np.linalg.eig(A)
    oscillatory = np.abs(lam.imag) > 1e-9 * np.abs(lam)
    i = int(np.argmax(np.where(oscillatory, lam.real, -np.inf)))
    v = vectors[:, i]
    tip = np.asarray(open_loop.tip_aileron) @ v[open_loop.q]
    if abs(tip) == 0:
        raise ValueError(
            "simulation.initial_aileron_deg: the critical mode does not move the tip aileron, "
            "so the initial condition cannot be scaled by it"
        )
    return np.real(v / tip) * np.deg2rad(cfg.simulation.initial_aileron_deg)


def _loop(cfg: Config, control) -> ClosedLoop:
    return _closed_loop(_arrays(cfg.parameters), control, "modal")


@eqx.filter_jit
def _simulate(loop, speed, x0, duration, sample_rate, rtol, atol):
    loop = replace_controller(loop, speed)
    history = run(
        loop, speed, x0, duration=duration, sample_rate=sample_rate, rtol=rtol, atol=atol
    )
    return history, growth_rate(history)


@dataclasses.dataclass(frozen=True)
class SimulationReport:
    """One run: the SPEC 10 summary and the histories."""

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
    """Run ``cfg`` closed by ``control`` at ``speed`` (m/s) from SPEC 8's initial condition.

    FloatingPointError when the solver fails (its step limit or a non-finite state)."""
    control = _prepare(cfg, control, linear=False)
    speed = _check_speed(speed)
    sim = cfg.simulation
    duration, sample_rate = _check_duration(
        sim.duration if duration is None else duration,
        sim.sample_rate if sample_rate is None else sample_rate,
    )
    loop = _loop(cfg, control)
    x0 = initial_state(cfg, loop)
    history, rate = _simulate(
        loop, jnp.asarray(speed), jnp.asarray(x0), duration, sample_rate, sim.rtol, sim.atol
    )
    history, rate = jax.device_get((history, rate))
    if history.failed_segment > 0:
        t = float(history.t[int(history.failed_segment) - 1])
        raise FloatingPointError(
            f"simulate: the solver failed at t = {t:.4g} s ({control.name}, {speed} m/s): "
            "its step limit or a non-finite state; loosen simulation.rtol/atol or shorten the run"
        )
    lever = float(cfg.dampers.lever_arm)
    return SimulationReport(
        control=control.name,
        speed_m_s=speed,
        growth_rate_per_s=float(rate),
        diverged=bool(history.diverged_segment > 0),
        peak_tip_plunge_m=float(np.abs(history.tip[:, 0]).max()),
        peak_tip_pitch_deg=float(np.rad2deg(np.abs(history.tip[:, 1]).max())),
        peak_tip_aileron_deg=float(np.rad2deg(np.abs(history.tip[:, 2]).max())),
        peak_damper_force_n=(np.abs(history.moment).max(axis=0) / lever).tolist(),
        solver_steps=int(history.steps),
        solver_status="diverged (stopped)" if history.diverged_segment > 0 else "successful",
        history=history,
    )


@eqx.filter_jit
def _rates(loop, speeds, x0, duration, sample_rate, rtol, atol):
    # Designs one speed at a time (LAPACK inside: see harwing_jax.batch on jaxlib's pool),
    # then the runs side by side: their right-hand sides are matrix-vector products only.
    loops = jax.lax.map(lambda u: replace_controller(loop, u), speeds)

    def one(loop_u, u):
        h = run(loop_u, u, x0, duration=duration, sample_rate=sample_rate, rtol=rtol, atol=atol)
        return growth_rate(h), h.failed_segment

    return jax.vmap(one)(loops, speeds)


def _runner(cfg: Config, control, duration=None):
    """speeds -> growth rates of ``cfg`` closed by ``control``: the loop, the initial state
    and the settings resolved once, so that a bisection pays only for its runs."""
    sim = cfg.simulation
    duration, rate = _check_duration(
        sim.duration if duration is None else duration, sim.sample_rate
    )
    loop = _loop(cfg, control)
    x0 = jnp.asarray(initial_state(cfg, loop))

    def rates(speeds) -> np.ndarray:
        speeds = float_vector("speeds", speeds, "m/s")
        for u in speeds:
            _check_speed(float(u), "speeds")
        out, _ = _rates(loop, jnp.asarray(speeds), x0, duration, rate, sim.rtol, sim.atol)
        return np.asarray(out)

    return rates


def growth_rates(cfg: Config, speeds, control="none", *, duration=None) -> np.ndarray:
    """Energy growth rates (1/s) of runs at each speed, one vmapped call; NaN where a run
    failed, +inf where it diverged."""
    speeds = float_vector("speeds", speeds, "m/s")  # before the loop is built
    return _runner(cfg, _prepare(cfg, control, linear=False), duration)(speeds)


@dataclasses.dataclass(frozen=True)
class SemiActiveFlutter:
    """The lowest speed whose run does not decay (growth rate >= 0), SPEC 8."""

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
    control = _prepare(cfg, control, linear=False)
    if speed_min is None or speed_max is None:
        base = flutter(cfg)
        ref = base.flutter_speed_m_s if base.found else float(cfg.flutter.speed_max) / 2.5
        speed_min = 0.8 * ref if speed_min is None else speed_min
        speed_max = 2.5 * ref if speed_max is None else speed_max
    lo, hi = check_speed_range(speed_min, speed_max)
    grid = np.linspace(lo, hi, n_grid)
    growth = _runner(cfg, control)
    rates = growth(grid)
    if progress:
        progress(f"{control.name}: growth rates on {n_grid} speeds in [{lo:.3g}, {hi:.3g}] m/s")
    grows = ~(rates < 0)  # NaN (failure) counts as not decaying, conservatively
    if grows[0]:
        return SemiActiveFlutter(
            control.name,
            False,
            "not decaying at the lowest speed searched",
            None,
            None,
            grid.tolist(),
            rates.tolist(),
        )
    if not grows.any():
        return SemiActiveFlutter(
            control.name,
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
        progress(f"{control.name}: bisecting [{a:.4g}, {b:.4g}] m/s to {BISECTION_TOLERANCE} m/s")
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
        control.name, True, reason, 0.5 * (a + b), (a, b), grid.tolist(), rates.tolist()
    )
