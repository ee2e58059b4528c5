"""The ``sgi-drake`` command line. Heavy modules are imported inside each command so
that ``--help`` answers at once."""

from __future__ import annotations

import argparse
import json
import sys

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_INFEASIBLE = 3
EXIT_SOLVER_FAILED = 4

EPILOG = """exit codes:
  0  success (for `run`: a finished run, whatever its termination reason)
  2  bad input: unreadable file, malformed JSON/YAML, a missing, unknown or ill-typed
     field, an out-of-range value; the message names the file, line and field
  3  gfo: the single grasp given is infeasible (no force closure for its load)
  4  gfo: the solver failed on the single grasp given
"""


class InputError(Exception):
    """Bad input: printed as one line on stderr, exit code 2."""


def _read_text(path: str) -> str:
    if path == "-":
        return sys.stdin.read()
    try:
        with open(path, encoding="utf-8") as stream:
            return stream.read()
    except OSError as err:
        raise InputError(f"{path}: cannot read: {err.strerror}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None


def _gfo_records(path: str, text: str):
    """(line number, parsed object or error message) for each grasp in the input."""
    if path.endswith(".jsonl"):
        items = [(n, line) for n, line in enumerate(text.splitlines(), 1) if line.strip()]
        if not items:
            raise InputError(f"{path}: no grasps (the file is empty)")
    elif path == "-" or path.endswith(".json"):
        items = [(1, text)]
    else:
        raise InputError(f"{path}: expected a .json or .jsonl file, or - for stdin")
    for line_no, chunk in items:
        try:
            yield line_no, json.loads(chunk), None
        except json.JSONDecodeError as err:
            line = line_no + err.lineno - 1
            yield line, None, f"malformed JSON: {err.msg} (column {err.colno})"


def cmd_gfo(args) -> int:
    from .gfo import GfoSolver
    from .grasp_io import GraspInputError, grasp_from_json

    text = _read_text(args.file)
    solvers: dict = {}
    outcomes = []
    for line_no, obj, error in _gfo_records(args.file, text):
        if error is None:
            try:
                grasp = grasp_from_json(obj)
            except GraspInputError as err:
                error = str(err)
        if error is not None:
            print(f"{args.file}:{line_no}: {error}", file=sys.stderr)
            outcomes.append("bad")
            continue
        key = (grasp.num_contacts, grasp.friction[0])
        solver = solvers.setdefault(key, GfoSolver(grasp.num_contacts, grasp.friction))
        result = solver.solve(grasp.G(), grasp.w_ext())
        print(json.dumps(result.to_json()), flush=True)
        outcomes.append(result.status)
    if "bad" in outcomes:
        return EXIT_BAD_INPUT
    if len(outcomes) == 1 and outcomes[0] == "infeasible":
        return EXIT_INFEASIBLE
    if len(outcomes) == 1 and outcomes[0] == "failed":
        return EXIT_SOLVER_FAILED
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sgi-drake",
        description="Sequential Grasp Improvement (SGI) by sensitivity analysis, on Drake.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    gfo = sub.add_parser(
        "gfo",
        help="grasping force optimization of grasps given as JSON",
        description="Solve the GFO (min √Σfn², hard-finger friction cones) for each grasp "
        "and print one JSON object per grasp on stdout. FILE is .json (one grasp), "
        ".jsonl (one grasp a line; valid lines are answered even if others are bad) "
        "or - (one grasp on stdin).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    gfo.add_argument("file", metavar="FILE")
    gfo.set_defaults(func=cmd_gfo)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InputError as err:
        print(f"sgi-drake: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("sgi-drake: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
