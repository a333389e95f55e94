"""The describing-function boundary of the constant-voltage MR schemes
(harwing_jax/services/describing.py): the equivalent dashpot against the damper's own
parameters, the limits in the amplitude and the fixed point. Against the time domain (where
the aileron slides, and where it sticks): tests/test_stability_map.py, on its map.
"""

import dataclasses
import math

import numpy as np
import pytest

from harwing_jax import presets
from harwing_jax.services import api
from harwing_jax.services.describing import (
    describing_boundary,
    equivalent_sizes,
    viscous_limit,
)

pytestmark = pytest.mark.usefixtures("one_blas_thread")

AMPLITUDES = [1.0, 20.0, 45.0, 80.0]


@pytest.fixture(scope="module")
def cfg():
    return presets.hu_zhou_2007()


@pytest.fixture(scope="module")
def mr_off(cfg):
    return describing_boundary(cfg, "mr-off", AMPLITUDES)


def _with_sizes(cfg, sizes):
    dampers = dataclasses.replace(cfg.dampers, viscous_size=np.asarray(sizes, dtype=float))
    return dataclasses.replace(cfg, dampers=dampers)


def test_equivalent_dashpot_is_coulomb_friction_on_the_lever_arm(cfg):
    """c_rot = r^2 c0 + 4 r F_f / (pi w a), F_f = alpha z_u, written out from the paper's
    SI parameters (not through the damper module's helpers)."""
    mr, r = cfg.mr, cfg.dampers.lever_arm
    z_u = (mr.A / (mr.gamma + mr.beta)) ** (1.0 / mr.n)
    assert z_u == pytest.approx(4.472e-3, rel=1e-3)
    assert r * mr.alpha_a * z_u == pytest.approx(0.7746, rel=1e-3)  # N m at 0 V (presets)
    a, w = math.radians(7.0), 8.0
    for control, u in (("mr-off", 0.0), ("mr-on", mr.v_max)):
        c0, alpha = mr.c0a + mr.c0b * u, mr.alpha_a + mr.alpha_b * u
        want = r**2 * c0 + 4 * r * alpha * z_u / (math.pi * w * a * np.array([1.0, 0.5]))
        got = equivalent_sizes(cfg, control, a, w, [1.0, 0.5])
        np.testing.assert_allclose(got, want, rtol=1e-12)
        assert viscous_limit(cfg, control) == pytest.approx(r**2 * c0, rel=1e-12)


def test_boundary_falls_with_amplitude_to_the_viscous_limit(cfg, mr_off):
    """As a -> inf the friction's share 4 r F_f / (pi w a) vanishes and U_DF tends to the
    passive flutter speed with the sizes r^2 c0. The friction enters only as F_f / a, so
    scaling alpha_a by 1e-9 at 10 deg is the amplitude 1e10 deg. Between the limits the
    boundary falls with a (checked at 1, 20, 45, 80 deg); it is not monotone everywhere:
    from 3 to 10 deg it rises by 0.04 m/s, because the passive flutter speed itself falls
    as the sizes grow from 0.7 to 1.6 N m s/rad (14.44 to 14.33 m/s)."""
    n = cfg.dampers.n_dampers
    limit = api.flutter(_with_sizes(cfg, np.full(n, viscous_limit(cfg, "mr-off"))), "passive")
    assert limit.flutter_speed_m_s == pytest.approx(12.832, abs=1e-3)
    weak = dataclasses.replace(cfg, mr=dataclasses.replace(cfg.mr, alpha_a=cfg.mr.alpha_a * 1e-9))
    far = describing_boundary(weak, "mr-off", [10.0])
    assert far.boundary_m_s[0] == pytest.approx(limit.flutter_speed_m_s, abs=1e-6)
    speeds = mr_off.boundary_m_s
    assert all(u is not None for u in speeds)
    assert all(hi > lo for hi, lo in zip(speeds, speeds[1:])), speeds
    assert speeds[-1] > limit.flutter_speed_m_s + 0.5  # 80 deg: still well above the limit


def test_boundary_is_a_fixed_point_of_the_passive_flutter_search(cfg, mr_off):
    """Each speed and frequency is the passive flutter point of the sizes reported, and
    those sizes are the describing function at that frequency. One aileron shape
    (model.n_aileron = 1): every station turns as the tip does, so phi = 1."""
    for a, u, f, n, sizes in zip(
        mr_off.amplitudes_deg,
        mr_off.boundary_m_s,
        mr_off.frequency_hz,
        mr_off.iterations,
        mr_off.equivalent_sizes,
        strict=True,
    ):
        point = api.flutter(_with_sizes(cfg, sizes), "passive")
        assert point.flutter_speed_m_s == pytest.approx(u, rel=1e-12)
        assert point.flutter_frequency_hz == pytest.approx(f, rel=1e-12)
        again = equivalent_sizes(cfg, "mr-off", math.radians(a), 2 * math.pi * f, [1.0, 1.0])
        np.testing.assert_allclose(sizes, again, rtol=1e-7)
        assert 1 <= n <= 12


def test_mr_on_and_no_flutter_in_range(cfg, mr_off):
    """At v_max the friction is 5.1 times the 0 V one: at 1 deg the boundary is higher,
    and at 0.5 deg the sizes (62 N m s/rad) hold the aileron so that the equivalent wing
    does not flutter up to flutter.speed_max: None, with the sizes still reported."""
    on = describing_boundary(cfg, "mr-on", [0.5, 1.0])
    assert on.boundary_m_s[0] is None and on.frequency_hz[0] is None
    assert min(on.equivalent_sizes[0]) > 50.0
    assert on.boundary_m_s[1] > mr_off.boundary_m_s[0] + 10.0


@pytest.mark.parametrize(
    ("control", "amplitudes", "match"),
    [
        ("passive", [10.0], "^control: 'passive'"),
        ("clipped", [10.0], "^control: 'clipped'"),
        ("mr-off", [0.0], "^amplitudes_deg"),
        ("mr-off", [10.0, 90.0], "^amplitudes_deg"),
        ("mr-off", [math.nan], "^amplitudes_deg"),
        ("mr-off", [], "^amplitudes_deg"),
        ("mr-off", "ten", "^amplitudes_deg"),
        ("mr-off", [[1.0]], "^amplitudes_deg"),
    ],
)
def test_invalid_requests_name_the_parameter(cfg, control, amplitudes, match):
    with pytest.raises(ValueError, match=match):
        describing_boundary(cfg, control, amplitudes)
