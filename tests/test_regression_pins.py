"""Behaviour pins across refactors: every preset's flutter speed, frequency, divergence speed
and flutter-speed gradient, as the code of the commit named in the data file computed them.

These are this model's own numbers (the published benchmarks are checked elsewhere); they
exist so that a reshaping of the code that should not change behaviour provably does not.

Speeds and frequencies are compared at 1e-12. Gradients were identical to 1e-12 through the
architecture change. The new flutter search (Newton on the tracked branch instead of a fixed
bisection, scale-robust structural modes, the modal lag states) moves the crossing by ~1e-14,
and the implicit gradient is only as accurate as the SVD null vectors behind it: on Goland
the paper's strip lag states and the modal ones give gradients 3.6e-9 apart, both within
the noise of a Richardson central difference. Goland's gradients therefore compare at 1e-8;
every other case stayed within 1.4e-13 (or the absolute term for zero-by-symmetry entries)
and keeps 1e-9 (the finite-difference checks in test_flutter.py hold them to 1e-5
independently).
"""

import json
import pathlib

import numpy as np
import pytest

from harwing_jax import presets
from harwing_jax.config import flat_float_keys, get_value
from harwing_jax.services.api import flutter, flutter_speed_gradient

from helpers import with_dampers, with_model, with_wing

PINS = json.loads((pathlib.Path(__file__).parent / "data" / "regression_pins.json").read_text())
RTOL = 1e-12
GRADIENT_RTOL = 1e-9
GRADIENT_RTOL_BY_PRESET = {"goland": 1e-8}
"""Goland's gradient moved by 3.68e-9 (relative) with the modal lag states and the new
search: the SVD null vectors behind the implicit gradient are only that accurate there. The
other presets moved by at most 1.4e-13 and keep GRADIENT_RTOL."""


PIN_VISCOUS_SIZE = 5.0
"""dampers.viscous_size of the pinned commit (then the preset's placeholder; since issue 7
the preset holds the Eq. 26 fit). The pinned configurations keep it, so that a change of
default does not pass for a change of behaviour."""


def _hu_zhou_2007():
    c = presets.hu_zhou_2007()
    return with_dampers(c, c.dampers.positions, np.full(c.dampers.n_dampers, PIN_VISCOUS_SIZE))


def _flexible_aileron():
    return with_wing(with_model(_hu_zhou_2007(), n_aileron=2), hinge_stiffness=50.0)


CONFIGS = {
    "hu-zhou-2007": _hu_zhou_2007,
    "hu-zhou-2007-literal": presets.hu_zhou_2007_literal,
    "goland": presets.goland,
    "typical-section": presets.typical_section,
    "flexible-aileron": _flexible_aileron,
}


def _close(value, pinned, rtol=RTOL, atol=0.0):
    if pinned is None:
        return value is None
    return value is not None and abs(value - pinned) <= rtol * abs(pinned) + atol


@pytest.mark.parametrize("case", sorted(PINS["cases"]))
def test_pinned_flutter_point_and_gradient(case):
    name, control = case.split("/")
    pin = PINS["cases"][case]
    cfg = CONFIGS[name]()
    rep = flutter(cfg, control)
    assert rep.found == pin["found"]
    for key in ("flutter_speed_m_s", "flutter_frequency_hz", "divergence_speed_m_s"):
        assert _close(getattr(rep, key), pin[key]), (key, getattr(rep, key), pin[key])
    if not pin["found"]:
        return
    _, grad = flutter_speed_gradient(cfg, control)
    keys = flat_float_keys(cfg)
    assert sorted(keys) == sorted(pin["gradient"])
    scale = max(abs(v) for v in pin["gradient"].values())
    rtol = GRADIENT_RTOL_BY_PRESET.get(name, GRADIENT_RTOL)
    for key in keys:
        value = float(np.asarray(get_value(grad, key)))
        # Zero-by-symmetry entries are roundoff: compare them against the largest entry.
        assert _close(value, pin["gradient"][key], rtol, 1e-13 * scale), (key, value)
