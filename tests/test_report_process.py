"""The report's soft-wing stages in a second process (harwing_jax.edges.report.soft_wing):
results come back through it as the stages give them, its errors come back as the same kind
of error in one line, and one CPU (or HARWING_REPORT_PROCESSES=1) keeps them here. The
full stages are tested on their own (tests/test_design.py, tests/test_semi_active_design.py);
three dampers make both skip at once, so that only the process is what is timed here."""

import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

from harwing_jax.config import load_config
from harwing_jax.edges.report import soft_wing

THREE = ["dampers.positions=[1.0, 2.0, 4.0]", "dampers.viscous_size=5"]


def test_results_come_back_from_the_second_process(tmp_path, monkeypatch):
    monkeypatch.setattr(soft_wing, "parallel_cpus", lambda: 2)
    monkeypatch.delenv("HARWING_REPORT_PROCESSES", raising=False)
    cfg = load_config(sets=THREE)
    heard = []
    stages = soft_wing.start(cfg, tmp_path, True, heard.append)
    assert isinstance(stages, soft_wing.SoftWingStages)
    got = stages.join()
    here = soft_wing.run_here(cfg, tmp_path, heard.append, True)
    assert got.pop("seconds") > 0 and here.pop("seconds") > 0
    assert got == here
    assert got["design"][0] == {"skipped": "the optimised-design section needs two dampers"}
    assert not pathlib.Path(stages._dir.name).exists()  # its folder is cleaned up


def test_an_error_of_the_second_process_is_raised_here_in_its_kind(tmp_path, monkeypatch):
    monkeypatch.setattr(soft_wing, "parallel_cpus", lambda: 2)
    monkeypatch.delenv("HARWING_REPORT_PROCESSES", raising=False)
    monkeypatch.setattr(soft_wing, "to_toml", lambda cfg: "[wing]\nsemispan = -1.0\n")
    stages = soft_wing.start(load_config(sets=THREE), tmp_path, True, print)
    with pytest.raises(ValueError, match="semispan"):
        stages.join()


@pytest.mark.parametrize("cpus, variable", [(1, None), (2, "1")])
def test_one_cpu_or_the_variable_keeps_the_stages_here(cpus, variable, monkeypatch):
    monkeypatch.setattr(soft_wing, "parallel_cpus", lambda: cpus)
    if variable is None:
        monkeypatch.delenv("HARWING_REPORT_PROCESSES", raising=False)
    else:
        monkeypatch.setenv("HARWING_REPORT_PROCESSES", variable)
    stages = soft_wing.start(load_config(sets=THREE), pathlib.Path("."), True, print)
    assert not isinstance(stages, soft_wing.SoftWingStages)


@pytest.mark.skipif(soft_wing.parallel_cpus() < 2, reason="one CPU: no second process")
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_stopping_the_report_stops_its_second_process(tmp_path, sig, code):
    """Ctrl-C or SIGTERM while both processes work: the command ends in one line with its
    code, and the second process (which would otherwise go on computing) is gone."""
    env = {**os.environ, "HARWING_REPORT_PROCESSES": ""}
    run = subprocess.Popen(
        [sys.executable, "-m", "harwing_jax.edges.cli", "reproduce", "--quick",
         "--out", str(tmp_path / "out")],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    child = None
    began = time.monotonic()
    while child is None and time.monotonic() - began < 60:
        time.sleep(0.2)
        found = subprocess.run(["pgrep", "-P", str(run.pid)], capture_output=True, text=True)
        child = int(found.stdout.split()[0]) if found.stdout.split() else None
    assert child is not None, "the second process never started"
    run.send_signal(sig)
    _, err = run.communicate(timeout=30)
    assert run.returncode == code, err
    assert "Traceback" not in err
    time.sleep(0.5)
    assert not pathlib.Path(f"/proc/{child}").exists() or _zombie(child)


def _zombie(pid: int) -> bool:
    try:
        return pathlib.Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"
    except OSError:
        return True
