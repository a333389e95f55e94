"""Fig. 3 of Hu & Zhou (2007): real parts against speed and root locus, plus V-g and V-f,
for the calibrated wing and for Table 1 read literally.

    python studies/fig3_stability.py [OUT_DIR]
"""

import sys

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from harwing_jax import presets  # noqa: E402
from harwing_jax.edges.figures.sweeps import save_sweep_figures  # noqa: E402
from harwing_jax.services import api  # noqa: E402
from harwing_jax.services.sweep import sweep  # noqa: E402


def main(out="studies/out/fig3"):
    for cfg, speeds in (
        (presets.hu_zhou_2007(), np.linspace(0.5, 30.0, 300)),
        (presets.hu_zhou_2007_literal(), np.linspace(0.01, 1.0, 300)),
    ):
        rep = api.flutter(cfg)
        sw = sweep(cfg, speeds)
        paths = save_sweep_figures(
            f"{out}/{cfg.name}",
            np.asarray(sw.speeds),
            np.asarray(sw.eigenvalues),
            flutter_speed=rep.flutter_speed_m_s,
            title=cfg.name,
        )
        print(
            f"{cfg.name}: U_F = {rep.flutter_speed_m_s:.6f} m/s, "
            f"f_F = {rep.flutter_frequency_hz:.6f} Hz -> {paths[0].parent}"
        )


if __name__ == "__main__":
    main(*sys.argv[1:])
