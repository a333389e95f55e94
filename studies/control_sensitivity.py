"""How much the controlled flutter speeds depend on what the paper does not state.

Varies, one at a time about the hu-zhou-2007 defaults: the lever arm r_D, Vmax, the LQR
weight ratio (input weight), the noise intensities (process noise), a fixed against a
scheduled design speed, and the initial amplitude (tip aileron degrees). For each it prints
the clipped-optimal, MR-at-0-V and MR-at-Vmax flutter speeds (growth rate of the
structural-energy envelope >= 0, bisected to 0.05 m/s) and the passive (Eq. 26 refitted at
12.5 m/s) and active (design fixed at 12.5 m/s) ones from eigenvalues, and draws
``control_sensitivity.png``.

    python studies/control_sensitivity.py [--duration S] [--out DIR]
"""

import argparse
import dataclasses
import pathlib

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from harwing_jax import presets  # noqa: E402
from harwing_jax.config import load_config  # noqa: E402
from harwing_jax.control.lqg import fit_viscous, lqr_gain  # noqa: E402
from harwing_jax.model import assemble  # noqa: E402
from harwing_jax.services import api, timedomain  # noqa: E402

STUDIES = {
    "dampers.lever_arm": [0.05, 0.1, 0.2, 0.5, 1.0],
    "dampers.v_max": [1.0, 2.0, 4.0, 8.0],
    "control.input_weight": [0.0064, 0.064, 0.64],
    "control.process_noise": [1e-2, 1.0, 1e2],
    "control.design_speed": [None, 12.5],
    "simulation.initial_aileron_deg": [1.0, 3.0, 10.0, 20.0],
}
SCHEMES = ("clipped", "mr-off", "mr-on")


def _with_eq26(cfg):
    """Passive dampers refitted by Eq. 26 to this configuration's LQR gain at 12.5 m/s."""
    plant = assemble(cfg.parameters, "modal")
    size = np.asarray(fit_viscous(plant, lqr_gain(plant, 12.5, cfg.parameters.control)).size)
    return dataclasses.replace(cfg, dampers=dataclasses.replace(cfg.dampers, viscous_size=size))


def _speeds(cfg):
    row = {}
    for name in SCHEMES:
        row[name] = timedomain.semi_active_flutter(cfg, name).flutter_speed_m_s
    row["passive"] = api.flutter(_with_eq26(cfg), "passive").flutter_speed_m_s
    fixed = cfg
    if cfg.control.scheduled:
        fixed = dataclasses.replace(
            cfg, control=dataclasses.replace(cfg.control, design_speed=12.5)
        )
    row["active (fixed at 12.5)"] = api.flutter(fixed, "active").flutter_speed_m_s
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=8.0, help="s per run")
    parser.add_argument("--out", default="harwing-results/sensitivity")
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    print("| key | value | " + " | ".join((*SCHEMES, "passive", "active (fixed at 12.5)")) + " |")
    print("|---|---|" + "---|" * (len(SCHEMES) + 2))
    for key, values in STUDIES.items():
        for value in values:
            sets = [f"simulation.duration={args.duration}"]
            if value is not None:
                sets.append(f"{key}={value}")
            cfg = load_config("hu-zhou-2007", sets=sets)
            row = _speeds(cfg)
            results.setdefault(key, []).append((value, row))
            cells = " | ".join("none" if v is None else f"{v:.2f}" for v in row.values())
            print(f"| {key} | {'scheduled' if value is None else value} | {cells} |", flush=True)
    fig = Figure(figsize=(11, 6.5))
    axes = fig.subplots(2, 3).ravel()
    for ax, (key, rows) in zip(axes, results.items(), strict=True):
        labels = [("scheduled" if v is None else f"{v:g}") for v, _ in rows]
        x = np.arange(len(rows))
        for scheme in rows[0][1]:
            y = [np.nan if r[scheme] is None else r[scheme] for _, r in rows]
            ax.plot(x, y, "o-", ms=3, lw=1, label=scheme)
        ax.axhline(
            api.flutter(presets.preset("hu-zhou-2007")).flutter_speed_m_s, color="0.6", lw=0.8
        )
        ax.set_xticks(x, labels)
        ax.set_title(key, fontsize=9)
        ax.set_ylabel("flutter speed (m/s)")
        ax.grid(True, lw=0.4, alpha=0.5)
    axes[0].legend(fontsize=7, frameon=False)
    fig.tight_layout()
    fig.savefig(out / "control_sensitivity.png", dpi=130)
    print(f"wrote {out / 'control_sensitivity.png'}")


if __name__ == "__main__":
    main()
