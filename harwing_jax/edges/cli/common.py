"""What every ``harwing`` command shares: the parser's options, loading the configuration,
progress, writing ``--out``, naming flags in messages, and the exit codes.

Exit codes: 0 success; 2 invalid input (one line on stderr naming the key; an ``--out``
refused by its rule or unwritable included); 3 numerical failure; 130 interrupted (SIGINT);
143 terminated (SIGTERM: ``main`` raises it as an interrupt, so ``--out`` is left as it was
and no staging folder remains, then exits 128 + 15). :func:`exit_code` is the one place an
exception becomes one (143 is ``main``'s, since a KeyboardInterrupt does not say which
signal raised it).

``--out DIR`` is replaced as a whole (:class:`..io.Staged`): DIR must be absent, an empty
directory, or a directory harwing wrote before (it holds ``.harwing-out``); anything else is
refused before any computation, since replacing it would delete files harwing did not write.
"""

from __future__ import annotations

import argparse
import os
import re
import sys

import numpy as np

__all__ = [
    "EXIT_INTERRUPTED",
    "EXIT_INVALID",
    "EXIT_NUMERICAL",
    "EXPECTED_ERRORS",
    "FLAGS",
    "process_seconds",
    "MAX_CPU_DEVICES",
    "Once",
    "Parser",
    "add_common",
    "add_parallel",
    "add_range",
    "check_environment",
    "design",
    "exit_code",
    "load",
    "out_dir",
    "progress",
    "with_flags",
    "write",
]

EXIT_INVALID = 2
EXIT_NUMERICAL = 3
EXIT_INTERRUPTED = 130

# Keys or argument names in library messages, and the flags that set them.
FLAGS = {
    "flutter.speed_min": "--speed-min",
    "flutter.speed_max": "--speed-max",
    "devices": "--devices",
    "coordinator": "--coordinator",
    "num_processes": "--num-processes",
    "process_id": "--process-id",
    "target_speed": ("--target-flutter-speed", "--target-speed"),
    "amplitude": "--amplitude",
    "frequency": "--frequency",
    "voltage": "--voltage",
    "cycles": "--cycles",
    "speed": "--speed",
    "speeds": "--speeds",
    "config": "--config",
    "simulation.duration": "--duration",
    "sets": "--set",
    "out": "--out",
    "objective": "--objective",
    "variables": "--variables",
    "budget": "--budget",
    "starts": "--starts",
    "steps": "--steps",
    "method": "--method",
    "amplitudes": "--amplitudes",
    "energies": "--energies",
}
"""A dotted key is named wherever it appears; an argument name (no dot: ``speed``, ``out``)
only where a message starts with it, since the same word also occurs in prose. Where two
commands set one name by different flags, the flag of the command that ran is named."""


class Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own exit code 2 is ours too; keep one line
        self.exit(EXIT_INVALID, f"{self.prog}: {message}\n")


class Once(argparse.Action):
    """An option that may be given once: a second value would silently replace the first."""

    def __call__(self, parser, namespace, values, option_string=None):
        if getattr(namespace, self.dest) is not None:
            parser.error(f"{option_string} given twice; give it once")
        setattr(namespace, self.dest, values)


def out_dir(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("must name a directory, got an empty string")
    return text


def add_common(p: argparse.ArgumentParser, default_preset: str = "hu-zhou-2007") -> None:
    p.add_argument(
        "--preset", default=default_preset, help=f"base preset (default {default_preset})"
    )
    p.add_argument(
        "--config",
        metavar="FILE.toml",
        action=Once,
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
    from ..io import OUT_RULE

    p.add_argument(
        "--out",
        metavar="DIR",
        type=out_dir,
        help="write figures, arrays.npz, result.json and the resolved config.toml into DIR; "
        + OUT_RULE.replace("%", "%%"),
    )


def add_parallel(p: argparse.ArgumentParser, what: str) -> None:
    """``--devices`` and the flags of a run over several processes (or hosts)."""
    p.add_argument(
        "--devices",
        type=int,
        default=1,
        help=f"split the {what} over N devices of this process (on the CPU, JAX shows one "
        "device unless JAX_NUM_CPU_DEVICES=N is set; default 1)",
    )
    p.add_argument(
        "--coordinator",
        metavar="HOST:PORT",
        help="several processes: process 0's address (or HARWING_COORDINATOR); with "
        "--num-processes and --process-id, every process takes its share of the members; "
        "each waits at most HARWING_JOIN_TIMEOUT_S seconds (default 120) for the others to "
        "join, then exits 2; a partner silent for HARWING_HEARTBEAT_TIMEOUT_S seconds "
        "(default 30) mid-run ends the others with exit 3",
    )
    p.add_argument(
        "--num-processes", type=int, help="several processes: how many (HARWING_NUM_PROCESSES)"
    )
    p.add_argument(
        "--process-id", type=int, help="several processes: this one's, from 0 (HARWING_PROCESS_ID)"
    )


MAX_CPU_DEVICES = 1024
"""The most CPU devices the environment may ask JAX for. Each costs memory and start-up
time when JAX starts its CPU backend, more than in proportion (measured against one
device: 1024 devices 0.12 GB and 0.4 s more, 4096 devices 0.42 GB and 4.8 s more, 100000
still starting after 170 s at 6.4 GB), and CPU devices share the same cores, so more
devices than cores split a batch without speeding it up."""

_DEVICE_COUNT_FLAG = re.compile(
    r"(?:^|\s)--?xla_force_host_platform_device_count(?:=(\S*))?(?=\s|$)"
)


def _device_count(name: str, text: str) -> None:
    if not (text.isdigit() and text.isascii() and 1 <= int(text) <= MAX_CPU_DEVICES):
        raise ValueError(
            f"{name} = {text[:40]!r} is invalid: must be an integer in [1, "
            f"{MAX_CPU_DEVICES}] (CPU devices of this process), written in digits"
        )


def check_environment() -> None:
    """ValueError naming the first variable of the environment the command reads whose
    value is invalid, and its allowed values. Called before anything imports JAX, which
    reads JAX_NUM_CPU_DEVICES at its import (a traceback for ``abc``) and XLA_FLAGS' device
    count when its backend starts (a traceback for 0, a crash for 100000). The variables of
    a run over several processes (HARWING_COORDINATOR, HARWING_NUM_PROCESSES,
    HARWING_PROCESS_ID) are checked together where they are read
    (:func:`...services.sharding.initialize`), and HARWING_CACHE_DIR may be any path: a
    cache folder that cannot be made leaves caching off."""
    from ...budget import memory_limit

    env = os.environ
    if "JAX_NUM_CPU_DEVICES" in env:  # empty too: JAX refuses ""
        _device_count("JAX_NUM_CPU_DEVICES", env["JAX_NUM_CPU_DEVICES"])
    for match in _DEVICE_COUNT_FLAG.finditer(env.get("XLA_FLAGS", "")):
        _device_count("XLA_FLAGS: --xla_force_host_platform_device_count", match[1] or "")
    no_cache = env.get("HARWING_NO_CACHE", "")
    if no_cache not in ("", "0", "1"):
        raise ValueError(
            f"HARWING_NO_CACHE = {no_cache[:40]!r} is invalid: must be 1 (no compilation "
            "cache) or 0 (the cache on, as when it is unset)"
        )
    memory_limit()  # HARWING_MEMORY_LIMIT_GB: its own message


def add_range(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--speed-min", type=float, help="lowest searched speed, m/s (flutter.speed_min)"
    )
    p.add_argument(
        "--speed-max", type=float, help="highest searched speed, m/s (flutter.speed_max)"
    )


def load(args):
    """The validated Config of the command line; --speed-min/--speed-max become
    flutter.speed_min/speed_max, so config.toml records the range that ran."""
    from ...config import load_config

    sets = list(args.sets)
    for flag, key in (("speed_min", "flutter.speed_min"), ("speed_max", "flutter.speed_max")):
        value = getattr(args, flag, None)
        if value is not None:
            sets.append(f"{key}={value!r}")
    return load_config(args.preset, args.config, sets)


def process_seconds() -> float | None:
    """Seconds since this process started (Linux: its start in /proc/self/stat against the
    time since boot), so that "done in" counts the interpreter and the imports too; None
    where the system does not say."""
    try:
        with open("/proc/self/stat") as f:
            # the command name (field 2) may hold spaces; the fields after it do not
            fields = f.read().rsplit(")", 1)[1].split()
        start = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22, clock ticks
        with open("/proc/uptime") as f:
            return max(float(f.read().split()[0]) - start, 0.0)
    except (OSError, ValueError, IndexError):
        return None


def progress(msg: str) -> None:
    print(f"[harwing] {msg}", file=sys.stderr, flush=True)


def design(cfg) -> dict:
    return {
        "damper_positions_m": np.asarray(cfg.dampers.positions).tolist(),
        "viscous_size": np.asarray(cfg.dampers.viscous_size).tolist(),
    }


def write(out, cfg, result, **arrays) -> None:
    from ...config import to_toml
    from ..io import write_run

    write_run(out, result, to_toml(cfg), **arrays)


def with_flags(message: str, args) -> str:
    """Name the flag beside each key that the user set through one."""
    for key, flags in FLAGS.items():
        for flag in (flags,) if isinstance(flags, str) else flags:
            dest = flag.lstrip("-").replace("-", "_")
            if getattr(args, dest, None) is None and dest != "devices":
                continue
            k = re.escape(key)
            pattern = rf"(?<![\w.-]){k}(?![\w])" if "." in key else rf"^{k}(?=[:=\[ ])"
            message = re.sub(pattern, f"{key} ({flag})", message)
            break
    return message


EXPECTED_ERRORS = (KeyboardInterrupt, ValueError, OSError, ArithmeticError)
"""What a command may raise and exit on with one line; anything else is a bug and keeps its
traceback."""


def exit_code(error: BaseException) -> int:
    """The exit code of a command that raised ``error``, one of :data:`EXPECTED_ERRORS`."""
    if isinstance(error, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    if isinstance(error, ArithmeticError):  # FloatingPointError, NumericalFailure included
        return EXIT_NUMERICAL
    return EXIT_INVALID  # invalid input (ValueError), or an unwritable --out (OSError)
