"""What a command prints for a person (without ``--json``): tables where the result is a
table (a ``--vary`` grid, a stability map per scheme, a semi-active design), ``key: value``
lines otherwise, long lists summarised. The JSON (``--json``, ``result.json``) stays
complete; this is only the reading of it."""

from __future__ import annotations

__all__ = ["human", "table"]

LIST_SHOWN = 8
"""Lists longer than this are shown by their length and ends in the key: value lines."""


def table(head: list[str], rows: list[list[str]], left=(0,)) -> str:
    """Columns aligned: those in ``left`` (words) to the left, the rest (numbers) right."""
    widths = [max(len(r[i]) for r in (head, *rows)) for i in range(len(head))]

    def line(r):
        cells = (
            c.ljust(w) if i in left else c.rjust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        )
        return "  ".join(cells).rstrip()

    return "\n".join([line(head), "  ".join("-" * w for w in widths), *map(line, rows)])


def _num(v, digits: int = 6) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def _value(v) -> str:
    if isinstance(v, list) and len(v) > LIST_SHOWN:
        return f"[{len(v)} values: {_num(v[0])} ... {_num(v[-1])}]"
    if isinstance(v, float):
        return _num(v, 10)
    return str(v)


def _lines(result: dict, skip=()) -> list[str]:
    lines = []
    for k, v in result.items():
        if k in skip:
            continue
        if isinstance(v, dict):
            lines.append(f"{k}:")
            lines.extend(f"  {kk}: {_value(vv)}" for kk, vv in v.items())
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            lines.append(f"{k}: {len(v)} entries (see --json)")
        else:
            lines.append(f"{k}: {_value(v)}")
    return lines


def _vary(result: dict) -> str:
    keys = result.get("keys") or [result["key"]]
    if "keys" in result:
        import itertools

        columns = [result["values"][k] for k in keys]
        members = list(itertools.product(*columns))
    else:
        members = [(v,) for v in result["values"]]
    head = [*keys, "flutter (m/s)", "frequency (Hz)", "divergence (m/s)", "status"]
    rows = [
        [*(_num(x) for x in member), _num(u), _num(f), _num(d), reason]
        for member, u, f, d, reason in zip(
            members, result["flutter_speed_m_s"], result["flutter_frequency_hz"],
            result["divergence_speed_m_s"], result["reason"], strict=True,
        )
    ]  # fmt: skip
    meta = [f"preset: {result['preset']}", f"control: {result['control']}"]
    return "\n".join([*meta, "", table(head, rows, left=(len(head) - 1,))])


def _maps(result: dict) -> str:
    out = [f"preset: {result['preset']}", f"initial condition: {result['initial_condition']}"]
    linear = result.get("linear_flutter_m_s") or {}
    if linear:
        out.append(
            "linear flutter (m/s): "
            + ", ".join(f"{k} {_num(v, 5)}" for k, v in linear.items() if v is not None)
        )
    for m in result["maps"]:
        by_angle = "amplitudes_deg" in m
        sizes = m["amplitudes_deg"] if by_angle else m["energies_j"]
        head = ["initial " + ("aileron (deg)" if by_angle else "energy (J)"), "boundary (m/s)",
                "outcome"]  # fmt: skip
        rows = [
            [_num(s), "-" if b is None else f"{b:.2f}", reason]
            for s, b, reason in zip(sizes, m["boundary_m_s"], m["reason"], strict=True)
        ]
        out += ["", f"{m['control']} ({m['runs']} runs)", table(head, rows, left=(2,))]
    return "\n".join(out)


def _semi_active(result: dict) -> str:
    rob = result["robustness"]
    unit = result["initial_size"]["unit"]
    head = ["layout", "positions (m)", "lever arm (m)"]
    head += [f"{s:g} {unit}" for s in rob["sizes"]] + [rob["other_initial_mode"]]
    rows = []
    for which in ("paper", "optimized"):
        d = result[which]
        cells = [
            f"{b:.2f}" if b is not None else o
            for b, o in zip(rob["boundary_m_s"][which], rob["outcome"][which], strict=True)
        ]
        other = rob["other_mode_boundary_m_s"][which]
        rows.append([
            which, ", ".join(f"{p:.3f}" for p in d["damper_positions_m"]),
            f"{d['lever_arm_m']:.3f}", *cells,
            f"{other:.2f}" if other is not None else rob["other_mode_outcome"][which],
        ])  # fmt: skip
    return "\n".join(
        [
            f"preset: {result['preset']}",
            f"{result['control']} boundary (m/s), initial mode {rob['initial_mode']}:",
            table(head, rows, left=(0, 1)),
            "",
            f"verdict: {rob.get('verdict', '-')}",
            f"verified by its own bisection: {_num(result['verified'])}",
            f"{result['layouts_evaluated']} layouts, {result['runs']} runs, "
            f"{result['wall_time_s']:.0f} s",
        ]
    )


def human(command: str, result: dict) -> str:
    """The result of ``command`` for a person."""
    if command == "reproduce":
        from ..report.table import summary_text

        return summary_text(result)
    if command == "flutter" and ("key" in result or "keys" in result):
        return _vary(result)
    if command == "stability-map" and result.get("maps"):
        return _maps(result)
    if command == "optimize" and result.get("objective") == "semi-active-speed":
        return _semi_active(result)
    return "\n".join(_lines(result))
