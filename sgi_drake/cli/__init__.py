"""The ``sgi-drake`` command line: one module per command (``register`` adds its parser,
``cmd_*`` runs it), what they share in ``common``. Heavy modules are imported inside each
command so that ``--help`` answers at once."""

from __future__ import annotations

import argparse
import sys

from .. import figures
from . import batch, demo, diagram, gfo, hold, init, sensitivity, simulate
from . import object as object_command
from . import run as run_command
from .batch import cmd_batch
from .common import (
    EPILOG,
    EXIT_BAD_INPUT,
    EXIT_BUSY,
    EXIT_INFEASIBLE,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_SOLVER_FAILED,
    InputError,
    _is_grasp_error,
    _load_heavy_modules,
    _negative_values,
    _on_sigterm,
)
from .demo import cmd_demo
from .diagram import cmd_diagram
from .gfo import cmd_gfo
from .hold import cmd_hold
from .init import cmd_init
from .object import cmd_object
from .run import cmd_run
from .sensitivity import cmd_sensitivity
from .simulate import cmd_simulate

__all__ = ["EXIT_BAD_INPUT", "EXIT_BUSY", "EXIT_INFEASIBLE", "EXIT_INTERRUPTED", "EXIT_OK",
           "EXIT_SOLVER_FAILED", "InputError", "build_parser", "cmd_batch", "cmd_demo", "cmd_diagram",
           "cmd_gfo", "cmd_hold", "cmd_init", "cmd_object", "cmd_run", "cmd_sensitivity", "cmd_simulate",
           "main", "run"]
# --help lists the commands in this order.
COMMANDS = (gfo, sensitivity, run_command, simulate, hold, init, batch, object_command, diagram, demo)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sgi-drake",
        description="Sequential Grasp Improvement (SGI) by sensitivity analysis, on Drake.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.register(sub)
    return parser


# The commands that write figures (costs.png, hand.png): they start the figure helper first.
_DRAWING = ("run", "demo")


def main(argv: list[str] | None = None) -> int:
    import signal

    # First, before any heavy import (see _SIGNALS).
    for signum in (signal.SIGTERM, signal.SIGINT):
        if signal.getsignal(signum) in (signal.SIG_DFL, signal.default_int_handler, None):
            signal.signal(signum, _on_sigterm)
    try:
        parser = build_parser()
        args = parser.parse_args(_negative_values(sys.argv[1:] if argv is None else list(argv)))
        if args.command in _DRAWING:
            figures.start_helper()  # matplotlib loads on another core meanwhile (see figures)
        _load_heavy_modules(args.command)
        return args.func(args)
    except InputError as err:
        print(f"sgi-drake: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("sgi-drake: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as err:
        if _interrupted(err):  # an interrupt inside C code that re-raised it as another error
            print("sgi-drake: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        report = sys.modules.get("sgi_drake.report")
        if report is not None and isinstance(err, report.OutputError):  # an output path
            print(f"sgi-drake: {err}", file=sys.stderr)
            return EXIT_BUSY if isinstance(err, report.OutputBusy) else EXIT_BAD_INPUT
        if not _is_grasp_error(err):
            raise
        where = getattr(args, "scenario", None) or "the scenario"
        print(f"sgi-drake: {where}: its initial grasp is not valid: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        figures.stop_helper()


def _interrupted(err: BaseException) -> bool:
    """Whether ``err`` came of an interrupt: a KeyboardInterrupt among its causes and
    contexts (a SIGTERM while numba loads a cached kernel comes out as "SystemError:
    CPUDispatcher(…) returned a result with an exception set", the interrupt its context)."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


def run() -> None:
    """The console script: ``main``'s exit code, also after an interrupt. (An interrupt that
    reached pydrake's C++ side can make the interpreter re-raise SIGINT as it exits, -2,
    after the command has already cleaned up and said so: exit at once with 130 then.)"""
    code = main()
    if code == EXIT_INTERRUPTED:
        import os

        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
