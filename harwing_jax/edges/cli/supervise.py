"""A run over several processes, watched from outside: JAX's coordination client ends a
process natively (``abort()``, exit 134, a C++ stack trace) when the service refuses it (an
id given twice, an id outside the run's count) or loses its partners, which no Python
handler can catch. So the ``harwing`` command of such a run starts itself again as a child
and waits: the child's stdout passes through unchanged, its stderr too but for the native
log lines, and a native end becomes one line and the exit code of its cause (2: refused at
the join, a setup to fix; 3: a partner lost mid-run). Signals are passed on to the child,
whose own handlers give 130 and 143.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading

from ..processes import die_with_parent

__all__ = ["lost_processes", "several_processes", "supervise"]

CHILD = "HARWING_SUPERVISED"
"""Set in the child's environment: it runs the command itself."""

_NATIVE = re.compile(r"^([IWEF])\d{4} \d\d:\d\d:\d\d\.\d+\s+\d+ [^\]]+\] ?(.*)$")
"""An absl/glog line: severity, date, time, thread, file:line]."""
_TRACE = ("*** Check failure stack trace", "    @ ", "RPC: ", "Aborted")
_PYTHON = ("[harwing]", "harwing", "Traceback")
"""How the child's own stderr lines start: after a native line, lines that do not are its
continuation (a multi-line absl message)."""
_UNHEALTHY = re.compile(r"stopped sending heartbeats\):\s*([0-9][0-9,\s]*)")


def lost_processes(native: str) -> str | None:
    """Which process the coordination service's messages ``native`` say was lost, in
    words: the ones that stopped sending heartbeats, or process 0 where the service itself
    (which process 0 hosts) went away; None where they say neither."""
    found = _UNHEALTHY.search(native)
    if found:
        ids = sorted({int(x) for x in re.findall(r"[0-9]+", found[1])})
        return ("processes " if len(ids) > 1 else "process ") + ", ".join(map(str, ids))
    if "leader task" in native or "coordination service has stopped" in native:
        return "process 0 (the coordinator)"
    return None


def several_processes(argv: list[str]) -> bool:
    """The command line or the environment asks for a run over several processes."""
    if os.environ.get(CHILD):
        return False
    flagged = any(a == "--coordinator" or a.startswith("--coordinator=") for a in argv)
    return flagged or bool(os.environ.get("HARWING_COORDINATOR"))


def _command(argv: list[str]) -> str:
    words = [a for a in argv if not a.startswith("-")]
    return f"harwing {words[0]}" if words else "harwing"


def supervise(argv: list[str]) -> int:
    """Run ``harwing argv`` as a child and return its exit code (or the code of its
    native end)."""
    child = subprocess.Popen(
        [sys.executable, "-m", "harwing_jax.edges.cli", *argv],
        env=dict(os.environ, **{CHILD: "1"}),
        stderr=subprocess.PIPE,
        text=True,
        errors="replace",
        preexec_fn=die_with_parent,
    )
    state = {"joined": False, "fatal": None, "native": [], "inside": False}

    def relay():
        for line in child.stderr:
            native = _NATIVE.match(line)
            if native:
                state["inside"] = True
                state["native"].append(native[2])
                if native[1] == "F" and state["fatal"] is None:
                    state["fatal"] = native[2].strip().split(". ")[0]
                continue
            if state["inside"] and not line.startswith(_PYTHON):
                state["native"].append(line)  # the rest of a multi-line native message
                continue
            state["inside"] = False
            if line.startswith(_TRACE) or (state["fatal"] and not line.strip()):
                continue
            if line.startswith("[harwing] process "):  # printed once the join succeeded
                state["joined"] = True
            sys.stderr.write(line)
            sys.stderr.flush()

    reader = threading.Thread(target=relay, daemon=True)
    reader.start()

    def forward(number, frame):
        if child.poll() is None:
            child.send_signal(number)

    previous = {n: signal.signal(n, forward) for n in (signal.SIGINT, signal.SIGTERM)}
    try:
        code = child.wait()
    finally:
        for n, handler in previous.items():
            signal.signal(n, handler)
    reader.join(timeout=5.0)
    if code in (-signal.SIGABRT, 128 + signal.SIGABRT):
        why = state["fatal"] or "the coordination service ended it"
        if state["joined"]:
            lost = lost_processes("".join(state["native"]))
            who = f"{lost} of the run" if lost else "a partner process"
            print(
                f"{_command(argv)}: {who} stopped answering mid-run (no heartbeat within "
                "HARWING_HEARTBEAT_TIMEOUT_S); this one was ended by JAX's coordination "
                f"service ({why[:200]})",
                file=sys.stderr,
            )
            return 3
        print(
            f"{_command(argv)}: distributed: the coordination service refused this process "
            f"({why[:200]}); give every process the same --coordinator and --num-processes "
            "and a distinct --process-id in [0, P - 1]",
            file=sys.stderr,
        )
        return 2
    return code if code >= 0 else 128 - code
