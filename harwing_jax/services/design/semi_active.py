"""Dampers placed for the semi-active wing: the layout (and lever arm) that raises the
hard-law stability boundary of a nonlinear scheme, by the batched pattern search of
:mod:`harwing_jax.design.semi_active`.

The work, in order (docs/design.md, "The semi-active boundary"):

1. the landscape: for two dampers, the boundary over a grid of (y1, y2) with y1 <= y2
   (the dampers are alike, so the map is symmetric) at the configured lever arm, one
   batched stability map;
2. the starts: the configured layout and the best distinct cells of the landscape (a Latin
   hypercube where there is no landscape);
3. the compass search from every start at once, each iteration's polls of all starts in
   one batched map, a move accepted only where it raises the boundary by more than the
   bisection tolerance;
4. the winner verified by :func:`~harwing_jax.services.timedomain.semi_active_flutter`
   on the same speed grid, and the configured and winning layouts compared at other
   initial sizes and under the other initial-mode reading (robust, or lucky).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import numpy as np

from ...design.semi_active import INITIAL_STEP, PatternStart, advance_start, polls
from ...params import INITIAL_MODES, Config
from ..prepare import host_only
from ..stability_map import MAX_SIZES, stability_map
from ..timedomain import BISECTION_TOLERANCE, semi_active_flutter
from .semi_active_report import Boundary, SemiActiveDesignReport, layout_dict
from .semi_active_request import SemiActiveRequest, with_layout

__all__ = ["ROBUST_AMPLITUDES", "semi_active_design"]

ROBUST_AMPLITUDES = (3.0, 10.0, 20.0)
"""deg of tip aileron: the sizes the reported layouts are compared at."""


class _Evaluator:
    """Boundaries of many layouts, each computed once: every call one batched map (in
    maps of at most MAX_SIZES rows)."""

    def __init__(self, request: SemiActiveRequest):
        self.request = request
        self.cache: dict[tuple, Boundary] = {}
        self.runs = 0

    @staticmethod
    def key(positions, lever) -> tuple:
        return (*np.round(np.asarray(positions, float), 9), round(float(lever), 9))

    def __call__(self, layouts, cfg: Config | None = None, sizes=None) -> list[Boundary]:
        """``layouts``: a list of (positions, lever arm); ``sizes`` per layout (default the
        request's); ``cfg`` in place of the request's (another initial mode), uncached."""
        req = self.request
        cached = cfg is None and sizes is None
        todo = [
            i for i, (p, r) in enumerate(layouts) if not cached or self.key(p, r) not in self.cache
        ]
        sizes = [req.size] * len(layouts) if sizes is None else list(sizes)
        found: dict[int, Boundary] = {}
        for at in range(0, len(todo), MAX_SIZES):
            part = todo[at : at + MAX_SIZES]
            positions = np.asarray([layouts[i][0] for i in part], float)
            levers = np.asarray([layouts[i][1] for i in part], float)
            m = stability_map(
                req.cfg if cfg is None else cfg, req.control, req.speeds,
                [sizes[i] for i in part], by=req.by, designs=(positions, levers),
            )  # fmt: skip
            self.runs += m.runs
            for j, i in enumerate(part):
                found[i] = Boundary(m.boundary_m_s[j], m.outcome[j], m.reason[j])
        out = []
        for i, (p, r) in enumerate(layouts):
            if i in found:
                if cached:
                    self.cache[self.key(p, r)] = found[i]
                out.append(found[i])
            else:
                out.append(self.cache[self.key(p, r)])
        return out


def _landscape(request, evaluate, say):
    y = np.linspace(request.lower[0], request.upper[0], request.landscape)
    lever = float(request.cfg.dampers.lever_arm)
    if "lever_arm" in request.variables:  # the configured lever arm, within its bounds
        lever = float(np.clip(lever, request.lower[-1], request.upper[-1]))
    pairs = [(i, j) for i in range(y.size) for j in range(i, y.size)]
    say(
        f"semi-active-speed: the landscape, {len(pairs)} layouts of (y1 <= y2) on a "
        f"{y.size} x {y.size} grid at lever arm {lever:g} m, in one batched map"
    )
    started = time.perf_counter()
    found = evaluate([((y[i], y[j]), lever) for i, j in pairs])
    values = np.full((y.size, y.size), np.nan)
    outcome = [[None] * y.size for _ in y]
    for (i, j), b in zip(pairs, found, strict=True):
        values[i, j] = values[j, i] = b.rank(request.speeds)
        outcome[i][j] = outcome[j][i] = b.outcome
    say(f"semi-active-speed: the landscape done in {time.perf_counter() - started:.0f} s")
    return y, lever, values, outcome


def _first_starts(request, landscape, rng) -> list[tuple[str, np.ndarray]]:
    d = request.cfg.dampers
    first = [("configured", request.unit(np.asarray(d.positions, float), float(d.lever_arm)))]
    if landscape is not None:
        y, lever, values, _ = landscape
        order = np.argsort(-np.nan_to_num(values, nan=-np.inf), axis=None)
        for flat in order:
            i, j = np.unravel_index(flat, values.shape)
            if i > j or len(first) >= request.starts:
                continue
            x = request.unit((y[i], y[j]), lever)
            if all(np.max(np.abs(x - s)) > 1e-9 for _, s in first):
                first.append((f"landscape cell ({y[i]:.3g}, {y[j]:.3g}) m", x))
    k = request.starts - len(first)
    # a Latin hypercube on the request's own box (design.starts.latin_starts spreads over
    # a DesignSpace, whose positions span the whole wing, not --position-bounds)
    if k > 0:
        dim = request.lower.shape[0]
        cells = np.stack([rng.permutation(k) for _ in range(dim)], axis=1)
        for row in (cells + rng.uniform(size=(k, dim))) / k:
            first.append(("latin hypercube", row))
    return first


def _search(request, evaluate, first, say) -> tuple[list[PatternStart], int]:
    def value_of(xs):
        return [b.rank(request.speeds) for b in evaluate([request.design(x) for x in xs])]

    values = value_of([x for _, x in first])
    starts = [
        PatternStart(x=x, value=v, step=INITIAL_STEP, path=((x, v),))
        for (_, x), v in zip(first, values, strict=True)
    ]
    iteration = 0
    began = time.perf_counter()
    while iteration < request.steps and not all(s.done for s in starts):
        iteration += 1
        active = [k for k, s in enumerate(starts) if not s.done]
        points = {k: polls(starts[k]) for k in active}
        batch = [x for k in active for x in points[k]]
        new = sum(1 for x in batch if _Evaluator.key(*request.design(x)) not in evaluate.cache)
        started = time.perf_counter()
        flat = value_of(batch)
        at = 0
        for k in active:
            n = points[k].shape[0]
            starts[k] = advance_start(
                starts[k], points[k], np.asarray(flat[at : at + n]), BISECTION_TOLERANCE
            )
            at += n
        # two starts on the same incumbent would poll the same points: keep the first
        for k in active:
            for j in range(k):
                if not starts[k].done and np.max(np.abs(starts[k].x - starts[j].x)) < 1e-9:
                    starts[k] = dataclasses.replace(starts[k], done=True)
        best = max(starts, key=lambda s: s.value)
        positions, lever = request.design(best.x)
        say(
            f"semi-active-speed: iteration {iteration} (of at most {request.steps}): "
            f"{len(batch)} polls of {len(active)} start(s), {new} new layouts in "
            f"{time.perf_counter() - started:.0f} s; best {best.value:.2f} m/s at "
            f"y = {', '.join(f'{p:.3f}' for p in positions)} m, lever arm {lever:.3f} m; "
            f"{sum(not s.done for s in starts)} start(s) still polling; "
            f"{time.perf_counter() - began:.0f} s so far"
        )
    return starts, iteration


def _robustness(request, evaluate, layouts, say) -> dict:
    """The boundaries of ``layouts`` (name -> (positions, lever)) at ROBUST_AMPLITUDES (or
    the configured energy x 0.1, 1, 10) and under the other initial-mode reading."""
    if request.by == "aileron":
        sizes = sorted({*ROBUST_AMPLITUDES, request.size})
    else:
        sizes = [0.1 * request.size, request.size, 10.0 * request.size]
    names = list(layouts)
    rows = [(layouts[n], s) for n in names for s in sizes]
    say(
        f"semi-active-speed: robustness, {len(names)} layouts at {len(sizes)} initial sizes "
        "and under the other initial mode"
    )
    found = evaluate([r[0] for r in rows], cfg=request.cfg, sizes=[r[1] for r in rows])
    mode = request.cfg.simulation.initial_mode
    other = next(m for m in INITIAL_MODES if m != mode)
    other_cfg = dataclasses.replace(
        request.cfg, simulation=dataclasses.replace(request.cfg.simulation, initial_mode=other)
    )
    moded = evaluate([layouts[n] for n in names], cfg=other_cfg, sizes=[request.size] * len(names))
    out = {
        "by": request.by,
        "sizes": sizes,
        "initial_mode": mode,
        "other_initial_mode": other,
        "boundary_m_s": {},
        "outcome": {},
        "other_mode_boundary_m_s": {},
        "other_mode_outcome": {},
    }
    for k, name in enumerate(names):
        part = found[k * len(sizes) : (k + 1) * len(sizes)]
        out["boundary_m_s"][name] = [b.boundary_m_s for b in part]
        out["outcome"][name] = [b.outcome for b in part]
        out["other_mode_boundary_m_s"][name] = moded[k].boundary_m_s
        out["other_mode_outcome"][name] = moded[k].outcome
    if len(names) == 2:
        out["verdict"] = _verdict(request, names, sizes, found, moded, other)
    return out


def _verdict(request, names, sizes, found, moded, other) -> str:
    """Whether the second layout's boundary beats the first's at every size and under the
    other initial mode, in words; a size where both decay at every speed mapped is a tie
    that says nothing either way."""
    a, b = names
    top = float(request.speeds[-1])
    unit = "deg" if request.by == "aileron" else "J"
    pairs = [(f"{s:g} {unit}", found[k], found[len(sizes) + k]) for k, s in enumerate(sizes)]
    pairs.append((f"the {other} initial mode", moded[0], moded[1]))
    won, lost, tied = [], [], []
    for label, x, y in pairs:
        if x.outcome == y.outcome == "stable everywhere":
            tied.append(label)
        elif y.rank(request.speeds) > x.rank(request.speeds) + BISECTION_TOLERANCE:
            won.append(label)
        else:
            lost.append(label)
    parts = []
    if won:
        parts.append(f"the {b} layout raises the boundary over the {a} one at " + ", ".join(won))
    if lost:
        parts.append(f"it does not at {', '.join(lost)}" if won else
                     f"the {b} layout does not raise the boundary over the {a} one at "
                     + ", ".join(lost))  # fmt: skip
    if tied:
        parts.append(
            f"both decay at every speed mapped (up to {top:.3g} m/s) at " + ", ".join(tied)
        )
    text = "; ".join(parts)
    return text


@host_only
def semi_active_design(
    cfg: Config,
    *,
    control=None,
    variables=None,
    position_bounds=None,
    lever_bounds=None,
    starts=None,
    steps=None,
    seed: int = 0,
    landscape=None,
    progress: Callable[[str], None] | None = None,
) -> SemiActiveDesignReport:
    """The damper layout (and lever arm) of ``cfg`` that maximises the hard-law stability
    boundary of ``control`` (mr-on by default; clipped or mr-off) at the configured initial
    condition. Bounds: ``position_bounds`` (default the span) for every damper, and
    ``lever_bounds`` (default LEVER_BOUNDS, m); ``starts`` (default 4): the configured
    layout and the best landscape cells; ``steps``: most iterations (default 30);
    ``landscape``: points per axis of the (y1, y2) map (default 7 for two dampers, 0 for
    none). See the module docstring for the steps of the work."""
    began = time.perf_counter()
    say = progress or (lambda _: None)
    request = SemiActiveRequest.build(
        cfg, control=control, variables=variables, position_bounds=position_bounds,
        lever_bounds=lever_bounds, starts=starts, steps=steps, seed=seed, landscape=landscape,
    )  # fmt: skip
    unit = "deg" if request.by == "aileron" else "J"
    say(
        f"semi-active-speed: {request.control} boundaries at {request.size:g} {unit}, each "
        f"bisected to {BISECTION_TOLERANCE} m/s on {request.speeds.size} speeds from "
        f"{request.speeds[0]:.3g} to {request.speeds[-1]:.3g} m/s, runs of "
        f"{cfg.simulation.duration:g} s; variables {', '.join(request.variables)}"
    )
    evaluate = _Evaluator(request)
    rng = np.random.default_rng(request.seed)
    grid = _landscape(request, evaluate, say) if request.landscape else None
    first = _first_starts(request, grid, rng)
    starts, iterations = _search(request, evaluate, first, say)
    best = max(range(len(starts)), key=lambda k: starts[k].value)
    positions, lever = request.design(starts[best].x)
    d = cfg.dampers
    paper = (np.asarray(d.positions, float), float(d.lever_arm))
    at_best, at_paper = evaluate([(positions, lever), paper])
    say("semi-active-speed: the winner verified by its own bisection (semi_active_flutter)")
    alone = semi_active_flutter(
        with_layout(request.cfg, positions, lever), request.control,
        speed_min=float(request.speeds[0]), speed_max=float(request.speeds[-1]),
        n_grid=int(request.speeds.size),
    )  # fmt: skip
    verified = (
        alone.found
        and at_best.boundary_m_s is not None
        and abs(alone.flutter_speed_m_s - at_best.boundary_m_s) <= BISECTION_TOLERANCE
    ) or (not alone.found and at_best.boundary_m_s is None)
    robust = _robustness(request, evaluate, {"paper": paper, "optimized": (positions, lever)}, say)
    optimized = layout_dict(positions, lever, at_best)
    optimized["bisection_m_s"] = alone.flutter_speed_m_s
    optimized["bisection_reason"] = alone.reason
    start_rows = []
    for (kind, x0), s in zip(first, starts, strict=True):
        p0, r0 = request.design(x0)
        pb, rb = request.design(s.x)
        start_rows.append({
            "kind": kind,
            "start": {"damper_positions_m": p0.tolist(), "lever_arm_m": r0},
            "best": {"damper_positions_m": pb.tolist(), "lever_arm_m": rb,
                     "boundary_m_s": s.value},
            "moves": s.moves,
            "final_step": s.step,
            "path": [{"damper_positions_m": request.design(x)[0].tolist(),
                      "lever_arm_m": request.design(x)[1], "boundary_m_s": v}
                     for x, v in s.path],
        })  # fmt: skip
    land = None
    if grid is not None:
        y, lever0, values, outcome = grid
        land = {
            "y_m": y.tolist(),
            "lever_arm_m": lever0,
            "boundary_m_s": [
                [None if not math.isfinite(v) else float(v) for v in row] for row in values
            ],
            "outcome": outcome,
            "note": "a cell is its boundary; where every run decays, the grid's top speed "
            "(a lower bound); where none decays at the lowest speed, its bottom",
        }
    notes = (
        "search: a batched compass search on the hard-law boundary (no gradient: the growth "
        "rate jumps across the boundary, and the landscape has several local optima), from "
        "the configured layout and the best landscape cells; a move must raise the boundary "
        f"by more than {BISECTION_TOLERANCE} m/s",
    )
    if not verified:
        notes += (
            f"the winner's bisection ({alone.flutter_speed_m_s} m/s, {alone.reason}) differs "
            f"from its map boundary ({at_best.boundary_m_s} m/s) by more than "
            f"{BISECTION_TOLERANCE} m/s: a verdict that is not monotone in the speed",
        )
    return SemiActiveDesignReport(
        control=request.control,
        variables=request.variables,
        initial_size={"by": request.by, "value": request.size, "unit": unit,
                      "initial_mode": cfg.simulation.initial_mode},
        speeds_m_s=request.speeds.tolist(),
        bounds={"lower": request.lower.tolist(), "upper": request.upper.tolist()},
        paper=layout_dict(*paper, at_paper),
        optimized=optimized,
        verified=bool(verified),
        starts=start_rows,
        landscape=land,
        robustness=robust,
        iterations=iterations,
        layouts_evaluated=len(evaluate.cache),
        runs=evaluate.runs,
        wall_time_s=time.perf_counter() - began,
        notes=notes,
    )  # fmt: skip
