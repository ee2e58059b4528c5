"""`sgi-drake hold SCENARIO`: does a grasp hold the object in Drake's contact simulation?"""

from __future__ import annotations

import json

from .common import (
    EXIT_OK,
    InputError,
    _command,
    _load_scenario,
)


def cmd_hold(args) -> int:
    scenario = _load_scenario(args.scenario)
    from ..evaluation import GfoInfeasibleError
    from ..hold import (
        TIME_STEP,
        HoldInputError,
        InfeasibleDirection,
        check_arguments,
        grasp_evaluation,
        hold_check,
        hold_check_directions,
    )
    from ..report import SCHEMA_VERSION, check_writable_file

    time_step = TIME_STEP if args.time_step is None else args.time_step
    try:  # before the SGI run that --grasp final needs
        check_arguments(args.grasp, args.duration, args.friction, args.mass, args.friction_margin,
                        time_step, args.gravity_directions)
    except HoldInputError as err:
        raise InputError(f"--{err.field.replace('_', '-')}: {err.reason}") from None
    if args.html is not None:
        if args.gravity_directions is not None:
            raise InputError("--html: records one simulation; not with --gravity-directions")
        check_writable_file(args.html, "--html")  # OutputError: exit 2 (main)

    meshcat = None
    if args.html:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
    evaluation = grasp_evaluation(scenario, args.grasp)
    options = {"duration": args.duration, "friction": args.friction, "mass": args.mass,
               "friction_margin": args.friction_margin, "time_step": time_step}
    try:
        if args.gravity_directions is not None:
            reports = hold_check_directions(scenario, evaluation, args.grasp, args.gravity_directions,
                                            **options)
        else:
            reports = [hold_check(scenario, evaluation, args.grasp, meshcat=meshcat, html_path=args.html,
                                  **options)]
    except GfoInfeasibleError as err:
        raise InputError(f"--friction-margin {args.friction_margin:g}: {err}") from None
    if args.json:
        if args.gravity_directions is None:
            out = {"schema_version": SCHEMA_VERSION, "scenario": scenario.name, **reports[0].to_json()}
        else:
            out = {"schema_version": SCHEMA_VERSION, "scenario": scenario.name, "grasp": args.grasp,
                   "held": all(r.held for r in reports), "directions": [r.to_json() for r in reports]}
        print(json.dumps(out))
        return EXIT_OK
    for r in reports:
        if isinstance(r, InfeasibleDirection):
            print(f"{scenario.name}, {r.grasp} grasp (gravity {[round(g, 3) for g in r.gravity]} m/s²): "
                  f"NOT held ({r.reason}; not simulated)")
        else:
            _print_hold(scenario, r, args.gravity_directions is not None)
    if args.gravity_directions is not None:
        held = sum(r.held for r in reports)
        print(f"{scenario.name}, {args.grasp} grasp: held in {held} of {len(reports)} gravity directions")
    if args.html:
        print(f"wrote {args.html}")
    return EXIT_OK


def _print_hold(scenario, r, direction: bool) -> None:
    import numpy as np

    if r.held:
        verdict = "held"
    elif r.in_bounds:
        verdict = (f"NOT held (in bounds for {r.duration_s:g} s, but its creep reaches "
                   f"{r.projected_drift_m * 1e3:.2f} mm, {r.projected_rotation_deg:.2f} deg at "
                   f"{r.horizon_s:g} s)")
    else:
        verdict = f"NOT held (out of bounds after {r.held_for_s:.2f} s"
        if r.dropped_at_s is not None:
            verdict += f", dropped: 5 cm away after {r.dropped_at_s:.2f} s, simulation stopped"
        verdict += ")"
    gravity = f" (gravity {np.round(r.gravity, 3).tolist()} m/s²)" if direction else ""
    print(f"{scenario.name}, {r.grasp} grasp{gravity}: {verdict}; drift "
          f"{r.translation_drift_m * 1e3:.3f} mm, "
          f"{r.rotation_drift_deg:.3f} deg over {r.duration_s:g} s (bound 2 mm, 2 deg), creep "
          f"{r.creep_rate_m_per_s * 1e3:.4f} mm/s; max slip {r.max_slip_m * 1e3:.3f} mm; joint effort "
          f"{r.joint_effort:.4g} N²m²; contact forces within {r.force_error_n:.3f} N of f_cmd "
          f"(μ {r.friction:g} simulated, f_cmd for μ/{r.friction_margin:g}, mass {r.mass:g} kg, "
          f"h {r.time_step_s:g} s)")


def register(sub) -> None:
    """Add the command to the sub-parsers ``sub``."""
    hold = _command(
        sub, "hold", "check in Drake's contact simulation that a grasp holds the object",
        "Simulate the grasp with the object free under gravity: the palm fixed at the grasp's "
        "wrist pose, fingers under soft PD toward the touching configuration plus τ = Jᵀf_cmd "
        "(f_cmd: the GFO forces for friction μ/--friction-margin), the object handed over by a "
        "fading fixture, then held --duration s by the contacts alone (point contact, SAP, "
        "--time-step). Held: within 2 mm and 2 deg for the whole hold and, at the creep measured "
        "over its second half, still at 60 s. "
        "Reports drift, slip, joint effort Σ τ² and simulated vs commanded contact forces; "
        "exit 0 whenever the check ran, whatever it found. --friction / --mass change only the "
        "simulated object (a grasp weaker than planned).")
    hold.add_argument("scenario", metavar="SCENARIO")
    hold.add_argument("--grasp", choices=("initial", "final"), default="final",
                      help="the scenario's initial grasp or where corrected SGI ends (default)")
    hold.add_argument("--duration", type=float, default=2.0,
                      help="hold time [s] after the hand-over (at most 600)")
    hold.add_argument("--friction", type=float, help="simulated μ (default: the scenario's)")
    hold.add_argument("--mass", type=float, help="simulated mass [kg] (default: the scenario's)")
    hold.add_argument("--friction-margin", type=float, default=1.25,
                      help="friction safety factor of the commanded forces (default 1.25)")
    hold.add_argument("--time-step", type=float, default=None,
                      help="the plant's time step [s] (default 0.00025; SAP's friction creep grows "
                      "with it)")
    hold.add_argument("--gravity-directions", type=int, default=None, metavar="N",
                      help="the field's gravity test: gravity along +x, -x, +y, -y, +z, -z of the "
                      "object (the first N of them), forces re-planned for each")
    hold.add_argument("--json", action="store_true", help="print the report as JSON")
    hold.add_argument("--html", metavar="FILE", help="save the Meshcat recording as HTML")
    hold.set_defaults(func=cmd_hold)

