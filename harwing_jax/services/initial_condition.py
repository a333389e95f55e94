"""The initial condition of the time domain (docs/conventions.md §8), as a stated setting.

A nonlinear (friction) loop has no stability independent of where it starts, so the start is
part of every answer: which critical eigenvector (``simulation.initial_mode``) and how large
(``simulation.initial_aileron_deg`` of tip aileron, or ``simulation.initial_energy`` of
structural energy). Every run reports the energy it started with.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import numpy as np

from .. import programs
from ..params import Config
from .api import flutter
from .prepare import host_only

__all__ = ["RESOLVED_AMPLITUDE", "InitialCondition", "initial_condition", "reference_speed"]

RESOLVED_AMPLITUDE = 1e4
"""The initial state's largest entry must exceed simulation.atol this many times: below
that the solver's error control is absolute, and a verdict measures round-off."""


@host_only
def reference_speed(cfg: Config) -> tuple[float, bool]:
    """(speed, found): the uncontrolled flutter speed of ``cfg`` (m/s), or its
    ``flutter.speed_max`` where it does not flutter in its range."""
    base = flutter(cfg)
    if base.found:
        return base.flutter_speed_m_s, True
    return float(cfg.flutter.speed_max), False


@eqx.filter_jit
def _states(parameters, speeds, sizes, by):
    # the plant assembled inside the compiled program: op by op it costs seconds
    return programs.initial_states(programs.uncontrolled_plant(parameters), speeds, sizes, by)


@eqx.filter_jit
def _energies(parameters, x0):
    return programs.structural_energy(programs.uncontrolled_plant(parameters), x0)


@dataclasses.dataclass(frozen=True)
class InitialCondition:
    """How the runs of one configuration start: ``states(speeds, sizes)`` gives them."""

    cfg: Config
    mode: str
    """``simulation.initial_mode``: "at-flutter-speed" or "at-speed"."""
    by: str
    """"aileron" (sizes are tip aileron deflections, deg) or "energy" (J)."""
    size: float
    """The configured size: ``initial_aileron_deg`` (deg) or ``initial_energy`` (J)."""
    reference_m_s: float | None
    """The speed whose eigenvector every run starts from (at-flutter-speed), else None."""

    @property
    def key(self) -> str:
        """The configuration key that sets the size."""
        name = "initial_aileron_deg" if self.by == "aileron" else "initial_energy"
        return "simulation." + name

    @property
    def unit(self) -> str:
        return "deg" if self.by == "aileron" else "J"

    def eigenvector(self) -> str:
        """Which eigenvector the runs start from, in words."""
        where = (
            f"at the uncontrolled flutter speed {self.reference_m_s:.4g} m/s"
            if self.mode == "at-flutter-speed"
            else "at each simulated speed"
        )
        return f"critical eigenvector {where}"

    def describe(self) -> str:
        """One line: which eigenvector, how large."""
        return f"{self.eigenvector()}, {self.size:g} {self.unit} ({self.key})"

    def states(self, speeds, sizes=None) -> tuple[np.ndarray, np.ndarray]:
        """(x0, E0): the initial plant state of a run at each of ``speeds`` (m/s) with its
        size (default the configured one; deg or J), and its structural energy (J).
        ValueError when a state cannot be scaled or is too small to resolve."""
        speeds = np.atleast_1d(np.asarray(speeds, dtype=np.float64))
        sizes = np.full(speeds.shape, self.size) if sizes is None else np.asarray(sizes, float)
        sizes = np.broadcast_to(sizes, speeds.shape).astype(np.float64)
        at = speeds if self.mode == "at-speed" else np.full(speeds.shape, self.reference_m_s)
        scale = np.deg2rad(sizes) if self.by == "aileron" else sizes
        parameters = programs.as_arrays(self.cfg.parameters)
        x0 = np.asarray(_states(parameters, at, scale, self.by))
        if not np.all(np.isfinite(x0)):
            raise ValueError(
                f"{self.key}: the critical mode does not move the tip aileron, so the initial "
                "condition cannot be phased by it"
            )
        self._check_resolved(x0, sizes)
        return x0, np.asarray(_energies(parameters, x0))

    def _check_resolved(self, x0: np.ndarray, sizes: np.ndarray) -> None:
        atol = self.cfg.simulation.atol
        largest = np.max(np.abs(x0), axis=1)
        bad = np.flatnonzero(~(largest > RESOLVED_AMPLITUDE * atol))
        if bad.size == 0:
            return
        i = int(bad[0])
        # the state grows as the size (aileron) or its square root (energy)
        size = float(sizes[i])
        need = math.inf
        if largest[i] > 0 and size != 0:
            ratio = RESOLVED_AMPLITUDE * atol / largest[i]
            need = abs(size) * (ratio if self.by == "aileron" else ratio**2)
        raise ValueError(
            f"{self.key} = {size!r} with simulation.atol = {atol!r}: "
            f"the run would have nothing to measure; its largest initial state "
            f"({largest[i]:.3g}) must exceed {RESOLVED_AMPLITUDE:g} x simulation.atol"
            + (f", i.e. |{self.key.split('.')[1]}| > {need:.3g}" if math.isfinite(need) else "")
            + ", or lower simulation.atol"
        )


@host_only
def initial_condition(cfg: Config, reference: float | None = None) -> InitialCondition:
    """The initial condition ``cfg`` states. ``reference``: the uncontrolled flutter speed
    when the caller has it (else one flutter search, only for "at-flutter-speed")."""
    sim = cfg.simulation
    by = "aileron" if sim.initial_energy is None else "energy"
    size = float(sim.initial_aileron_deg if by == "aileron" else sim.initial_energy)
    if sim.initial_mode == "at-flutter-speed" and reference is None:
        reference, _ = reference_speed(cfg)
    if sim.initial_mode == "at-speed":
        reference = None
    return InitialCondition(cfg, sim.initial_mode, by, size, reference)
