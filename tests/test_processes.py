"""Runs over several processes started wrongly, on localhost with real processes: every
wait on partners ends within HARWING_JOIN_TIMEOUT_S with one line and exit 2, never a
native abort or a traceback; signals end a wait for partners within the 2 s bound; a
partner killed mid-run ends the survivor within HARWING_HEARTBEAT_TIMEOUT_S with one line
naming the lost process and exit 3."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest

TIMEOUT_S = 3  # HARWING_JOIN_TIMEOUT_S of these runs
HEARTBEAT_S = 3  # HARWING_HEARTBEAT_TIMEOUT_S of these runs


def _AS(count: int, index: int) -> tuple[str, ...]:
    return ("--num-processes", str(count), "--process-id", str(index))


def _port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _start(*flags, timeout=TIMEOUT_S, heartbeat=HEARTBEAT_S, command="flutter"):
    env = dict(
        os.environ,
        HARWING_JOIN_TIMEOUT_S=str(timeout),
        HARWING_HEARTBEAT_TIMEOUT_S=str(heartbeat),
    )
    return subprocess.Popen(
        [sys.executable, "-m", "harwing_jax.edges.cli", command, "--json", *flags],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _finish(process, bound=60):
    out, err = process.communicate(timeout=bound)
    lines = [x for x in err.splitlines() if not x.startswith("[harwing]")]
    return process.returncode, out, lines


def _one_clean_line(code, out, lines, expected_code=2, command="flutter"):
    assert code == expected_code, (code, lines)
    assert out == ""
    assert len(lines) == 1, lines
    assert "Traceback" not in lines[0] and "Check failure" not in lines[0]
    assert lines[0].startswith(f"harwing {command}: ")


def _pair(first, second):
    port = f"localhost:{_port()}"
    a = _start("--coordinator", port, *first)
    time.sleep(0.5)
    b = _start("--coordinator", port, *second)
    return _finish(a), _finish(b)


def test_only_process_0_started_gives_up_after_the_join_timeout():
    t = time.perf_counter()
    code, out, lines = _finish(
        _start(
            "--coordinator", f"localhost:{_port()}", "--num-processes", "2", "--process-id", "0"
        )
    )
    _one_clean_line(code, out, lines)
    assert f"did not all join within {TIMEOUT_S} s" in lines[0]
    assert time.perf_counter() - t < TIMEOUT_S + 25


def test_an_unresolvable_coordinator_gives_up_after_the_join_timeout():
    code, out, lines = _finish(
        _start("--coordinator", "nosuchhost.invalid:12355", "--num-processes", "2",
               "--process-id", "1")
    )  # fmt: skip
    _one_clean_line(code, out, lines)


@pytest.mark.parametrize(
    ("first", "second"),
    [
        (_AS(2, 0), _AS(2, 0)),
        (_AS(2, 0), _AS(3, 1)),
        (_AS(2, 0), _AS(3, 2)),
    ],
    ids=["the same id twice", "counts that disagree", "an id outside process 0's count"],
)  # fmt: skip
def test_a_wrong_setup_is_exit_2_on_every_process(first, second):
    """Before: both silent for 300 s, or a native abort (exit 134) with a C++ stack trace,
    or (counts 2 and 3) both exit 0 with nothing noticed."""
    for code, out, lines in _pair(first, second):
        _one_clean_line(code, out, lines)


@pytest.mark.parametrize(("number", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_ends_the_wait_for_partners(number, code):
    """Before: Ctrl-C was ignored there (still running 120 s later) and SIGTERM killed
    with the raw signal and no line."""
    process = _start(
        "--coordinator", f"localhost:{_port()}", "--num-processes", "2", "--process-id", "0",
        timeout=120,
    )  # fmt: skip
    time.sleep(4.0)  # past the imports, waiting in the join
    t = time.perf_counter()
    process.send_signal(number)
    got, out, lines = _finish(process, bound=30)
    assert time.perf_counter() - t < 2.0
    assert got == code, (got, lines)
    assert len(lines) == 1 and "Traceback" not in lines[0], lines


@pytest.mark.parametrize(
    ("variable", "words"),
    [({"timeout": "abc"}, ("HARWING_JOIN_TIMEOUT_S",)),
     ({"heartbeat": "1.5"}, ("HARWING_HEARTBEAT_TIMEOUT_S", "[2, 86400]"))],
    ids=["join", "heartbeat"],
)  # fmt: skip
def test_a_bad_timeout_is_refused_naming_the_variable(variable, words):
    process = _start(
        "--coordinator", f"localhost:{_port()}", "--num-processes", "2", "--process-id", "0",
        **variable,
    )  # fmt: skip
    code, out, lines = _finish(process)
    _one_clean_line(code, out, lines)
    assert all(w in lines[0] for w in words)


@pytest.mark.parametrize("victim", [1, 0], ids=["a partner", "the coordinator"])
def test_a_partner_killed_mid_run_ends_the_survivor_naming_it(victim):
    """Before: the survivor printed a Python traceback (Gloo's DEADLINE_EXCEEDED) 103 s
    later and aborted natively, exit 134. SIGKILL, which the killed process cannot pass on
    to its supervised child: the child must go with it, or the run goes on waiting."""
    port = f"localhost:{_port()}"
    runs = [
        _start("--coordinator", port, *_AS(2, i), timeout=60, command="optimize") for i in (0, 1)
    ]
    joined = ""
    while "[harwing] process " not in joined:  # the join line: now mid-run
        line = runs[victim].stderr.readline()
        assert line, "the victim ended before joining"
        joined += line
    time.sleep(1.0)
    runs[victim].kill()
    t = time.perf_counter()
    code, out, lines = _finish(runs[1 - victim], bound=HEARTBEAT_S + 60)
    runs[victim].communicate(timeout=10)
    assert time.perf_counter() - t < HEARTBEAT_S + 15
    _one_clean_line(code, out, lines, expected_code=3, command="optimize")
    assert f"process {victim}" in lines[0] and "stopped answering mid-run" in lines[0]
