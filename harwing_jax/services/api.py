"""The flutter service: a configuration and a scheme in, plain numbers out.

Each function checks its configuration once (:mod:`.prepare`), estimates the memory, and
calls the pure programs of :mod:`harwing_jax.programs` through the exported-program cache
(:mod:`.aot`), so that the command line starts fast. Inside ``jax.jit`` or ``jax.grad`` call
the programs themselves: these functions are the host-side face of them.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import numpy as np

from .. import programs
from ..analysis import CriticalPoint
from ..control import ClosedLoop
from ..model import compact_lag
from ..params import Config, Parameters
from ..programs import SearchRange
from ..status import Status, divergence_message
from . import aot
from .prepare import host_only, raise_for, resolve_scheme, resolve_search, state_count
from .resources import check_memory

__all__ = [
    "FlutterReport",
    "flutter",
    "flutter_point",
    "flutter_speed_gradient",
    "flutter_with_gradient",
    "report",
    "system",
]


@dataclasses.dataclass(frozen=True)
class FlutterReport:
    """Plain-Python summary of one flutter analysis of a configuration."""

    control: str
    flutter_speed_m_s: float | None
    flutter_frequency_hz: float | None
    divergence_speed_m_s: float | None
    found: bool
    reason: str
    divergence_reason: str
    speed_min: float
    speed_max: float
    flutter_speed_uncertainty_m_s: float | None = None
    eigen_solves: int | None = None

    def to_dict(self) -> dict:
        return {
            "control": self.control,
            "found": self.found,
            "reason": self.reason,
            "flutter_speed_m_s": self.flutter_speed_m_s,
            "flutter_frequency_hz": self.flutter_frequency_hz,
            "flutter_speed_uncertainty_m_s": self.flutter_speed_uncertainty_m_s,
            "divergence_speed_m_s": self.divergence_speed_m_s,
            "divergence_reason": self.divergence_reason,
            "speed_range_m_s": [self.speed_min, self.speed_max],
            "eigen_solves": self.eigen_solves,
        }


_POINT_LIKE = CriticalPoint(*[np.zeros(())] * len(dataclasses.fields(CriticalPoint)))
"""The structure of the exported program's result, for calling it without a trace."""


def _flutter_program(arrays, scheme, gradient: bool):
    parameters, search = arrays
    return programs.analyse(parameters, scheme, search, gradient)


def _run(cfg: Config, control, speed_min, speed_max, gradient: bool):
    scheme = resolve_scheme(cfg, control)
    search = resolve_search(cfg, speed_min, speed_max)
    lag = compact_lag(cfg.model)
    check_memory(state_count(cfg, scheme, lag), probes=1, what="the flutter search")
    parameters = programs.as_arrays(cfg.parameters)
    point, grad = aot.call(
        "flutter",
        _flutter_program,
        (parameters, search),
        (scheme, gradient),
        (_POINT_LIKE, parameters if gradient else None),
    )
    return scheme, search, point, grad


_flutter_loop = eqx.filter_jit(programs.flutter_loop)


@host_only
def system(cfg: Config, control="none") -> ClosedLoop:
    """The closed loop of ``cfg`` on the flutter analyses' lag states: a linear system of
    the airspeed."""
    scheme = resolve_scheme(cfg, control)
    return _flutter_loop(programs.as_arrays(cfg.parameters), scheme)


@host_only
def flutter_point(cfg: Config, control="none", *, speed_min=None, speed_max=None):
    """The critical point of ``cfg`` closed by ``control`` (arrays, statuses as integers).

    ``speed_min``/``speed_max`` default to the preset's search range ``cfg.flutter``."""
    return _run(cfg, control, speed_min, speed_max, False)[2]


def report(point: CriticalPoint, control_name: str, search: SearchRange) -> FlutterReport:
    """A critical point as plain numbers; :class:`~.prepare.NumericalFailure` (a
    FloatingPointError) on a numerical failure."""
    point = jax.device_get(point)  # one transfer for every field, not one per field
    lo, hi = float(search.speed_min), float(search.speed_max)
    for status in (point.flutter_status, point.divergence_status):
        if int(status) == Status.NON_FINITE:
            singular = "(the state matrix is singular or overflows there)"
            raise_for(status, f"[{lo}, {hi}] m/s {singular}")
        raise_for(status, f"in [{lo}, {hi}] m/s")
    f_status = Status(int(point.flutter_status))
    d_status = Status(int(point.divergence_status))
    found = f_status == Status.FOUND
    return FlutterReport(
        control=control_name,
        flutter_speed_m_s=float(point.flutter_speed) if found else None,
        flutter_frequency_hz=float(point.flutter_frequency) / (2 * math.pi) if found else None,
        divergence_speed_m_s=float(point.divergence_speed) if d_status == Status.FOUND else None,
        found=bool(found),
        reason=f_status.message,
        divergence_reason=divergence_message(d_status),
        speed_min=lo,
        speed_max=hi,
        flutter_speed_uncertainty_m_s=float(point.flutter_uncertainty) if found else None,
        eigen_solves=int(point.eigen_solves),
    )


@host_only
def flutter(cfg: Config, control="none", *, speed_min=None, speed_max=None) -> FlutterReport:
    """Flutter and divergence speeds of a configuration, as plain numbers.

    Raises a FloatingPointError on a numerical failure (non-finite eigenvalues, or a
    refinement that did not converge)."""
    scheme, search, point, _ = _run(cfg, control, speed_min, speed_max, False)
    return report(point, scheme.name, search)


@host_only
def flutter_with_gradient(
    cfg: Config, control="none", *, speed_min=None, speed_max=None
) -> tuple[FlutterReport, Parameters]:
    """(report, gradient): the flutter report and d(flutter speed)/d(parameters) as a
    Parameters-shaped pytree (NaN where no flutter point is found), from one program."""
    scheme, search, point, grad = _run(cfg, control, speed_min, speed_max, True)
    return report(point, scheme.name, search), grad


@host_only
def flutter_speed_gradient(cfg: Config, control="none", *, speed_min=None, speed_max=None):
    """Flutter speed (m/s) and its exact (implicit) gradient, a Parameters-shaped pytree."""
    _, _, point, grad = _run(cfg, control, speed_min, speed_max, True)
    return point.flutter_speed, grad
