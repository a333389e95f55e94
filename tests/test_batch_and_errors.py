"""Batched flutter studies, the modal lag states they run on, and the command line's error
paths (issue 6): every failure is one line with exit 2 (invalid input), 3 (numerical) or
130 (interrupted), and a failed command leaves ``--out`` as it was."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from harwing_jax import presets
from harwing_jax.edges import cli
from harwing_jax.edges.io import Staged
from harwing_jax.model import assemble
from harwing_jax.services import api
from harwing_jax.services.batch import flutter_batch, vary, with_value

from helpers import assert_invalid, assert_png, harwing, harwing_ok

# --------------------------------------------------------------------------- modal lag


@pytest.fixture(scope="module")
def two_lag_forms():
    cfg = presets.preset("hu-zhou-2007")
    p = cfg.parameters
    return assemble(p, lag="strips"), assemble(p, lag="modal")


@pytest.mark.parametrize("U", [0.7, 6.0, 12.5, 30.0])
def test_modal_lag_has_the_strip_eigenvalues_that_can_cross(two_lag_forms, U):
    """The modal form keeps every eigenvalue of the strip form except the silent lag poles
    -U p_k / b, which never cross; the rest agree to round-off (numpy as the reference)."""
    strips, modal = two_lag_forms
    full = np.linalg.eigvals(np.asarray(strips.state_matrix(U)))
    small = np.linalg.eigvals(np.asarray(modal.state_matrix(U)))
    assert small.shape[0] < full.shape[0]
    scale = np.abs(full).max()
    unused = list(full)
    for lam in sorted(small, key=abs):  # pair each with its nearest unused strip eigenvalue
        j = int(np.argmin([abs(mu - lam) for mu in unused]))
        assert abs(unused[j] - lam) < 1e-9 * max(abs(lam), 1e-3 * scale), lam
        unused.pop(j)
    unmatched = np.array(unused)
    assert all(abs(lam.imag) < 1e-9 * abs(lam) and lam.real < 0 for lam in unmatched)


def test_modal_lag_same_frequency_response(two_lag_forms):
    """Same input-output map from hinge moments to the generalised displacements."""
    strips, modal = two_lag_forms
    U = 10.0

    def response(plant, w):
        A = np.asarray(plant.state_matrix(U))
        B = np.asarray(plant.inputs)
        H = np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B)
        return H[plant.q]

    for w in (0.5, 5.0, 40.0):
        a, b = response(strips, w), response(modal, w)
        assert np.allclose(a, b, rtol=1e-9, atol=1e-12 * np.abs(a).max()), w


# --------------------------------------------------------------------------- batch API


@pytest.fixture(scope="module")
def mass_study():
    cfg = presets.preset("hu-zhou-2007")
    values = np.array([0.7, 1.0, 1.3]) * float(cfg.wing.torsion_stiffness)
    return cfg, values, vary(cfg, "wing.torsion_stiffness", values, gradient=True)


def test_batch_matches_single_calls(mass_study):
    cfg, values, rep = mass_study
    for i, v in enumerate(values):
        one = api.flutter(with_value(cfg, "wing.torsion_stiffness", float(v)))
        assert rep.found[i] == one.found
        assert math.isclose(rep.flutter_speed_m_s[i], one.flutter_speed_m_s, rel_tol=1e-10)
    _, grad = api.flutter_with_gradient(
        with_value(cfg, "wing.torsion_stiffness", float(values[1]))
    )
    assert math.isclose(
        rep.gradient["wing.torsion_stiffness"][1], float(grad.wing.torsion_stiffness), rel_tol=1e-8
    )


def test_batch_reports_per_member():
    """A member without flutter in the range is reported, not raised, and not hidden."""
    cfg = presets.preset("hu-zhou-2007")
    stiff = with_value(cfg, "wing.bending_stiffness", 1e3 * float(cfg.wing.bending_stiffness))
    stiff = with_value(stiff, "wing.torsion_stiffness", 1e3 * float(cfg.wing.torsion_stiffness))
    rep = flutter_batch([cfg, stiff])
    assert rep.found == [True, False]
    assert rep.flutter_speed_m_s[1] is None
    assert "range" in rep.reason[1]


def test_batch_rejects_mixed_structure():
    cfg = presets.preset("hu-zhou-2007")
    other = presets.preset("hu-zhou-2007")
    import dataclasses

    other = dataclasses.replace(other, model=dataclasses.replace(other.model, n_strips=12))
    with pytest.raises(ValueError, match="member 1"):
        flutter_batch([cfg, other])


@pytest.mark.parametrize(
    ("name", "needle"),
    [("model.n_strips", "not a float"), ("dampers.positions", "[i]"), ("wing.nosuch", "nosuch")],
)
def test_with_value_rejects(name, needle):
    with pytest.raises(ValueError, match=None) as err:
        with_value(presets.preset("hu-zhou-2007"), name, 1.0)
    assert needle in str(err.value)


def test_vary_cli_json_and_figure(tmp_path, mass_study):
    cfg, values, rep = mass_study
    out = tmp_path / "study"
    result = harwing_ok(
        "flutter",
        "--vary",
        "wing.torsion_stiffness",
        repr(float(values[0])),
        repr(float(values[-1])),
        "3",
        "--gradient",
        "--json",
        "--out",
        str(out),
    )
    assert result["values"] == pytest.approx(list(values))
    for key in ("flutter_speed_m_s", "flutter_frequency_hz", "found", "reason", "gradient"):
        assert key in result
        assert (
            len(result[key] if key != "gradient" else result[key]["wing.torsion_stiffness"]) == 3
        )
    assert result["flutter_speed_m_s"] == pytest.approx(rep.flutter_speed_m_s, rel=1e-10)
    assert_png(out / "vary.png")
    saved = json.loads((out / "result.json").read_text())
    assert saved["values"] == result["values"]


def test_vary_cli_of_one_element_of_a_list_key(tmp_path):
    """``--vary section.key[i]`` labels its figure with the key's unit (the index is not
    part of the key's name)."""
    out = tmp_path / "positions"
    result = harwing_ok(
        "flutter", "--vary", "dampers.positions[1]", "2", "3", "3", "--json", "--out", str(out)
    )
    assert result["values"] == pytest.approx([2.0, 2.5, 3.0])
    assert all(result["found"])
    assert_png(out / "vary.png")


def test_vary_cli_bad_inputs():
    assert_invalid(harwing("flutter", "--vary", "wing.mass", "1", "2", "0", "--json"), "N")
    assert_invalid(
        harwing("flutter", "--vary", "model.n_strips", "1", "2", "3", "--json"), "not a float"
    )
    assert_invalid(harwing("flutter", "--vary", "wing.mass", "a", "2", "3", "--json"), "START")


# --------------------------------------------------------------------------- error paths


def test_staged_failure_leaves_out_untouched(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / ".harwing-out").write_text("harwing flutter\n")  # written by harwing: replaceable
    (out / "old.txt").write_text("before")
    with pytest.raises(RuntimeError), Staged(out) as tmp:
        (tmp / "result.json").write_text("{}")
        (tmp / "figure.png").write_bytes(b"x")
        raise RuntimeError("fails after writing")
    assert sorted(p.name for p in out.iterdir()) == [".harwing-out", "old.txt"]
    assert (out / "old.txt").read_text() == "before"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary sibling left


def test_staged_success_moves_everything(tmp_path):
    out = tmp_path / "out"
    with Staged(out) as tmp:
        (tmp / "sub").mkdir()
        (tmp / "sub" / "a.txt").write_text("a")
        (tmp / "b.txt").write_text("b")
    assert (out / "sub" / "a.txt").read_text() == "a"
    assert (out / "b.txt").read_text() == "b"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_out_file_refused_before_computing(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")

    def never(*a, **k):  # the check must come before any computation
        raise AssertionError("computed before checking --out")

    # Patched where every flutter computation passes, looked up at call time.
    monkeypatch.setattr(api, "_run", never)
    for command in ("flutter", "reproduce"):
        assert_invalid(harwing(command, "--out", str(blocker), "--json"), "--out", "directory")


def test_interrupt_exits_130(monkeypatch):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli.app, "_run", interrupted)
    run = harwing("flutter", "--json")
    assert run.code == 130
    assert run.err_lines == ["harwing flutter: interrupted"]


def test_config_size_limit(tmp_path):
    big = tmp_path / "big.toml"
    big.write_text("# padding\n" * 200_000)
    assert_invalid(harwing("flutter", "--config", str(big), "--json"), "big.toml", "KiB")


def test_config_nested_too_deep(tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 3000 + "]" * 3000 + "\n")
    assert_invalid(harwing("flutter", "--config", str(deep), "--json"), "deep.toml", "deep")


def test_huge_integer_is_invalid():
    assert_invalid(
        harwing("flutter", "--set", "model.n_strips=" + "9" * 400, "--json"),
        "model.n_strips",
        "400 digits",
    )


def test_calibrate_absurd_target():
    assert_invalid(
        harwing("calibrate", "--target-flutter-speed", "1e300", "--json"),
        "--target-flutter-speed",
    )


def test_memory_estimate_refuses_before_allocating(monkeypatch):
    monkeypatch.setenv("HARWING_MEMORY_LIMIT_GB", "1e-7")
    assert_invalid(harwing("flutter", "--json"), "model.n_strips", "HARWING_MEMORY_LIMIT_GB")
