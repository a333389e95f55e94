"""The design command of ``harwing``: ``optimize`` (damper positions, sizes, lever arm)."""

from __future__ import annotations

import numpy as np

from .common import add_common, add_parallel, load, progress, write

__all__ = ["COMMANDS", "add_parsers"]


def add_parsers(sub) -> None:
    from ...services.design import OBJECTIVES

    p = sub.add_parser(
        "optimize",
        help="optimise the damper design (positions, sizes, lever arm) by exact gradients",
        description="Projected Adam (optax) from the configured design and --starts - 1 "
        "more spread over the feasible set, in one compiled program; every start's best "
        "design is verified by a full flutter search. Problem (a): the objective under a "
        "total viscous-size budget; problem (b), --target-speed U: the least total size "
        "with no flutter below U (bisection on the budget).",
    )
    add_common(p)
    p.add_argument(
        "--objective",
        default="flutter-speed",
        choices=OBJECTIVES,
        help="flutter-speed (m/s, maximised); margin (KS bound of the least damping ratio "
        "up to --speed, maximised); energy (time integral of the free response's energy "
        "over its initial value at --speed, s, minimised); time-energy (the same for the "
        "MR dampers under the clipped-optimal law, by diffrax)",
    )
    p.add_argument(
        "--variables",
        default=None,
        help="comma-separated subset of positions,viscous_size,lever_arm (default "
        "positions,viscous_size; positions,lever_arm for time-energy)",
    )
    p.add_argument(
        "--budget",
        type=float,
        default=None,
        help="largest total viscous size, N m s/rad (default: the configured total)",
    )
    p.add_argument(
        "--target-speed",
        type=float,
        default=None,
        help="problem (b): the least total viscous size with no flutter below this, m/s",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=None,
        help="m/s: where the energy objectives run (default 1.1 x the uncontrolled "
        "flutter speed) and up to where the margin looks (default 1.1 x the configured "
        "design's flutter speed)",
    )
    p.add_argument("--starts", type=int, default=None, help="starts (default 8; time-energy 2)")
    p.add_argument(
        "--steps",
        type=int,
        default=None,
        help="most steps per start (default 150; time-energy 25)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the extra starts (default 0)")
    p.add_argument(
        "--method",
        default=None,
        choices=("lbfgs", "adam"),
        help="lbfgs (optax L-BFGS with a zoom line search on a smooth reparametrisation; "
        "default) or adam (projected Adam; the time-energy objective's only choice)",
    )
    p.add_argument(
        "--control",
        default=None,
        choices=("passive", "clipped"),
        help="passive (viscous dampers; default) or clipped (MR dampers; time-energy, its "
        "default)",
    )
    add_parallel(p, "starts")


def cmd_optimize(args) -> dict:
    from ...services.design import optimize
    from ...services.design_map import objective_map

    cfg = load(args)
    time_domain = args.objective == "time-energy"
    variables = args.variables or (
        "positions,lever_arm" if time_domain else "positions,viscous_size"
    )
    control = args.control or ("clipped" if time_domain else "passive")
    rep = optimize(
        cfg,
        objective=args.objective,
        variables=variables,
        control=control,
        budget=args.budget,
        target_speed=args.target_speed,
        speed=args.speed,
        starts=args.starts,
        steps=args.steps,
        seed=args.seed,
        method=args.method,
        progress=progress,
        devices=args.devices,
    )
    result = {"preset": cfg.name, **rep.to_dict(), "devices": args.devices}
    gained = (rep.optimized.flutter_speed_m_s, rep.initial.flutter_speed_m_s)
    if None not in gained:
        result["flutter_speed_gain_m_s"] = gained[0] - gained[1]
    progress(
        f"{rep.objective}: {rep.initial.objective} -> {rep.optimized.objective} "
        f"{rep.objective_unit}; flutter speed {gained[1]} -> {gained[0]} m/s".replace("  ", " ")
    )
    if args.out:
        from ..plots_design import save_design_figures

        grid = None
        if cfg.dampers.n_dampers == 2 and "positions" in rep.variables and not time_domain:
            progress("the objective over (y1, y2) for the map")
            grid = objective_map(cfg, rep)
        figures = save_design_figures(
            args.out, result, rep.history, float(cfg.wing.semispan), grid
        )
        result["figures"] = [f.name for f in figures]
        arrays = {f"history_{k}": np.asarray(v) for k, v in rep.history.items()}
        if grid is not None:
            arrays.update(map_y=np.asarray(grid[0]), map_values=np.asarray(grid[2]))
        write(args.out, cfg, result, **arrays)
    return result


COMMANDS = {"optimize": cmd_optimize}
