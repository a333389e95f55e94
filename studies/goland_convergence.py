"""Goland wing: flutter speed and frequency against the number of modes and strips.

python studies/goland_convergence.py
"""

import dataclasses

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from harwing_jax import presets  # noqa: E402
from harwing_jax.services import api  # noqa: E402

PUBLISHED = (137.2, 70.7)  # m/s, rad/s (Goland 1945)


def main():
    base = presets.goland()
    print(
        "| n_bending | n_torsion | n_strips | U_F (m/s) | vs 137.2 | omega_F (rad/s) | vs 70.7 |"
    )
    print("|---|---|---|---|---|---|---|")
    for nh, na, ns in ((1, 1, 10), (2, 2, 20), (3, 2, 20), (4, 3, 30), (6, 5, 50), (8, 6, 80)):
        cfg = dataclasses.replace(
            base, model=dataclasses.replace(base.model, n_bending=nh, n_torsion=na, n_strips=ns)
        )
        rep = api.flutter(cfg)
        w = 2 * np.pi * rep.flutter_frequency_hz
        print(
            f"| {nh} | {na} | {ns} | {rep.flutter_speed_m_s:.3f} | "
            f"{100 * (rep.flutter_speed_m_s / PUBLISHED[0] - 1):+.2f} % | {w:.3f} | "
            f"{100 * (w / PUBLISHED[1] - 1):+.2f} % |"
        )


if __name__ == "__main__":
    main()
