"""The comparison table of ``harwing reproduce``: its rows, as Markdown for the report and
as aligned text for the terminal."""

from __future__ import annotations

import dataclasses

__all__ = ["Row", "fmt", "summary_text", "table_lines"]


@dataclasses.dataclass(frozen=True)
class Row:
    quantity: str
    reference: float
    value: float | None
    reason: str

    @property
    def difference_percent(self) -> float | None:
        if self.value is None:
            return None
        return 100.0 * (self.value - self.reference) / self.reference


def fmt(v, digits=4):
    if v is None:
        return "n/a"
    return f"{v:.{digits}g}" if abs(v) < 1e4 else f"{v:.6g}"


def table_lines(rows: list[Row]) -> list[str]:
    lines = [
        "| quantity | paper / benchmark | this code | difference | reason |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        d = r.difference_percent
        diff = "n/a" if d is None else f"{d:+.2f} %"
        lines.append(
            f"| {r.quantity} | {fmt(r.reference)} | {fmt(r.value, 6)} | {diff} | {r.reason} |"
        )
    return lines


def summary_text(result: dict) -> str:
    """The comparison table of a :func:`reproduce` result as aligned plain text."""
    head = ("quantity", "paper", "this code", "difference")
    body = [
        (
            row["quantity"],
            fmt(row["reference"]),
            fmt(row["value"], 6),
            "n/a" if row["difference_percent"] is None else f"{row['difference_percent']:+.2f} %",
        )
        for row in result["table"]
    ]
    widths = [max(len(r[i]) for r in (head, *body)) for i in range(4)]

    def line(r):
        return "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        )

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(head), rule, *map(line, body), "", f"report: {result['report']}"])
