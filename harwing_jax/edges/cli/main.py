"""The ``harwing`` command (SPEC 10).

Exit codes: 0 success; 2 invalid input (one line on stderr naming the key); 3 numerical
failure. With ``--json`` stdout carries exactly one JSON object; progress goes to stderr.

This is the edge where names become objects: control schemes are looked up by name here,
and the library's messages, which name configuration keys (``flutter.speed_min``), gain the
flag that set the key (``--speed-min``).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time

import numpy as np

from . import runs as cli_time
from .ranges import sweep_speeds as _sweep_speeds
from .ranges import vary_values as _vary_values

EXIT_INVALID = 2
EXIT_NUMERICAL = 3

# Keys or argument names in library messages, and the flags that set them.
FLAGS = {
    "flutter.speed_min": "--speed-min",
    "flutter.speed_max": "--speed-max",
    "devices": "--devices",
    "target_speed": "--target-flutter-speed",
    "amplitude": "--amplitude",
    "frequency": "--frequency",
    "voltage": "--voltage",
    "cycles": "--cycles",
    "speed": "--speed",
    "simulation.duration": "--duration",
    "sets": "--set",
    "out": "--out",
}
"""A dotted key is named wherever it appears; an argument name (no dot: ``speed``, ``out``)
only where a message starts with it, since the same word also occurs in prose."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own exit code 2 is ours too; keep one line
        self.exit(EXIT_INVALID, f"{self.prog}: {message}\n")


class _Once(argparse.Action):
    """An option that may be given once: a second value would silently replace the first."""

    def __call__(self, parser, namespace, values, option_string=None):
        if getattr(namespace, self.dest) is not None:
            parser.error(f"{option_string} given twice; give it once")
        setattr(namespace, self.dest, values)


def _out_dir(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("must name a directory, got an empty string")
    return text


def _common(p: argparse.ArgumentParser, default_preset: str = "hu-zhou-2007") -> None:
    p.add_argument(
        "--preset", default=default_preset, help=f"base preset (default {default_preset})"
    )
    p.add_argument(
        "--config",
        metavar="FILE.toml",
        action=_Once,
        help="TOML file; may name its base preset (once)",
    )
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one key (VALUE is TOML), applied last; repeatable",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "--out",
        metavar="DIR",
        type=_out_dir,
        help="write figures, arrays.npz, result.json and the resolved config.toml",
    )


def _range(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--speed-min", type=float, help="lowest searched speed, m/s (flutter.speed_min)"
    )
    p.add_argument(
        "--speed-max", type=float, help="highest searched speed, m/s (flutter.speed_max)"
    )


def build_parser() -> argparse.ArgumentParser:
    from ...control import SCHEME_NAMES

    parser = _Parser(
        prog="harwing",
        description="Flutter of a high-aspect-ratio wing with aileron and hinge dampers.",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("flutter", help="flutter and divergence speed of one configuration")
    _common(p)
    _range(p)
    p.add_argument(
        "--control",
        default="none",
        choices=SCHEME_NAMES,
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
        metavar=("KEY", "START", "STOP", "N"),
        help="a parameter study: the flutter speed at N values of the float KEY "
        "(section.key or section.key[i]) from START to STOP, in one program",
    )

    p = sub.add_parser("sweep", help="eigenvalues against speed, with figures")
    _common(p)
    p.add_argument(
        "--speeds",
        nargs=3,
        metavar=("MIN", "MAX", "N"),
        help="speed grid in m/s (default: the preset's search range, 300 points)",
    )
    p.add_argument("--devices", type=int, default=1, help="shard the sweep over N devices")
    p.add_argument("--control", default="none", choices=SCHEME_NAMES)

    cli_time.add_parsers(sub, _common, SCHEME_NAMES)

    p = sub.add_parser(
        "calibrate",
        help="stiffness factor F that puts the flutter speed at a target",
        description="Finds F (all stiffnesses times F) by Newton on the differentiable "
        "flutter speed. The default base is the literal Table 1 wing, whose F the "
        "hu-zhou-2007 preset stores.",
    )
    _common(p, default_preset="hu-zhou-2007-literal")
    _range(p)
    p.add_argument("--target-flutter-speed", type=float, default=12.5, help="m/s (default 12.5)")

    p = sub.add_parser(
        "benchmark",
        help="time this code against the NumPy/SciPy baseline on the same matrices",
        description="Ratios are the baseline's time over this code's (medians, one "
        "process; this code's first, checked call is its warm-up). Every pair is checked "
        "to agree first; rows ending in _strip_form run the baseline on the paper's larger "
        "strip-lag matrices.",
    )
    p.add_argument("--quick", action="store_true", help="fewer repeats and smaller batches")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")

    p = sub.add_parser(
        "reproduce",
        help="regenerate the paper's figures and the comparison table",
        description="Recomputes every number of the reproduction table and writes report.md, "
        "result.json, config.toml, arrays.npz and the figures (fig3/, literal/, "
        "time_*/) into --out (default harwing-results); prints the table.",
    )
    _common(p)
    p.set_defaults(out="harwing-results")
    return parser


def _load(args):
    """The validated Config of the command line; --speed-min/--speed-max become
    flutter.speed_min/speed_max, so config.toml records the range that ran."""
    from ...config import load_config

    sets = list(args.sets)
    for flag, key in (("speed_min", "flutter.speed_min"), ("speed_max", "flutter.speed_max")):
        value = getattr(args, flag, None)
        if value is not None:
            sets.append(f"{key}={value!r}")
    return load_config(args.preset, args.config, sets)


def _progress(msg: str) -> None:
    print(f"[harwing] {msg}", file=sys.stderr, flush=True)


def _design(cfg) -> dict:
    return {
        "damper_positions_m": np.asarray(cfg.dampers.positions).tolist(),
        "viscous_size": np.asarray(cfg.dampers.viscous_size).tolist(),
    }


def _write(out, cfg, result, **arrays) -> None:
    from ...config import to_toml
    from ..io import write_run

    write_run(out, result, to_toml(cfg), **arrays)


def cmd_vary(args, cfg) -> dict:
    from ...services.batch import vary

    key, values = _vary_values(args)
    rep = vary(cfg, key, values, args.control, gradient=args.gradient)
    _progress(f"{len(values)} values of {key}: {sum(rep.found)} with a flutter point")
    result = {"preset": cfg.name, "key": key, "values": values.tolist(), **rep.to_dict()}
    if args.out:
        from ...config import parse_name
        from ..plots import save_vary_figure

        speeds = np.array([np.nan if v is None else v for v in rep.flutter_speed_m_s])
        unit = parse_name(key)[0].unit
        label = f"{key} ({unit})" if unit else key
        fig = save_vary_figure(args.out, label, values, speeds, title=cfg.name)
        result["figures"] = [fig.name]
        _write(args.out, cfg, result, values=values, flutter_speed_m_s=speeds)
    return result


def cmd_flutter(args) -> dict:
    from ...services.api import flutter, flutter_with_gradient
    from ...config import flat_float_keys, get_value
    from ...control import NONLINEAR_NAMES

    cfg = _load(args)
    if args.vary:
        return cmd_vary(args, cfg)
    if args.control in NONLINEAR_NAMES:
        return cli_time.flutter_nonlinear(args, cfg, _design(cfg), _write, _progress)
    if args.gradient:
        rep, grad = flutter_with_gradient(cfg, args.control)
    else:
        rep, grad = flutter(cfg, args.control), None
    result = {"preset": cfg.name, **rep.to_dict(), **_design(cfg)}
    if args.gradient:
        result["gradient"] = (
            {k: float(np.asarray(get_value(grad, k))) for k in flat_float_keys(cfg)}
            if rep.found
            else None
        )
    if args.out:
        _write(args.out, cfg, result)
    return result


def cmd_sweep(args) -> dict:
    from ...services.api import flutter, sweep
    from ..plots import save_sweep_figures

    cfg = _load(args)
    lo, hi, n = _sweep_speeds(args, cfg)
    speeds = np.linspace(lo, hi, n)
    sw = sweep(cfg, speeds, args.control, devices=args.devices)
    _progress(f"swept {n} speeds in [{lo:g}, {hi:g}] m/s on {args.devices} device(s)")
    rep = flutter(cfg, args.control, speed_min=max(lo, 1e-6), speed_max=hi)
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
        )
        result["figures"] = [p.name for p in paths]
        _write(
            args.out,
            cfg,
            result,
            speeds=np.asarray(sw.speeds),
            eigenvalues=eigs,
            frequency_hz=np.asarray(sw.frequency_hz),
            damping_ratio=np.asarray(sw.damping_ratio),
        )
    return result


def cmd_damper_loop(args) -> dict:
    return cli_time.cmd_damper_loop(args, _load, _write)


def cmd_simulate(args) -> dict:
    return cli_time.cmd_simulate(args, _load, _write, _progress)


def cmd_calibrate(args) -> dict:
    from ...services.api import calibrate
    from ...presets import CALIBRATED_STIFFNESS_FACTOR

    cfg = _load(args)
    cal = calibrate(cfg, args.target_flutter_speed)
    _progress(f"calibrated {cfg.name} to {args.target_flutter_speed} m/s")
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
        _write(args.out, cfg, result)
    return result


def cmd_reproduce(args) -> dict:
    from ..reproduce import reproduce

    return reproduce(_load(args), args.out, progress=_progress)


def cmd_benchmark(args) -> dict:
    from ..benchmark import run

    return run(quick=args.quick, progress=_progress)


COMMANDS = {
    "benchmark": cmd_benchmark,
    "flutter": cmd_flutter,
    "sweep": cmd_sweep,
    "calibrate": cmd_calibrate,
    "damper-loop": cmd_damper_loop,
    "simulate": cmd_simulate,
    "reproduce": cmd_reproduce,
}


def _human(command: str, result: dict) -> str:
    """A result for a person: the reproduction table, or one ``key: value`` per line."""
    if command == "reproduce":
        from ..reproduce import summary_text

        return summary_text(result)
    lines = []
    for k, v in result.items():
        if isinstance(v, dict):
            lines.append(f"{k}:")
            lines.extend(f"  {kk}: {vv}" for kk, vv in v.items())
        else:
            lines.append(f"{k}: {v}")
    return "\n".join(lines)


def _with_flags(message: str, args) -> str:
    """Name the flag beside each key that the user set through one."""
    for key, flag in FLAGS.items():
        dest = flag.lstrip("-").replace("-", "_")
        if getattr(args, dest, None) is None and dest != "devices":
            continue
        k = re.escape(key)
        pattern = rf"(?<![\w.-]){k}(?![\w])" if "." in key else rf"^{k}(?=[:=\[ ])"
        message = re.sub(pattern, f"{key} ({flag})", message)
    return message


def _run(args) -> dict:
    """The command, with ``--out`` checked first and written all at once: outputs go to a
    temporary sibling that replaces nothing until the command has succeeded."""
    if not getattr(args, "out", None):
        return COMMANDS[args.command](args)
    from ..io import Staged

    final = args.out
    with Staged(final) as tmp:
        args.out = str(tmp)
        try:
            result = COMMANDS[args.command](args)
        finally:
            args.out = final
    return result


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import jax

    from ...services.resources import enable_compilation_cache

    jax.config.update("jax_enable_x64", True)
    enable_compilation_cache()
    t0 = time.perf_counter()
    try:
        result = _run(args)
    except KeyboardInterrupt:
        print(f"harwing {args.command}: interrupted", file=sys.stderr)
        return 130
    except ValueError as e:
        print(f"harwing {args.command}: {_with_flags(str(e), args)}", file=sys.stderr)
        return EXIT_INVALID
    except OSError as e:
        where = f" {e.filename}" if getattr(e, "filename", None) else ""
        print(
            f"harwing {args.command}: --out: cannot write{where}: {e.strerror or e}",
            file=sys.stderr,
        )
        return EXIT_INVALID
    except ArithmeticError as e:  # FloatingPointError included
        print(f"harwing {args.command}: numerical failure: {e}", file=sys.stderr)
        return EXIT_NUMERICAL
    from ..io import jsonable

    if getattr(args, "out", None):
        _progress(f"wrote {args.out}")
    result = jsonable(result)
    if args.json:
        print(json.dumps(result))
    else:
        print(_human(args.command, result))
    _progress(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
