"""The report's control rows (the paper's Table 2): the passive viscous damper, active LQG
and the MR schemes, with their flutter speeds and the gain over the uncontrolled wing."""

from __future__ import annotations

import dataclasses

import numpy as np

from ...control import NONLINEAR_NAMES
from ...params import Config
from ...services.api import FlutterReport, flutter
from .paper import PAPER
from .table import Row, fmt

__all__ = ["map_row", "stage_control"]


def map_row(cfg: Config, m: dict | None) -> dict | None:
    """The MR row read from the stability map's row of ``cfg``'s own initial amplitude
    (``StabilityMap.to_dict()``): the same runs (duration, eigenvector, size) refined to the
    same tolerance as :func:`~harwing_jax.services.timedomain.semi_active_flutter`, so they
    are not run twice. None where the map has no such row or found no boundary."""
    sim = cfg.simulation
    if m is None or sim.initial_energy is not None or "amplitudes_deg" not in m:
        return None
    if m["initial_mode"] != sim.initial_mode:
        return None
    rows = [i for i, a in enumerate(m["amplitudes_deg"]) if a == sim.initial_aileron_deg]
    if not rows or m["boundary_m_s"][rows[0]] is None:
        return None
    i = rows[0]
    return {
        "control": m["control"],
        "found": True,
        "reason": m["reason"][i],
        "flutter_speed_m_s": m["boundary_m_s"][i],
        "bracket_m_s": m["bracket_m_s"][i],
        "grid_m_s": m["speeds_m_s"],
        "growth_rates_per_s": m["growth_rate_per_s"][i],
        "initial_mode": m["initial_mode"],
        "computed_by": f"the stability map's {sim.initial_aileron_deg:g} deg row",
    }


def stage_control(
    cfg: Config, main: FlutterReport, progress, maps: dict | None = None
) -> tuple[dict, list[Row]]:
    """Flutter speeds with control (docs/conventions.md §8): linear schemes from closed-loop
    eigenvalues, the MR schemes from the growth rate of runs; ``main`` is the uncontrolled
    report. ``maps``: the stability maps already computed (scheme name to
    ``StabilityMap.to_dict()``), whose row at the configured amplitude is the MR flutter
    speed; a scheme without one is bisected on its own."""
    from ...services.timedomain import semi_active_flutter

    u0 = main.flutter_speed_m_s
    passive = flutter(cfg, "passive")
    active = flutter(cfg, "active")
    active_fixed = None  # without an uncontrolled flutter point there is no speed to fix
    if u0 is not None:
        design = dataclasses.replace(cfg.control, design_speed=u0)
        active_fixed = flutter(dataclasses.replace(cfg, control=design), "active")
    semi = {}
    for name in NONLINEAR_NAMES:
        semi[name] = map_row(cfg, (maps or {}).get(name))
        if semi[name] is None:
            progress(f"{name}: growth rates of time-domain runs, then bisection")
            found = semi_active_flutter(cfg, name)
            semi[name] = {**dataclasses.asdict(found), "computed_by": "semi_active_flutter"}
    size = float(np.asarray(cfg.dampers.viscous_size)[0])

    def gain(v):
        if v is None or u0 is None:
            return ""
        return f" ({100 * (v / u0 - 1):+.1f} % over {u0:.4g} m/s)"

    rows = [
        Row(
            "Passive viscous flutter speed, Eq. 26 size (m/s)",
            PAPER["passive_flutter_speed_m_s"],
            passive.flutter_speed_m_s,
            f"C_D = {size:.4g} N m s/rad per damper from the LQR gain at {fmt(u0)} m/s with "
            f"Bryson's-rule weights{gain(passive.flutter_speed_m_s)}; the paper's weights are "
            "not given and C_D (so this row) scales with them",
        ),
        Row(
            "Clipped-optimal MR flutter speed (m/s)",
            PAPER["clipped_flutter_speed_m_s"],
            semi["clipped"]["flutter_speed_m_s"],
            f"lowest non-decaying {cfg.simulation.duration:g} s run from 10 deg, "
            f"r_D = {float(cfg.dampers.lever_arm):g} m"
            f"{gain(semi['clipped']['flutter_speed_m_s'])}; MR at 0 V: "
            f"{fmt(semi['mr-off']['flutter_speed_m_s'])}, at Vmax: "
            f"{fmt(semi['mr-on']['flutter_speed_m_s'])} m/s; depends on amplitude and r_D",
        ),
        Row(
            "Active LQG flutter speed, design fixed at the uncontrolled U_F (m/s)",
            PAPER["clipped_flutter_speed_m_s"],
            None if active_fixed is None else active_fixed.flutter_speed_m_s,
            "ideal actuators, the upper bound (no paper value; compared with the clipped row); "
            f"scheduled on the airspeed: {active.reason}",
        ),
    ]
    results = {
        "passive": passive.to_dict(),
        "active_fixed_design": None if active_fixed is None else active_fixed.to_dict(),
        "active_scheduled": active.to_dict(),
        **semi,
    }
    return results, rows
