"""The runs of one configuration, batched: their settings, memory and work, the convergence
check of loose tolerances, and the extension of marginal runs (docs/conventions.md §8).

:class:`Runner` is what the semi-active search and the stability map share: speeds and
initial sizes in, growth rates and verdicts out, every verdict by the same rules.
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
from ..budget import check_bytes
from ..params import Config
from ..programs import RunOptions
from ..rules import float_vector
from ..simulate import Integrator
from ..simulate.loop_inputs import steps_per_cycle
from ..status import Status
from .initial_condition import initial_condition
from .prepare import NumericalFailure, check_speed, state_count
from .resources import run_memory

__all__ = [
    "CHECKED_RTOL",
    "EXTENSION",
    "MARGINAL_CHANGE",
    "TIGHTENING",
    "Runner",
    "check_duration",
    "check_run_memory",
    "estimated_steps",
    "marginal",
    "needs_check",
    "run_options",
    "samples",
    "tighter",
    "unresolved",
]

CHECKED_RTOL = 1e-6
"""Runs at a looser simulation.rtol (or an atol looser than CHECKED_RTOL times the initial
state) are believed only after a convergence check: the verdicts that decide the answer
are rerun at tolerances 100 times tighter and must agree. The default tolerances (1e-8,
1e-10) are tighter; the test suite checks them by halving."""

TIGHTENING = 100.0
"""How much tighter the convergence check's rerun is."""

MARGINAL_CHANGE = 1e-2
"""A run whose energy envelope changes by less than this (in ln E, about 1 %) over its
growth window, and which has not come to rest, is marginal: its sign is not yet the sign
of its long-run behaviour, and its verdict is taken from the run EXTENSION times longer."""

EXTENSION = 4.0
"""How much longer the run that decides a marginal verdict is."""


def marginal(out: dict) -> np.ndarray:
    """Which runs of a batch (the arrays :class:`Runner` returns) are marginal: ran to the
    end, not at rest, and |growth rate| x window < MARGINAL_CHANGE."""
    width = out["windows"][:, 1] - out["windows"][:, 0]
    ran = out["status"] == int(Status.FOUND)
    return ran & ~out["rest"] & (np.abs(out["rates"]) * width < MARGINAL_CHANGE)


def check_duration(duration, sample_rate) -> tuple[float, float]:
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


def run_options(cfg: Config, duration=None, sample_rate=None) -> RunOptions:
    sim = cfg.simulation
    duration, sample_rate = check_duration(
        sim.duration if duration is None else duration,
        sim.sample_rate if sample_rate is None else sample_rate,
    )
    return RunOptions(
        duration=duration,
        sample_rate=sample_rate,
        integrator=Integrator(rtol=sim.rtol, atol=sim.atol),
    )


def tighter(options: RunOptions) -> RunOptions:
    integrator = dataclasses.replace(
        options.integrator, rtol=options.rtol / TIGHTENING, atol=options.atol / TIGHTENING
    )
    return dataclasses.replace(options, integrator=integrator)


def samples(options: RunOptions) -> int:
    return int(round(options.duration * options.sample_rate)) + 1


def check_run_memory(cfg: Config, scheme, options: RunOptions, members: int, states: bool):
    """The memory estimate of ``members`` runs side by side, before any is traced: a run
    that keeps its histories (``states``) keeps every state, command and moment at each
    sample; a grid of runs keeps only the energy (run_energy)."""
    n_dampers = len(np.atleast_1d(np.asarray(cfg.dampers.positions)))
    per_sample = state_count(cfg, scheme, "modal") + 3 * n_dampers + 5 if states else 1
    need = run_memory(samples(options), per_sample, members)
    what = (
        f"{members} run(s) of {options.duration:g} s at {options.sample_rate:g} Hz "
        f"({samples(options)} samples{f' of {per_sample} values' if states else ''})"
    )
    check_bytes(
        need,
        what=what,
        cause="simulation.duration",
        remedy="shorten the run or lower simulation.sample_rate",
    )
    return need


_growth_rates = eqx.filter_jit(programs.growth_rates)
_design_growth_rates = eqx.filter_jit(programs.design_growth_rates)
_plant = eqx.filter_jit(programs.uncontrolled_plant)


def estimated_steps(cfg: Config, scheme, options: RunOptions, x0, plant=None, omega=None):
    """About how many solver steps each run from plant states ``x0`` (rows) takes, before
    any is traced, as its memory is estimated (check_run_memory): one a sample period, and
    with MR dampers the Bouc-Wen steps of every cycle at the run's initial stroke
    (:func:`..simulate.loop_inputs.steps_per_cycle`, its max over the dampers: the stiffest
    sets the step). Within a factor of about 2 where the dampers slide (1.6 x at 1e3 J on
    the paper's wing); a wing the friction holds takes fewer. ``plant``: the uncontrolled
    plant on host arrays and ``omega`` (rad/s) its critical frequency, needed only for MR
    dampers."""
    x0 = np.atleast_2d(np.asarray(x0, dtype=np.float64))
    floor = options.duration * options.sample_rate
    steps = np.full(x0.shape[0], floor)
    if scheme.linear or plant is None or not omega or not math.isfinite(omega):
        return steps  # no stiff device: the steps end at every sample instant
    shapes = np.asarray(plant.damper_shapes)
    deflection, rate = x0[:, plant.q] @ shapes.T, x0[:, plant.qdot] @ shapes.T
    stroke = float(cfg.dampers.lever_arm) * np.hypot(deflection, rate / omega)
    cycles = options.duration * omega / (2 * math.pi)
    for i, x in enumerate(np.max(stroke, axis=1, initial=0.0)):
        per_cycle = steps_per_cycle(cfg.mr, float(x), options.rtol) if x > 0 else 0.0
        steps[i] += cycles * per_cycle
    return steps


def needs_check(cfg: Config, x0) -> bool:
    sim = cfg.simulation
    smallest = float(np.min(np.max(np.abs(np.atleast_2d(x0)), axis=-1)))  # member by member
    return sim.rtol > CHECKED_RTOL or sim.atol > CHECKED_RTOL * smallest


def unresolved(cfg: Config, speeds: str) -> NumericalFailure:
    sim = cfg.simulation
    return NumericalFailure(
        Status.NOT_CONVERGED,
        f"simulation.rtol = {sim.rtol:g}, simulation.atol = {sim.atol:g} do not resolve the "
        f"run: its verdict at {speeds} m/s changes when both are {TIGHTENING:g} times "
        "tighter; tighten them",
    )


class Runner:
    """(speeds, sizes) -> growth rates, verdicts, windows and initial energies of ``cfg``
    closed by ``scheme``: the initial condition and the settings resolved once, so that a
    bisection pays only for its runs. ``sizes`` (deg or J, default the configured size)
    go with the speeds, member by member, as do ``designs`` where given: (positions (n,
    n_dampers) m, lever arms (n,) m), a layout of the dampers per run (the semi-active
    design search); the initial states do not depend on them (the uncontrolled wing's)."""

    def __init__(self, cfg: Config, scheme, options: RunOptions, reference=None, progress=None):
        self.cfg, self.scheme, self.options = cfg, scheme, options
        self.parameters = programs.as_arrays(cfg.parameters)
        self.initial = initial_condition(cfg, reference)
        self.checked = False
        self.progress = progress  # told of the work a call adds: its marginal reruns
        self._motion = {}

    def estimated_steps(self, speeds, x0, options: RunOptions | None = None) -> np.ndarray:
        """:func:`estimated_steps` of runs at ``speeds`` from ``x0`` (the plant and its
        critical frequency at the eigenvector's speed assembled once)."""
        options = self.options if options is None else options
        if self.scheme.linear:
            return estimated_steps(self.cfg, self.scheme, options, x0)
        if "plant" not in self._motion:
            self._motion["plant"] = jax.device_get(_plant(self.parameters))
        plant = self._motion["plant"]
        speeds = np.broadcast_to(np.asarray(speeds, dtype=np.float64), (len(x0),))
        at = speeds if self.initial.reference_m_s is None else [self.initial.reference_m_s]
        # at-speed states: the highest of their frequencies, so that no run is underrated
        omega = max(self._omega(plant, float(u)) for u in np.unique(at))
        return estimated_steps(self.cfg, self.scheme, options, x0, plant, omega)

    def _omega(self, plant, speed: float) -> float:
        # the critical (least damped oscillatory) frequency, which the initial state has
        key = ("omega", speed)
        if key not in self._motion:
            lam = np.linalg.eigvals(np.asarray(plant.state_matrix(np.float64(speed))))
            lam = lam[np.abs(lam.imag) > 1e-9 * np.abs(lam)]
            self._motion[key] = float(np.abs(lam[np.argmax(lam.real)].imag)) if lam.size else 0.0
        return self._motion[key]

    def __call__(
        self, speeds, sizes=None, tight: bool = False, designs=None
    ) -> dict[str, np.ndarray]:
        speeds = float_vector("speeds", speeds, "m/s")
        for u in speeds:
            check_speed(float(u), "speeds")
        x0, e0 = self.initial.states(speeds, sizes)
        self.checked = self.checked or needs_check(self.cfg, x0)
        options = tighter(self.options) if tight else self.options
        out = self.runs(speeds, x0, options, designs)
        out["energies"] = e0
        out["extended"] = marginal(out)
        if out["extended"].any():
            # The verdict of a run whose envelope barely moves is taken from the same run
            # EXTENSION times longer (docs/conventions.md §8): friction settling a held wing
            # can raise the energy by 1e-3 over 8 s and lower it over 32.
            idx = np.flatnonzero(out["extended"])
            # padded to the call's own size: one more compiled shape per call size, not one
            # per count of marginal members (a vmapped batch of repeated members costs
            # little more than one, since its members wait for the slowest anyway)
            size = speeds.shape[0]
            padded = np.concatenate([idx, np.full(size - idx.size, idx[-1])])
            longer = dataclasses.replace(options, duration=EXTENSION * options.duration)
            if self.progress:
                steps = self.estimated_steps(speeds[idx], x0[idx], longer)
                self.progress(
                    f"{self.scheme.name}: {idx.size} marginal run(s) rerun {EXTENSION:g} "
                    f"times longer ({longer.duration:g} s), about {np.max(steps):.2g} solver "
                    "steps in the longest"
                )
            more = self.runs(
                speeds[padded],
                x0[padded],
                longer,
                None if designs is None else tuple(np.asarray(d)[padded] for d in designs),
            )
            for key in ("rates", "decays", "status", "windows", "rest", "held"):
                out[key][idx] = more[key][: idx.size]
        return out

    def runs(self, speeds, x0, options, designs=None) -> dict[str, np.ndarray]:
        """One batched call from the given initial states, as it stands (no extension)."""
        check_run_memory(self.cfg, self.scheme, options, speeds.shape[0], states=False)
        speeds, x0 = jnp.asarray(speeds), jnp.asarray(x0)
        if designs is None:
            out = _growth_rates(self.parameters, self.scheme, speeds, x0, options)
        else:
            positions, levers = (jnp.asarray(d, dtype=jnp.float64) for d in designs)
            out = _design_growth_rates(
                self.parameters, self.scheme, positions, levers, speeds, x0, options
            )
        rates, decays, status, windows, rest, held = jax.device_get(out)
        return {
            "rates": np.array(rates),
            "decays": np.array(decays),
            "status": np.array(status),
            "windows": np.array(windows),
            "rest": np.array(rest),
            "held": np.array(held),
        }

    def confirm(self, speeds, decays, sizes=None, designs=None) -> None:
        """The convergence check of loose tolerances (CHECKED_RTOL): the verdicts at
        ``speeds`` rerun tighter must equal ``decays``."""
        if not self.checked:
            return
        tight = self(speeds, sizes, tight=True, designs=designs)["decays"]
        changed = [u for u, a, b in zip(speeds, decays, tight, strict=True) if a != b]
        if changed:
            raise unresolved(self.cfg, ", ".join(f"{u:.4g}" for u in changed))
