"""Signals that land where Python cannot raise: inside a garbage-collection callback (JAX
registers one) or during the interpreter's teardown. Real processes, bounded in time."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time

import harwing_jax

# A command whose run registers a gc callback that raises KeyboardInterrupt once, as a
# SIGINT handled during JAX's _xla_gc_callback does, then works for 20 s: the interrupt
# must still end it, at once and in one line.
_SWALLOWED = textwrap.dedent(
    """
    import gc, sys, time
    from harwing_jax.edges.cli import app

    def run(args):
        fired = []

        def callback(phase, info):
            if not fired:
                fired.append(1)
                raise KeyboardInterrupt

        gc.callbacks.append(callback)
        gc.collect()
        for _ in range(200):
            time.sleep(0.1)
        return {}

    app._run = run
    sys.argv = ["harwing", "flutter", "--json"]
    app.entry()
    """
)


def test_an_interrupt_swallowed_by_a_gc_callback_still_ends_the_command():
    t = time.perf_counter()
    run = subprocess.run(
        [sys.executable, "-c", _SWALLOWED],
        capture_output=True,
        text=True,
        timeout=60,
        # whatever the test runner inherited (a background job ignores SIGINT)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    elapsed = time.perf_counter() - t
    assert run.returncode == 130, (run.returncode, run.stderr)
    assert "Traceback" not in run.stderr and "Exception ignored" not in run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("harwing flutter: interrupted"), lines
    assert elapsed < 15.0  # not the 20 s of work: the interrupt ended it


_TEARDOWN = textwrap.dedent(
    """
    import atexit, os, signal, sys, time
    from harwing_jax.edges.cli import app

    def slow_teardown():  # stands in for JAX's exit hooks
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)

    atexit.register(slow_teardown)
    app._run = lambda args: {"ok": True}
    sys.argv = ["harwing", "flutter", "--json"]
    app.entry()
    """
)


def test_sigterm_during_teardown_ends_quietly_with_its_code():
    run = subprocess.run(
        [sys.executable, "-c", _TEARDOWN], capture_output=True, text=True, timeout=60
    )
    assert run.returncode == 143, (run.returncode, run.stderr)
    assert json.loads(run.stdout) == {"harwing_version": harwing_jax.__version__, "ok": True}
    assert "Traceback" not in run.stderr
