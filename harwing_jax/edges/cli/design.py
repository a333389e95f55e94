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
        help="optimise the damper design (positions, sizes, lever arm) by exact gradients, "
        "or the MR wing's boundary by a batched pattern search",
        description="An active-set SQP on exact gradients (BFGS curvature, bounds and the "
        "budget held exactly, a KKT test to stop) from the configured design, a Latin "
        "hypercube and the edges of the box (a damper alone, at the root or the tip), the "
        "best design then polished by moving or removing each damper; every start's best "
        "design is verified by a full flutter search. Problem (a): the objective under a "
        "total viscous-size budget; problem (b), --target-speed U: the least total size "
        "with no flutter below U. Defaults follow the objective. The semi-active-speed "
        "objective (the hard-law boundary of MR dampers, which has no gradient) is searched "
        "instead by a batched compass search over the positions and the lever arm from the "
        "configured layout and the best cells of a (y1, y2) landscape, the winner verified "
        "by its own bisection and compared with the configured layout at 3, 10 and 20 deg "
        "and under the other initial mode (about 4 minutes for mr-on on 2 cores).",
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
        choices=("sqp", "adam", "pattern"),
        help="sqp (active-set SQP with BFGS; the default), adam (projected Adam; the "
        "time-energy objective's only choice) or pattern (a batched compass search on "
        "hard-law boundaries; semi-active-speed's only choice)",
    )
    p.add_argument(
        "--control",
        default=None,
        action=Once,
        choices=("passive", "clipped", "mr-on", "mr-off"),
        help="passive (viscous dampers; default), clipped (MR dampers; time-energy's "
        "default), mr-on or mr-off (MR dampers at Vmax or 0 V; semi-active-speed, whose "
        "default is mr-on)",
    )
    p.add_argument(
        "--position-bounds",
        nargs=2,
        type=float,
        metavar=("LO", "HI"),
        default=None,
        action=Once,
        help="semi-active-speed: the span stations every damper may take, m (default the "
        "whole span)",
    )
    p.add_argument(
        "--lever-bounds",
        nargs=2,
        type=float,
        metavar=("LO", "HI"),
        default=None,
        action=Once,
        help="semi-active-speed: the box of the MR dampers' lever arm, m (default 0.1 0.3)",
    )
    p.add_argument(
        "--landscape",
        type=int,
        default=None,
        action=Once,
        help="semi-active-speed: points per axis of the boundary's map over (y1, y2), "
        "which also gives the starts (default 7 for two dampers; 0: none). The boundary "
        "is taken at the configured initial condition (simulation.initial_aileron_deg, "
        "default 10, or simulation.initial_energy; simulation.initial_mode)",
    )
    add_parallel(p, "starts")


_SEMI_ACTIVE_FLAGS = {"position_bounds": "--position-bounds", "lever_bounds": "--lever-bounds",
                      "landscape": "--landscape"}  # fmt: skip
_GRADIENT_FLAGS = {"budget": "--budget", "target_speed": "--target-speed", "speed": "--speed"}


def cmd_optimize(args) -> dict:
    from ...services.design import objective_map, optimize

    semi_active = args.objective == "semi-active-speed"
    unused = _GRADIENT_FLAGS if semi_active else _SEMI_ACTIVE_FLAGS
    given = [flag for dest, flag in unused.items() if getattr(args, dest) is not None]
    if semi_active and args.devices != 1:
        given.append("--devices")
    if given:
        whom = "the semi-active-speed objective" if semi_active else "this objective"
        them, belong = ("it", "belongs") if len(given) == 1 else ("them", "belong")
        use = "" if semi_active else f" ({them} {belong} to --objective semi-active-speed)"
        raise ValueError(f"{', '.join(given)}: {whom} has no use for {them}{use}")
    cfg = load(args)
    if semi_active:
        return _semi_active(args, cfg)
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
    progress(_summary(rep))
    if args.out:
        from ..figures.design import save_design_figures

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


def _number(v, unit: str = "") -> str:
    return "none" if v is None else f"{v:.6g}{' ' + unit if unit else ''}"


def _summary(rep) -> str:
    """One line: the objective from the configured to the optimised design, the flutter
    speed where it is another number, and the dampers the optimum does not need."""
    line = (
        f"{rep.objective}: {_number(rep.initial.objective, rep.objective_unit)} -> "
        f"{_number(rep.optimized.objective, rep.objective_unit)}"
    )
    speeds = (rep.initial.flutter_speed_m_s, rep.optimized.flutter_speed_m_s)
    if rep.objective != "flutter-speed" and speeds != (None, None):
        line += f"; flutter speed {_number(speeds[0], 'm/s')} -> {_number(speeds[1], 'm/s')}"
    unneeded = [i + 1 for i, need in enumerate(rep.optimized.damper_needed) if not need]
    if unneeded and "viscous_size" in rep.variables:
        which = ", ".join(str(i) for i in unneeded)
        line += f"; damper {which} not needed (size below 0.1 % of the total)"
    return line


def _semi_active(args, cfg) -> dict:
    from ...services.design import semi_active_design

    if args.method not in (None, "pattern"):
        raise ValueError(
            f"--method {args.method}: the semi-active-speed objective is searched by "
            "pattern (a batched compass search on hard-law boundaries)"
        )
    rep = semi_active_design(
        cfg, control=args.control, variables=args.variables, position_bounds=args.position_bounds,
        lever_bounds=args.lever_bounds, starts=args.starts, steps=args.steps,
        seed=0 if args.seed is None else args.seed, landscape=args.landscape, progress=progress,
    )  # fmt: skip
    result = {"preset": cfg.name, **rep.to_dict()}

    def layout(d):
        where = ", ".join(f"{p:.3f}" for p in d["damper_positions_m"])
        b = d["boundary_m_s"]
        return f"({where}) m, lever arm {d['lever_arm_m']:.3f} m: " + (
            f"{b:.2f} m/s" if b is not None else d["outcome"]
        )

    size = rep.initial_size
    progress(
        f"semi-active-speed, {rep.control} at {size['value']:g} {size['unit']}: paper "
        f"{layout(rep.paper)} -> optimised {layout(rep.optimized)}"
        f"{'' if rep.verified else ' (NOT confirmed by its own bisection)'}; "
        f"{rep.layouts_evaluated} layouts, {rep.runs} runs in {rep.wall_time_s:.0f} s"
    )
    if "verdict" in rep.robustness:
        progress(f"semi-active-speed: {rep.robustness['verdict']}")
    if args.out:
        import numpy as np

        from ..figures.semi_active import save_semi_active_figures

        figures = save_semi_active_figures(args.out, result)
        result["figures"] = [f.name for f in figures]
        arrays = {}
        if rep.landscape:
            arrays["landscape_y_m"] = np.asarray(rep.landscape["y_m"])
            arrays["landscape_boundary_m_s"] = np.array(
                [
                    [np.nan if v is None else v for v in row]
                    for row in rep.landscape["boundary_m_s"]
                ]
            )
        write(args.out, cfg, result, **arrays)
    return result


COMMANDS = {"optimize": cmd_optimize}
