"""The report of ``harwing reproduce`` as a reader gets it: ``report.md`` with every figure
embedded under a numbered caption that says what to see and which of the paper's figures it
corresponds to, and ``report.html``, the same page self-contained (figures inlined, no
request leaves the file), plus the provenance of the run.

The sections are Markdown written by the stages; this module only lays them out, captions
the figures and converts the small Markdown subset the stages write (headings, paragraphs,
bullet lists, pipe tables, ``code`` and **bold**) to HTML.
"""

from __future__ import annotations

import base64
import dataclasses
import datetime
import html
import os
import pathlib
import platform
import re
import subprocess

__all__ = ["CAPTIONS", "Caption", "caption_of", "provenance", "write_report"]


@dataclasses.dataclass(frozen=True)
class Caption:
    text: str
    """What the figure shows and what to look at."""
    paper: str = ""
    """The paper's figure it corresponds to ("Fig. 3(a)"), or "" for one of ours."""


CAPTIONS: tuple[tuple[str, Caption], ...] = (
    (
        "fig3/real_part.png",
        Caption(
            "Real parts of the eigenvalues against airspeed, uncontrolled wing (calibrated "
            "stiffness): the flutter speed is where the first oscillatory branch crosses zero.",
            "Fig. 3(a)",
        ),
    ),
    (
        "fig3/root_locus.png",
        Caption(
            "Root locus of the uncontrolled wing over the airspeed: the flutter mode crosses "
            "into the right half-plane.",
            "Fig. 3(b)",
        ),
    ),
    (
        "fig3/vg.png",
        Caption(
            "V-g: the damping of each mode against airspeed, uncontrolled wing; flutter where a "
            "branch crosses zero."
        ),
    ),
    (
        "fig3/vf.png",
        Caption(
            "V-f: the frequency of each mode against airspeed, uncontrolled wing; the flutter "
            "frequency where the damping crosses zero."
        ),
    ),
    (
        "sweep_passive/vg.png",
        Caption(
            "V-g with the passive viscous dampers (Eq. 26 sizes): a branch crosses zero at "
            "the table's passive flutter speed, later than uncontrolled. The dampers make the "
            "aileron mode real (not drawn) over part of the range, so its oscillatory pieces "
            "are separate branches; each branch is named by the nearest structural mode."
        ),
    ),
    (
        "sweep_passive/vf.png",
        Caption("V-f with the passive viscous dampers: the mode frequencies against airspeed."),
    ),
    (
        "sweep_active/vg.png",
        Caption(
            "V-g with the active LQG, its design fixed at the uncontrolled flutter speed: "
            "the closed loop's branches, the estimator's included (named by the nearest "
            "structural mode, so a mode and its estimate can share a name); flutter where one "
            "crosses zero, at the active row's speed."
        ),
    ),
    (
        "sweep_active/vf.png",
        Caption("V-f with the active LQG, design fixed at the uncontrolled flutter speed."),
    ),
    (
        "literal/",
        Caption(
            "The same analysis with Table 1 read literally: its stiffnesses put flutter at "
            "0.28 m/s, which is why the stiffness is calibrated (comparison table)."
        ),
    ),
    (
        "time_clipped_12.5/tip_histories.png",
        Caption(
            "Tip plunge, pitch and aileron at 12.5 m/s: uncontrolled (the paper's Fig. 4) and "
            "under clipped-optimal control with the MR dampers (Fig. 6).",
            "Figs. 4 and 6",
        ),
    ),
    (
        "time_clipped_15.5/tip_histories.png",
        Caption(
            "Tip histories at 15.5 m/s, uncontrolled and under clipped-optimal control.", "Fig. 7"
        ),
    ),
    (
        "time_clipped_15.5/damper_forces.png",
        Caption(
            "Command voltage and desired and delivered damper forces under clipped-optimal "
            "control at 15.5 m/s, per damper.",
            "Fig. 8",
        ),
    ),
    (
        "time_passive_12.5/tip_histories.png",
        Caption(
            "Tip histories at 12.5 m/s with the passive viscous dampers sized by Eq. 26.", "Fig. 9"
        ),
    ),
    (
        "time_passive_15.5/tip_histories.png",
        Caption("Tip histories at 15.5 m/s with the passive viscous dampers.", "Fig. 10"),
    ),
    (
        "damper_forces.png",
        Caption(
            "Per damper, {scheme}, {speed} m/s: the delivered force, the LQG's desired "
            "force where the scheme has one (dashed; clipped to the panel where the damper "
            "cannot deliver it), and the command beneath (V for an MR damper, N m for the "
            "ideal actuator)."
        ),
    ),
    (
        "time_",
        Caption(
            "Tip histories, {scheme}, {speed} m/s, near the paper's clipped-optimal "
            "flutter speed (17.6 m/s), uncontrolled beneath; a diverged run ends where it "
            "was stopped."
        ),
    ),
    (
        "stability/stability_map.png",
        Caption(
            "Where runs stop decaying: the semi-active boundary speed against the initial tip "
            "aileron amplitude, per scheme, with the linear flutter speeds as vertical lines."
        ),
    ),
    (
        "stability/growth_",
        Caption(
            "Growth rate of the structural energy over (speed, initial amplitude), "
            "{scheme}; the boundary is where it stops being negative."
        ),
    ),
    (
        "design/optimize_history.png",
        Caption(
            "The passive design optimisation: the flutter speed and the KKT residual of every "
            "start against its steps."
        ),
    ),
    (
        "design/damper_layout.png",
        Caption(
            "The paper's layout against the optimised passive layout on the span (marker area: "
            "viscous size)."
        ),
    ),
    (
        "design/objective_map.png",
        Caption(
            "The passive flutter speed over the two damper positions, with every start's path."
        ),
    ),
    (
        "semi_active_landscape.png",
        Caption(
            "The semi-active boundary of {scheme} over the two damper positions (the "
            "landscape of the search), with every start's path to the optimised layout."
        ),
    ),
    (
        "semi_active_robustness.png",
        Caption(
            "Robust or lucky, {scheme}: the paper and the optimised layouts' boundaries at 3, "
            "10 and 20 deg and under the other initial-mode reading."
        ),
    ),
    (
        "/histories.png",
        Caption(
            "Both layouts, {scheme}, at a speed between their boundaries: the paper's "
            "does not decay, the optimised one does."
        ),
    ),
)
"""Captions by the figure's path inside the report folder: the first entry that the path
ends with (a full name) or contains (a folder or prefix) gives it; {scheme} and {speed}
are read from the path (``time_<scheme>_<speed>/``, ``growth_<scheme>.png``,
``semi_active_<scheme>/``)."""


def _fields(relative: str) -> dict[str, str]:
    from ..figures.stability import scheme_words

    run = re.search(r"time_([a-z-]+)_([0-9.]+)/", relative)
    if run:
        return {"scheme": scheme_words(run[1]), "speed": run[2]}
    one = re.search(r"growth_([a-z-]+)\.png$|semi_active_([a-z-]+)/", relative)
    return {"scheme": scheme_words(one[1] or one[2])} if one else {}


def caption_of(relative: str) -> Caption:
    found = next((c for key, c in CAPTIONS if relative.endswith(key)), None)
    found = found or next((c for key, c in CAPTIONS if key in relative), Caption(relative))
    text = found.text
    for name, value in _fields(relative).items():
        text = text.replace("{" + name + "}", value)
    return dataclasses.replace(found, text=text)


def _commit() -> str | None:
    """The checkout's commit, "+modified" where its tracked files differ from it; None
    outside a git checkout (an installed wheel)."""
    here = str(pathlib.Path(__file__).resolve().parent)

    def git(*args):
        return subprocess.run(
            ["git", "-C", here, *args], capture_output=True, text=True, timeout=5, check=False
        )

    try:
        head = git("rev-parse", "--short=12", "HEAD")
        if head.returncode != 0 or not head.stdout.strip():
            return None
        dirty = git("status", "--porcelain", "--untracked-files=no").stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+modified" if dirty else "")


def provenance(seconds: float) -> dict:
    """Which code wrote the report, when, where and how long it took."""
    import jax

    from ... import __version__

    return {
        "harwing_version": __version__,
        "commit": _commit(),
        "date_utc": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M:%S"),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.system()}",
        "python": platform.python_version(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "run_time_s": round(float(seconds), 1),
    }


def _inline(text: str) -> str:
    text = html.escape(text, quote=False)
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", text)


def _html_body(markdown: str) -> str:
    out, para, rows, items = [], [], [], []

    def flush():
        if para:
            out.append(f"<p>{_inline(' '.join(para))}</p>")
            para.clear()
        if items:
            out.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in items) + "</ul>")
            items.clear()
        if rows:
            cells = [[c.strip() for c in r.strip().strip("|").split("|")] for r in rows]
            body = [r for r in cells[1:] if not all(set(c) <= set("-: ") for c in r)]
            head = "".join(f"<th>{_inline(c)}</th>" for c in cells[0])
            trs = "".join(
                "<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in body
            )
            out.append(f"<table><thead><tr>{head}</tr></thead><tbody>{trs}</tbody></table>")
            rows.clear()

    for line in markdown.splitlines():
        if line.startswith("<figure"):
            flush()
            out.append(line)
        elif line.startswith("#"):
            flush()
            level = len(line) - len(line.lstrip("#"))
            out.append(f"<h{level}>{_inline(line[level:].strip())}</h{level}>")
        elif line.startswith("|"):
            if para or items:
                flush()
            rows.append(line)
        elif line.startswith("- "):
            if para or rows:
                flush()
            items.append(line[2:])
        elif not line.strip():
            flush()
        elif items and line.startswith("  "):
            items[-1] += " " + line.strip()
        else:
            para.append(line.strip())
    flush()
    return "\n".join(out)


_STYLE = (
    "body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em;"
    "line-height:1.45;color:#222}table{border-collapse:collapse;margin:1em 0;"
    "font-size:90%}td,th{border:1px solid #bbb;padding:.25em .5em;vertical-align:top}"
    "th{background:#eee}figure{margin:2em 0}img{max-width:100%}figcaption{font-size:92%}"
    "code{background:#f3f3f3;padding:0 .2em}"
)


def write_report(out: pathlib.Path, title: str, sections: list[str], figures, prov: dict):
    """``report.md`` and ``report.html`` in ``out``; ``figures``: their paths (inside
    ``out``), in the order the reader meets them. Returns the two paths."""
    from ..io import write_text

    out = pathlib.Path(out)
    head = [
        f"# {title}",
        "",
        f"harwing {prov['harwing_version']}"
        + (f", commit {prov['commit']}" if prov.get("commit") else "")
        + f"; {prov['date_utc']} UTC; {prov['machine']}; JAX {prov['jax']} on "
        f"{prov['backend']}; {prov['run_time_s']:.0f} s.",
        "",
    ]
    md_figs, html_figs = ["## Figures", ""], ["<h2>Figures</h2>"]
    for k, path in enumerate(figures, start=1):
        rel = str(pathlib.Path(path).relative_to(out))
        cap = caption_of(rel)
        paper = f" (the paper's {cap.paper})" if cap.paper else " (not in the paper)"
        words = f"**Figure {k}.** {cap.text}{paper} `{rel}`"
        md_figs += [f"![Figure {k}]({rel})", "", words, ""]
        data = base64.b64encode(pathlib.Path(path).read_bytes()).decode("ascii")
        html_figs.append(
            f'<figure><img alt="Figure {k}" src="data:image/png;base64,{data}">'
            f"<figcaption>{_inline(words)}</figcaption></figure>"
        )
    markdown = "\n".join(head + sections + md_figs)
    md = write_text(out / "report.md", markdown)
    page = (
        f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>'
        f"{html.escape(title)}</title><style>{_STYLE}</style></head><body>"
        + _html_body("\n".join(head + sections))
        + "\n".join(html_figs)
        + "</body></html>\n"
    )
    page_path = write_text(out / "report.html", page)
    return md, page_path
