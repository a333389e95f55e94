"""Where the hinge dampers go and how large they are (issue 14, item 5).

On the hu-zhou-2007 wing with a flexible aileron (``model.n_aileron = 3``; with the paper's
single aileron shape the positions cannot matter) and the passive viscous dampers:

1. the optimal positions and size split against the paper's layout (l/3 and l, the Eq. 26
   sizes, same total), over ``wing.aileron_stiffness`` from the calibrated value down to the
   stiffness where the aileron twist mode meets the flutter frequency. That stiffness is
   found, not assumed: the in-vacuo frequency of the lowest flexible aileron-family mode
   (the structure's modal frequencies) against the passive flutter frequency of the paper's
   layout, the sign change of their log-ratio located by Brent's method in log stiffness,
   and checked against the tracked low-speed eigenvalue of that mode. On this wing the sign
   change is a jump, not a zero: the twist mode veers with the first bending mode right at
   the flutter frequency, and the aileron-dominated partner of the pair jumps across it
   where the two exchange character (the JSON and results.md give both sides);
2. the least total damper size with no flutter below a target speed (problem (b)), for a few
   targets on the soft-aileron wing (``wing.aileron_stiffness = 14``);
3. the normalised sensitivities p/U_f dU_f/dp of every float parameter at the paper's design,
   from the exact (implicit) gradient.

Writes ``results.json`` (every number), ``results.md`` (the tables) and the figures
``stiffness_sweep.png``, ``min_budget.png`` and ``sensitivity.png`` to ``--out``.

    python studies/damper_placement.py [--out DIR] [--starts K] [--steps N] [--points M]
"""

import argparse
import math
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from scipy.optimize import brentq  # noqa: E402

import harwing_jax as hw  # noqa: E402
from harwing_jax.config import flat_float_keys, get_value  # noqa: E402
from harwing_jax.edges.io import write_figure, write_json, write_text  # noqa: E402
from harwing_jax.model import structural_model  # noqa: E402
from harwing_jax.services.design import optimize  # noqa: E402

PRESET = "hu-zhou-2007"
BASE_SETS = ("model.n_aileron=3",)
SOFT_STIFFNESS = 14.0
"""The soft-aileron wing of issue 14, where positions move the flutter speed most."""
TOP_TARGET = 20.0
AILERON = 2
"""The aileron family in ``StructuralModel.families``."""


_BAR_OPEN = False


def _log(msg):
    global _BAR_OPEN
    print(("\n" if _BAR_OPEN else "") + msg, file=sys.stderr, flush=True)
    _BAR_OPEN = False


def _bar(prefix):
    """optimize's progress lines: redrawn in place on a terminal, one per line in a log."""

    def show(msg):
        global _BAR_OPEN
        if sys.stderr.isatty():
            print(f"\r\033[K{prefix}{msg}", end="", file=sys.stderr, flush=True)
            _BAR_OPEN = True
        else:
            _log(prefix + msg)

    return show


def _config(stiffness=None):
    sets = list(BASE_SETS)
    if stiffness is not None:
        sets.append(f"wing.aileron_stiffness={float(stiffness)!r}")
    return hw.load_config(PRESET, sets=sets)


def _modes(cfg):
    """In-vacuo frequencies (Hz) and the family holding most of each mode's kinetic energy."""
    s = structural_model(cfg.parameters.wing, cfg.parameters.model)
    return np.asarray(s.frequencies) / (2 * np.pi), np.asarray(s.families)


def _twist_hz(cfg):
    """In-vacuo frequency of the lowest flexible aileron-dominated mode (psi_0 = 1 is rigid
    without a hinge spring, so the first flexible one is the spanwise twist of the aileron).
    Where the twist mode veers with another mode (torsion at about 5e3-2e4 N m^2 near 30 Hz,
    the first bending mode near the flutter frequency) the label follows whichever partner
    holds more aileron energy, so this frequency jumps there."""
    f, fam = _modes(cfg)
    return float(np.min(f[(fam == AILERON) & (f > 0)]))


def _flutter_hz(cfg):
    rep = hw.flutter(cfg, "passive")
    if not rep.found:
        k = cfg.wing.aileron_stiffness
        raise RuntimeError(f"no passive flutter point at aileron stiffness {k}: {rep.reason}")
    return rep.flutter_frequency_hz


def _frequencies(k):
    cfg = _config(k)
    f, fam = _modes(cfg)
    return {
        "stiffness": float(k),
        "twist_in_vacuo_hz": _twist_hz(cfg),
        "flutter_frequency_hz": _flutter_hz(cfg),
        "modes_hz": f.tolist(),
        "families": fam.tolist(),
    }


def find_meeting_stiffness(k_cal):
    """The aileron stiffness where the twist mode's in-vacuo frequency reaches the paper
    layout's passive flutter frequency (a zero of their log-ratio, or the jump across it
    where the twist mode veers), with every evaluation kept for the figure."""
    evals = []

    def gap(log_k):
        e = _frequencies(math.exp(log_k))
        evals.append(e)
        return math.log(e["twist_in_vacuo_hz"] / e["flutter_frequency_hz"])

    hi = math.log(k_cal)
    if gap(hi) <= 0:
        raise RuntimeError("the twist mode is already below the flutter frequency at k_cal")
    # The twist frequency goes roughly as sqrt(k), so a factor 4 per step is about a factor
    # 2 in frequency: the bracket closes in a few steps without overshooting far.
    lo = hi - math.log(4.0)
    while gap(lo) > 0:
        lo -= math.log(4.0)
        if lo < math.log(k_cal) - 40:
            raise RuntimeError("no stiffness brings the twist mode down to flutter")
    k = math.exp(brentq(gap, lo, lo + math.log(4.0), xtol=1e-6, rtol=1e-10))
    cfg = _config(k)
    ft, ff = _twist_hz(cfg), _flutter_hz(cfg)
    # Brent's method closes on a jump as readily as on a zero: tell them apart by the
    # twist frequency just either side.
    below, above = (_twist_hz(_config(k * (1 + s * 1e-4))) for s in (-1, 1))
    f, fam = _modes(cfg)
    jump = abs(math.log(above / below)) > 1e-2
    # Cross-check on the aeroelastic system: the tracked branch whose frequency at the
    # lowest speed of the search range is nearest the in-vacuo twist frequency.
    u0 = float(cfg.flutter.speed_min)
    sw = hw.sweep(cfg, np.array([u0, 2 * u0]), "none")
    f_low = np.asarray(sw.frequency_hz)[0]
    low = float(f_low[np.argmin(np.abs(f_low - ft))])
    return {
        "stiffness": k,
        "frequency_map": [_frequencies(kk) for kk in np.geomspace(k_cal, k / 3, 40)],
        "twist_in_vacuo_hz": ft,
        "flutter_frequency_hz": ff,
        "kind": "jump (veering)" if jump else "crossing",
        "twist_just_below_hz": below,
        "twist_just_above_hz": above,
        "modes_hz": f.tolist(),
        "families": fam.tolist(),
        "twist_at_low_speed_hz": low,
        "low_speed_m_s": u0,
        "evaluations": sorted(evals, key=lambda e: e["stiffness"]),
    }


def _inboard_first(design):
    """(positions, sizes) of a DesignResult, inboard damper first: the dampers are alike,
    so their numbering carries nothing and sorting keeps the curves over stiffness whole."""
    order = np.argsort(design.damper_positions_m, kind="stable")
    return (
        np.asarray(design.damper_positions_m)[order].tolist(),
        np.asarray(design.viscous_size)[order].tolist(),
    )


def _starts_at_best(rep, rtol=1e-3):
    best = rep.optimized.flutter_speed_m_s
    return sum(
        s.best.flutter_speed_m_s is not None and s.best.flutter_speed_m_s >= best * (1 - rtol)
        for s in rep.starts
    )


def _design_row(rep):
    ini, opt = rep.initial, rep.optimized
    positions, sizes = _inboard_first(opt)
    gain = (
        None
        if ini.flutter_speed_m_s is None or opt.flutter_speed_m_s is None
        else opt.flutter_speed_m_s - ini.flutter_speed_m_s
    )
    return {
        "paper_flutter_speed_m_s": ini.flutter_speed_m_s,
        "paper_positions_m": ini.damper_positions_m,
        "paper_viscous_size": ini.viscous_size,
        "optimized_positions_m": positions,
        "optimized_viscous_size": sizes,
        "optimized_flutter_speed_m_s": opt.flutter_speed_m_s,
        "optimized_reason": opt.flutter_reason,
        "gain_m_s": gain,
        "gain_percent": None if gain is None else 100 * gain / ini.flutter_speed_m_s,
        "starts_within_0.1_percent_of_best": _starts_at_best(rep),
        "budget": rep.budget,
        "converged": rep.converged,
        "steps": rep.steps,
        "starts": [
            {
                "kind": s.kind,
                "start": s.start,
                "flutter_speed_m_s": s.best.flutter_speed_m_s,
                "positions_m": s.best.damper_positions_m,
                "viscous_size": s.best.viscous_size,
                "steps": s.steps,
                "stopped": s.status.message,
            }
            for s in rep.starts
        ],
    }


def stiffness_sweep(k_cal, k_meet, points, starts, steps):
    rows = []
    for k in np.geomspace(k_cal, k_meet, points):
        cfg = _config(k)
        t = time.perf_counter()
        rep = optimize(
            cfg,
            objective="flutter-speed",
            variables=("positions", "viscous_size"),
            starts=starts,
            steps=steps,
            progress=_bar(f"k = {k:.4g}: "),
        )
        row = {
            "stiffness": float(k),
            "twist_in_vacuo_hz": _twist_hz(cfg),
            "paper_flutter_frequency_hz": _flutter_hz(cfg),
            **_design_row(rep),
            "wall_s": time.perf_counter() - t,
        }
        rows.append(row)
        _log(
            f"k = {k:.4g} N m^2: paper {row['paper_flutter_speed_m_s']:.4f} m/s, optimised "
            f"{row['optimized_flutter_speed_m_s']:.4f} m/s at "
            f"{np.round(row['optimized_positions_m'], 3).tolist()} m, sizes "
            f"{np.round(row['optimized_viscous_size'], 3).tolist()} ({row['wall_s']:.1f} s)"
        )
    return rows


def min_budget(targets, starts, steps):
    cfg = _config(SOFT_STIFFNESS)
    rows = []
    for u in targets:
        t = time.perf_counter()
        rep = optimize(
            cfg,
            objective="flutter-speed",
            variables=("positions", "viscous_size"),
            target_speed=float(u),
            starts=starts,
            steps=steps,
            progress=_bar(f"target {u:.3f} m/s: "),
        )
        opt = rep.optimized
        positions, sizes = _inboard_first(opt)
        rows.append(
            {
                "target_speed_m_s": float(u),
                "least_total_size": rep.budget,
                "viscous_size": sizes,
                "positions_m": positions,
                "starts_within_0.1_percent_of_best": _starts_at_best(rep),
                "verified_flutter_speed_m_s": opt.flutter_speed_m_s,
                "reason": opt.flutter_reason,
                "converged": rep.converged,
                "budget_trials": rep.budget_trials,
                "wall_s": time.perf_counter() - t,
            }
        )
        _log(
            f"target {u:.3f} m/s: least total {rep.budget:.4f} N m s/rad, verified "
            f"{opt.flutter_speed_m_s} m/s ({rows[-1]['wall_s']:.1f} s)"
        )
    return rows


def sensitivities():
    cfg = _config()
    speed, grad = hw.flutter_speed_gradient(cfg, "passive")
    speed = float(speed)
    rows = []
    for key in flat_float_keys(cfg):
        p = float(np.asarray(get_value(cfg, key)))
        g = float(np.asarray(get_value(grad, key)))
        rows.append({"key": key, "value": p, "gradient": g, "normalised": p / speed * g})
    rows.sort(key=lambda r: -abs(r["normalised"]))
    return {"flutter_speed_m_s": speed, "rows": rows, "finite_difference_check": _fd(cfg, rows)}


def _set_text(cfg, key, value):
    """A --set string for ``key`` (an element of an array key sets the whole array)."""
    if "[" not in key:
        return f"{key}={value!r}"
    name, index = key[:-1].split("[")
    v = np.array(get_value(cfg, name), float)
    v[int(index)] = value
    return f"{name}=[{', '.join(repr(float(x)) for x in v)}]"


def _fd(cfg, rows, count=3, rel=1e-6):
    """Finite differences of the largest entries, so that the chart is not taken on trust
    alone: central, or forward where the configuration refuses the backward step (the tip
    damper beyond a shortened semispan) rather than checking a different design."""

    def speed(r, delta):
        sets = [*BASE_SETS, _set_text(cfg, r["key"], r["value"] + delta)]
        return hw.flutter(hw.load_config(PRESET, sets=sets), "passive").flutter_speed_m_s

    checks = []
    for r in rows:
        if len(checks) == count or r["value"] == 0:
            break
        h = rel * abs(r["value"])
        plus = speed(r, h)
        try:
            fd, kind = (plus - speed(r, -h)) / (2 * h), "central"
        except ValueError:
            fd, kind = (plus - speed(r, 0.0)) / h, "forward"
        checks.append(
            {
                "key": r["key"],
                "kind": kind,
                "step": h,
                "gradient": r["gradient"],
                "difference": fd,
                "relative_error": abs(fd - r["gradient"]) / max(abs(r["gradient"]), 1e-300),
            }
        )
    return checks


# ------------------------------------------------------------------------------ figures


def _name(j, n):
    return ("inboard damper", "outboard damper")[j] if n == 2 else f"damper {j + 1} from the root"


def sweep_figure(meet, rows, semispan):
    k = np.array([r["stiffness"] for r in rows])
    fig = Figure(figsize=(11, 7.5), layout="constrained")
    ax = fig.subplots(2, 2)
    a = ax[0, 0]
    a.semilogx(k, [r["paper_flutter_speed_m_s"] for r in rows], "o-", label="paper layout")
    a.semilogx(k, [r["optimized_flutter_speed_m_s"] for r in rows], "s-", label="optimised")
    a.set_ylabel("passive flutter speed (m/s)")
    a.legend(frameon=False, fontsize=8)
    a = ax[0, 1]
    pos = np.array([r["optimized_positions_m"] for r in rows]) / semispan
    for j in range(pos.shape[1]):
        a.semilogx(k, pos[:, j], "o-", label=_name(j, pos.shape[1]))
    for y in np.asarray(rows[0]["paper_positions_m"]) / semispan:
        a.axhline(y, color="0.6", lw=0.8, ls="--")
    a.set_ylabel("optimised position y/l (dashed: paper)")
    a.set_ylim(-0.05, 1.05)
    a.legend(frameon=False, fontsize=8)
    a = ax[1, 0]
    size = np.array([r["optimized_viscous_size"] for r in rows])
    for j in range(size.shape[1]):
        a.semilogx(k, size[:, j], "o-", label=_name(j, pos.shape[1]))
    a.axhline(rows[0]["paper_viscous_size"][0], color="0.6", lw=0.8, ls="--")
    a.set_ylabel("optimised size (N m s/rad; dashed: Eq. 26)")
    a.legend(frameon=False, fontsize=8)
    a = ax[1, 1]
    ev = meet["frequency_map"]
    ks = np.array([e["stiffness"] for e in ev])
    f = np.array([e["modes_hz"] for e in ev])
    fam = np.array([e["families"] for e in ev])
    for family, (name, colour) in enumerate(
        (("bending", "tab:green"), ("torsion", "tab:purple"), ("aileron", "tab:orange"))
    ):
        kk, ff = np.broadcast_to(ks[:, None], f.shape)[fam == family], f[fam == family]
        a.loglog(kk[ff > 0], ff[ff > 0], ".", color=colour, ms=4, label=f"{name} (in vacuo)")
    a.loglog(
        ks, [e["flutter_frequency_hz"] for e in ev], "k-", lw=1, label="flutter (paper layout)"
    )
    a.axvline(meet["stiffness"], color="0.4", lw=0.8, ls=":")
    a.plot([meet["stiffness"]], [meet["twist_in_vacuo_hz"]], "kx", ms=7)
    a.set_ylabel("frequency (Hz)")
    a.legend(frameon=False, fontsize=8)
    for a in ax.ravel():
        a.set_xlabel("wing.aileron_stiffness (N m^2)")
        a.grid(True, lw=0.4, alpha=0.5)
    fig.suptitle(f"{PRESET}, n_aileron = 3: optimised damper layout against stiffness")
    return fig


def budget_figure(rows, paper_total):
    fig = Figure(figsize=(6.4, 4.0), layout="constrained")
    a = fig.subplots()
    x = np.arange(len(rows))
    bottom = np.zeros(len(rows))
    sizes = np.array([r["viscous_size"] for r in rows])
    for j in range(sizes.shape[1]):
        a.bar(x, sizes[:, j], bottom=bottom, label=_name(j, sizes.shape[1]))
        bottom += sizes[:, j]
    for i, r in enumerate(rows):
        # A damper sized zero sits anywhere: its station says nothing.
        carrying = np.asarray(r["viscous_size"]) > 1e-3 * r["least_total_size"]
        where = ", ".join(f"{p:.2f}" for p in np.asarray(r["positions_m"])[carrying])
        a.annotate(f"y = {where} m", (i, bottom[i]), ha="center", va="bottom", fontsize=7)
    a.axhline(paper_total, color="0.4", lw=0.8, ls="--", label="paper total (Eq. 26)")
    a.set_xticks(x, [f"{r['target_speed_m_s']:.2f}" for r in rows])
    a.set_xlabel("target speed (m/s): no flutter below it")
    a.set_ylabel("least total size (N m s/rad)")
    a.set_title(f"wing.aileron_stiffness = {SOFT_STIFFNESS:g}, n_aileron = 3", fontsize=9)
    a.legend(frameon=False, fontsize=8)
    return fig


def sensitivity_figure(sens):
    rows = sens["rows"]
    fig = Figure(figsize=(6.4, 0.25 * len(rows) + 1.2), layout="constrained")
    a = fig.subplots()
    y = np.arange(len(rows))[::-1]
    v = np.array([r["normalised"] for r in rows])
    a.barh(y, v, color=np.where(v >= 0, "tab:blue", "tab:red"))
    for yi, vi in zip(y, v, strict=True):
        a.annotate(
            f"{vi:+.2g}",
            (vi, yi),
            xytext=(3 if vi >= 0 else -3, 0),
            textcoords="offset points",
            ha="left" if vi >= 0 else "right",
            va="center",
            fontsize=6,
        )
    a.margins(x=0.15)
    a.set_yticks(y, [r["key"] for r in rows], fontsize=7)
    a.axvline(0, color="0.3", lw=0.6)
    a.set_xlabel("p / U_f  dU_f/dp")
    a.set_title(f"passive, n_aileron = 3, U_f = {sens['flutter_speed_m_s']:.3f} m/s", fontsize=9)
    a.grid(True, axis="x", lw=0.4, alpha=0.5)
    return fig


# ------------------------------------------------------------------------------ tables


def _f(v, fmt=".4f"):
    return "none" if v is None else format(v, fmt)


def _vec(v, fmt=".3f"):
    return "[" + ", ".join(format(x, fmt) for x in v) + "]"


def markdown(result):
    m = result["meeting_stiffness"]
    if m["kind"] == "crossing":
        how = f"crosses it ({m['twist_in_vacuo_hz']:.4f} Hz)"
    else:
        how = (
            f"jumps across it, from {m['twist_just_below_hz']:.4f} Hz just below to "
            f"{m['twist_just_above_hz']:.4f} Hz just above: there the twist mode veers with "
            "the first bending mode and the two exchange character"
        )
    lines = [
        "# Damper placement (n_aileron = 3, passive viscous dampers)",
        "",
        f"The aileron twist mode (lowest flexible aileron-dominated mode in vacuo) meets the "
        f"paper layout's passive flutter frequency ({m['flutter_frequency_hz']:.4f} Hz) at "
        f"wing.aileron_stiffness = {m['stiffness']:.4g} N m^2: it {how}. In-vacuo modes there "
        f"(Hz): {_vec(m['modes_hz'], '.3f')}. The nearest branch of the uncontrolled wing at "
        f"{m['low_speed_m_s']:g} m/s: {m['twist_at_low_speed_hz']:.4f} Hz.",
        "",
        "## Optimal layout against aileron stiffness (same total size as the paper)",
        "",
        "Positions and sizes inboard damper first; twist: the lowest flexible aileron-family "
        "mode in vacuo; starts: how many of the starts ended within 0.1 % of the best.",
        "",
        "| k_beta (N m^2) | twist (Hz) | paper U_f (m/s) | positions (m) | sizes (N m s/rad) "
        "| optimised U_f (m/s) | gain (m/s) | gain (%) | starts |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["stiffness_sweep"]:
        lines.append(
            f"| {r['stiffness']:.4g} | {r['twist_in_vacuo_hz']:.3f} "
            f"| {_f(r['paper_flutter_speed_m_s'])} | {_vec(r['optimized_positions_m'])} "
            f"| {_vec(r['optimized_viscous_size'])} | {_f(r['optimized_flutter_speed_m_s'])} "
            f"| {_f(r['gain_m_s'], '+.4f')} | {_f(r['gain_percent'], '+.2f')} "
            f"| {r['starts_within_0.1_percent_of_best']}/{len(r['starts'])} |"
        )
    lines += [
        "",
        f"## Least total size for no flutter below a target (k_beta = {SOFT_STIFFNESS:g})",
        "",
        f"Paper layout: U_f = {_f(result['soft_paper_flutter_speed_m_s'])} m/s with total "
        f"{result['paper_total_size']:.4f} N m s/rad.",
        "",
        "| target (m/s) | least total size | split (N m s/rad) | positions (m) "
        "| verified U_f (m/s) | budgets tried |",
        "|---|---|---|---|---|---|",
    ]
    for r in result["min_budget"]:
        lines.append(
            f"| {r['target_speed_m_s']:.3f} | {r['least_total_size']:.4f} "
            f"| {_vec(r['viscous_size'])} | {_vec(r['positions_m'])} "
            f"| {_f(r['verified_flutter_speed_m_s'])} | {len(r['budget_trials'])} |"
        )
    s = result["sensitivity"]
    lines += [
        "",
        f"## Sensitivities at the paper design (U_f = {s['flutter_speed_m_s']:.4f} m/s)",
        "",
        "| key | value | dU_f/dp | p/U_f dU_f/dp |",
        "|---|---|---|---|",
    ]
    for r in s["rows"]:
        lines.append(
            f"| {r['key']} | {r['value']:.6g} | {r['gradient']:.6g} | {r['normalised']:+.4g} |"
        )
    lines.append("")
    for c in s["finite_difference_check"]:
        lines.append(
            f"- {c['key']}: exact {c['gradient']:.8g}, {c['kind']} difference "
            f"{c['difference']:.8g} (step {c['step']:.3g}, relative error "
            f"{c['relative_error']:.1e})"
        )
    lines += [
        "",
        "p/U_f dU_f/dp of wing.elastic_axis and wing.hinge depends on their origin (semichords "
        "aft of mid-chord); a parameter at 0 has no normalised value.",
        "",
        f"Wall time {result['wall_s']:.1f} s; {result['starts']} starts, {result['steps']} "
        "steps per optimisation.",
        "",
    ]
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="studies/out/damper_placement")
    parser.add_argument("--starts", type=int, default=8, help="starts per optimisation")
    parser.add_argument("--steps", type=int, default=100, help="most steps per start")
    parser.add_argument("--points", type=int, default=6, help="stiffness values")
    parser.add_argument("--targets", type=int, default=3, help="target speeds of problem (b)")
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    t0 = time.perf_counter()

    k_cal = float(hw.load_config(PRESET).wing.aileron_stiffness)
    _log(f"calibrated wing.aileron_stiffness = {k_cal:.6g} N m^2")
    meet = find_meeting_stiffness(k_cal)
    _log(
        f"twist mode meets flutter at k = {meet['stiffness']:.6g} N m^2 "
        f"({meet['twist_in_vacuo_hz']:.4f} Hz)"
    )
    sweep_rows = stiffness_sweep(k_cal, meet["stiffness"], args.points, args.starts, args.steps)

    soft = hw.flutter(_config(SOFT_STIFFNESS), "passive").flutter_speed_m_s
    targets = np.linspace(soft, TOP_TARGET, args.targets + 1)[1:]
    budget_rows = min_budget(targets, args.starts, args.steps)

    sens = sensitivities()
    cfg = _config()
    result = {
        "preset": PRESET,
        "sets": list(BASE_SETS),
        "control": "passive",
        "calibrated_aileron_stiffness": k_cal,
        "paper_total_size": float(np.sum(cfg.dampers.viscous_size)),
        "soft_aileron_stiffness": SOFT_STIFFNESS,
        "soft_paper_flutter_speed_m_s": soft,
        "meeting_stiffness": meet,
        "stiffness_sweep": sweep_rows,
        "min_budget": budget_rows,
        "sensitivity": sens,
        "starts": args.starts,
        "steps": args.steps,
        "wall_s": time.perf_counter() - t0,
        "figures": ["stiffness_sweep.png", "min_budget.png", "sensitivity.png"],
    }
    semispan = float(cfg.wing.semispan)
    write_figure(out / "stiffness_sweep.png", sweep_figure(meet, sweep_rows, semispan))
    write_figure(out / "min_budget.png", budget_figure(budget_rows, result["paper_total_size"]))
    write_figure(out / "sensitivity.png", sensitivity_figure(sens))
    write_json(out / "results.json", result)
    write_text(out / "results.md", markdown(result))
    print(markdown(result))
    _log(f"wrote {out} in {result['wall_s']:.1f} s")


if __name__ == "__main__":
    main()
