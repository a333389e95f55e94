"""The long jobs of ``harwing``: ``reproduce`` (the paper's figures and the comparison
table) and ``benchmark`` (timings against the NumPy/SciPy baseline)."""

from __future__ import annotations

from .common import add_common, load, progress

__all__ = ["COMMANDS", "add_parsers"]


def add_parsers(sub) -> None:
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
        description="Recomputes every number of the report and writes into --out (default "
        "harwing-results): report.html (self-contained, every figure embedded under a "
        "numbered caption naming the paper's figure), report.md, results.json (every "
        "number, with the version, commit, date, machine and run time; also as "
        "result.json), config.toml, arrays.npz, and the figures in fig3/, literal/, "
        "time_*/, stability/, design/, semi_active_*/; prints the comparison table. The "
        "full run takes about 11 minutes and 3.6 GB on 2 cores, --quick about 2.5 minutes and "
        "2.8 GB (a first run, which also compiles; the soft-wing sections run in a second "
        "process alongside, HARWING_REPORT_PROCESSES=1 keeps them in one).",
    )
    add_common(p)
    p.add_argument(
        "--quick", action="store_true", help="the same report on smaller grids and searches"
    )
    p.set_defaults(out="harwing-results")


def cmd_reproduce(args) -> dict:
    from ..report.reproduce import reproduce

    return reproduce(load(args), args.out, progress=progress, quick=args.quick)


def cmd_benchmark(args) -> dict:
    from ..benchmark import run

    return run(quick=args.quick, progress=progress)


COMMANDS = {"benchmark": cmd_benchmark, "reproduce": cmd_reproduce}
