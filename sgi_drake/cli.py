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


def _load_scenario(path: str):
    from .scenario import ScenarioError, load_scenario

    try:
        return load_scenario(path)
    except ScenarioError as err:
        raise InputError(str(err)) from None


def _parse_p(text: str | None, scenario):
    import numpy as np

    from .scenario import NUM_PARAMETERS

    if text is None:
        return scenario.initial_parameters
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"--p: expected {NUM_PARAMETERS} comma-separated numbers") from None
    if len(values) != NUM_PARAMETERS or not all(np.isfinite(values)):
        raise InputError(f"--p: expected {NUM_PARAMETERS} finite numbers, got {len(values)}")
    return np.array(values)


def cmd_sensitivity(args) -> int:
    from .evaluation import GfoInfeasibleError
    from .kinematics import IkError
    from .sensitivities import sensitivity

    scenario = _load_scenario(args.scenario)
    p = _parse_p(args.p, scenario)
    try:
        s = sensitivity(scenario, p)
    except (GfoInfeasibleError, IkError) as err:
        raise InputError(f"--p: no valid grasp there: {err}") from None
    ev = s.evaluation
    if args.json:
        out = {"scenario": scenario.name, "parameters": scenario.parameter_names(),
               "p": ev.p.tolist(), "z": ev.z, "F": ev.F,
               "inv_manipulability": ev.inv_manipulability,
               "joint_limit_measure": ev.joint_limit_measure, "q": ev.q.tolist(),
               "forces_local": ev.forces_local.tolist(), "lambda": ev.lam.tolist(),
               "mu": ev.mu.tolist(), "contacts": list(ev.gfo.contacts), **s.to_json()}
        print(json.dumps(out))
        return EXIT_OK
    w = scenario.weights
    print(f"{scenario.name}: z = {ev.z:.6g} = {w.w1:g}·F({ev.F:.6g} N) + {w.w2:.3g}/M({ev.manipulability:.3g})"
          f" + {w.w3:g}·Q({ev.joint_limit_measure:.6g})")
    print(f"{'parameter':>14s} {'value':>12s} {'dz/dp':>12s} {'dF/dp':>12s} {'d(1/M)/dp':>12s} {'dQ/dp':>12s}")
    for name, *vals in zip(scenario.parameter_names(), ev.p, s.dz_dp, s.dF_dp,
                           s.dinv_manipulability_dp, s.djoint_limit_measure_dp, strict=True):
        print(f"{name:>14s} " + " ".join(f"{v:12.5g}" for v in vals))
    for warning in s.warnings:
        print(f"warning: {warning}", file=sys.stderr)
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

    sens = sub.add_parser(
        "sensitivity",
        help="z(p), its three terms and all derivatives at a grasp of a scenario",
        description="Evaluate z = w1·F + w2/M + w3·Q at p (default: the scenario's initial "
        "grasp) and its derivatives with respect to all 16 parameters (contacts' surface "
        "coordinates in finger order thumb…little, then the wrist pose X_OH as x, y, z [m], "
        "roll, pitch, yaw [rad]).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sens.add_argument("scenario", metavar="SCENARIO", help="scenario YAML, e.g. diagrams/cylinder.yaml")
    sens.add_argument("--p", metavar="V1,V2,...", help="the 16 parameters, comma separated")
    sens.add_argument("--json", action="store_true", help="print JSON instead of a table")
    sens.set_defaults(func=cmd_sensitivity)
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
