"""`harwing reproduce`: every stage of the report in turn, then the report written.

Orchestration only: each section module of this package computes its own group of results
from the public API (:mod:`harwing_jax.services`) and gives its rows, figures and text; this
module runs them in the order their inputs need, shows stage k of N with an estimate, and
assembles the report in the order a reader meets it (the comparison table first).
"""

from __future__ import annotations

import pathlib
import time
from collections.abc import Callable

import numpy as np

from ... import presets
from ...config import to_toml
from ...params import Config
from ..io import write_json, write_run
from .control import stage_control
from .maps import stage_maps
from .paper import calibration_text, stage_benchmarks, stage_paper
from .soft_wing import SoftWingStages
from .soft_wing import start as start_soft_wing
from .sweeps import stage_sweeps
from .table import table_lines
from .time_histories import stage_time_histories
from .writer import provenance, write_report

__all__ = ["STAGES", "reproduce"]

STAGES = (
    ("uncontrolled flutter, Table 1 read literally, calibration", 20, 13),
    ("Goland wing and Hodges & Pierce typical section", 12, 8),
    ("eigenvalue sweeps (Fig. 3)", 6, 5),
    ("time histories (Figs. 4 and 6-10)", 55, 42),
    ("stability maps over the initial amplitude", 111, 72),
    ("linear and semi-active control (the paper's Table 2)", 17, 10),
)
"""(name, seconds of the full run, seconds of --quick) of the stages this process runs, in
order, as measured on 2 cores from a cold compilation cache beside the soft-wing stages:
what the progress estimates from. The control rows come after the maps because the MR rows
are the maps' rows at the configured amplitude."""

SOFT_WING = (
    "optimised passive design and semi-active placement (soft flexible aileron)",
    650,
    132,
)
"""The soft-wing stages (:mod:`.soft_wing`), which run alongside the others in a second
process where there are two CPUs (else after them, here)."""


def _map_arrays(maps: dict, arrays: dict) -> None:
    for name, m in (maps.get("maps") or {}).items():
        key = name.replace("-", "_")
        arrays[f"map_{key}_growth_rate_per_s"] = np.array(m["growth_rate_per_s"], float)
        arrays[f"map_{key}_speeds_m_s"] = np.asarray(m["speeds_m_s"], float)
        arrays[f"map_{key}_amplitudes_deg"] = np.asarray(m["amplitudes_deg"], float)


class _Clock:
    """Stage k of N with an estimate of the time left, and the seconds of every stage for
    the provenance. ``alongside``: the soft-wing stages run in a second process, so what is
    left is the longer of the two groups; otherwise they come after the others."""

    def __init__(self, quick: bool, progress):
        self.began = time.perf_counter()
        self.left = [t[2] if quick else t[1] for t in STAGES]
        self.soft = SOFT_WING[2] if quick else SOFT_WING[1]
        self.alongside, self.progress = False, progress
        self.n = len(STAGES) + 1
        self.marks: dict[str, float] = {}

    def so_far(self) -> float:
        return time.perf_counter() - self.began

    def stage(self, k: int) -> None:
        self.marks[STAGES[k][0]] = time.perf_counter()
        rest = sum(self.left[k:])
        rest = max(rest, self.soft - self.so_far()) if self.alongside else rest + self.soft
        self.progress(
            f"stage {k + 1} of {self.n}: {STAGES[k][0]} (about {rest:.0f} s left, "
            f"{self.so_far():.0f} s so far)"
        )

    def soft_wing(self) -> None:
        self.marks["the soft-wing stages, or the wait for them"] = time.perf_counter()
        self.progress(
            f"stage {self.n} of {self.n}: waiting for the soft-wing stages "
            f"({self.so_far():.0f} s so far)"
            if self.alongside
            else f"stage {self.n} of {self.n}: {SOFT_WING[0]}"
        )

    def stage_seconds(self) -> dict[str, float]:
        """Seconds from each mark to the next, the last to now."""
        marks = [*self.marks.items(), ("end", time.perf_counter())]
        return {name: round(marks[i + 1][1] - t, 1) for i, (name, t) in enumerate(marks[:-1])}


def reproduce(
    cfg: Config,
    out: str | pathlib.Path,
    progress: Callable[[str], None] = lambda msg: None,
    quick: bool = False,
) -> dict:
    """Run every stage, write ``report.md``, ``report.html``, ``results.json`` (also as
    ``result.json``), ``config.toml``, ``arrays.npz`` and the figures into ``out``, and
    return the results. ``quick``: the same report on smaller grids."""
    out = pathlib.Path(out)
    clock = _Clock(quick, progress)  # the run's time counts from here
    soft = start_soft_wing(cfg, out, quick, progress)
    clock.alongside = isinstance(soft, SoftWingStages)
    if clock.alongside:
        progress(f"stage {clock.n} of {clock.n}: {SOFT_WING[0]}, in a second process alongside")
    try:
        return _stages(cfg, out, progress, quick, soft, clock)
    except BaseException:
        soft.stop()
        raise


def _stages(cfg: Config, out: pathlib.Path, progress, quick: bool, soft, clock: _Clock):
    literal = presets.hu_zhou_2007_literal()
    clock.stage(0)
    reports, results, rows = stage_paper(cfg, literal)
    clock.stage(1)
    bench, bench_rows = stage_benchmarks()
    results.update(bench)
    clock.stage(2)
    figs, arrays = stage_sweeps(cfg, literal, reports, out, quick)
    clock.stage(3)
    figs += stage_time_histories(cfg, out, arrays)
    clock.stage(4)
    maps, map_figs, map_text = stage_maps(cfg, out, progress, quick)
    results["stability_maps"] = maps
    _map_arrays(maps, arrays)
    clock.stage(5)
    control, control_rows = stage_control(cfg, reports[0], progress, maps.get("maps"))
    results["control"] = control
    rows += bench_rows + control_rows
    clock.soft_wing()
    found = soft.join()
    seconds = clock.stage_seconds()
    design, design_figs, design_text, design_arrays = found["design"]
    results["design"] = design
    semi, semi_figs, semi_text, semi_arrays = found["semi_active"]
    results["semi_active_design"] = semi
    arrays.update(design_arrays)
    arrays.update(semi_arrays)
    figs += map_figs + design_figs + semi_figs
    sections = [
        f"Configuration: `{cfg.name}` (resolved in `config.toml`)"
        + (", quick run: smaller grids and searches than the full report" if quick else "")
        + ".",
        "",
        "## The paper's numbers and the benchmarks",
        "",
        *table_lines(rows),
        "",
        calibration_text(results["calibration"]),
        "",
        map_text,
        design_text,
        semi_text,
    ]
    result = {
        "preset": cfg.name,
        "quick": quick,
        **results,
        "table": [
            {
                "quantity": r.quantity,
                "reference": r.reference,
                "value": r.value,
                "difference_percent": r.difference_percent,
                "reason": r.reason,
            }
            for r in rows
        ],
        "report": "report.html",
        "figures": [str(p.relative_to(out)) for p in figs],
    }
    prov = provenance(clock.so_far())
    prov["stage_seconds"] = seconds
    prov["soft_wing_seconds"] = round(found["seconds"], 1)
    prov["soft_wing_alongside"] = clock.alongside
    write_report(out, "harwing reproduce: Hu & Zhou (2007) and beyond", sections, figs, prov)
    result["provenance"] = prov
    write_run(out, result, to_toml(cfg), **arrays)
    write_json(out / "results.json", {"harwing_version": prov["harwing_version"], **result})
    progress(f"report.html and report.md written ({prov['run_time_s']:.0f} s)")
    return result
