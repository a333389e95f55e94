"""``harwing stability-map``: growth rates over (speed, initial amplitude) and the boundary
curve of each scheme."""

from __future__ import annotations

import dataclasses

import numpy as np

from .common import add_common, design, load, progress, write
from .ranges import MAP_POINTS, map_speeds

__all__ = ["COMMANDS", "add_parsers", "cmd_stability_map"]

DEFAULT_AMPLITUDES = "1,3,10,20"
"""deg: the sizes of the README's sensitivity table, the paper's 10 among them."""


def add_parsers(sub, scheme_names) -> None:
    p = sub.add_parser(
        "stability-map",
        help="growth rate over (speed, initial amplitude) and the boundary of each scheme",
        description="Runs the closed loop from the critical eigenvector "
        "(simulation.initial_mode) scaled to each initial amplitude (or energy) at each "
        "speed, all runs of a scheme batched, and narrows per amplitude the lowest speed "
        "whose run does not decay to 0.05 m/s (docs/conventions.md §8). JSON: speeds_m_s, "
        "amplitudes_deg (or energies_j), growth_rate_per_s (one row per amplitude), "
        "boundary_m_s (per amplitude, null if none in range), outcome (per amplitude: found, "
        "stable everywhere, unstable everywhere, unstable at the lowest speed or failed), "
        "initial_energy_j; a map whose every run failed exits 3; the first "
        "scheme's map at the top level, every scheme's under maps. --out adds "
        "stability_map.png (the boundaries; the linear none and passive as vertical lines), "
        "growth_<scheme>.png and arrays.npz.",
    )
    add_common(p)
    p.add_argument(
        "--control",
        required=True,
        help="a scheme, or several separated by commas (any of " + ", ".join(scheme_names) + ")",
    )
    p.add_argument(
        "--speeds",
        nargs=3,
        metavar=("MIN", "MAX", "N"),
        help=f"speed grid, m/s, N from 2 to {MAP_POINTS} (default: 0.8 to 2.8 times the "
        "uncontrolled flutter speed, 13 speeds)",
    )
    sizes = p.add_mutually_exclusive_group()
    sizes.add_argument(
        "--amplitudes",
        default=None,
        help="initial tip aileron amplitudes, deg, comma-separated "
        f"(default {DEFAULT_AMPLITUDES})",
    )
    sizes.add_argument(
        "--energies", default=None, help="initial structural energies, J, comma-separated"
    )


def _controls(text: str, names) -> list[str]:
    if not str(text).strip():
        raise ValueError("--control: name at least one scheme")
    controls = _items("--control", text)
    for c in controls:
        if c not in names:
            raise ValueError(f"--control: unknown scheme {c!r}; allowed: {', '.join(names)}")
    if len(set(controls)) != len(controls):
        raise ValueError("--control: a scheme is named twice")
    return controls


def _items(flag: str, text: str) -> list[str]:
    """The comma-separated items of ``flag``; an empty one is refused, not skipped (an empty
    list would run the default sizes, and "1,,3" is likely a typo)."""
    from ...rules import quoted

    items = [x.strip() for x in str(text).split(",")]
    if not any(items):
        raise ValueError(f"{flag}: the list is empty; give values separated by commas")
    if not all(items):
        raise ValueError(
            f"{flag}: {quoted(text)} has an empty item; give values separated by commas"
        )
    return items


def _numbers(flag: str, text: str) -> list[float]:
    items = _items(flag, text)
    try:
        return [float(x) for x in items]
    except ValueError:
        raise ValueError(f"{flag}: expected numbers separated by commas, got {text!r}") from None


def _shown(boundary, outcome) -> str:
    """A row's boundary in the summary: its speed, or why it has none."""
    return f"{boundary:.2f}" if boundary is not None else outcome


def cmd_stability_map(args) -> dict:
    from ...control import SCHEME_NAMES
    from ...services.initial_condition import initial_condition, reference_speed
    from ...services.stability_map import check_sizes, linear_flutter_speeds, stability_map

    cfg = load(args)
    controls = _controls(args.control, SCHEME_NAMES)
    by = "energy" if args.energies is not None else "aileron"
    flag = "--energies" if by == "energy" else "--amplitudes"
    if by == "energy":
        text = args.energies
    else:  # only an absent flag takes the default: an empty one is refused
        text = DEFAULT_AMPLITUDES if args.amplitudes is None else args.amplitudes
    sizes = check_sizes(_numbers(flag, text), by).tolist()
    grid = None if args.speeds is None else map_speeds(args)  # before any search
    reference, _ = reference_speed(cfg)
    if grid is None:
        speeds = np.linspace(0.8 * reference, 2.8 * reference, 13)
    else:
        speeds = np.linspace(*grid)
    maps = [stability_map(cfg, c, speeds, sizes, by=by, progress=progress) for c in controls]
    linear = linear_flutter_speeds(cfg)
    first = maps[0].to_dict()
    result = {
        "preset": cfg.name,
        **first,
        "initial_condition": initial_condition(cfg, reference).eigenvector(),
        "criterion": "boundary_m_s: the lowest speed whose run does not decay (its "
        "structural-energy envelope does not fall and it has not come to rest), to 0.05 m/s; "
        "docs/conventions.md §8",
        "linear_flutter_m_s": linear,
        "maps": [m.to_dict() for m in maps],
        **design(cfg),
    }
    for m in maps:
        shown = ", ".join(
            f"{s:g}: {_shown(b, o)}"
            for s, b, o in zip(m.sizes, m.boundary_m_s, m.outcome, strict=True)
        )
        progress(f"{m.control} boundary (m/s) per {'deg' if by == 'aileron' else 'J'}: {shown}")
    if args.out:
        from ..figures.stability import save_stability_figures

        figures = save_stability_figures(
            args.out, [dataclasses.asdict(m) for m in maps], linear, title=cfg.name
        )
        result["figures"] = [f.name for f in figures]
        arrays = {"speeds_m_s": speeds, "sizes": np.asarray(sizes)}
        for m in maps:
            key = m.control.replace("-", "_")
            arrays[f"growth_rate_per_s_{key}"] = np.asarray(m.growth_rate_per_s)
            arrays[f"boundary_m_s_{key}"] = np.array(
                [np.nan if b is None else b for b in m.boundary_m_s]
            )
            arrays[f"initial_energy_j_{key}"] = np.asarray(m.initial_energy_j)
        write(args.out, cfg, result, **arrays)
    return result


COMMANDS = {"stability-map": cmd_stability_map}
