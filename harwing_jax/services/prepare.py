"""Preparing a run once: the configuration validated, the scheme resolved, the search range
checked, the memory it needs estimated; and the one place where a program's status becomes
an exception of the Python API.

Errors name configuration keys (``flutter.speed_min``) or argument names (``speed``); the
command line adds its flag names.
"""

from __future__ import annotations

import functools
import numbers

import jax
import numpy as np

from ..config import check_speed_range, validate
from ..config.validation import SPEED_HIGHEST
from ..control import AbstractScheme, scheme_named
from ..model import plant_states
from ..params import Config
from ..programs import SearchRange
from ..rules import Real, float_vector
from ..status import Status
from .resources import grid_size

__all__ = [
    "NumericalFailure",
    "host_only",
    "check_devices",
    "check_speed",
    "check_speeds",
    "raise_for",
    "resolve_scheme",
    "resolve_search",
    "state_count",
]


class NumericalFailure(FloatingPointError):
    """A program's status was a numerical failure; ``status`` says which."""

    def __init__(self, status: Status, message: str):
        super().__init__(message)
        self.status = status


def host_only(call):
    """Refuse ``call`` under a JAX transformation, before anything is read.

    A configuration-level call checks its inputs as Python numbers and returns host values:
    under ``jax.grad`` a traced input would be read as its value (its gradient cut to an
    exact, silent 0), under ``jax.jit`` or ``vmap`` it cannot be read at all. Either way the
    caller is pointed to the pure programs, which transform."""

    @functools.wraps(call)
    def checked(*args, **kwargs):
        leaves = jax.tree_util.tree_leaves((args, kwargs))
        # A traced input, or a call inside a trace with constant inputs (jax.jit over a
        # function that closes over the configuration), where an array made here is a
        # tracer too and reading it as a number would fail deep inside.
        if any(isinstance(x, jax.core.Tracer) for x in leaves) or isinstance(
            jax.numpy.zeros(()), jax.core.Tracer
        ):
            raise TypeError(
                f"harwing_jax.{call.__name__} takes and returns host values and carries no "
                "gradient, so it cannot run under jax.jit, grad or vmap; transform the pure "
                "programs instead: harwing_jax.programs.flutter_point, "
                "flutter_value_and_grad, analyse, tracked_sweep, closed_loop_run, "
                "growth_rates (inputs from programs.as_arrays(cfg.parameters) and "
                "harwing_jax.control.scheme_named)"
            )
        return call(*args, **kwargs)

    return checked


def raise_for(status, where: str) -> Status:
    """The :class:`Status` of an integer ``status``; :class:`NumericalFailure` if it is a
    failure, its message followed by ``where`` (the range or run it happened in)."""
    status = Status(int(status))
    if status.is_failure:
        raise NumericalFailure(status, f"{status.message} {where}".rstrip())
    return status


def resolve_scheme(cfg: Config, control, *, linear: bool = True) -> AbstractScheme:
    """Validate ``cfg`` and resolve ``control`` (a scheme or its name); ``linear``: the
    caller needs a state matrix."""
    validate(cfg)
    scheme = scheme_named(control)
    if linear and not scheme.linear:
        raise ValueError(
            f"control: {scheme.name!r} is nonlinear and has no state matrix; its flutter "
            "speed comes from time-domain runs (harwing_jax.services.timedomain."
            "semi_active_flutter)"
        )
    scheme.check(cfg.parameters)
    return scheme


def resolve_search(cfg: Config, speed_min=None, speed_max=None) -> SearchRange:
    """The search of ``cfg`` (its ``flutter`` settings unless overridden), checked; the
    bounds as float64 arrays, so that a new range reuses the compiled program."""
    lo = cfg.flutter.speed_min if speed_min is None else speed_min
    hi = cfg.flutter.speed_max if speed_max is None else speed_max
    lo, hi = check_speed_range(lo, hi)
    return SearchRange(
        np.asarray(lo, dtype=np.float64),
        np.asarray(hi, dtype=np.float64),
        grid_size(cfg.flutter.n_speeds, lo, hi),
    )


def state_count(cfg: Config, scheme: AbstractScheme, lag: str = "strips") -> int:
    """States of ``cfg``'s plant in the lag realization ``lag``, with the scheme's own."""
    return plant_states(cfg.model, lag) + scheme.extra_states(cfg.parameters, lag)


def check_speed(speed, name: str = "speed") -> float:
    """A speed (m/s) > 0, named ``name`` in the error."""
    return float(Real(gt=0).check(name, speed, "m/s"))


def check_speeds(speeds, *, positive_because: str | None = None) -> np.ndarray:
    """A grid of at least two finite speeds in [0, SPEED_HIGHEST] m/s (the flutter search's
    own upper bound, :mod:`harwing_jax.config.validation`); ``positive_because``: why 0 is
    refused too (the caller's scheme cannot be analysed at rest), said in the message."""
    speeds = float_vector("speeds", speeds, "m/s")
    if speeds.shape[0] < 2:
        raise ValueError("speeds: need at least two speeds (MIN MAX N with N >= 2)")
    if not (np.all(np.isfinite(speeds)) and np.all(speeds >= 0)):
        raise ValueError("speeds: every speed must be finite and >= 0 m/s")
    if not np.all(speeds <= SPEED_HIGHEST):
        raise ValueError(f"speeds: every speed must be <= {SPEED_HIGHEST:g} m/s")
    if positive_because and not np.all(speeds > 0):
        raise ValueError(f"speeds: 0 m/s is invalid here: {positive_because}")
    return speeds


def check_devices(devices) -> int:
    """A count of the JAX devices of this process (a distributed run uses that many of
    every process's)."""
    available = jax.local_device_count()
    if (
        isinstance(devices, bool)
        or not isinstance(devices, numbers.Integral)
        or not 1 <= devices <= available
    ):
        raise ValueError(
            f"devices = {devices!r} is invalid: must be an integer in [1, {available}] "
            "(the JAX devices of this process; on the CPU, JAX shows one unless "
            "JAX_NUM_CPU_DEVICES=N is set before it starts)"
        )
    return int(devices)
