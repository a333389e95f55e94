"""Atomic writers for results: a reader never sees a half-written file, and an ``--out``
folder is replaced as a whole (:class:`Staged`) or not at all."""

from __future__ import annotations

import json
import math
import os
import pathlib
import shutil
import signal
import stat
import tempfile
import threading
import time
from typing import Any

import numpy as np

__all__ = [
    "MARKER",
    "OUT_RULE",
    "Staged",
    "abandon_staged",
    "check_out",
    "jsonable",
    "write_atomic",
    "write_figure",
    "write_json",
    "write_npz",
    "write_run",
    "write_text",
]


def write_figure(path, figure, dpi: int = 130) -> pathlib.Path:
    """A matplotlib figure as PNG at ``path``, atomically (folders created)."""
    return write_atomic(
        path, lambda f: figure.savefig(f, format="png", dpi=dpi, bbox_inches="tight")
    )


def write_atomic(path, write) -> pathlib.Path:
    """Call ``write(binary_file)`` on a temporary file beside ``path``, then rename it. An
    OSError of ``write`` that names no file names ``path``."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        try:
            with os.fdopen(fd, "wb") as f:
                write(f)
        except OSError as e:
            if e.filename is None:  # a failed write() or close(): say which file it was
                raise OSError(e.errno, e.strerror or str(e), str(path)) from e
            raise
        # mkstemp creates the file 0600; give it the permissions a plain open() would.
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def write_text(path, text: str) -> pathlib.Path:
    return write_atomic(path, lambda f: f.write(text.encode()))


def jsonable(value: Any) -> Any:
    """Plain JSON types; non-finite floats become null (JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray) or hasattr(value, "__array__"):
        return jsonable(np.asarray(value).tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


def write_json(path, obj: Any) -> pathlib.Path:
    return write_text(path, json.dumps(jsonable(obj), indent=2) + "\n")


def write_npz(path, **arrays) -> pathlib.Path:
    return write_atomic(
        path, lambda f: np.savez(f, **{k: np.asarray(v) for k, v in arrays.items()})
    )


def write_run(out, result: dict, config_toml: str, **arrays) -> None:
    """The standard contents of an ``--out`` directory: result.json (with the version of
    harwing that wrote it), the resolved configuration as config.toml and, when given, the
    arrays as arrays.npz."""
    from .. import __version__

    out = pathlib.Path(out)
    write_json(out / "result.json", {"harwing_version": __version__, **result})
    write_text(out / "config.toml", config_toml)
    if arrays:
        write_npz(out / "arrays.npz", **arrays)


# --------------------------------------------------------------------------- --out as a whole

MARKER = ".harwing-out"
"""The file in every ``--out`` folder harwing writes: one line ``harwing COMMAND``. It is
what lets a later command replace that folder as a whole."""

OUT_RULE = (
    "DIR must be absent, empty, or a folder harwing wrote before (it holds "
    f"{MARKER}); it is replaced as a whole, only when the command succeeds"
)
"""The rule of :func:`check_out`, as the ``--out`` help text states it."""


def _target(path: pathlib.Path) -> pathlib.Path:
    """The folder ``path`` names, absolute, symbolic links followed: what is swapped (a link
    to it then leads to the new folder)."""
    return pathlib.Path(os.path.realpath(path))


def _is_marked(folder: pathlib.Path) -> bool:
    marker = folder / MARKER
    if marker.is_symlink() or not marker.is_file():
        return False
    try:
        with open(marker, "rb") as f:
            return f.readline(200).startswith(b"harwing")
    except OSError:
        return False


def _why_not_replaceable(path: pathlib.Path, target: pathlib.Path) -> str | None:
    """Why the existing folder ``target`` (``path`` as the user named it) may not be
    replaced, or None when it may."""
    if os.path.ismount(target):
        return f"{path} is a mount point; name a new folder inside it"
    cwd = pathlib.Path(os.path.realpath(os.getcwd()))
    if cwd == target or target in cwd.parents:
        return f"{path} holds the current directory; name a folder beside it"
    try:
        with os.scandir(target) as entries:
            empty = next(entries, None) is None
    except OSError as e:
        return f"cannot read {path} ({e.strerror or e})"
    if not empty and not _is_marked(target):
        return (
            f"{path} is not empty and harwing did not write it (no {MARKER} in it); "
            "--out is replaced as a whole, so name a new or empty folder"
        )
    return None


def check_out(out) -> pathlib.Path:
    """``--out`` checked before any computation, by :data:`OUT_RULE`: ``out`` must be absent,
    an empty directory, or a directory harwing wrote before (it holds :data:`MARKER`), and
    the folder it is in must be writable, since the outputs are staged beside it. Raises
    ValueError (``out: ...``, naming ``out`` as given) otherwise; returns ``out`` as a Path."""
    path = pathlib.Path(out)
    target = _target(path)
    if target.parent == target:
        raise ValueError(f"out: {path} is a filesystem root; name a folder inside it")
    if target.exists():
        if not target.is_dir():
            raise ValueError(f"out: {path} exists and is not a directory")
        why = _why_not_replaceable(path, target)
        if why:
            raise ValueError(f"out: {why}")
    parent = target.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"out: cannot create {path} ({parent} is not a directory)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(
            f"out: cannot write {path}: its folder {parent} is not writable "
            "(outputs are staged beside --out, then swapped in)"
        )
    return path


class _Signals:
    """SIGINT and SIGTERM while a :class:`Staged` folder exists. A signal whose handler
    raises (Ctrl-C's KeyboardInterrupt, the CLI's SIGTERM handler) is remembered, so that the
    swap is called off even where Python swallowed the exception (a signal arriving in a gc
    callback or ``__del__`` prints "Exception ignored" and the command runs on); a signal
    left to its default action (SIGTERM outside the CLI) unwinds as KeyboardInterrupt, and
    once the staging folder is gone it ends the process as it would have. While folders are
    created, swapped or removed (``holding``) signals wait and are delivered after. Main
    thread only (Python runs signal handlers there alone)."""

    NUMBERS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM") if hasattr(signal, n))

    def __init__(self):
        self.previous: dict = {}
        self.holding = False
        self.pending: list[int] = []  # arrived while holding
        self.stopped: list[int] = []  # their handler raised: the command was told to stop

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for number in self.NUMBERS:
            handler = signal.getsignal(number)
            if callable(handler) or handler == signal.SIG_DFL:  # not SIG_IGN, not C's own
                self.previous[number] = handler
                signal.signal(number, self._on_signal)

    def _on_signal(self, number, frame) -> None:
        if self.holding:
            self.pending.append(number)
            return
        handler = self.previous[number]
        if not callable(handler):  # SIG_DFL: unwind first, end the process after
            self.stopped.append(number)
            raise KeyboardInterrupt
        try:
            handler(number, frame)
        except BaseException:
            self.stopped.append(number)
            raise

    def restore(self, raised: bool) -> None:
        """Put the handlers back, then deliver what waited; ``raised``: the command's
        exception (from a stopping handler, if any) is already on its way."""
        previous, self.previous = self.previous, {}
        for number, handler in previous.items():
            signal.signal(number, handler)
        owed = self.pending + [
            n for n in self.stopped if not raised or not callable(previous.get(n))
        ]
        for number in dict.fromkeys(owed):
            handler = previous.get(number)
            if callable(handler):
                handler(number, None)  # may raise: the command stops here
            else:
                signal.raise_signal(number)  # the default action, leftovers removed


class Staged:
    """Write a command's outputs into a staging folder beside ``out`` and swap it in as a
    whole when the command succeeds: after success ``out`` holds exactly what the command
    wrote (nothing stale from an earlier run); after a failure it is as it was.

    The rule (:data:`OUT_RULE`; :func:`check_out` applies it when this is constructed, so
    before any computation, and again just before the swap): ``out`` must be absent, an
    empty directory, or a directory harwing wrote before, recognised by the :data:`MARKER`
    file (``.harwing-out``, one line ``harwing COMMAND``) that every output folder gets.
    Anything else (``--out ~``, ``--out .`` in a project) is refused with ValueError, since
    replacing it would delete files harwing did not write; so is a mount point or a folder
    holding the current directory. The folder that holds ``out`` must be writable: staging
    lives there.

    ``with Staged(out, command) as tmp: ...`` writes under ``tmp``
    (``.NAME.harwing-staging-XXXX`` beside ``out``). On success the marker is added, the
    old ``out`` is renamed aside (``.NAME.harwing-old-XXXX``), ``tmp`` is renamed to ``out``
    (if that fails, the old one is renamed back) and the old one is deleted; ``out`` keeps
    the old folder's permissions. On any exception the staging folder (and any parent folder
    created for it) is removed and ``out`` is untouched. SIGINT and SIGTERM (:class:`_Signals`)
    wait while folders are created, swapped or removed, so no hidden folder survives them;
    one whose handler raised calls the swap off even if the body swallowed the exception.
    Every OSError of a staged write or of the swap names ``out`` (or the file under it),
    never the staging folder."""

    def __init__(self, out, command: str = "harwing"):
        self.out = check_out(out)
        self.command = command
        self.tmp: pathlib.Path | None = None
        self._created: list[pathlib.Path] = []
        self._signals = _Signals()

    def _in_out(self, error: OSError) -> pathlib.Path | None:
        """The user's path of the staged file ``error`` concerned, or None if none."""
        for name in (error.filename2, error.filename):
            if self.tmp is None or name is None:
                continue
            try:
                rel = pathlib.Path(os.fsdecode(name)).relative_to(self.tmp)
            except (TypeError, ValueError):
                continue
            return self.out / rel if rel.parts else self.out
        return None

    def _named(self, error: OSError, where: pathlib.Path | None = None, note: str = ""):
        """``error`` naming the user's path ``where``: by default the staged file it
        concerned, as a path under ``out``, else ``out`` itself."""
        where = where or self._in_out(error) or self.out
        return OSError(error.errno, (error.strerror or str(error)) + note, str(where))

    def __enter__(self) -> pathlib.Path:
        target = _target(self.out)
        signals = self._signals
        signals.install()
        signals.holding = True
        try:
            missing = [p for p in (target.parent, *target.parent.parents) if not p.exists()]
            for folder in reversed(missing):
                folder.mkdir()
                self._created.append(folder)
            self.tmp = pathlib.Path(
                tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.harwing-staging-")
            )
        except BaseException as e:
            self._remove_created()
            signals.holding = False
            signals.restore(raised=True)
            if isinstance(e, OSError):
                raise self._named(e) from e
            raise
        signals.holding = False
        _OPEN.add(self)
        return self.tmp

    def abandon(self) -> None:
        """Remove the staging folder now, from another thread, for a process about to end
        at once (:func:`abandon_staged`); a swap in progress is let finish first."""
        for _ in range(500):  # a swap is a few renames: wait for it, 5 s at most
            if not self._signals.holding:
                break
            time.sleep(0.01)
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
        self._remove_created()

    def _remove_created(self) -> None:
        for folder in reversed(self._created):
            try:
                folder.rmdir()
            except OSError:
                break

    def __exit__(self, kind, value, traceback) -> None:
        assert self.tmp is not None
        signals = self._signals
        signals.holding = True
        raised = kind is not None
        try:
            if kind is None and not signals.stopped:
                try:
                    self._swap()
                except BaseException:
                    raised = True
                    raise
                finally:
                    shutil.rmtree(self.tmp, ignore_errors=True)  # gone after a swap
                    self._remove_created()  # kept when out is in them
            else:  # failed, or told to stop (whether or not its exception got through)
                shutil.rmtree(self.tmp, ignore_errors=True)
                self._remove_created()
        finally:
            _OPEN.discard(self)
            signals.holding = False
            signals.restore(raised)
        if kind is None and signals.stopped:  # its handler, called again, did not raise
            raise KeyboardInterrupt
        if isinstance(value, OSError) and self._in_out(value) is not None:
            raise self._named(value) from value  # a staged write failed

    def _swap(self) -> None:
        tmp, target = self.tmp, _target(self.out)
        try:
            write_text(tmp / MARKER, f"harwing {self.command}\n")
        except OSError as e:
            raise self._named(e) from e
        old = None
        mode = 0o777 & ~_umask()
        if target.exists():  # the rule again: it may have changed while the command ran
            why = (
                _why_not_replaceable(self.out, target)
                if target.is_dir()
                else f"{self.out} is no longer a directory"
            )
            if why:
                raise ValueError(f"out: {why} (it changed during the run; nothing written)")
            mode = stat.S_IMODE(target.stat().st_mode)
        try:
            os.chmod(tmp, mode)  # mkdtemp's 0700 would make the new out private
            if target.exists():
                old = pathlib.Path(
                    tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.harwing-old-")
                )
                os.rmdir(old)  # a unique name reserved; the old out takes it
                os.rename(target, old)
        except OSError as e:
            raise self._named(e) from e
        try:
            os.rename(tmp, target)
        except OSError as e:
            if old is not None:
                try:
                    os.rename(old, target)
                except OSError:
                    raise self._named(e, note=f"; its previous contents are in {old}") from e
            raise self._named(e) from e
        if old is not None:
            try:
                shutil.rmtree(old)
            except OSError as e:
                note = f"; written, but the previous contents are left in {old}"
                raise self._named(e, self.out, note) from e


_OPEN: set[Staged] = set()
"""The :class:`Staged` folders of this process that have not been swapped in or removed."""


def abandon_staged() -> None:
    """Remove every open staging folder (and any parent created for it), leaving each
    ``--out`` as it was: for a process about to end without unwinding (the CLI's signal
    watcher, when the main thread is inside a compiled computation)."""
    for staged in list(_OPEN):
        staged.abandon()
