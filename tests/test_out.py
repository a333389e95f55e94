"""``--out`` as one replacement (:class:`harwing_jax.edges.io.Staged`): a failed command
leaves ``--out`` byte-identical and its folder without leftovers, a successful one leaves
exactly what it wrote, a folder harwing did not write is refused before any computation,
SIGTERM leaves no staging folder, and every write error names the user's path.

Most tests drive ``Staged`` with a fake command; the CLI tests use the cheapest commands
(``flutter --preset typical-section``, ``damper-loop``), and one real subprocess checks
SIGTERM."""

from __future__ import annotations

import errno
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

from harwing_jax.edges import io as hio
from harwing_jax.edges.io import MARKER, Staged, check_out, write_atomic, write_run, write_text

from helpers import assert_invalid, harwing

FLUTTER = ("flutter", "--preset", "typical-section", "--json")
LOOP = ("damper-loop", "--amplitude", "0.01", "--frequency", "2", "--voltage", "2", "--json")


# --------------------------------------------------------------------------- helpers


def snapshot(folder: pathlib.Path) -> dict[str, bytes] | None:
    """Every file under ``folder`` (relative path -> bytes), folders as None; None if absent."""
    if not folder.exists():
        return None
    return {
        str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None)
        for p in sorted(folder.rglob("*"))
    }


def entries(parent: pathlib.Path) -> set[str]:
    return {p.name for p in parent.iterdir()}


def make_out(root: pathlib.Path, state: str) -> pathlib.Path:
    """``root/out`` absent, empty, or written by an earlier harwing command."""
    out = root / "out"
    if state != "absent":
        out.mkdir()
    if state == "previous":
        (out / MARKER).write_text("harwing sweep\n")
        (out / "result.json").write_text('{"old": 1}\n')
        (out / "arrays.npz").write_bytes(b"old arrays")
        (out / "fig3").mkdir()
        (out / "fig3" / "vg.png").write_bytes(b"old figure")
    return out


def fake_command(folder: pathlib.Path, fail_after: int | None = None) -> None:
    """Writes four outputs the way the commands do (write_run, write_atomic, a subfolder),
    raising RuntimeError after ``fail_after`` of them."""
    steps = [
        lambda: write_run(folder, {"new": 2}, "[wing]\n", x=[1.0, 2.0]),
        lambda: write_text(folder / "report.md", "new report\n"),
        lambda: write_atomic(folder / "fig3" / "vg.png", lambda f: f.write(b"new figure")),
        lambda: write_text(folder / "b.txt", "b\n"),
    ]
    for i, step in enumerate(steps):
        if i == fail_after:
            raise RuntimeError(f"fails after {i} outputs")
        step()


class FailOnCall:
    """``os.replace`` and ``os.rename`` (the staged writes and the swap) failing on their
    ``n``-th call together, with ENOSPC naming the path as the OS would."""

    def __init__(self, monkeypatch, n: int):
        self.n, self.calls = n, 0
        for name in ("replace", "rename"):
            real = getattr(os, name)
            monkeypatch.setattr(os, name, self._wrap(real))

    def _wrap(self, real):
        def call(src, dst, *a, **k):
            self.calls += 1
            if self.calls == self.n:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(src), None, str(dst))
            return real(src, dst, *a, **k)

        return call


def count_os_calls(tmp_path, monkeypatch) -> int:
    root = tmp_path / "count"
    root.mkdir()
    out = make_out(root, "previous")
    with monkeypatch.context() as m:
        counter = FailOnCall(m, 0)
        with Staged(out, "flutter") as tmp:
            fake_command(tmp)
    return counter.calls


# ---------------------------------------------------------------- a failure changes nothing

STATES = ("absent", "empty", "previous")
N_OS_CALLS = 9  # 7 staged files (6 outputs, the marker), the swap's 2 renames; checked below


def test_os_call_count(tmp_path, monkeypatch):
    assert count_os_calls(tmp_path, monkeypatch) == N_OS_CALLS


@pytest.mark.parametrize("state", STATES)
@pytest.mark.parametrize("fail_after", range(4))
def test_failed_command_leaves_out_identical(tmp_path, state, fail_after):
    out = make_out(tmp_path, state)
    before, around = snapshot(out), entries(tmp_path)
    with pytest.raises(RuntimeError), Staged(out, "flutter") as tmp:
        fake_command(tmp, fail_after)
    assert snapshot(out) == before
    assert entries(tmp_path) == around  # no staging or old folder left beside it


OS_FAILURES = [
    (state, n)
    for state in STATES
    for n in range(1, N_OS_CALLS + (0 if state == "absent" else 1))  # absent: nothing aside
]


@pytest.mark.parametrize(("state", "n"), OS_FAILURES)
def test_failed_write_or_swap_leaves_out_identical(tmp_path, monkeypatch, state, n):
    """The n-th os.replace/os.rename fails: during the staged writes, the marker, moving
    the old folder aside, or moving the staging folder in (then the old one comes back)."""
    out = make_out(tmp_path, state)
    before, around = snapshot(out), entries(tmp_path)
    FailOnCall(monkeypatch, n)
    with pytest.raises(OSError) as caught, Staged(out, "flutter") as tmp:
        fake_command(tmp)
    monkeypatch.undo()
    assert snapshot(out) == before
    assert entries(tmp_path) == around
    message = str(caught.value)
    assert str(out) in message and "harwing-staging" not in message, message
    assert "No space left" in message


def test_failed_rollback_says_where_the_old_contents_are(tmp_path, monkeypatch):
    out = make_out(tmp_path, "previous")
    before = snapshot(out)
    FailOnCall(monkeypatch, N_OS_CALLS)  # staging -> out fails...
    real_rename = os.rename

    def rename(src, dst):  # ... and so does putting the old one back
        if "harwing-old" in str(src):
            raise OSError(errno.EIO, "I/O error", str(src))
        return real_rename(src, dst)

    monkeypatch.setattr(os, "rename", rename)
    with pytest.raises(OSError) as caught, Staged(out, "flutter") as tmp:
        fake_command(tmp)
    monkeypatch.undo()
    (old,) = [p for p in tmp_path.iterdir() if "harwing-old" in p.name]
    assert str(out) in str(caught.value) and str(old) in str(caught.value)
    assert snapshot(old) == before  # nothing lost, and the message says where it is
    assert not any("harwing-staging" in p.name for p in tmp_path.iterdir())


def test_missing_parents_are_removed_after_a_failure(tmp_path):
    out = tmp_path / "a" / "b" / "out"
    with pytest.raises(RuntimeError), Staged(out, "flutter") as tmp:
        fake_command(tmp, 1)
    assert entries(tmp_path) == set()


# ------------------------------------------------------------- success replaces as a whole


def test_success_leaves_exactly_what_was_written(tmp_path):
    out = make_out(tmp_path, "previous")
    os.chmod(out, 0o750)
    with Staged(out, "flutter") as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".out.harwing-staging-")
        write_text(tmp / "result.json", "{}\n")
    assert snapshot(out) == {MARKER: b"harwing flutter\n", "result.json": b"{}\n"}
    assert entries(tmp_path) == {"out"}
    assert out.stat().st_mode & 0o777 == 0o750  # the folder's permissions kept


def test_stale_outputs_are_gone(tmp_path):
    out = tmp_path / "out"
    with Staged(out, "sweep") as tmp:
        write_text(tmp / "a.txt", "A1")
        write_text(tmp / "b.txt", "B1")
    with Staged(out, "flutter") as tmp:
        write_text(tmp / "a.txt", "A2")
    assert snapshot(out) == {MARKER: b"harwing flutter\n", "a.txt": b"A2"}
    assert entries(tmp_path) == {"out"}


def test_new_out_gets_default_permissions(tmp_path):
    out = tmp_path / "new"
    with Staged(out, "flutter") as tmp:
        write_text(tmp / "a.txt", "A")
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~umask  # not mkdtemp's 0700


def test_link_to_out_still_leads_to_it(tmp_path):
    real = make_out(tmp_path, "previous")
    link = tmp_path / "link"
    link.symlink_to(real, target_is_directory=True)
    with Staged(link, "flutter") as tmp:
        write_text(tmp / "a.txt", "A")
    assert link.is_symlink() and (link / "a.txt").read_text() == "A"
    assert entries(tmp_path) == {"out", "link"}


def test_signal_during_the_swap_is_delivered_after_it(tmp_path, monkeypatch, sigint_raises):
    """SIGINT in the middle of the swap: held back until out is whole, then raised."""
    out = make_out(tmp_path, "previous")
    real_rename = os.rename

    def rename(src, dst):
        signal.raise_signal(signal.SIGINT)
        return real_rename(src, dst)

    monkeypatch.setattr(os, "rename", rename)
    with pytest.raises(KeyboardInterrupt), Staged(out, "flutter") as tmp:
        write_text(tmp / "a.txt", "A")
    assert snapshot(out) == {MARKER: b"harwing flutter\n", "a.txt": b"A"}
    assert entries(tmp_path) == {"out"}
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_swallowed_interrupt_calls_the_swap_off(tmp_path, sigint_raises):
    """Ctrl-C whose KeyboardInterrupt was swallowed (as in a gc callback, where Python
    prints "Exception ignored" and runs on): out is not replaced, and it is raised again."""
    out = make_out(tmp_path, "previous")
    before = snapshot(out)
    with pytest.raises(KeyboardInterrupt), Staged(out, "flutter") as tmp:
        write_text(tmp / "a.txt", "A")
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt:
            pass
        write_text(tmp / "b.txt", "B")
    assert snapshot(out) == before
    assert entries(tmp_path) == {"out"}


def test_default_sigterm_cleans_up_then_ends_the_process(tmp_path):
    """Outside the CLI SIGTERM keeps its default action, after the staging folder is gone."""
    out = make_out(tmp_path, "previous")
    before = snapshot(out)
    script = (  # io.py alone (NumPy, no JAX): a quick process
        "import importlib.util, os, signal, sys, time\n"
        "signal.signal(signal.SIGTERM, signal.SIG_DFL)\n"  # whatever this process inherited
        "spec = importlib.util.spec_from_file_location('hio', sys.argv[2])\n"
        "hio = importlib.util.module_from_spec(spec)\n"
        "spec.loader.exec_module(hio)\n"
        "with hio.Staged(sys.argv[1]) as tmp:\n"
        "    hio.write_text(tmp / 'a.txt', 'A')\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "    time.sleep(30)\n"
    )
    argv = [sys.executable, "-c", script, str(out), hio.__file__]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert proc.returncode == -signal.SIGTERM, proc.stderr
    assert snapshot(out) == before
    assert entries(tmp_path) == {"out"}


# --------------------------------------------------------------------------- the rule


def test_refused_before_anything_is_written(tmp_path, monkeypatch):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("mine")
    (tmp_path / "file").write_text("")
    fake_marker = tmp_path / "fake"
    fake_marker.mkdir()
    (fake_marker / MARKER).write_text("not ours\n")
    (fake_marker / "x").write_text("x")
    for path, needle in [
        (mine, "harwing did not write it"),
        (fake_marker, "harwing did not write it"),
        (tmp_path / "file", "not a directory"),
        (pathlib.Path("/"), "filesystem root"),
    ]:
        around = entries(tmp_path)
        with pytest.raises(ValueError, match=r"^out: ") as caught:
            Staged(path, "flutter")
        assert str(path) in str(caught.value) and needle in str(caught.value)
        assert entries(tmp_path) == around
    monkeypatch.chdir(mine)
    with pytest.raises(ValueError, match="current directory"):
        check_out(".")  # an empty or harwing folder the shell is in is refused too
    assert (mine / "thesis.tex").read_text() == "mine"


def test_empty_and_previous_folders_are_accepted(tmp_path):
    for state in ("empty", "previous"):
        root = tmp_path / state
        root.mkdir()
        assert check_out(make_out(root, state)) == root / "out"


def test_changed_during_the_run_is_refused_at_the_swap(tmp_path):
    out = make_out(tmp_path, "empty")
    with pytest.raises(ValueError, match="changed during the run"), Staged(out) as tmp:
        write_text(tmp / "a.txt", "A")
        (out / "notes.txt").write_text("the user's")  # written while the command runs
    assert snapshot(out) == {"notes.txt": b"the user's"}
    assert entries(tmp_path) == {"out"}


def test_unwritable_parent_refused(tmp_path, monkeypatch):
    """Checked through os.access, so that it holds for root too."""
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, m: p != tmp_path and real_access(p, m))
    with pytest.raises(ValueError, match=r"^out: cannot write .*not writable") as caught:
        Staged(tmp_path / "out")
    assert str(tmp_path / "out") in str(caught.value)


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores permissions")
def test_read_only_parent_names_the_users_path(tmp_path):
    parent = tmp_path / "ro"
    parent.mkdir()
    parent.chmod(0o500)
    try:
        with pytest.raises(ValueError, match="not writable") as caught:
            Staged(parent / "out")
        assert str(parent / "out") in str(caught.value)
    finally:
        parent.chmod(0o700)


# --------------------------------------------------------------------------- errors name --out


def test_staging_failure_names_out(tmp_path, monkeypatch):
    def refuse(dir=None, prefix=None, **k):
        raise PermissionError(errno.EACCES, "Permission denied", os.path.join(dir, prefix))

    monkeypatch.setattr(hio.tempfile, "mkdtemp", refuse)
    staged = Staged(tmp_path / "a" / "out")
    with pytest.raises(OSError) as caught, staged:
        pass
    assert str(caught.value).endswith(f"Permission denied: '{tmp_path / 'a' / 'out'}'")
    assert entries(tmp_path) == set()  # the parent created for staging is gone again


def test_write_error_names_the_file_under_out(tmp_path):
    out = tmp_path / "out"

    def full(f):
        raise OSError(errno.ENOSPC, "No space left on device")  # as f.write() raises it

    with pytest.raises(OSError) as caught, Staged(out) as tmp:
        write_atomic(tmp / "fig3" / "vg.png", full)
    assert caught.value.filename == str(out / "fig3" / "vg.png")
    assert entries(tmp_path) == set()


def test_other_os_errors_pass_unchanged(tmp_path):
    with pytest.raises(FileNotFoundError) as caught, Staged(tmp_path / "out"):
        open(tmp_path / "missing.toml")
    assert caught.value.filename == str(tmp_path / "missing.toml")


# --------------------------------------------------------------------------- the command line


def test_cli_refuses_a_folder_it_did_not_write(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "keep.txt").write_text("keep")
    run = harwing(*FLUTTER, "--out", str(mine))
    assert_invalid(run, "harwing flutter: out (--out): ", str(mine), MARKER)
    assert entries(tmp_path) == {"mine"} and entries(mine) == {"keep.txt"}


COMMAND_ARGS = {
    "flutter": [],
    "sweep": [],
    "calibrate": [],
    "reproduce": [],
    "simulate": ["--speed", "10"],
    "damper-loop": ["--amplitude", "0.01", "--frequency", "2", "--voltage", "1"],
}


@pytest.mark.parametrize("command", sorted(COMMAND_ARGS))
def test_cli_checks_out_before_computing(tmp_path, monkeypatch, command):
    from harwing_jax.edges.cli import app

    def never(args):
        raise AssertionError("computed before checking --out")

    monkeypatch.setitem(app.COMMANDS, command, never)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "keep.txt").write_text("keep")
    run = harwing(command, *COMMAND_ARGS[command], "--out", str(mine), "--json")
    assert_invalid(run, f"harwing {command}: out (--out): ", str(mine))


def test_cli_empty_then_previous_then_stale(tmp_path):
    handler = signal.getsignal(signal.SIGTERM)
    out = tmp_path / "out"
    out.mkdir()
    assert harwing(*LOOP, "--out", str(out)).code == 0  # an empty folder is accepted
    assert entries(out) == {MARKER, "arrays.npz", "config.toml", "damper_loop.png", "result.json"}
    assert (out / MARKER).read_text() == "harwing damper-loop\n"
    run = harwing(*FLUTTER, "--out", str(out))  # a folder harwing wrote is replaced
    assert run.code == 0, run
    assert entries(out) == {MARKER, "config.toml", "result.json"}  # no stale arrays or figure
    assert (out / MARKER).read_text() == "harwing flutter\n"
    assert entries(tmp_path) == {"out"}
    assert signal.getsignal(signal.SIGTERM) is handler  # main restored it


def test_sigterm_leaves_out_as_it_was(tmp_path):
    out = make_out(tmp_path, "previous")
    before, around = snapshot(out), entries(tmp_path)
    proc = subprocess.Popen(
        [sys.executable, "-m", "harwing_jax.edges.cli", *LOOP, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not any("harwing-staging" in n for n in entries(tmp_path)):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no staging folder appeared"
            time.sleep(0.005)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    # 143, and at once: the console entry ends a stopped command with os._exit, skipping
    # the teardown that waited for (or crashed in) a computation already dispatched.
    assert proc.returncode == 143, stderr
    assert "harwing damper-loop: terminated (SIGTERM)" in stderr.splitlines(), stderr
    assert stdout == ""
    assert snapshot(out) == before
    assert entries(tmp_path) == around


_BLOCKED_COMMAND = r"""
import pathlib, sys
import jax, jax.numpy as jnp
from harwing_jax.edges.cli import app, entry

def blocked(args):  # a command stuck in one long compiled call, --out half written
    (pathlib.Path(args.out) / "partial.txt").write_text("x")
    loop = jax.jit(lambda x: jax.lax.fori_loop(0, 10**10, lambda i, x: jnp.sin(x) + 1e-9, x))
    print("ready", file=sys.stderr, flush=True)
    loop(jnp.asarray(1.0)).block_until_ready()

app.COMMANDS["damper-loop"] = blocked
sys.argv = ["harwing", "damper-loop", "--amplitude", "0.01", "--frequency", "2",
            "--voltage", "1", "--out", sys.argv[1]]
entry()
"""


def test_sigterm_inside_a_compiled_call_ends_the_command_promptly(tmp_path):
    """Python's handler cannot run while the main thread is inside one XLA call; the CLI's
    watcher thread removes the staging folder and ends the process after GRACE_S."""
    from harwing_jax.edges.cli.app import GRACE_S

    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-c", _BLOCKED_COMMAND, str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stderr.readline().strip() == "ready"
        time.sleep(0.5)
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=60)
        waited = time.monotonic() - sent
    finally:
        proc.kill()
    assert proc.returncode == 143, stderr
    assert "harwing damper-loop: terminated (SIGTERM)" in stderr
    assert waited < GRACE_S + 10, waited
    assert sorted(os.listdir(tmp_path)) == []  # no staging folder, no out


_BUSY_COMMAND = r"""
import pathlib, sys, time
from harwing_jax.edges.cli import app, entry

def busy(args):  # a command working in Python, --out half written
    (pathlib.Path(args.out) / "partial.txt").write_text("x")
    print("ready", file=sys.stderr, flush=True)
    time.sleep(120)

app.COMMANDS["damper-loop"] = busy
sys.argv = ["harwing", "damper-loop", "--amplitude", "0.01", "--frequency", "2",
            "--voltage", "1", "--out", sys.argv[1]]
entry()
"""

# Sets SIGINT's disposition, then becomes the command: what a shell does to a job it starts.
_WITH_SIGINT = (
    "import os, signal, sys; signal.signal(signal.SIGINT, signal.{}); "
    "os.execv(sys.executable, [sys.executable, *sys.argv[1:]])"
)


@pytest.mark.parametrize("disposition", ["SIG_DFL", "SIG_IGN"])
def test_sigint_stops_the_command_however_it_was_started(tmp_path, disposition):
    """A background job of a non-interactive shell (`cmd &` in a script) inherits SIGINT
    ignored (SIG_IGN): the CLI installs its own handler, so Ctrl-C still ends the command
    with 130 and one line, and leaves no --out and no staging folder."""
    out = tmp_path / "out"
    wrapper = _WITH_SIGINT.format(disposition)
    proc = subprocess.Popen(
        [sys.executable, "-c", wrapper, "-c", _BUSY_COMMAND, str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stderr.readline().strip() == "ready"
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    assert stderr.splitlines() == ["harwing damper-loop: interrupted"], stderr
    assert stdout == ""
    assert sorted(os.listdir(tmp_path)) == []
