"""The time-domain commands of ``harwing`` (``simulate``, ``damper-loop``) and the
semi-active branch of ``flutter``."""

from __future__ import annotations

import numpy as np

from .common import add_common, design, load, progress, write

__all__ = ["COMMANDS", "add_parsers", "cmd_damper_loop", "cmd_simulate", "flutter_nonlinear"]

GROWTH_HELP = (
    "growth_rate_per_s is d ln E/dt of the structural-energy envelope E over the last half "
    "of the run (growth_window_s; up to the stop for a diverged run): per energy, twice the "
    "amplitude's growth rate"
)


def add_parsers(sub, scheme_names) -> None:
    p = sub.add_parser(
        "simulate",
        help="closed-loop time histories at one speed (diffrax)",
        description="Integrates wing, lag states, MR damper states and estimator from the "
        "critical eigenvector (simulation.initial_mode: at-flutter-speed, the default, or "
        "at-speed) scaled to simulation.initial_aileron_deg at the tip or to "
        "simulation.initial_energy J; initial_energy_j reports it. "
        + GROWTH_HELP
        + ". verdict: decaying, at rest (decaying: the energy no longer changes, whatever "
        "the sign of a round-off rate), not decaying, or diverged (a run whose energy "
        "exceeds 100 times its initial value is stopped). A marginal run (envelope moving "
        "by less than 1 % over the window) takes its verdict from the run 4 times longer "
        "(verdict_from). At "
        "simulation.rtol > 1e-6 the run is repeated 100 times tighter and must give the "
        "same verdict. A solver failure or an unresolved verdict exits 3.",
    )
    add_common(p)
    p.add_argument("--speed", type=float, required=True, help="airspeed U, m/s")
    p.add_argument("--control", default="none", choices=scheme_names)
    p.add_argument("--duration", type=float, help="s (default simulation.duration)")

    p = sub.add_parser("damper-loop", help="steady hysteresis loop of one MR damper")
    add_common(p)
    p.add_argument("--amplitude", type=float, required=True, help="stroke amplitude M, m")
    p.add_argument("--frequency", type=float, required=True, help="drive frequency, Hz")
    p.add_argument("--voltage", type=float, required=True, help="command, V (0..dampers.v_max)")
    p.add_argument("--cycles", type=int, default=4, help="cycles driven; the last is reported")


def flutter_nonlinear(args, cfg) -> dict:
    """``flutter --control clipped|mr-off|mr-on``: growth rates on a grid, then bisection."""
    from ...services.timedomain import semi_active_flutter

    if args.gradient:
        raise ValueError(
            f"--gradient: not defined for control {args.control!r} (a time-domain "
            "criterion); available for none, passive and active"
        )
    rep = semi_active_flutter(
        cfg, args.control, speed_min=args.speed_min, speed_max=args.speed_max, progress=progress
    )
    result = {
        "preset": cfg.name,
        "control": rep.control,
        "found": rep.found,
        "reason": rep.reason,
        "flutter_speed_m_s": rep.flutter_speed_m_s,
        "flutter_frequency_hz": None,
        "divergence_speed_m_s": None,
        "criterion": "the lowest speed whose run does not decay: its structural-energy envelope "
        "does not fall and it has not come to rest (docs/conventions.md §8)",
        "initial_condition": rep.initial_condition,
        "bracket_m_s": rep.bracket_m_s,
        "grid_m_s": rep.grid_m_s,
        "growth_rates_per_s": [None if not np.isfinite(g) else g for g in rep.growth_rates_per_s],
        **design(cfg),
    }
    if args.out:
        write(
            args.out,
            cfg,
            result,
            grid_m_s=np.asarray(rep.grid_m_s),
            growth_rates_per_s=np.asarray(rep.growth_rates_per_s),
        )
    return result


def cmd_simulate(args) -> dict:
    from ...services.timedomain import simulate

    cfg = load(args)
    rep = simulate(cfg, args.speed, args.control, duration=args.duration, progress=progress)
    progress(
        f"{rep.control} at {rep.speed_m_s} m/s: {rep.verdict}, {rep.solver_steps} solver steps"
    )
    result = {"preset": cfg.name, **rep.to_dict()}
    if args.out:
        from ..figures.time_histories import save_time_figures

        base = None
        if args.control != "none":
            base = simulate(cfg, args.speed, "none", duration=args.duration).history
        h = rep.history
        names = save_time_figures(
            args.out,
            h,
            base,
            control=rep.control,
            speed=rep.speed_m_s,
            lever_arm=float(cfg.dampers.lever_arm),
            title=cfg.name,
            verdict=rep.verdict,
        )
        result["figures"] = [p.name for p in names]
        write(
            args.out,
            cfg,
            result,
            t=np.asarray(h.t),
            tip=np.asarray(h.tip),
            moment=np.asarray(h.moment),
            desired_moment=np.asarray(h.desired_moment),
            command=np.asarray(h.command),
            energy=np.asarray(h.energy),
        )
    return result


def cmd_damper_loop(args) -> dict:
    from ...services.prepare import raise_for
    from ...simulate import damper_loop
    from ...simulate.loop_inputs import check_damper_loop_inputs, steps_per_cycle
    from ..figures.damper_loop import save_damper_loop_figure

    cfg = load(args)

    def loop(voltage):
        # throw=False: the status comes back, and a failure is an exception here (exit 3).
        run = damper_loop(
            cfg.mr, args.amplitude, args.frequency, voltage, args.cycles, throw=False
        )
        where = (
            f"after {int(run.solver_steps)} steps (damper-loop at amplitude "
            f"{args.amplitude:g} m, {args.frequency:g} Hz, {float(voltage):g} V)"
        )
        raise_for(run.status, where)
        return run

    check_damper_loop_inputs(cfg.mr, args.amplitude, args.frequency, args.voltage, args.cycles)
    steps = args.cycles * steps_per_cycle(cfg.mr, args.amplitude, 1e-10)
    if steps > 1e6:  # about 3 microseconds a step on one core
        progress(f"damper-loop: {args.cycles} cycles, about {steps:.2g} solver steps")
    run = loop(args.voltage)
    result = {"preset": cfg.name, **run.to_dict()}
    if args.out:
        loops = {v: loop(v) for v in np.linspace(0.0, float(cfg.mr.v_max), 5)}
        title = f"{cfg.name}: M = {args.amplitude:g} m, {args.frequency:g} Hz"
        result["figures"] = [save_damper_loop_figure(args.out, loops, title=title).name]
        write(args.out, cfg, result, **run.histories())
    return result


COMMANDS = {"simulate": cmd_simulate, "damper-loop": cmd_damper_loop}
