"""`sgi-drake run SCENARIO`: Sequential Grasp Improvement on a scenario."""

from __future__ import annotations

from .common import (
    EXIT_OK,
    InputError,
    _check_max_iterations,
    _check_mode,
    _command,
    _load_scenario,
    _print_result,
    run_one,
)


def cmd_run(args) -> int:
    from pathlib import Path

    scenario = _load_scenario(args.scenario)
    _check_max_iterations(args.max_iterations)
    if args.out is not None and not args.out.strip():
        raise InputError("--out: an empty path (leave --out out for results/<name>)")
    out = Path(args.out) if args.out is not None else Path("results") / scenario.name
    _check_mode(scenario, args.mode)
    result, files = run_one(scenario, args.mode, out, args.quiet, args.max_iterations)
    _print_result(result, files)
    return EXIT_OK


def register(sub) -> None:
    """Add the command to the sub-parsers ``sub``."""
    run = _command(
        sub, "run", "run Sequential Grasp Improvement on a scenario",
        "Run SGI from the scenario's initial grasp and write trace.csv, summary.json, "
        "costs.png and hand.png to --out (default results/<name>/). `paper` mode is the paper's "
        "Alg. 1 (first-order propagation of the optimal state); `corrected` mode re-solves the "
        "state at every step and controls the step against the true z.")
    run.add_argument("scenario", metavar="SCENARIO")
    run.add_argument("--mode", choices=("paper", "corrected"), default="corrected")
    run.add_argument("--out", metavar="DIR")
    run.add_argument("--max-iterations", type=int, metavar="N", help="override the scenario's cap")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=cmd_run)

