"""The ``harwing`` command: the parser of every command family, and the one place where
a command's result is printed and its exception becomes an exit code.

Exit codes: 0 success; 2 invalid input (one line on stderr naming the key); 3 numerical
failure; 130 interrupted (:func:`.common.exit_code`); 143 terminated (SIGTERM, which
:func:`main` turns into an exception so that ``--out`` is left as it was). With ``--json``
stdout carries exactly one JSON object; progress goes to stderr.

This is the edge where names become objects: control schemes are looked up by name here,
and the library's messages, which name configuration keys (``flutter.speed_min``), gain the
flag that set the key (``--speed-min``).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time

from . import analyses, design, jobs, runs, stability
from .common import (
    EXIT_INTERRUPTED,
    EXIT_INVALID,
    EXIT_NUMERICAL,
    EXPECTED_ERRORS,
    Parser,
    check_environment,
    exit_code,
    process_seconds,
    progress,
    with_flags,
)
from .human import human

__all__ = ["COMMANDS", "build_parser", "entry", "main"]

EXIT_TERMINATED = 128 + signal.SIGTERM  # 143, as a shell reports a process ended by SIGTERM


def build_parser() -> Parser:
    from ... import __version__
    from ...control import SCHEME_NAMES

    parser = Parser(
        prog="harwing",
        description="Flutter of a high-aspect-ratio wing with aileron and hinge dampers.",
    )
    parser.add_argument("--version", action="version", version=f"harwing {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    analyses.add_parsers(sub, SCHEME_NAMES)
    runs.add_parsers(sub, SCHEME_NAMES)
    stability.add_parsers(sub, SCHEME_NAMES)
    design.add_parsers(sub)
    jobs.add_parsers(sub)
    return parser


COMMANDS = {
    **analyses.COMMANDS,
    **runs.COMMANDS,
    **stability.COMMANDS,
    **design.COMMANDS,
    **jobs.COMMANDS,
}


def _run(args) -> dict:
    """The command, with ``--out`` checked first (:func:`..io.check_out`) and replaced as a
    whole: outputs go to a staging folder beside it that replaces ``--out`` only once the
    command has succeeded."""
    if not getattr(args, "out", None):
        return COMMANDS[args.command](args)
    from ..io import Staged

    final = args.out
    with Staged(final, args.command) as tmp:
        args.out = str(tmp)
        try:
            result = COMMANDS[args.command](args)
        finally:
            args.out = final
    return result


def _message(error: BaseException, args) -> str:
    """The one line a failed command prints after its name."""
    if isinstance(error, KeyboardInterrupt):
        return "interrupted"
    if isinstance(error, ValueError):
        return with_flags(str(error), args)
    if isinstance(error, OSError):
        where = f" {error.filename}" if getattr(error, "filename", None) else ""
        return f"--out: cannot write{where}: {error.strerror or error}"
    return f"numerical failure: {error}"


GRACE_S = 1.5
"""Seconds a signal's Python handler is given to unwind the command before the watcher
ends the process itself (:func:`_watch_signals`): inside the bound of 2 s for the whole
exit, with room for the process that supervises a run of several (.supervise)."""


def _watch_signals(command: str):
    """Make SIGINT and SIGTERM end the command promptly even inside a compiled computation.

    Python runs signal handlers in the main thread between bytecodes, so while that thread
    is inside one XLA call (a semi-active grid of long runs: minutes to hours) the handler,
    and with it the unwinding that leaves ``--out`` as it was, waits for the call to
    return. CPython's C-level handler still writes the signal's number to the wakeup fd at
    once: a daemon thread reads it, gives the handler GRACE_S to unwind the command (the
    usual path), and otherwise removes the staging folders itself (``--out`` untouched)
    and ends the process with 128 + the signal's number. Returns the function that stops
    watching."""
    import os
    import socket

    from ..io import abandon_staged

    reader, writer = socket.socketpair()
    writer.setblocking(False)
    previous_fd = signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    done = threading.Event()
    stopping = {signal.SIGINT: "interrupted (SIGINT)", signal.SIGTERM: "terminated (SIGTERM)"}

    def watch():
        while True:
            try:
                numbers = reader.recv(64)
            except OSError:
                return
            if not numbers or done.is_set():
                return
            for number in numbers:
                if number in stopping and not done.wait(GRACE_S):
                    abandon_staged()
                    os.write(2, f"harwing {command}: {stopping[number]}\n".encode())
                    os._exit(128 + number)

    watcher = threading.Thread(target=watch, name="harwing-signals", daemon=True)
    watcher.start()

    def stop() -> None:
        done.set()
        signal.set_wakeup_fd(previous_fd)
        try:  # wake the watcher, which sees `done` and returns, before its socket closes
            writer.send(b"\0")
        except OSError:
            pass
        watcher.join(timeout=1.0)
        writer.close()
        reader.close()

    return stop


def _redeliver(terminated: list, fallback):
    """An unraisable-exception hook for the command's run. A signal's KeyboardInterrupt
    raised inside a callback that Python cannot propagate from (JAX's garbage-collection
    callback, a weakref finaliser) is printed as "Exception ignored ... Traceback" and
    swallowed. Here it is not printed; the signal is sent again, so that its handler runs
    once the callback has returned and the command unwinds from there (``--out`` restored,
    one line, 130 or 143) instead of waiting for the watcher."""
    import os

    def hook(unraisable) -> None:
        if not isinstance(unraisable.exc_value, KeyboardInterrupt):
            fallback(unraisable)
            return
        number = signal.SIGTERM if terminated else signal.SIGINT
        if terminated:
            terminated.clear()  # the handler records it again when it runs
        # From another thread a moment later: sent from here, the handler would run inside
        # this hook, and its exception would be unraisable again.
        threading.Timer(0.01, os.kill, (os.getpid(), number)).start()

    return hook


def _join(args) -> tuple[bool, bool]:
    """Join a run of several processes where the flags or the environment ask for one:
    (whether it is one, whether this process is the one that prints and writes ``--out``).
    A join that does not complete within ``HARWING_JOIN_TIMEOUT_S`` ends the process with
    one line and exit 2 (JAX's own deadline, later, aborts natively)."""
    if not hasattr(args, "coordinator"):
        return False, True
    from ...services import sharding

    timeout = sharding.join_timeout()
    armed = threading.Event()
    armed.set()

    def give_up():
        if armed.is_set():
            print(
                f"harwing {args.command}: distributed: the processes did not all join within "
                f"{timeout:g} s (HARWING_JOIN_TIMEOUT_S); start every process with the same "
                "--coordinator (a host every process resolves) and --num-processes, and a "
                "distinct --process-id in [0, P - 1]",
                file=sys.stderr,
            )
            sys.stderr.flush()
            os._exit(EXIT_INVALID)

    watchdog = threading.Timer(timeout, give_up)
    watchdog.daemon = True
    watchdog.start()
    try:
        setup = sharding.initialize(args.coordinator, args.num_processes, args.process_id)
    finally:
        armed.clear()
        watchdog.cancel()
    if setup is None:
        return False, True
    progress(f"process {setup.process_id} of {setup.num_processes} ({setup.coordinator})")
    if not sharding.is_lead():
        args.out = None
    return True, sharding.is_lead()


def _prog(argv: list[str] | None) -> str:
    """``harwing COMMAND`` before the command line is parsed (the only option ahead of a
    command is --help), so that every refusal starts the same way."""
    words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
    return f"harwing {words[0]}" if words and words[0] in COMMANDS else "harwing"


def main(argv: list[str] | None = None) -> int:
    try:  # before the parser, whose scheme names import JAX
        check_environment()
    except ValueError as e:
        print(f"{_prog(argv)}: {e}", file=sys.stderr)
        return EXIT_INVALID
    args = build_parser().parse_args(argv)
    import jax

    from ...services.resources import enable_compilation_cache

    jax.config.update("jax_enable_x64", True)
    enable_compilation_cache()
    t0 = time.perf_counter()
    terminated = []

    def on_sigterm(signum, frame):  # unwinds like Ctrl-C, so --out's staging is removed
        terminated.append(signum)
        raise KeyboardInterrupt("terminated")

    in_main = threading.current_thread() is threading.main_thread()
    previous = {}
    if in_main:
        previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, on_sigterm)
        # Ctrl-C stops the command however it was started: a background job of a
        # non-interactive shell (`cmd &` in a script) inherits SIGINT ignored, and then
        # Python installs no KeyboardInterrupt handler of its own.
        if not callable(signal.getsignal(signal.SIGINT)):
            previous[signal.SIGINT] = signal.signal(signal.SIGINT, signal.default_int_handler)
    stop_watching = _watch_signals(args.command) if in_main else None
    previous_hook = sys.unraisablehook
    if in_main:
        sys.unraisablehook = _redeliver(terminated, previous_hook)
    several = False
    try:
        # After the handlers: Ctrl-C and SIGTERM end a wait for partners too.
        several, lead = _join(args)
        result = _run(args)
    except EXPECTED_ERRORS as e:
        if terminated and isinstance(e, KeyboardInterrupt):
            print(f"harwing {args.command}: terminated (SIGTERM)", file=sys.stderr)
            return EXIT_TERMINATED
        print(f"harwing {args.command}: {_message(e, args)}", file=sys.stderr)
        return exit_code(e)
    except Exception as e:  # noqa: BLE001 - see below
        if not several:
            raise  # a bug: its traceback
        # Over several processes a collective that fails (Gloo's or NCCL's deadline) means
        # a partner stopped answering; the interpreter's teardown would then abort in
        # jax.distributed's shutdown, so the process ends here.
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(
            f"harwing {args.command}: a partner process stopped answering mid-run ({first[:200]})",
            file=sys.stderr,
        )
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(EXIT_NUMERICAL)
    finally:
        if in_main:  # main may run again in this process (the tests call it in-process)
            sys.unraisablehook = previous_hook
            stop_watching()
            for number, handler in previous.items():
                signal.signal(number, signal.SIG_DFL if handler is None else handler)
    if terminated:  # its exception was swallowed (a gc callback): the command ran on
        print(f"harwing {args.command}: terminated (SIGTERM)", file=sys.stderr)
        return EXIT_TERMINATED
    from ..io import jsonable

    if not lead:  # the lead process prints and writes; the others only computed
        return 0
    if getattr(args, "out", None):
        progress(f"wrote {args.out}")
    result = jsonable(result)
    if args.json:  # what result.json holds (..io.write_run), the version first
        from ... import __version__

        if isinstance(result, dict):
            result = {"harwing_version": __version__, **result}
        print(json.dumps(result))
    else:
        print(human(args.command, result))
    # From the process's start, the imports included, where this is the process's command
    # line; from main's start where main is called with arguments (tests, a Python host).
    since_start = process_seconds() if argv is None else None
    progress(f"done in {time.perf_counter() - t0 if since_start is None else since_start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())


def entry() -> None:
    """The console script: :func:`main`, then the process ends with its code. A command
    stopped by SIGINT or SIGTERM ends at once (``os._exit`` after flushing), without the
    interpreter's teardown, which would wait for a computation already dispatched to XLA
    (measured: 270 s after SIGTERM for a 2000 s semi-active grid) and sometimes crashed
    in JAX's own exit hooks. ``--out`` has been restored by then."""
    import os

    from .supervise import several_processes, supervise

    if several_processes(sys.argv[1:]):
        sys.exit(supervise(sys.argv[1:]))
    code = main()
    if code in (EXIT_TERMINATED, EXIT_INTERRUPTED):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)

    # The command is over and its output written: a signal during the interpreter's
    # teardown (JAX's exit hooks take a while) ends the process quietly with its code,
    # rather than with the raw signal or a traceback from inside a hook.
    def quietly(number, frame):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(128 + number)

    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, quietly)
    sys.exit(code)
