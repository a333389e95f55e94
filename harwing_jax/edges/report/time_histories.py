"""The time-history stage of ``harwing reproduce``: the paper's Figs. 4 and 6-10, and every
scheme near the paper's clipped-optimal flutter speed, with the arrays behind them."""

from __future__ import annotations

import pathlib

import numpy as np

from ...params import Config

__all__ = ["TIME_RUNS", "stage_time_histories"]


TIME_RUNS = (
    (12.5, ("clipped", "passive")),
    (15.5, ("clipped", "passive")),
    (17.6, ("clipped", "mr-off", "mr-on", "active")),
)
"""(speed m/s, schemes): the paper's Figs. 4 and 6-10, then every scheme near the paper's
clipped-optimal flutter speed of 17.6 m/s."""


def stage_time_histories(cfg: Config, out: pathlib.Path, arrays: dict | None = None):
    """Tip histories (uncontrolled beneath) and damper forces of TIME_RUNS; their arrays
    (time, tip, moments, commands; the stopped part of a diverged run left out) into
    ``arrays`` under ``time_<scheme>_<speed>_*``."""
    from ...services.timedomain import simulate
    from ..figures.time_histories import computed, save_time_figures

    figs = []

    def keep(key, h):
        if arrays is not None:
            n = computed(h)
            for field in ("t", "tip", "moment", "command", "desired_moment", "energy"):
                arrays[f"{key}_{field}"] = np.asarray(getattr(h, field))[:n]

    for speed, schemes in TIME_RUNS:
        base = simulate(cfg, speed, "none").history
        keep(f"time_none_{speed:g}", base)
        for name in schemes:
            run = simulate(cfg, speed, name)
            keep(f"time_{name}_{speed:g}", run.history)
            figs += save_time_figures(
                out / f"time_{name}_{speed:g}",
                run.history,
                base,
                control=name,
                speed=speed,
                lever_arm=float(cfg.dampers.lever_arm),
                title=cfg.name,
                verdict=run.verdict,
            )
    return figs
