"""What every output says about where it came from: ``harwing --version``, the version in
every result.json, a "done in" that counts from the process's start, and the compilation
cache that the Python API turns on as the command line does."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import harwing_jax
from harwing_jax.edges.cli.common import process_seconds

from helpers import harwing


def test_version_flag_prints_the_package_version():
    run = harwing("--version")
    assert run.code == 0, run
    assert run.out.strip() == f"harwing {harwing_jax.__version__}"


def test_every_result_json_names_the_version(tmp_path):
    out = tmp_path / "out"
    run = harwing("flutter", "--out", str(out))
    assert run.code == 0, run
    result = json.loads((out / "result.json").read_text())
    assert result["harwing_version"] == harwing_jax.__version__


def test_process_seconds_counts_from_the_process_start():
    # independently: ps's elapsed time of this process, whole seconds
    ps = subprocess.run(
        ["ps", "-o", "etimes=", "-p", str(os.getpid())], capture_output=True, text=True
    )
    ours = process_seconds()
    assert ours is not None
    if ps.returncode == 0 and ps.stdout.strip():
        assert abs(ours - float(ps.stdout)) <= 2.0, (ours, ps.stdout)
    before = process_seconds()
    time.sleep(0.2)
    assert process_seconds() - before >= 0.15


def test_done_in_counts_from_the_process_start(monkeypatch, capsys):
    """The console script (main on sys.argv) reports the process's age, imports included;
    main called with arguments (a Python host, these tests) reports its own time."""
    from harwing_jax.edges.cli import app

    monkeypatch.setattr(app, "process_seconds", lambda: 1234.5)
    monkeypatch.setattr(sys, "argv", ["harwing", "flutter", "--json"])
    assert app.main() == 0
    assert "done in 1234.5 s" in capsys.readouterr().err
    run = harwing("flutter", "--json")
    assert run.code == 0 and "done in 1234.5 s" not in run.err, run


def _cache_dir_after_import(env: dict) -> str:
    code = "import harwing_jax.services, jax; print(jax.config.jax_compilation_cache_dir)"
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    return run.stdout.strip()


def test_the_python_api_turns_the_compilation_cache_on_unless_told_not_to(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("HARWING_")}
    assert _cache_dir_after_import({**env, "HARWING_CACHE_DIR": str(tmp_path)}) == str(tmp_path)
    assert _cache_dir_after_import({**env, "HARWING_NO_CACHE": "1"}) == "None"


def test_every_report_figure_has_its_own_caption_and_the_papers_figure():
    from harwing_jax.edges.report.writer import caption_of

    paper = {
        "fig3/real_part.png": "Fig. 3(a)",
        "fig3/root_locus.png": "Fig. 3(b)",
        "time_clipped_12.5/tip_histories.png": "Figs. 4 and 6",
        "time_clipped_15.5/tip_histories.png": "Fig. 7",
        "time_clipped_15.5/damper_forces.png": "Fig. 8",
        "time_passive_12.5/tip_histories.png": "Fig. 9",
        "time_passive_15.5/tip_histories.png": "Fig. 10",
    }
    for path, fig in paper.items():
        assert caption_of(path).paper == fig, path
    ours = ["time_mr-on_17.6/tip_histories.png", "semi_active_mr-on/histories.png",
            "stability/growth_clipped.png", "design/objective_map.png"]  # fmt: skip
    texts = [caption_of(p).text for p in ours]
    assert len(set(texts)) == len(texts)  # no figure borrows another's caption
    assert all(caption_of(p).paper == "" for p in ours)
    assert "17.6" in texts[0] and "between their boundaries" in texts[1]
    # the scheme and speed of a run are named, from the figure's folder
    assert "MR at Vmax, 17.6 m/s" in texts[0] and "MR at Vmax" in texts[1]
    assert "clipped-optimal" in texts[2]
    forces = caption_of("time_passive_12.5/damper_forces.png").text
    assert "passive viscous, 12.5 m/s" in forces and "{" not in forces
