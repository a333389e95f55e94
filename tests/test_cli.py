"""End-to-end tests of the ``harwing`` command (docs/conventions.md §9).

Most tests call :func:`harwing_jax.edges.cli.main` in-process, so the JAX compile cache is shared
between them; runs that several tests read are module-scoped fixtures. A few real subprocess
runs check what only a fresh process can show: stdout of ``--json`` is one JSON object and
nothing else, and an invalid input gives exit code 2 with one stderr line and no traceback.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

import harwing_jax
from harwing_jax import presets
from harwing_jax.config import flat_float_keys, get_value, load_config, to_toml
from harwing_jax.services import api

from helpers import assert_invalid, assert_png, harwing, harwing_ok

FLUTTER_KEYS = {
    "flutter_speed_m_s",
    "flutter_frequency_hz",
    "divergence_speed_m_s",
    "control",
    "found",
    "reason",
    "damper_positions_m",
    "viscous_size",
}
FIGURES = ("real_part.png", "root_locus.png", "vg.png", "vf.png")


# --------------------------------------------------------------------------- shared runs


@pytest.fixture(scope="module")
def default_flutter() -> dict:
    return harwing_ok("flutter", "--json")


@pytest.fixture(scope="module")
def goland_flutter() -> dict:
    return harwing_ok("flutter", "--preset", "goland", "--json")


@pytest.fixture(scope="module")
def passive_gradient() -> dict:
    return harwing_ok("flutter", "--control", "passive", "--gradient", "--json")


@pytest.fixture(scope="module")
def passive_gradient_two_ailerons() -> dict:
    return harwing_ok(
        "flutter", "--control", "passive", "--set", "model.n_aileron=2", "--gradient", "--json"
    )


@pytest.fixture(scope="module")
def sweep_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    return out, harwing_ok("sweep", "--speeds", "5", "20", "61", "--out", str(out), "--json")


class _NoSoftWing:
    """The soft-wing stages of the report, left out (tested on their own)."""

    def join(self):
        return {"design": ({}, [], "", {}), "semi_active": ({}, [], "", {}), "seconds": 0.0}

    def stop(self):
        pass


@pytest.fixture(scope="module")
def reproduce_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    # 1 s runs keep the semi-active bisections short; the numbers of the full 8 s runs are
    # the README's, not this test's. The optimised-design stage is tested in
    # tests/test_design.py, the map stage in tests/test_stability_map.py and the semi-active
    # design in tests/test_semi_active_design.py, where their
    # compiled programs are already warm; the time-history figures are those of `simulate
    # --out` (tests/test_control_schemes.py). They are left out here to keep the suite
    # within its time.
    from harwing_jax.edges.report import reproduce
    from harwing_jax.services import runner

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(reproduce, "start_soft_wing", lambda *args: _NoSoftWing())
        mp.setattr(reproduce, "stage_maps", lambda *args: ({}, [], ""))
        mp.setattr(reproduce, "stage_time_histories", lambda *args: [])
        # 1 s runs are marginal by the rule of tests/test_stability_map.py far more often
        # than 8 s ones; its 4 s reruns would double this fixture (data/semi_active_pins.json)
        mp.setattr(runner, "MARGINAL_CHANGE", 0.0)
        return out, harwing_ok(
            "reproduce", "--set", "simulation.duration=1", "--out", str(out), "--json"
        )


# --------------------------------------------------------------------------- flutter


def test_flutter_default_preset(default_flutter):
    r = default_flutter
    assert FLUTTER_KEYS <= set(r), sorted(r)
    assert r["control"] == "none"
    assert r["found"] is True
    assert isinstance(r["reason"], str) and r["reason"]
    assert abs(r["flutter_speed_m_s"] - 12.5) < 1e-6
    assert r["flutter_frequency_hz"] > 0
    cfg = load_config()
    assert r["damper_positions_m"] == pytest.approx(np.asarray(cfg.dampers.positions).tolist())
    assert r["viscous_size"] == pytest.approx(np.asarray(cfg.dampers.viscous_size).tolist())
    assert len(r["damper_positions_m"]) == len(r["viscous_size"]) > 0


def test_flutter_goland(goland_flutter):
    assert goland_flutter["found"] is True
    assert goland_flutter["flutter_speed_m_s"] == pytest.approx(137.2, rel=0.015)
    assert goland_flutter["flutter_frequency_hz"] > 0


def test_flutter_passive_raises_flutter_speed(default_flutter, passive_gradient):
    assert passive_gradient["control"] == "passive"
    assert passive_gradient["found"] is True
    assert passive_gradient["flutter_speed_m_s"] > default_flutter["flutter_speed_m_s"] + 0.5


def _check_gradient(result: dict, cfg) -> dict:
    grad = result["gradient"]
    assert isinstance(grad, dict)
    assert list(grad) == flat_float_keys(cfg)
    for key, value in grad.items():
        assert isinstance(value, float) and math.isfinite(value), (key, value)
    return grad


def test_flutter_gradient_one_aileron_mode(passive_gradient):
    cfg = load_config()
    assert cfg.model.n_aileron == 1
    grad = _check_gradient(passive_gradient, cfg)
    n = np.shape(cfg.dampers.positions)[0]
    assert n >= 1
    # A spanwise-uniform aileron rotation: where a hinge damper sits cannot matter.
    for i in range(n):
        assert grad[f"dampers.positions[{i}]"] == 0.0
        assert grad[f"dampers.viscous_size[{i}]"] > 0  # more damping, higher flutter speed


def test_flutter_gradient_two_aileron_modes(passive_gradient_two_ailerons):
    r = passive_gradient_two_ailerons
    cfg = load_config(sets=["model.n_aileron=2"])
    grad = _check_gradient(r, cfg)
    assert grad["dampers.positions[0]"] != 0.0
    assert grad["dampers.viscous_size[0]"] > 0
    assert r["flutter_speed_m_s"] > 12.5


def test_flutter_gradient_matches_finite_difference():
    """d(flutter speed)/d(air.density), uncontrolled, against a central difference."""
    grad = harwing_ok("flutter", "--gradient", "--json")
    _check_gradient(grad, load_config())
    rho, h = float(load_config().air.density), 1e-4
    plus = harwing_ok("flutter", "--set", f"air.density={rho + h!r}", "--json")
    minus = harwing_ok("flutter", "--set", f"air.density={rho - h!r}", "--json")
    fd = (plus["flutter_speed_m_s"] - minus["flutter_speed_m_s"]) / (2 * h)
    assert fd < 0  # denser air flutters sooner
    assert grad["gradient"]["air.density"] == pytest.approx(fd, rel=1e-3)


def test_flutter_gradient_refused_for_time_domain_schemes():
    run = harwing("flutter", "--control", "clipped", "--gradient", "--json")
    assert_invalid(run, "--gradient", "clipped")


def test_flutter_none_found_below_flutter():
    r = harwing_ok("flutter", "--speed-max", "5", "--json")
    assert r["found"] is False
    assert r["flutter_speed_m_s"] is None
    assert r["flutter_frequency_hz"] is None
    assert isinstance(r["reason"], str) and r["reason"] and r["reason"] != "found"
    assert r["speed_range_m_s"] == [0.5, 5.0]


def test_flutter_gradient_null_when_not_found():
    r = harwing_ok("flutter", "--speed-max", "5", "--gradient", "--json")
    assert r["found"] is False
    assert r["gradient"] is None


def test_flutter_already_unstable():
    r = harwing_ok("flutter", "--speed-min", "13", "--speed-max", "20", "--json")
    assert r["found"] is False
    assert r["flutter_speed_m_s"] is None
    assert "already unstable" in r["reason"]


def test_flutter_config_file_then_set(tmp_path, goland_flutter):
    file = tmp_path / "goland-thin-air.toml"
    file.write_text('preset = "goland"\n\n[air]\ndensity = 1.0\n')
    thin = harwing_ok("flutter", "--config", str(file), "--json")
    assert thin["found"] is True
    # Lower density than Goland's 1.225 kg/m^3: a higher flutter speed.
    assert thin["flutter_speed_m_s"] > goland_flutter["flutter_speed_m_s"] * 1.03

    out = tmp_path / "run"
    run = harwing(
        "flutter", "--config", str(file), "--set", "air.density=1.5", "--out", str(out), "--json"
    )
    assert run.code == 0, run
    dense = run.json
    assert dense["preset"] == "goland"
    # --set wins over the file: denser than Goland's default, so below it.
    assert dense["flutter_speed_m_s"] < goland_flutter["flutter_speed_m_s"] * 0.97

    # --out: result.json is what was printed; config.toml reloads to the same config.
    assert json.loads((out / "result.json").read_text()) == dense
    reloaded = load_config(file=out / "config.toml")
    expected = load_config(file=file, sets=["air.density=1.5"])
    goland = load_config("goland")
    assert reloaded.name == "goland"
    assert float(reloaded.air.density) == 1.5
    assert to_toml(reloaded) == to_toml(expected)
    for key in flat_float_keys(expected):
        assert float(get_value(reloaded, key)) == float(get_value(expected, key)), key
        if key != "air.density":  # keys the file omits keep the base preset's value
            assert float(get_value(reloaded, key)) == float(get_value(goland, key)), key
    assert reloaded.model == expected.model


# --------------------------------------------------------------------------- sweep


def test_sweep_json(sweep_run, default_flutter):
    _, r = sweep_run
    assert {"flutter_speed_m_s", "divergence_speed_m_s", "n_speeds", "devices"} <= set(r)
    assert r["n_speeds"] == 61
    assert r["devices"] == 1
    assert r["flutter_speed_m_s"] == pytest.approx(default_flutter["flutter_speed_m_s"], abs=1e-6)
    assert r["divergence_speed_m_s"] is None


def test_sweep_out_arrays_and_figures(sweep_run):
    out, r = sweep_run
    with np.load(out / "arrays.npz") as npz:
        speeds, eigs = npz["speeds"], npz["eigenvalues"]
    assert speeds.shape == (61,)
    np.testing.assert_allclose(speeds, np.linspace(5.0, 20.0, 61))
    assert eigs.shape == (61, 48)
    assert np.iscomplexobj(eigs)
    assert np.all(np.isfinite(eigs))
    # The arrays agree with the reported flutter speed: stable below it, unstable above.
    growth = eigs.real.max(axis=1)
    v_f = r["flutter_speed_m_s"]
    assert np.all(growth[speeds < v_f - 0.3] < 0)
    assert np.all(growth[speeds > v_f + 0.3] > 0)
    for name in FIGURES:
        assert_png(out / name)
    assert json.loads((out / "result.json").read_text()) == r  # figures listed in both
    assert load_config(file=out / "config.toml").name == "hu-zhou-2007"


def test_sweep_too_many_devices():
    run = harwing("sweep", "--devices", "99", "--speeds", "5", "20", "11", "--json")
    assert run.code == 2, run
    assert run.out == "", run
    assert "--devices" in run.err_lines[-1], run
    assert "99" in run.err_lines[-1], run


def test_sweep_bad_speeds():
    assert_invalid(harwing("sweep", "--speeds", "5", "x", "10", "--json"), "--speeds")


# --------------------------------------------------------------------------- calibrate


def test_calibrate_default():
    r = harwing_ok("calibrate", "--json")
    assert r["preset"] == "hu-zhou-2007-literal"
    assert r["target_flutter_speed_m_s"] == 12.5
    assert r["stiffness_factor"] == pytest.approx(presets.CALIBRATED_STIFFNESS_FACTOR, rel=1e-9)
    assert r["flutter_speed_m_s"] == pytest.approx(12.5, rel=1e-9)
    assert r["flutter_frequency_hz"] > 0


def test_calibrate_negative_target():
    run = harwing("calibrate", "--target-flutter-speed", "-1", "--json")
    assert run.code == 2, run
    assert run.out == "", run
    assert "--target-flutter-speed" in run.err_lines[-1], run


# --------------------------------------------------------------------------- reproduce


def test_reproduce_report(reproduce_run):
    out, r = reproduce_run
    report = (out / "report.md").read_text()
    assert report.startswith("# harwing reproduce")
    table = [line for line in report.splitlines() if line.startswith("|")]
    assert table[0].startswith("| quantity |")
    assert set(table[1]) <= set("|-: ")
    assert len(table) >= 2 + 6
    rows = [[cell.strip() for cell in line.strip("|").split("|")] for line in table[2:]]
    references = [row[1] for row in rows]
    assert "12.5" in references
    assert "0.753" in references
    assert all(len(row) == len(rows[0]) for row in rows)
    # every figure embedded under a numbered caption, the paper's figure named where it has one
    figures = r["figures"]
    assert len(figures) == 4 + 4 + 2 + 2  # Fig. 3, the literal wing, V-g/V-f passive, active
    for k, name in enumerate(figures, start=1):
        assert f"![Figure {k}]({name})" in report
    assert "**Figure 1.** " in report and "the paper's Fig. 3(a)" in report
    assert "see the README" not in report


def test_reproduce_html_is_self_contained(reproduce_run):
    import base64
    import re

    out, r = reproduce_run
    page = (out / "report.html").read_text()
    images = re.findall(r'<img alt="Figure (\d+)" src="([^"]+)"', page)
    assert [int(k) for k, _ in images] == list(range(1, len(r["figures"]) + 1))
    for _, src in images:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    # nothing is fetched from outside: no remote source, stylesheet or script
    assert not re.search(r'(src|href)="(https?:)?//', page)
    assert "<table>" in page and "<figcaption>" in page


def test_reproduce_html_renders_in_a_real_browser(reproduce_run, tmp_path):
    """Headless Chromium (Debian's, which .ci/run installs) with every host unresolvable:
    every image decodes and the page is not blank."""
    import shutil

    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("chromium is not installed here (.ci/run installs it)")
    out, r = reproduce_run
    probe = (
        (out / "report.html")
        .read_text()
        .replace(
            "</body>",
            "<script>window.onload=()=>{const im=[...document.images];"
            "document.body.setAttribute('data-decoded',im.filter(i=>i.complete&&"
            "i.naturalWidth>0).length);document.body.setAttribute('data-images',im.length);"
            "document.body.setAttribute('data-height',document.body.scrollHeight)}</script></body>",
        )
    )
    page = tmp_path / "probe.html"
    page.write_text(probe)
    flags = [
        "--headless", "--no-sandbox", "--disable-gpu", "--host-resolver-rules=MAP * ~NOTFOUND",
        f"--user-data-dir={tmp_path / 'profile'}",
    ]  # fmt: skip
    dom = subprocess.run(
        [browser, *flags, "--virtual-time-budget=5000", "--dump-dom", page.as_uri()],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    import re

    found = dict(re.findall(r'data-(decoded|images|height)="(\d+)"', dom.stdout))
    assert found.get("images") == str(len(r["figures"])), (found, dom.stderr[-2000:])
    assert found["decoded"] == found["images"]
    assert int(found["height"]) > 2000  # text, tables and eight figures, not a blank page
    shot = tmp_path / "shot.png"
    subprocess.run(
        [browser, *flags, f"--screenshot={shot}", "--window-size=1200,2000", page.as_uri()],
        capture_output=True, timeout=120, check=False,
    )  # fmt: skip
    from matplotlib.image import imread

    pixels = imread(shot)
    assert pixels.std() > 0.05  # not a page of one colour


def test_reproduce_provenance(reproduce_run):
    out, r = reproduce_run
    prov = r["provenance"]
    assert prov["harwing_version"] == harwing_jax.__version__
    assert {"commit", "date_utc", "machine", "python", "jax", "run_time_s"} <= set(prov)
    assert prov["run_time_s"] > 0
    stages = prov["stage_seconds"]  # every stage in the order run, then the soft wing's
    assert list(stages)[0].startswith("uncontrolled flutter")
    assert list(stages)[-1] == "the soft-wing stages, or the wait for them"
    assert all(t >= 0 for t in stages.values())
    assert sum(stages.values()) <= prov["run_time_s"] + 0.5
    saved = json.loads((out / "results.json").read_text())
    assert saved == json.loads((out / "result.json").read_text())


def test_reproduce_json(reproduce_run):
    out, r = reproduce_run
    keys = {"preset", "uncontrolled", "literal", "calibration", "goland", "typical_section"}
    assert keys | {"table", "report", "figures"} <= set(r)
    assert r["preset"] == "hu-zhou-2007"
    assert r["report"] == "report.html"
    assert abs(r["uncontrolled"]["flutter_speed_m_s"] - 12.5) < 1e-6
    assert r["uncontrolled"]["flutter_frequency_hz"] > 0
    cal = r["calibration"]
    assert cal["stiffness_factor"] == pytest.approx(presets.CALIBRATED_STIFFNESS_FACTOR, rel=1e-9)
    assert cal["stored_factor"] == presets.CALIBRATED_STIFFNESS_FACTOR
    assert cal["flutter_speed_m_s"] == pytest.approx(12.5, rel=1e-9)
    assert r["goland"]["flutter_speed_m_s"] == pytest.approx(137.2, rel=0.015)
    assert r["typical_section"]["reduced_flutter_speed"] == pytest.approx(2.18, rel=0.02)
    # The Table 1 wing read literally is far too soft: it flutters well below 12.5 m/s.
    assert 0 < r["literal"]["flutter_speed_m_s"] < 1.0
    refs = {row["reference"] for row in r["table"]}
    assert {12.5, 0.753} <= refs
    assert json.loads((out / "result.json").read_text()) == r


def _same_report(row: dict, rep: api.FlutterReport) -> None:
    assert row["control"] == rep.control and row["found"] is rep.found is True, (row, rep)
    for key in ("flutter_speed_m_s", "flutter_frequency_hz"):
        assert row[key] == pytest.approx(getattr(rep, key), rel=1e-12), (key, row, rep)


def test_reproduce_linear_control_rows(reproduce_run):
    """The passive and active rows are the API's flutter reports of the preset: Eq. 26
    dampers, the LQG designed at the uncontrolled flutter speed, and the scheduled LQG,
    which the separation principle keeps stable over the whole range."""
    _, r = reproduce_run
    control = r["control"]
    cfg = presets.preset("hu-zhou-2007")
    u0 = api.flutter(cfg).flutter_speed_m_s
    assert u0 == pytest.approx(r["uncontrolled"]["flutter_speed_m_s"], rel=1e-12)
    _same_report(control["passive"], api.flutter(cfg, "passive"))
    fixed = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, design_speed=u0))
    _same_report(control["active_fixed_design"], api.flutter(fixed, "active"))
    scheduled = control["active_scheduled"]
    assert scheduled["control"] == "active"
    assert scheduled["found"] is False and scheduled["flutter_speed_m_s"] is None
    assert scheduled["reason"] == api.flutter(cfg, "active").reason


def test_reproduce_control_stage_without_an_uncontrolled_flutter_point(monkeypatch):
    """A configuration that does not flutter in its range has no speed to fix the active
    design at: that row is empty, the text says n/a, and nothing raises. The MR bisections
    are stubbed (they are not what is checked here)."""
    from harwing_jax.edges.report import control as reproduce
    from harwing_jax.services import timedomain

    def unfound(cfg, name):
        return timedomain.SemiActiveFlutter(name, False, "stubbed", None, None, [], [])

    monkeypatch.setattr(timedomain, "semi_active_flutter", unfound)
    cfg = load_config(sets=["flutter.speed_max=8"])
    main = api.flutter(cfg)
    assert not main.found
    results, rows = reproduce.stage_control(cfg, main, lambda msg: None)
    assert results["active_fixed_design"] is None
    fixed_row = [r for r in rows if "design fixed" in r.quantity][0]
    assert fixed_row.value is None
    assert "n/a m/s" in rows[0].reason
    assert results["passive"] == api.flutter(cfg, "passive").to_dict()


def test_reproduce_mr_rows_are_the_maps_rows_at_the_configured_amplitude():
    """The MR flutter speeds of the table are the stability map's row at the configured
    amplitude and eigenvector (the same runs; the map's boundary is checked against the
    bisection in tests/test_stability_map.py); a map without that row gives none, and the
    row is then bisected on its own."""
    from harwing_jax.edges.report import control

    cfg = load_config()
    mode = cfg.simulation.initial_mode
    m = {
        "control": "clipped",
        "initial_mode": mode,
        "amplitudes_deg": [3.0, 10.0],
        "speeds_m_s": [10.0, 14.0],
        "growth_rate_per_s": [[-1.0, 1.0], [-2.0, 2.0]],
        "boundary_m_s": [12.0, 13.0],
        "bracket_m_s": [[11.99, 12.01], [12.99, 13.01]],
        "reason": ["found", "found"],
    }
    row = control.map_row(cfg, m)
    assert row["flutter_speed_m_s"] == 13.0 and row["bracket_m_s"] == [12.99, 13.01]
    assert row["growth_rates_per_s"] == [-2.0, 2.0] and "10 deg row" in row["computed_by"]

    def changed(**sim):
        return dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation, **sim))

    assert control.map_row(changed(initial_aileron_deg=5.0), m) is None
    assert control.map_row(cfg, {**m, "initial_mode": "other"}) is None
    assert control.map_row(cfg, {**m, "boundary_m_s": [12.0, None]}) is None
    assert control.map_row(changed(initial_energy=1.0), m) is None
    assert control.map_row(cfg, None) is None


def test_reproduce_semi_active_speeds_hold_their_pins(reproduce_run):
    """The growth-rate flutter speeds of the MR schemes are those of the code before the
    time domain stood on its own programs, to the bisection tolerance."""
    import json
    import pathlib

    from harwing_jax.services.timedomain import BISECTION_TOLERANCE

    pins = json.loads(
        (pathlib.Path(__file__).parent / "data" / "semi_active_pins.json").read_text()
    )
    _, r = reproduce_run
    for name, pinned in pins["flutter_speed_m_s"].items():
        got = r["control"][name]["flutter_speed_m_s"]
        assert abs(got - pinned) <= BISECTION_TOLERANCE, (name, got, pinned)


def test_reproduce_figures(reproduce_run):
    out, r = reproduce_run
    for name in FIGURES:
        assert f"fig3/{name}" in r["figures"]
        assert_png(out / "fig3" / name)
    for control in ("passive", "active"):  # V-g and V-f of the closed loops too
        assert {f"sweep_{control}/vg.png", f"sweep_{control}/vf.png"} <= set(r["figures"])
    for rel in r["figures"]:
        assert_png(out / rel)
    with np.load(out / "arrays.npz") as npz:
        assert npz["active_eigenvalues"].shape[1] > npz["passive_eigenvalues"].shape[1]
        assert npz["eigenvalues"].shape[0] == npz["speeds"].shape[0]
        # the literal wing's figures have their arrays too
        assert npz["literal_eigenvalues"].shape[0] == npz["literal_speeds"].shape[0]
        assert npz["literal_speeds"][-1] < 1.0  # the literal wing's sweep, not the main one


# --------------------------------------------------------------------------- invalid input

BAD_TOML = "{bad_toml}"


BAD_INPUTS = [
    (["flutter", "--set", "wing.mass=-1"], ["wing.mass", "> 0"]),
    (["flutter", "--set", "wing.semispn=4"], ["wing.semispn", "did you mean wing.semispan"]),
    (["flutter", "--set", "air.density=0"], ["air.density", "> 0"]),
    (["flutter", "--set", "wing.elastic_axis=1.2"], ["wing.elastic_axis", "1.2"]),
    (["flutter", "--set", "dampers.positions=[1.0, 9.0]"], ["dampers.positions", "semispan"]),
    (["flutter", "--set", "model.n_bending=1.5"], ["model.n_bending", "integer"]),
    (["flutter", "--set", "wing.mass=nan"], ["wing.mass", "finite"]),
    (["flutter", "--set", "wing.mass=true"], ["wing.mass", "number"]),
    (["flutter", "--set", "wing.mass=abc"], ["wing.mass", "abc"]),
    (["flutter", "--set", "wings.mass=1"], ["wings.mass", "did you mean wing"]),
    (["flutter", "--set", "dampers.viscous_size=-1"], ["dampers.viscous_size", ">= 0"]),
    (["flutter", "--config", "/nonexistent.toml"], ["/nonexistent.toml"]),
    (["flutter", "--config", BAD_TOML], ["bad.toml", "not valid TOML"]),
    (["flutter", "--preset", "nosuch"], ["preset", "nosuch", "hu-zhou-2007"]),
    (["flutter", "--control", "bogus"], ["--control", "bogus"]),
    (["flutter", "--speed-max", "-3"], ["--speed-max"]),
    (["flutter", "--speed-min", "20", "--speed-max", "10"], ["--speed-max", "--speed-min"]),
    (["sweep", "--speeds", "5", "20", "1"], ["--speeds", "N"]),
    (["sweep", "--speeds", "5", "inf", "10"], ["--speeds", "MIN < MAX"]),
    (["nosuch"], ["nosuch", "flutter"]),
    ([], ["command"]),
]


@pytest.mark.parametrize(
    ("argv", "needles"), BAD_INPUTS, ids=[" ".join(a) or "no-command" for a, _ in BAD_INPUTS]
)
def test_invalid_input(argv, needles, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[wing\nmass = 1\n")
    argv = [str(bad) if a == BAD_TOML else a for a in argv]
    if argv:
        argv.append("--json")
    assert_invalid(harwing(*argv), *needles)


def test_invalid_config_file_key(tmp_path):
    file = tmp_path / "typo.toml"
    file.write_text('preset = "goland"\n[air]\ndensty = 1.0\n')
    assert_invalid(
        harwing("flutter", "--config", str(file), "--json"), "air.densty", "air.density"
    )


# --------------------------------------------------------------------------- help


@pytest.mark.parametrize(
    "command", ["flutter", "sweep", "calibrate", "reproduce", "simulate", "damper-loop"]
)
def test_subcommand_help(command):
    run = harwing(command, "--help")
    assert run.code == 0, run
    assert run.out.startswith(f"usage: harwing {command}")
    for option in ("--preset", "--config", "--set", "--json", "--out"):
        assert option in run.out, option


def test_top_level_help():
    run = harwing("--help")
    assert run.code == 0, run
    assert run.out.startswith("usage: harwing")
    for command in ("flutter", "sweep", "calibrate", "reproduce"):
        assert command in run.out


# --------------------------------------------------------------------------- subprocess


def _subprocess(tmp_path, *argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "harwing_jax.edges.cli", *argv],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_subprocess_json_stdout_is_one_object(tmp_path):
    proc = _subprocess(tmp_path, "flutter", "--json")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.endswith("}\n"), proc.stdout
    assert proc.stdout.count("\n") == 1, proc.stdout
    result = json.loads(proc.stdout)  # raises on anything besides one JSON value
    assert isinstance(result, dict)
    assert abs(result["flutter_speed_m_s"] - 12.5) < 1e-6
    assert "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []  # no --out: nothing written


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["flutter", "--set", "wing.mass=-1", "--json"], "wing.mass"),
        (["flutter", "--preset", "nosuch", "--json"], "nosuch"),
    ],
)
def test_subprocess_invalid_input(tmp_path, argv, needle):
    proc = _subprocess(tmp_path, *argv)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert needle in lines[0]


# --------------------------------------------------------------------------- former gaps
# Contract behaviour (docs/conventions.md §9: one line on stderr, exit code 2) that the CLI
# once lacked; the xfail markers went with the fix, and these tests now guard it.


@pytest.mark.parametrize(
    "argv",
    [
        ["sweep", "--devices", "99", "--speeds", "5", "20", "11", "--json"],
        ["calibrate", "--target-flutter-speed", "-1", "--json"],
    ],
)
def test_invalid_input_stderr_is_one_line(argv):
    assert len(harwing(*argv).err_lines) == 1


def test_unwritable_out_is_invalid_input(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    run = harwing("flutter", "--out", str(blocker / "sub"), "--json")
    assert run.code == 2, run
    assert len(run.err_lines) == 1, run


# --------------------------------------------------------------------------- edge options


def test_empty_out_is_invalid():
    assert_invalid(harwing("flutter", "--out", "", "--json"), "--out", "empty")


def test_second_config_is_invalid(tmp_path):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text('preset = "goland"\n')
    b.write_text("[air]\ndensity = 1.0\n")
    assert_invalid(
        harwing("flutter", "--config", str(a), "--config", str(b), "--json"), "--config", "twice"
    )


def test_reproduce_without_json_prints_the_table(reproduce_run, tmp_path):
    from harwing_jax.edges.report.table import summary_text

    _, r = reproduce_run
    text = summary_text(r)
    lines = text.splitlines()
    assert lines[0].split()[:2] == ["quantity", "paper"]
    assert "np.float64" not in text and "{" not in text
    assert len([ln for ln in lines if "%" in ln]) >= 6  # one difference per computed row
    assert any(ln.startswith("Goland wing flutter speed") for ln in lines)
