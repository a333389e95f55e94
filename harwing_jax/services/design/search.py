"""The local searches of a request: every start through one compiled program, in chunks
with progress in between, then the best design polished.

The programs (start, advance a chunk, evaluate cold) go through the exported-program cache
(:mod:`..aot`), keyed by the problem's settings and shapes, so a second ``harwing
optimize`` of the same kind traces nothing. Every batch (the starts, then the polishing
moves, then each trial budget of problem (b)) has the same number of members, padded with
copies of its last, so the three programs serve them all. Over several devices or
processes the starts are split by :func:`..sharding.over_members` instead.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ... import programs
from ...design import (
    DesignSpace,
    Evaluation,
    OptimizerSettings,
    Problem,
    Start,
    StartState,
    advance,
    begin,
    edge_starts,
    latin_starts,
    polish_moves,
)
from ...design.optimize import state_like
from ...design.starts import unique
from ...programs import SearchRange
from .. import aot
from ..sharding import over_members
from .request import DesignRequest
from .verify import host_design

__all__ = [
    "ADVANCE",
    "BEGIN",
    "CHUNK",
    "COLD",
    "FLUTTER",
    "Program",
    "Solved",
    "problem_of",
    "run_starts",
    "solve",
    "space_of",
]

CHUNK = 25
"""Steps per call of the compiled program between progress reports."""
LEVER_BOX = (0.1, 10.0)
"""The lever arm's box, as multiples of the configured arm."""
SIZE_SCALE_CAP = 10.0
"""A damper's typical size is the budget shared evenly, at most this times the configured
share: a budget of 1e20 must not make the first steps 1e19 long."""


def space_of(cfg, variables, budget: float) -> DesignSpace:
    r = float(cfg.dampers.lever_arm)
    n = cfg.dampers.n_dampers
    total = float(np.sum(cfg.dampers.viscous_size))
    share = budget / n if math.isfinite(budget) else 10.0
    if total > 0:
        share = min(share, SIZE_SCALE_CAP * total / n)
    return DesignSpace(
        names=variables,
        n_dampers=n,
        semispan=jnp.asarray(float(cfg.wing.semispan)),
        budget=jnp.asarray(budget),
        lever_bounds=jnp.asarray([LEVER_BOX[0] * r, LEVER_BOX[1] * r]),
        size_scale=jnp.asarray(share),
    )


def problem_of(request: DesignRequest, budget: float) -> Problem:
    objective = request.objective.build(request.scheme, request.search, request.speed)
    space = space_of(request.cfg, request.variables, budget)
    return Problem(objective, space, programs.as_arrays(request.cfg.parameters))


# ------------------------------------------------------------------ the compiled program

BEGIN, ADVANCE, FLUTTER = range(3)
"""What a call of the design program does: start the searches at ``xs`` (which evaluates
each afresh, from no hint: the cold evaluation that verifies designs), advance ``states``
by a chunk, or find the flutter points of the designs ``xs`` (a linear scheme whose
objective is not the flutter speed itself; its value and status are the flutter speed's)."""
COLD = BEGIN


class _Design(eqx.Module):
    problem: Problem
    search: SearchRange | None
    """Where the FLUTTER mode searches (None: no such mode)."""


def _program(arrays, static, settings, chunk):
    # One program for the modes: a fresh process loads each executable from JAX's cache
    # at about 1.5 us a byte, so the full search (about 0.2 MB compiled) appears in as few
    # places as it can: once in the start, once in the line search, once in FLUTTER.
    dynamic, states, xs, active, mode = arrays
    design = eqx.combine(dynamic, static)
    problem = design.problem
    k = xs.shape[0]
    nothing = jax.tree.map(lambda a: jnp.zeros((k,) + a.shape, a.dtype), _EVALUATION_LIKE)

    def started(_):
        # Padding members (``active`` False) are not evaluated: they stand as stopped.
        def one(member):
            x, on, blank = member
            stopped = dataclasses.replace(blank, done=jnp.asarray(True))
            return jax.lax.cond(on, lambda: begin(problem, settings, x), lambda: stopped)

        return jax.lax.map(one, (xs, active, states)), nothing

    def advanced(_):
        return advance(problem, settings, states, chunk), nothing

    branches = [started, advanced]
    if design.search is not None:
        scheme = problem.objective.scheme

        def flutter_of(x):
            parameters = problem.space.set(problem.parameters, x)
            cp = programs.flutter_point(parameters, scheme, design.search)
            return Evaluation(
                cp.flutter_speed, cp.flutter_status, cp.flutter_speed, cp.flutter_frequency
            )

        none = jax.tree.map(lambda a: a[0], nothing)

        def flutter_if(member):
            x, on = member
            return jax.lax.cond(on, flutter_of, lambda x: none, x)

        branches.append(lambda _: (states, jax.lax.map(flutter_if, (xs, active))))
    return jax.lax.switch(mode, branches, None)


_EVALUATION_LIKE = Evaluation(np.zeros(()), np.zeros((), np.int64), np.zeros(()), np.zeros(()))


class Program:
    """The design program of one problem, settings and batch size, called by mode (one
    exported program; over several devices or processes the modes split the members by
    :func:`..sharding.over_members` instead)."""

    def __init__(
        self,
        problem: Problem,
        settings: OptimizerSettings,
        size: int,
        search: SearchRange | None,
        devices: int = 1,
    ):
        self.problem, self.settings, self.size, self.devices = problem, settings, size, devices
        self.design = _Design(problem, search)
        self.dynamic, self.static = eqx.partition(self.design, eqx.is_array)
        k = sum(s.stop - s.start for s in problem.space.slices().values())
        self.like = state_like(settings, k, 2 * k + 1)
        self.blank = jax.tree.map(
            lambda a: np.zeros((size,) + np.shape(a), np.asarray(a).dtype), self.like
        )

    def __call__(self, mode: int, states, xs, real: int | None = None):
        """The program in ``mode`` on ``states`` and designs ``xs`` (``size`` members, of
        which the first ``real`` are not padding)."""
        active = np.arange(self.size) < (self.size if real is None else real)
        if self.devices == 1 and jax.process_count() == 1:
            args = (self.dynamic, states, xs, active, np.asarray(mode, np.int32))
            static = (self.static, self.settings, CHUNK)
            like = (self.like, _EVALUATION_LIKE)
            return jax.device_get(aot.call("design", _program, args, static, like))
        shared = (self.design, self.settings, mode)
        return over_members(_members, (states, xs, active), shared, devices=self.devices)

    def start(self, xs) -> StartState:
        return self(BEGIN, self.blank, _padded(list(xs), self.size), len(xs))[0]

    def advance(self, states) -> StartState:
        return self(ADVANCE, states, np.zeros((self.size, states.x.shape[1])))[0]

    def evaluate(self, mode: int, xs) -> Evaluation:
        """Mode COLD (the objective afresh) or FLUTTER (the flutter point) at every design
        of ``xs`` (any count), as host arrays."""
        xs = np.asarray(xs, dtype=float)
        if mode == FLUTTER and self.design.search is None:
            mode = COLD  # the flutter-speed objective: its cold value is the flutter point
        out = []
        for i in range(0, xs.shape[0], self.size):
            batch = xs[i : i + self.size]
            states, ev = self(mode, self.blank, _padded(list(batch), self.size), len(batch))
            out.append(_cut(states.evaluation if mode == COLD else ev, batch.shape[0]))
        return jax.tree.map(lambda *a: np.concatenate(a), *out)


def _members(members, shared):
    # The members' share of one device: the same four modes, mapped over its members.
    states, xs, active = members
    design, settings, mode = shared
    dynamic, static = eqx.partition(design, eqx.is_array)
    return _program((dynamic, states, xs, active, mode), static, settings, CHUNK)


def run_starts(
    program: Program,
    xs: np.ndarray,
    *,
    progress: Callable[[str], None] | None = None,
    label: str = "",
) -> StartState:
    """Every start of ``xs`` (at most ``program.size``) run to its stop, as host arrays."""
    real = len(xs)
    problem = program.problem
    states = program.start(xs)  # the padding members stand as stopped
    sign = problem.sign
    while True:
        done = np.asarray(states.done)[:real]
        if progress is not None:
            values = sign * np.asarray(states.best.value)[:real]
            best = sign * np.min(np.where(np.isfinite(values), values, np.inf))
            bar = "#" * int(20 * np.sum(done) / real)
            progress(
                f"{label}[{bar:<20}] {int(np.sum(done))}/{real} starts stopped, "
                f"{int(np.sum(np.asarray(states.step)[:real]))} steps, best "
                f"{problem.objective.name} {best:.6g} {problem.objective.unit}".rstrip()
            )
        if bool(np.all(np.asarray(states.done))):
            return _cut(states, real)
        states = program.advance(states)


# ---------------------------------------------------------------------- starts and polish


def _flutter_search(request: DesignRequest) -> SearchRange | None:
    """The search of the program's FLUTTER mode: none for a nonlinear scheme (no flutter
    point; runs decide) or for the flutter-speed objective (its value is the point)."""
    obj = request.objective
    if not obj.needs_state_matrix or obj.reports_flutter_point:
        return None
    return request.search


@dataclasses.dataclass(frozen=True)
class Solved:
    """The local searches of one budget: the starts tried and where each ended."""

    program: Program
    starts: list[Start]
    states: StartState
    """Host arrays, one member per start (padding cut off)."""

    @property
    def problem(self) -> Problem:
        return self.program.problem


def batch_size(n: int) -> int:
    """The members of the design program for n starts: the next power of two, so that a
    few compiled programs serve every count of starts (the padding costs nothing: its
    members stand as stopped)."""
    return 1 << max(n - 1, 0).bit_length()


def _padded(xs: list[np.ndarray], size: int) -> np.ndarray:
    rows = list(xs) + [xs[-1]] * (size - len(xs))
    return np.asarray(rows, dtype=float)


def _cut(states: StartState, n: int) -> StartState:
    return jax.tree.map(lambda a: np.asarray(a)[:n], states)


def _join(a: StartState, b: StartState) -> StartState:
    return jax.tree.map(lambda u, v: np.concatenate([np.asarray(u), np.asarray(v)]), a, b)


def _winner(problem: Problem, states: StartState) -> int:
    ok = (np.asarray(states.best.status) == 0) & np.isfinite(np.asarray(states.best.value))
    scores = np.where(ok, -problem.sign * np.asarray(states.best.value), -np.inf)
    return int(np.argmax(scores))


def solve(
    request: DesignRequest,
    budget: float,
    progress: Callable[[str], None] | None = None,
    label: str = "",
) -> Solved:
    """The starts of ``request`` at ``budget``: the configured design, a Latin hypercube,
    and (``request.edges``) the box's edges; then the best design's polishing moves
    (:func:`~harwing_jax.design.polish_moves`), each a local search of its own."""
    problem = problem_of(request, budget)
    space = problem.space
    x0 = host_design(request.cfg, space)
    starts = latin_starts(space, x0, request.starts, request.seed)
    if request.edges:
        starts = unique(starts + edge_starts(space, x0))
    size = batch_size(len(starts))
    program = Program(problem, request.settings, size, _flutter_search(request), request.devices)
    states = run_starts(program, [s.x for s in starts], progress=progress, label=label)
    if request.edges:
        best = np.asarray(states.best_x)[_winner(problem, states)]
        moves = unique(polish_moves(space, best))
        moves = [m for m in moves if not any(np.allclose(m.x, s.x) for s in starts)]
        # In batches of the start count, so that the same program serves them.
        for i in range(0, len(moves), size):
            batch = moves[i : i + size]
            polished = run_starts(
                program, [m.x for m in batch], progress=progress, label=f"{label}polish: "
            )
            starts += batch
            states = _join(states, polished)
    return Solved(program, starts, states)
