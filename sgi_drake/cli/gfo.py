"""`sgi-drake gfo FILE`: the GFO of grasps given as JSON."""

from __future__ import annotations

import sys

from .common import (
    EXIT_BAD_INPUT,
    EXIT_INFEASIBLE,
    EXIT_OK,
    EXIT_SOLVER_FAILED,
    InputError,
    _command,
    _read_text,
)


def _gfo_records(path: str, text: str):
    """(line number, grasp text) for each grasp in the input; lines count ``\n`` only."""
    if path.endswith(".jsonl"):
        items = [(n, line) for n, line in enumerate(text.split("\n"), 1) if line.strip()]
        if not items:
            raise InputError(f"{path}: no grasps (the file is empty)")
        return items
    if path == "-" or path.endswith(".json"):
        return [(1, text)]
    raise InputError(f"{path}: expected a .json or .jsonl file, or - for stdin")


def cmd_gfo(args) -> int:
    import orjson

    from ..gfo import GfoSolver
    from ..grasp_io import GraspInputError, grasp_from_json, parse_json
    from ..report import SCHEMA_VERSION

    text = _read_text(args.file)
    out = sys.stdout.buffer
    solvers: dict = {}  # one program per (number of contacts, friction)
    outcomes = []
    for line_no, chunk in _gfo_records(args.file, text):
        try:
            grasp = grasp_from_json(parse_json(chunk))
        except GraspInputError as err:
            print(f"{args.file}:{line_no + err.line - 1}: {err}", file=sys.stderr)
            outcomes.append("bad")
            continue
        key = (grasp.num_contacts, float(grasp.friction[0]))
        solver = solvers.get(key)
        if solver is None:
            solver = solvers[key] = GfoSolver(grasp.num_contacts, grasp.friction)
        result = solver.solve(grasp.G(), grasp.w_ext())
        out.write(orjson.dumps({"schema_version": SCHEMA_VERSION, "line": line_no, **result.to_json()},
                               option=orjson.OPT_APPEND_NEWLINE))
        outcomes.append(result.status)
    out.flush()
    if "bad" in outcomes:
        return EXIT_BAD_INPUT
    if len(outcomes) == 1 and outcomes[0] == "infeasible":
        return EXIT_INFEASIBLE
    if len(outcomes) == 1 and outcomes[0] == "failed":
        return EXIT_SOLVER_FAILED
    return EXIT_OK


def register(sub) -> None:
    """Add the command to the sub-parsers ``sub``."""
    gfo = _command(
        sub, "gfo", "grasping force optimization of grasps given as JSON",
        "Solve the GFO (min √Σfn², hard-finger friction cones) for each grasp "
        "and print one JSON object per grasp on stdout. FILE is .json (one grasp), "
        ".jsonl (one grasp a line; valid lines are answered even if others are bad) "
        "or - (one grasp on stdin).")
    gfo.add_argument("file", metavar="FILE")
    gfo.set_defaults(func=cmd_gfo)

