"""Where the local searches of a design start: the configured design, the edges of the
feasible set, a Latin hypercube, and the polishing moves tried around the best design.

The flutter speed of a damper layout has several local maxima, and the better ones often
sit on the edges of the box: a damper at the root or the tip, one size at zero, the whole
budget on one damper (measured on the soft aileron at k_beta = 31.1 N m^2, where eight
random starts reported a two-damper design with a 0.005 N m s/rad sliver and the better
design has a small damper at a span end). So the edges are starts of their own, not left
to chance, and the best local optimum is then polished by moving each damper to a span end
or removing it, each move followed by a local search.

Everything here is host-side NumPy: which designs to try is a decision made once, before
the compiled searches run.
"""

from __future__ import annotations

import numpy as np

from .space import DesignSpace

__all__ = ["Start", "edge_starts", "latin_starts", "polish_moves", "unique"]

SHARE = 0.05
"""The budget fraction a damper moved to a span end keeps at least (taken from the largest
damper): a damper with no size at an end would change nothing."""


class Start:
    """A start design and what it is (``configured``, ``latin hypercube``, ``edge: ...``,
    ``polish: ...``)."""

    __slots__ = ("x", "kind")

    def __init__(self, x: np.ndarray, kind: str):
        self.x = np.asarray(x, dtype=float)
        self.kind = kind


def latin_starts(space: DesignSpace, x0: np.ndarray, k: int, seed: int) -> list[Start]:
    """The configured design x0, then k - 1 designs spread over the feasible set: positions
    stratified (a Latin hypercube, so that even a handful of starts covers the span), sizes
    on the budget's face split at random, the lever arm log-uniform in its box."""
    rng = np.random.default_rng(seed)
    parts = {n: np.asarray(v) for n, v in space.split(np.asarray(x0)).items()}
    starts = [Start(x0, "configured")]
    m = k - 1
    if m <= 0:
        return starts
    strata = {
        name: (
            rng.permuted(np.tile(np.arange(m), (len(v), 1)), axis=1).T + rng.random((m, len(v)))
        )
        / m
        for name, v in parts.items()
    }
    budget = _budget(space, parts)
    for j in range(m):
        row = []
        for name, v in parts.items():
            u = strata[name][j]
            if name == "positions":
                row.append(u * float(space.semispan))
            elif name == "viscous_size":
                row.append(rng.dirichlet(np.ones(len(v))) * budget)
            else:
                lo, hi = (float(b) for b in space.lever_bounds)
                row.append(lo * (hi / lo) ** u)
        starts.append(Start(np.concatenate(row), "latin hypercube"))
    return starts


def _budget(space: DesignSpace, parts: dict) -> float:
    """The total size the spread designs share: the dampers' typical sizes together
    (:attr:`DesignSpace.size_scale`, so that a huge budget does not start every search
    at huge sizes), else the budget, else the configured total (at least 1 N m s/rad)."""
    if space.size_scale is not None:
        return space.n_dampers * float(space.size_scale)
    b = float(space.budget)
    if np.isfinite(b):
        return b
    return max(float(np.sum(parts.get("viscous_size", np.ones(1)))), 1.0)


def _join(space: DesignSpace, parts: dict) -> np.ndarray:
    return np.concatenate([np.atleast_1d(parts[n]) for n in space.slices()])


def edge_starts(space: DesignSpace, x0: np.ndarray) -> list[Start]:
    """Designs on the edges of the box, from the configured design: each damper alone with
    the whole budget, each damper at the root and at the tip, the lever arm at each end of
    its box."""
    base = {n: np.array(v, dtype=float) for n, v in space.split(np.asarray(x0)).items()}
    n = space.n_dampers
    out = []
    if "viscous_size" in base and n > 1:
        total = _budget(space, base)
        for j in range(n):
            parts = {k: v.copy() for k, v in base.items()}
            parts["viscous_size"] = np.where(np.arange(n) == j, total, 0.0)
            out.append(Start(_join(space, parts), f"edge: damper {j + 1} alone"))
    if "positions" in base:
        for j in range(n):
            for end, where in ((0.0, "root"), (float(space.semispan), "tip")):
                parts = {k: v.copy() for k, v in base.items()}
                parts["positions"][j] = end
                out.append(Start(_join(space, parts), f"edge: damper {j + 1} at the {where}"))
    if "lever_arm" in base:
        for bound, where in zip(np.asarray(space.lever_bounds), ("shortest", "longest")):
            parts = {k: v.copy() for k, v in base.items()}
            parts["lever_arm"] = np.array([float(bound)])
            out.append(Start(_join(space, parts), f"edge: the {where} lever arm"))
    return out


def polish_moves(space: DesignSpace, x: np.ndarray) -> list[Start]:
    """Moves from the best design x: each damper removed (its size shared out among the
    others in proportion), and each damper moved to the root and to the tip keeping at
    least SHARE of the budget (taken from the largest other damper)."""
    base = {n: np.array(v, dtype=float) for n, v in space.split(np.asarray(x)).items()}
    n = space.n_dampers
    out = []
    sizes = base.get("viscous_size")
    if sizes is not None and n > 1:
        for j in range(n):
            rest = np.delete(sizes, j)
            if sizes[j] <= 0 or np.sum(rest) <= 0:
                continue
            new = sizes + sizes[j] * np.where(np.arange(n) == j, 0.0, sizes / np.sum(rest))
            new[j] = 0.0
            parts = {k: v.copy() for k, v in base.items()}
            parts["viscous_size"] = new
            out.append(Start(_join(space, parts), f"polish: damper {j + 1} removed"))
    if "positions" in base:
        total = _budget(space, base)
        for j in range(n):
            for end, where in ((0.0, "root"), (float(space.semispan), "tip")):
                parts = {k: v.copy() for k, v in base.items()}
                parts["positions"][j] = end
                if sizes is not None and n > 1 and sizes[j] < SHARE * total:
                    new = sizes.copy()
                    donor = int(np.argmax(np.where(np.arange(n) == j, -np.inf, sizes)))
                    moved = min(SHARE * total - sizes[j], new[donor])
                    new[j] += moved
                    new[donor] -= moved
                    parts["viscous_size"] = new
                out.append(Start(_join(space, parts), f"polish: damper {j + 1} to the {where}"))
    return out


def unique(starts: list[Start], rtol: float = 1e-12) -> list[Start]:
    """``starts`` without repeats (the first of equal designs is kept)."""
    kept: list[Start] = []
    for s in starts:
        if not any(np.allclose(s.x, k.x, rtol=rtol, atol=rtol) for k in kept):
            kept.append(s)
    return kept
