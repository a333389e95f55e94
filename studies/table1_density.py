"""How the calibrated flutter frequency depends on the air density the paper leaves unstated.

For each density the Table 1 wing is recalibrated to 12.5 m/s and its flutter frequency is
compared with the paper's 0.753 Hz.

    python studies/table1_density.py
"""

import dataclasses

import jax

jax.config.update("jax_enable_x64", True)

from harwing_jax import params, presets  # noqa: E402
from harwing_jax.services import calibration  # noqa: E402


def main():
    literal = presets.hu_zhou_2007_literal()
    print("| density (kg/m^3) | F | f_F (Hz) | vs 0.753 Hz |")
    print("|---|---|---|---|")
    for rho in (1.0, 1.1, 1.15, 1.2, 1.225, 1.3):
        cfg = dataclasses.replace(literal, air=params.Air(density=rho))
        cal = calibration.calibrate(cfg, 12.5)
        f = cal.flutter_frequency_hz
        print(f"| {rho} | {cal.factor:.2f} | {f:.4f} | {100 * (f / 0.753 - 1):+.2f} % |")


if __name__ == "__main__":
    main()
