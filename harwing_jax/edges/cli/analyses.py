"""The linear analyses of ``harwing``: ``flutter`` (with ``--gradient`` and ``--vary``),
``sweep`` and ``calibrate``."""

from __future__ import annotations

import numpy as np

from . import runs
from .common import add_common, add_parallel, add_range, design, load, progress, write
from .ranges import sweep_speeds, vary_axes

__all__ = ["COMMANDS", "add_parsers"]


def add_parsers(sub, scheme_names) -> None:
    p = sub.add_parser("flutter", help="flutter and divergence speed of one configuration")
    add_common(p)
    add_range(p)
    p.add_argument(
        "--control",
        default="none",
        choices=scheme_names,
        help="none; passive (viscous, dampers.viscous_size) and active (LQG, ideal "
        "actuators) from closed-loop eigenvalues; clipped, mr-off, mr-on (MR dampers) "
        "from the growth rate of time-domain runs, bisected to 0.05 m/s",
    )
    p.add_argument(
        "--gradient",
        action="store_true",
        help="d(flutter speed)/d(key) for every float of [wing], [air], [dampers]",
    )
    p.add_argument(
        "--vary",
        nargs=4,
        action="append",
        metavar=("KEY", "START", "STOP", "N"),
        help="a parameter study: the flutter speed at N values of the float KEY "
        "(section.key or section.key[i]) from START to STOP, in one program; repeated, "
        "a design grid over every combination (the first KEY varying slowest)",
    )
    add_parallel(p, "members of --vary")

    p = sub.add_parser("sweep", help="eigenvalues against speed, with figures")
    add_common(p)
    p.add_argument(
        "--speeds",
        nargs=3,
        metavar=("MIN", "MAX", "N"),
        help="speed grid in m/s (default: the preset's search range, 300 points)",
    )
    p.add_argument("--devices", type=int, default=1, help="shard the sweep over N devices")
    p.add_argument("--control", default="none", choices=scheme_names)

    p = sub.add_parser(
        "calibrate",
        help="stiffness factor F that puts the flutter speed at a target",
        description="Finds F (all stiffnesses times F) by Newton on the differentiable "
        "flutter speed. The default base is the literal Table 1 wing, whose F the "
        "hu-zhou-2007 preset stores.",
    )
    add_common(p, default_preset="hu-zhou-2007-literal")
    add_range(p)
    p.add_argument("--target-flutter-speed", type=float, default=12.5, help="m/s (default 12.5)")


def cmd_vary(args, cfg) -> dict:
    from ...services.batch import grid

    axes = vary_axes(args)
    keys = list(axes)
    rep = grid(
        cfg, axes, args.control, gradient=args.gradient, progress=progress, devices=args.devices
    )
    progress(f"{len(rep.found)} members: {sum(rep.found)} with a flutter point")
    shape = [len(v) for v in axes.values()]
    if len(keys) == 1:
        key, values = keys[0], axes[keys[0]]
        result = {"preset": cfg.name, "key": key, "values": values.tolist(), **rep.to_dict()}
    else:
        values = None
        result = {
            "preset": cfg.name,
            "keys": keys,
            "values": {k: v.tolist() for k, v in axes.items()},
            "shape": shape,
            **rep.to_dict(),
        }
    result["devices"] = args.devices
    if args.out:
        from ...config import parse_name
        from ..figures.sweeps import save_grid_figure, save_vary_figure

        speeds = np.array([np.nan if v is None else v for v in rep.flutter_speed_m_s])
        arrays = {f"values_{i}": v for i, v in enumerate(axes.values())}
        units = [parse_name(k)[0].unit for k in keys]
        labels = [f"{k} ({u})" if u else k for k, u in zip(keys, units, strict=True)]
        if values is not None:
            fig = save_vary_figure(args.out, labels[0], values, speeds, title=cfg.name)
            result["figures"] = [fig.name]
            arrays = {"values": values}
        elif len(keys) == 2:
            columns = list(axes.values())
            fig = save_grid_figure(
                args.out, labels, *columns, speeds.reshape(shape), title=cfg.name
            )
            result["figures"] = [fig.name]
        write(args.out, cfg, result, flutter_speed_m_s=speeds.reshape(shape), **arrays)
    return result


def cmd_flutter(args) -> dict:
    from ...config import flat_float_keys, get_value
    from ...control import NONLINEAR_NAMES
    from ...services.api import flutter, flutter_with_gradient

    cfg = load(args)
    if args.vary:
        return cmd_vary(args, cfg)
    if args.devices != 1:
        raise ValueError(
            "--devices: a single flutter search runs on one device; it splits "
            "the members of --vary"
        )
    if args.control in NONLINEAR_NAMES:
        return runs.flutter_nonlinear(args, cfg)
    if args.gradient:
        rep, grad = flutter_with_gradient(cfg, args.control)
    else:
        rep, grad = flutter(cfg, args.control), None
    result = {"preset": cfg.name, **rep.to_dict(), **design(cfg)}
    if args.gradient:
        result["gradient"] = (
            {k: float(np.asarray(get_value(grad, k))) for k in flat_float_keys(cfg)}
            if rep.found
            else None
        )
    if args.out:
        write(args.out, cfg, result)
    return result


def cmd_sweep(args) -> dict:
    from ...config.validation import SPEED_LOWEST
    from ...services.api import flutter
    from ...services.sweep import mode_names, sweep
    from ..figures.sweeps import save_sweep_figures

    cfg = load(args)
    lo, hi, n = sweep_speeds(args, cfg)
    speeds = np.linspace(lo, hi, n)
    sw = sweep(cfg, speeds, args.control, devices=args.devices)
    progress(f"swept {n} speeds in [{lo:g}, {hi:g}] m/s on {args.devices} device(s)")
    rep = flutter(cfg, args.control, speed_min=max(lo, SPEED_LOWEST), speed_max=hi)
    result = {
        "preset": cfg.name,
        "control": args.control,
        "flutter_speed_m_s": rep.flutter_speed_m_s,
        "flutter_frequency_hz": rep.flutter_frequency_hz,
        "divergence_speed_m_s": rep.divergence_speed_m_s,
        "found": rep.found,
        "reason": rep.reason,
        "n_speeds": n,
        "devices": args.devices,
    }
    if args.out:
        eigs = np.asarray(sw.eigenvalues)
        paths = save_sweep_figures(
            args.out,
            np.asarray(sw.speeds),
            eigs,
            flutter_speed=rep.flutter_speed_m_s,
            divergence_speed=rep.divergence_speed_m_s,
            title=cfg.name,
            mode_names=mode_names(cfg),
        )
        result["figures"] = [p.name for p in paths]
        write(
            args.out,
            cfg,
            result,
            speeds=np.asarray(sw.speeds),
            eigenvalues=eigs,
            frequency_hz=np.asarray(sw.frequency_hz),
            damping_ratio=np.asarray(sw.damping_ratio),
        )
    return result


def cmd_calibrate(args) -> dict:
    from ...presets import CALIBRATED_STIFFNESS_FACTOR
    from ...services.calibration import calibrate

    cfg = load(args)
    cal = calibrate(cfg, args.target_flutter_speed)
    progress(f"calibrated {cfg.name} to {args.target_flutter_speed} m/s")
    result = {
        "preset": cfg.name,
        "target_flutter_speed_m_s": args.target_flutter_speed,
        "stiffness_factor": cal.factor,
        "initial_factor": cal.initial_factor,
        "newton_steps": cal.newton_steps,
        "flutter_speed_m_s": cal.flutter_speed_m_s,
        "flutter_frequency_hz": cal.flutter_frequency_hz,
        "stored_factor_hu_zhou_2007": CALIBRATED_STIFFNESS_FACTOR,
        "factor_over_4pi2_mass": cal.factor / (4 * np.pi**2 * cfg.wing.mass),
    }
    if args.out:
        write(args.out, cfg, result)
    return result


COMMANDS = {"flutter": cmd_flutter, "sweep": cmd_sweep, "calibrate": cmd_calibrate}
