"""The semi-active wing's stability boundary as a design objective, and the search that
fits it: a batched compass (pattern) search on the hard-law boundary.

Why no gradient. The boundary of a nonlinear scheme (clipped-optimal, MR dampers at 0 V or
Vmax) is the lowest speed whose run stops decaying. Across it the run switches from
decaying to running away: on the soft-aileron wing (MR Vmax, 10 deg) the growth rate
jumps from -0.33 to +2.01 1/s across 0.06 m/s at the paper's layout and from -0.25 to
+3.15 1/s at the best layout of the positions, so "the speed where the growth rate is zero"
has no derivative there; and a 7 x 7 map of the boundary over (y1, y2) jumps by up to 11 m/s
between neighbouring cells 0.67 m apart (docs/design.md). A
search that needs only comparisons of boundaries, each a bisection of hard-law runs, is
what such a landscape allows; it costs many runs, so every iteration polls all starts'
neighbours in one batched stability map (:func:`harwing_jax.services.stability_map`).

Everything here is host-side arithmetic on the unit box (no physics): the service
:mod:`harwing_jax.services.design.semi_active` evaluates the boundaries.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from ..control import AbstractScheme
from .objectives import AbstractObjective, Evaluation

__all__ = [
    "INITIAL_STEP",
    "SMALLEST_STEP",
    "PatternStart",
    "SemiActiveSpeed",
    "advance_start",
    "polls",
]

INITIAL_STEP = 1.0 / 8.0
"""First poll step, as a fraction of each variable's range (0.5 m of a 4 m span)."""

SMALLEST_STEP = 1.0 / 64.0
"""A start stops once its step would fall below this fraction of each range (6 cm of a 4 m
span, 3 mm of the default lever-arm box): finer than the features of the landscape a
bisection to 0.05 m/s can tell apart."""


class SemiActiveSpeed(AbstractObjective):
    """The hard-law stability boundary of a nonlinear scheme (m/s, maximised): the lowest
    speed whose run from the configured initial condition (``simulation.initial_aileron_deg``
    or ``simulation.initial_energy``, ``simulation.initial_mode``) does not decay, as
    :func:`harwing_jax.services.semi_active_flutter` bisects it.

    Not a function a transform can trace: each value is a bisection of batched runs, so
    the design service evaluates many layouts at once on the host
    (:func:`harwing_jax.services.design.semi_active.semi_active_design`), and the search
    is the pattern search of this module (``method="pattern"``)."""

    scheme: AbstractScheme

    name: ClassVar[str] = "semi-active-speed"
    unit: ClassVar[str] = "m/s"
    maximise: ClassVar[bool] = True
    description: ClassVar[str] = (
        "the hard-law stability boundary of the MR-damped wing (mr-on, clipped or mr-off; "
        "m/s, maximised) by a batched pattern search"
    )
    controls: ClassVar[tuple[str, ...]] = ("mr-on", "clipped", "mr-off")
    needs_state_matrix: ClassVar[bool] = False
    variables: ClassVar[tuple[str, ...]] = ("positions", "lever_arm")
    default_variables: ClassVar[tuple[str, ...]] = ("positions", "lever_arm")
    methods: ClassVar[tuple[str, ...]] = ("pattern",)
    default_starts: ClassVar[int] = 4
    default_steps: ClassVar[int] = 30
    batched: ClassVar[bool] = True
    """Evaluated in batches on the host, not traced."""

    @classmethod
    def build(cls, scheme: AbstractScheme, search, speed) -> SemiActiveSpeed:
        return cls(scheme)

    def __call__(self, parameters) -> Evaluation:
        raise TypeError(
            "the semi-active-speed objective is a bisection of batched time-domain runs: "
            "it is evaluated on the host by harwing_jax.services.design.semi_active, not "
            "called on traced parameters"
        )


@dataclasses.dataclass(frozen=True)
class PatternStart:
    """One start of the compass search, in unit-box coordinates."""

    x: np.ndarray
    """(d,) the incumbent, each variable scaled to [0, 1] over its bounds."""
    value: float
    """Its boundary (m/s); -inf where unknown or failed."""
    step: float
    """Current poll step (fraction of each range)."""
    done: bool = False
    moves: int = 0
    path: tuple = ()
    """Every incumbent so far, oldest first, as (x, value)."""


def polls(start: PatternStart) -> np.ndarray:
    """The 2 d compass neighbours of the incumbent at the current step, clipped to the unit
    box, without those that the clip returns onto the incumbent: (k, d), k <= 2 d."""
    d = start.x.shape[0]
    moves = np.concatenate([np.eye(d), -np.eye(d)]) * start.step
    points = np.clip(start.x[None, :] + moves, 0.0, 1.0)
    keep = np.any(np.abs(points - start.x[None, :]) > 1e-12, axis=1)
    return points[keep]


def advance_start(
    start: PatternStart, points: np.ndarray, values: np.ndarray, tolerance: float
) -> PatternStart:
    """The start after its polls were evaluated: it moves to the best poll that beats the
    incumbent by more than ``tolerance`` (the boundaries' own resolution, so that no move
    rests on the bisection's last digit) and keeps its step; otherwise it halves the step,
    and stops once the step would fall below SMALLEST_STEP."""
    values = np.where(np.isfinite(values), values, -np.inf)
    if values.size and values.max() > start.value + tolerance:
        j = int(np.argmax(values))
        x, value = points[j], float(values[j])
        return dataclasses.replace(
            start, x=x, value=value, moves=start.moves + 1, path=(*start.path, (x, value))
        )
    step = start.step / 2.0
    return dataclasses.replace(start, step=step, done=step < SMALLEST_STEP)
