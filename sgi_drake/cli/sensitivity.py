"""`sgi-drake sensitivity SCENARIO`: z(p), its terms and derivatives at a grasp."""

from __future__ import annotations

import json
import sys

from .common import (
    EXIT_OK,
    InputError,
    _command,
    _load_scenario,
)


def _parse_p(text: str | None, scenario):
    import numpy as np

    NUM_PARAMETERS = scenario.num_parameters  # noqa: N806 (2 per contact + 6)
    if text is None:
        return scenario.initial_parameters
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"--p: expected {NUM_PARAMETERS} comma-separated numbers") from None
    if len(values) != NUM_PARAMETERS:
        raise InputError(f"--p: expected {NUM_PARAMETERS} numbers, got {len(values)}")
    bad = [i for i, v in enumerate(values) if not np.isfinite(v)]
    if bad:
        raise InputError(f"--p: value {bad[0] + 1} ({values[bad[0]]}) is not a finite number")
    return np.array(values)


def cmd_sensitivity(args) -> int:
    from ..evaluation import GfoInfeasibleError
    from ..hands.kinematics import IkError
    from ..sensitivities import sensitivity

    scenario = _load_scenario(args.scenario)
    p = _parse_p(args.p, scenario)
    try:
        s = sensitivity(scenario, p)
    except (GfoInfeasibleError, IkError) as err:
        where = "--p: no valid grasp there" if args.p is not None else \
            f"{args.scenario}: its initial grasp is not valid"
        raise InputError(f"{where}: {err}") from None
    ev = s.evaluation
    if args.json:
        from ..report import SCHEMA_VERSION

        out = {"schema_version": SCHEMA_VERSION, "scenario": scenario.name,
               "parameters": scenario.parameter_names(),
               "p": ev.p.tolist(), "z": ev.z, "F": ev.F,
               "inv_manipulability": ev.inv_manipulability,
               "joint_limit_measure": ev.joint_limit_measure, "q": ev.q.tolist(),
               "forces_local": ev.forces_local.tolist(), "lambda": ev.lam.tolist(),
               "mu": ev.mu.tolist(), "contacts": list(ev.gfo.contacts), **s.to_json()}
        print(json.dumps(out))
        return EXIT_OK
    w = scenario.weights
    print(f"{scenario.name}: z = {ev.z:.6g} = {w.w1:g}·F({ev.F:.6g} N)"
          f" + {w.w2:.3g}/M({ev.manipulability:.3g}) + {w.w3:g}·Q({ev.joint_limit_measure:.6g})")
    header = ("parameter", "value", "dz/dp", "dF/dp", "d(1/M)/dp", "dQ/dp")
    print(f"{header[0]:>14s} " + " ".join(f"{h:>12s}" for h in header[1:]))
    for name, *vals in zip(scenario.parameter_names(), ev.p, s.dz_dp, s.dF_dp,
                           s.dinv_manipulability_dp, s.djoint_limit_measure_dp, strict=True):
        print(f"{name:>14s} " + " ".join(f"{v:12.5g}" for v in vals))
    for warning in s.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    return EXIT_OK


def register(sub) -> None:
    """Add the command to the sub-parsers ``sub``."""
    sens = _command(
        sub, "sensitivity", "z(p), its three terms and all derivatives at a grasp of a scenario",
        "Evaluate z = w1·F + w2/M + w3·Q at p (default: the scenario's initial "
        "grasp) and its derivatives with respect to all its parameters (contacts' surface "
        "coordinates in the scenario's finger order, then the wrist pose X_OH as x, y, z [m], "
        "roll, pitch, yaw [rad]: 16 for the DLR/HIT II's five fingers).")
    sens.add_argument("scenario", metavar="SCENARIO", help="scenario YAML, e.g. diagrams/cylinder.yaml")
    sens.add_argument("--p", metavar="V1,V2,...",
                      help="the scenario's parameters (2 per contact + 6), comma separated")
    sens.add_argument("--json", action="store_true", help="print JSON instead of a table")
    sens.set_defaults(func=cmd_sensitivity)

