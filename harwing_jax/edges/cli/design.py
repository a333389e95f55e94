"""The design command of ``harwing``: ``optimize`` (damper positions, sizes, lever arm)."""

from __future__ import annotations

from .common import Once, add_common, add_parallel, load, progress, write

__all__ = ["COMMANDS", "add_parsers"]


class _Objectives:
    """The registered objectives' names, read on first use: building the parser for every
    command must not import the design layer (and with it optax and diffrax)."""

    def _names(self):
        from ...design.registry import OBJECTIVE_NAMES

        return OBJECTIVE_NAMES

    def __contains__(self, name):
        return name in self._names()

    def __iter__(self):
        return iter(self._names())


class _ObjectiveHelp(str):
    """The --objective help, written from the registry when argparse formats it."""

    def __mod__(self, params):
        from ...design.registry import OBJECTIVES

        described = "; ".join(f"{o.name}: {o.description}" for o in OBJECTIVES)
        return described + " (default flutter-speed)"


def add_parsers(sub) -> None:
    p = sub.add_parser(
        "optimize",
        help="optimise the damper design (positions, sizes, lever arm) by exact gradients",
        description="An active-set SQP on exact gradients (BFGS curvature, bounds and the "
        "budget held exactly, a KKT test to stop) from the configured design, a Latin "
        "hypercube and the edges of the box (a damper alone, at the root or the tip), the "
        "best design then polished by moving or removing each damper; every start's best "
        "design is verified by a full flutter search. Problem (a): the objective under a "
        "total viscous-size budget; problem (b), --target-speed U: the least total size "
        "with no flutter below U. Defaults follow the objective.",
    )
    add_common(p)
    p.add_argument(
        "--objective",
        default=None,
        action=Once,
        choices=_Objectives(),
        metavar="OBJECTIVE",  # a metavar of the choices would read them now
        help=_ObjectiveHelp("the objective (see the registry)"),
    )
    p.add_argument(
        "--variables",
        default=None,
        action=Once,
        help="comma-separated subset of positions,viscous_size,lever_arm (default: the "
        "objective's, positions,viscous_size; sizes alone where model.n_aileron = 1, since "
        "positions then change nothing; positions,lever_arm for time-energy)",
    )
    p.add_argument(
        "--budget",
        type=float,
        default=None,
        action=Once,
        help="largest total viscous size, N m s/rad (default: the configured total)",
    )
    p.add_argument(
        "--target-speed",
        type=float,
        default=None,
        action=Once,
        help="problem (b): the least total viscous size with no flutter below this, m/s",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=None,
        action=Once,
        help="m/s: where the energy objectives run (default 1.1 x the uncontrolled "
        "flutter speed) and up to where the margin looks (default 1.1 x the configured "
        "design's flutter speed; at most flutter.speed_max)",
    )
    p.add_argument(
        "--starts",
        type=int,
        default=None,
        action=Once,
        help="spread starts: the configured design and a Latin hypercube (default 8; "
        "time-energy 2); with more than one, the box's edges are starts too and the best "
        "design is polished",
    )
    p.add_argument(
        "--steps",
        type=int,
        default=None,
        action=Once,
        help="most steps per start (default 100; time-energy 25)",
    )
    p.add_argument(
        "--seed", type=int, default=None, action=Once, help="seed of the spread starts (0)"
    )
    p.add_argument(
        "--method",
        default=None,
        action=Once,
        choices=("sqp", "adam"),
        help="sqp (active-set SQP with BFGS; the default) or adam (projected Adam; the "
        "time-energy objective's only choice)",
    )
    p.add_argument(
        "--control",
        default=None,
        action=Once,
        choices=("passive", "clipped"),
        help="passive (viscous dampers; default) or clipped (MR dampers; time-energy, its "
        "default)",
    )
    add_parallel(p, "starts")


def cmd_optimize(args) -> dict:
    from ...services.design import objective_map, optimize

    cfg = load(args)
    rep = optimize(
        cfg,
        objective=args.objective or "flutter-speed",
        variables=args.variables,
        control=args.control,
        budget=args.budget,
        target_speed=args.target_speed,
        speed=args.speed,
        starts=args.starts,
        steps=args.steps,
        seed=0 if args.seed is None else args.seed,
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
        time_domain = not rep.starts or args.objective == "time-energy"
        if cfg.dampers.n_dampers == 2 and "positions" in rep.variables and not time_domain:
            progress("the objective over (y1, y2) for the map")
            grid = objective_map(cfg, rep)
        figures = save_design_figures(
            args.out, result, rep.history, float(cfg.wing.semispan), grid
        )
        result["figures"] = [f.name for f in figures]
        arrays = rep.history.arrays()
        if grid is not None:
            arrays.update(map_y=grid[0], map_values=grid[2])
        write(args.out, cfg, result, **arrays)
    return result


COMMANDS = {"optimize": cmd_optimize}
