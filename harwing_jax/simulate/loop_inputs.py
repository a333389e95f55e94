"""What :func:`harwing_jax.simulate.damper_loop` may be asked, checked on the host before
anything is traced: the inputs against their ranges, and the work and memory of the solve
estimated from the stroke (the step count per cycle that the z equation's stiffness sets,
:mod:`harwing_jax.simulate.damper_loop`'s docstring) and bounded by the package's memory
budget (:mod:`harwing_jax.budget`)."""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np

from ..budget import check_bytes
from ..devices.mr_damper import saturation_z
from ..params import MRDamper
from ..rules import Integer, Real, is_host_value, require_x64, rule_of, unit_of

__all__ = ["DENSE_BYTES_PER_STEP", "check_damper_loop_inputs", "steps_per_cycle"]

_CYCLES = Integer(1, 100_000)
_N_SAVE = Integer(8, 1_000_000)
_MAX_STEPS = Integer(1, 1 << 26)
_TOLERANCE = Real(gt=0, lt=1)


def _check_mr(mr) -> None:
    if not isinstance(mr, MRDamper):
        raise ValueError(f"mr must be an MRDamper, got {type(mr).__name__}")
    for field in dataclasses.fields(mr):
        rule, value = rule_of(field), getattr(mr, field.name)
        if rule is not None and is_host_value(value):
            # one damper per loop (vmap for a batch): every leaf a finite scalar in range
            rule.check(f"mr.{field.name}", value, unit_of(field))


DENSE_BYTES_PER_STEP = 8 * (9 * 3 + 1)
"""Bytes of the reported cycle's dense output per solver step: Tsit5's seven stages and the
step's two ends for three states, and its time."""


def steps_per_cycle(mr: MRDamper, amplitude, rtol) -> float:
    """The solver steps one cycle takes, estimated from the stability-limited count (2.3 M
    A / z_u per cycle, taken as 3) plus the steps near the reversals; host numbers only
    (a JAX array amplitude counts as 4 cm of the paper's damper). May be inf."""
    if all(is_host_value(x) for x in (mr.A, mr.gamma, mr.beta, mr.n, amplitude)):
        with jax.ensure_compile_time_eval():  # host numbers, also inside a user's jit
            z_u = float(saturation_z(mr))
        with np.errstate(over="ignore"):
            ratio = float(np.float64(mr.A) * np.float64(amplitude) / z_u)
    else:
        ratio = 1000.0
    tight = max(1.0, -math.log10(float(rtol) if is_host_value(rtol) else 1e-10) - 5)
    return 3.0 * ratio + 40.0 * tight


def _default_max_steps(per_cycle: float) -> int:
    """A per-cycle step bound with a margin of 4 on the estimate; a power of two and at
    least 2^14, so that strokes up to a few cm share one compiled program."""
    return 1 << max(14, math.ceil(math.log2(4.0 * per_cycle)))


def check_damper_loop_inputs(
    mr: MRDamper,
    amplitude,
    frequency,
    voltage,
    cycles: int = 4,
    *,
    z0=0.0,
    u0=None,
    rtol=1e-10,
    atol=1e-10,
    n_save: int = 1024,
    max_steps: int | None = None,
) -> tuple[int, int, int]:
    """Check the inputs of :func:`damper_loop` on the host: ValueError naming the argument
    (ranges in :func:`damper_loop`). Values given as Python or NumPy numbers are checked;
    JAX arrays are not read back. Returns (cycles, n_save, max_steps), the step bound
    defaulted."""
    require_x64()
    _check_mr(mr)
    for name, value, rule, unit in (
        ("amplitude", amplitude, Real(gt=0), "m"),
        ("frequency", frequency, Real(gt=0), "Hz"),
        ("z0", z0, Real(), "m"),
        ("u0", u0, Real(ge=0), "V"),
        ("rtol", rtol, _TOLERANCE, ""),
        ("atol", atol, _TOLERANCE, ""),
    ):
        if is_host_value(value):
            rule.check(name, value, unit)
    if is_host_value(voltage):
        if is_host_value(mr.v_max):
            v_max = float(mr.v_max)
            try:
                Real(ge=0, le=v_max).check("voltage", voltage, "V")
            except ValueError as e:
                raise ValueError(f"{e}; {v_max!r} V is dampers.v_max") from None
        else:
            Real(ge=0).check("voltage", voltage, "V")
    cycles = _CYCLES.check("cycles", cycles)
    n_save = _N_SAVE.check("n_save", n_save)
    if max_steps is None:
        per_cycle = steps_per_cycle(mr, amplitude, rtol)
        if not 4.0 * per_cycle <= _MAX_STEPS.hi:  # inf included
            raise ValueError(
                f"amplitude = {float(amplitude):g} m is invalid for this damper: a cycle "
                f"would take about {per_cycle:.3g} solver steps (stroke / saturation stroke "
                f"x 3), and with a margin of 4 more than the bound of {_MAX_STEPS.hi} per "
                "cycle; the Bouc-Wen "
                "fit holds for strokes of a few cm"
            )
        max_steps = _default_max_steps(per_cycle)
    max_steps = _MAX_STEPS.check("max_steps", max_steps)
    check_bytes(
        DENSE_BYTES_PER_STEP * max_steps + 8 * 8 * n_save,
        what=f"the reported cycle's dense output ({max_steps} steps) and {n_save} samples",
        cause="amplitude",
        remedy="a smaller stroke needs fewer steps",
    )
    return cycles, n_save, max_steps
