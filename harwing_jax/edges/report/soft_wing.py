"""The report's two soft-wing stages (the optimised passive design and the dampers placed
for the semi-active boundary) in a second process, while the first runs the others.

They need nothing of the other stages, and every stage runs on one core (a vmapped batch
shares one core; a compilation takes one), so on two cores the report takes about the
longer of the two groups instead of their sum. The second process is a fresh interpreter
(``python -m``), not a fork of this one (JAX runs threads) nor a ``multiprocessing`` spawn
(that would import the caller's script again); it reads the configuration as TOML, speaks
its progress on stderr, which this process relays line by line, and leaves its results as
JSON. It dies with this process (Linux), and is killed if this process stops early.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from ...config import to_toml
from ...params import Config

__all__ = ["SoftWingStages", "parallel_cpus", "run_here", "start"]


_PREFIX = "soft wing: "

_KINDS = {"ValueError": ValueError, "OSError": OSError, "FloatingPointError": ArithmeticError}
"""The errors a command reports in one line (``cli.common.EXPECTED_ERRORS``), by the name
under which the child passes them on and this process raises them anew (an arithmetic
error as a FloatingPointError); anything else is a bug and keeps its traceback."""


def parallel_cpus() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def run_here(cfg: Config, out: pathlib.Path, progress, quick: bool) -> dict:
    """Both stages in this process: {"design": (results, figures, text, arrays),
    "semi_active": ..., "seconds": how long they took}."""
    from .design import stage_design
    from .semi_active import stage_semi_active

    began = time.perf_counter()
    return {
        "design": stage_design(cfg, out, progress, quick),
        "semi_active": stage_semi_active(cfg, out, progress, quick),
        "seconds": time.perf_counter() - began,
    }


class SoftWingStages:
    """Both stages under way in a second process; :meth:`join` waits for their results."""

    def __init__(self, cfg: Config, out: pathlib.Path, quick: bool, progress):
        self._dir = tempfile.TemporaryDirectory(prefix="harwing-report-")
        folder = pathlib.Path(self._dir.name)
        (folder / "config.toml").write_text(to_toml(cfg))
        command = [
            sys.executable, "-m", __name__, str(folder), str(out), str(int(quick)),
            str(os.getpid()),
        ]  # fmt: skip
        self._tail: list[str] = []
        self._child = subprocess.Popen(
            command,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )  # no preexec_fn: code run between fork and exec is unsafe beside JAX's threads
        self._relay = threading.Thread(target=self._read, args=(progress,), daemon=True)
        self._relay.start()

    def _read(self, progress) -> None:
        for line in self._child.stderr:
            line = line.rstrip("\n")
            if line.startswith(_PREFIX):
                progress(line)
            elif line:
                self._tail = (self._tail + [line])[-20:]

    def join(self) -> dict:
        """Wait for the child: its results as :func:`run_here` gives them (figures as
        paths). RuntimeError, with the child's last words, where it failed."""
        code = self._child.wait()
        self._relay.join()
        try:
            folder = pathlib.Path(self._dir.name)
            path, error = folder / "results.json", folder / "error.json"
            if error.exists():
                said = json.loads(error.read_text())
                kind = _KINDS[said["kind"]]
                raise (FloatingPointError if kind is ArithmeticError else kind)(said["message"])
            if code != 0 or not path.exists():
                said = "\n".join(self._tail[-8:]) or "nothing on stderr"
                raise RuntimeError(
                    f"the soft-wing stages of the report failed (exit {code}):\n{said}"
                )
            found = json.loads(path.read_text())
            seconds = found.pop("seconds")
            return {
                **{
                    k: (r, [pathlib.Path(f) for f in figs], text, _arrays(arrays))
                    for k, (r, figs, text, arrays) in found.items()
                },
                "seconds": seconds,
            }
        finally:
            self._dir.cleanup()

    def stop(self) -> None:
        """Kill the child (this process is stopping early)."""
        if self._child.poll() is None:
            self._child.kill()
            self._child.wait()
        self._dir.cleanup()


def _arrays(lists: dict) -> dict:
    # JSON wrote NaN as null; float arrays read it back as NaN
    return {k: np.array(v, dtype=float) for k, v in lists.items()}


class _Here:
    """Both stages in this process, when :meth:`join` is called (one CPU, or asked for)."""

    def __init__(self, cfg: Config, out: pathlib.Path, quick: bool, progress):
        self.args = (cfg, out, progress, quick)

    def join(self) -> dict:
        return run_here(*self.args)

    def stop(self) -> None:
        pass


def start(cfg: Config, out: pathlib.Path, quick: bool, progress) -> SoftWingStages | _Here:
    """Both stages started in a second process where this one may use two CPUs or more and
    HARWING_REPORT_PROCESSES is not 1; otherwise they run here at :meth:`join`."""
    if parallel_cpus() < 2 or os.environ.get("HARWING_REPORT_PROCESSES", "").strip() == "1":
        return _Here(cfg, out, quick, progress)
    return SoftWingStages(cfg, out, quick, progress)


def _main(folder: str, out: str, quick: str, parent: str) -> int:
    import signal

    from ..processes import die_with_parent

    die_with_parent()
    if os.getppid() != int(parent):  # it ended before the line above took effect
        return 1
    import jax

    # The parent reports an interruption; this process only stops.
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    jax.config.update("jax_enable_x64", True)
    from ...config import load_config
    from ..io import write_json

    def say(msg: str) -> None:
        print(_PREFIX + msg, file=sys.stderr, flush=True)

    try:
        cfg = load_config(file=pathlib.Path(folder) / "config.toml")
        found = run_here(cfg, pathlib.Path(out), say, quick == "1")
    except (ValueError, OSError, ArithmeticError) as error:  # the parent raises it anew
        kind = next(k for k in _KINDS if isinstance(error, _KINDS[k]))
        write_json(pathlib.Path(folder) / "error.json", {"kind": kind, "message": str(error)})
        return 1
    seconds = found.pop("seconds")
    results = {k: (r, [str(f) for f in fs], text, a) for k, (r, fs, text, a) in found.items()}
    results["seconds"] = seconds
    write_json(pathlib.Path(folder) / "results.json", results)
    return 0


if __name__ == "__main__":
    sys.exit(_main(*sys.argv[1:]))
