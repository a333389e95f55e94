"""The amplitude-dependent stability boundary of the semi-active wing under both readings of
"the critical eigenvector" (simulation.initial_mode), against the describing-function
estimate for the MR dampers held at constant voltage.

For each scheme (clipped-optimal, MR at 0 V, MR at Vmax) and each reading (the eigenvector
at the uncontrolled flutter speed; that at the simulated speed) it maps the growth rate over
(speed, initial tip aileron amplitude) and narrows each amplitude's boundary to 0.05 m/s.
Writes ``table.md``, ``result.json``, ``arrays.npz`` and the figures under ``--out``.

    python studies/stability_map.py [--amplitudes 1,3,10,20] [--speeds 10 36 14] [--out DIR]
"""

import argparse
import dataclasses
import json
import pathlib
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from harwing_jax import presets  # noqa: E402
from harwing_jax.edges.figures.stability import save_stability_figures  # noqa: E402
from harwing_jax.services import api  # noqa: E402
from harwing_jax.services.describing import describing_boundary  # noqa: E402
from harwing_jax.services.stability_map import stability_map  # noqa: E402

SCHEMES = ("clipped", "mr-off", "mr-on")
MODES = ("at-flutter-speed", "at-speed")


def _cell(b) -> str:
    return "none in range" if b is None else f"{b:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--amplitudes", default="1,3,10,20")
    parser.add_argument("--speeds", nargs=3, type=float, default=[10.0, 36.0, 14])
    parser.add_argument("--out", default="studies/out/stability_map")
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    amplitudes = [float(a) for a in args.amplitudes.split(",")]
    lo, hi, n = args.speeds
    speeds = np.linspace(lo, hi, int(n))
    base = presets.hu_zhou_2007()
    linear = {k: api.flutter(base, k).flutter_speed_m_s for k in ("none", "passive")}

    described = {s: describing_boundary(base, s, amplitudes) for s in ("mr-off", "mr-on")}
    estimates = {
        f"{s}, describing function": (d.boundary_m_s, amplitudes) for s, d in described.items()
    }
    maps, arrays = {}, {"speeds_m_s": speeds, "amplitudes_deg": np.asarray(amplitudes)}
    for mode in MODES:
        cfg = dataclasses.replace(
            base, simulation=dataclasses.replace(base.simulation, initial_mode=mode)
        )
        for name in SCHEMES:
            t = time.perf_counter()
            m = stability_map(cfg, name, speeds, amplitudes, progress=print)
            print(f"{mode} {name}: {m.boundary_m_s} in {time.perf_counter() - t:.0f} s")
            maps[(mode, name)] = m
            key = f"{mode}_{name}".replace("-", "_")
            arrays[f"growth_{key}"] = np.asarray(m.growth_rate_per_s)
            arrays[f"energy_{key}"] = np.asarray(m.initial_energy_j)
        save_stability_figures(
            out / mode,
            [dataclasses.asdict(maps[(mode, s)]) for s in SCHEMES],
            linear,
            estimates=estimates,
            title=f"hu-zhou-2007, eigenvector {mode}",
        )

    lines = [
        "Boundary speed (m/s): the lowest speed whose run does not decay, per initial tip "
        "aileron amplitude.",
        "",
        "| scheme | eigenvector | " + " | ".join(f"{a:g} deg" for a in amplitudes) + " |",
        "|---|---|" + "---|" * len(amplitudes),
    ]
    for name in SCHEMES:
        for mode in MODES:
            cells = " | ".join(_cell(b) for b in maps[(mode, name)].boundary_m_s)
            lines.append(f"| {name} | {mode} | {cells} |")
        if name in described:
            cells = " | ".join(_cell(b) for b in described[name].boundary_m_s)
            lines.append(f"| {name} | describing function | {cells} |")
    lines += ["", f"Linear: none {linear['none']:.4f} m/s, passive {linear['passive']:.4f} m/s."]
    text = "\n".join(lines) + "\n"
    (out / "table.md").write_text(text)
    print(text)
    result = {
        "speeds_m_s": speeds.tolist(),
        "amplitudes_deg": amplitudes,
        "linear_flutter_m_s": linear,
        "maps": [m.to_dict() for m in maps.values()],
        "describing_function": {k: dataclasses.asdict(v) for k, v in described.items()},
    }
    (out / "result.json").write_text(json.dumps(result, indent=1, default=float))
    np.savez(out / "arrays.npz", **arrays)


if __name__ == "__main__":
    main()
