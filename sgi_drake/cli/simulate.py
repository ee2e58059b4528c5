"""`sgi-drake simulate SCENARIO`: SGI commanding the hand in a simulated Diagram."""

from __future__ import annotations

from .common import (
    EXIT_OK,
    InputError,
    _check_max_iterations,
    _check_mode,
    _command,
    _load_scenario,
)


def cmd_simulate(args) -> int:
    import math
    import time

    scenario = _load_scenario(args.scenario)
    if not (math.isfinite(args.time_cap) and 0 < args.time_cap <= 3600):
        raise InputError("--time-cap: must be > 0 and at most 3600 s")
    if not (math.isfinite(args.period) and 1e-3 <= args.period <= 10):
        raise InputError("--period: must be in [0.001, 10] s")
    _check_max_iterations(args.max_iterations)
    if args.html is not None:
        from ..report import check_writable_file

        check_writable_file(args.html, "--html")  # OutputError: exit 2 (main)
    meshcat = None
    if args.html or args.meshcat:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
    from ..systems import simulate

    _check_mode(scenario, args.mode)
    report = simulate(scenario, args.mode, args.period, args.max_iterations, args.time_cap,
                      meshcat=meshcat, html_path=args.html)
    tips = max(report.fingertip_errors, default=float("nan"))
    wrist = max(report.wrist_errors, default=float("nan"))
    print(f"{scenario.name} ({args.mode}): SGI {report.termination} after {report.iterations} iterations; "
          f"simulated {report.sim_time:.2f} s in {report.wall_time:.2f} s wall; worst tracking before an "
          f"update: fingertips {tips * 1000:.3f} mm, wrist {wrist * 1000:.3f} mm")
    if args.html:
        print(f"wrote {args.html} ({report.html_bytes / 1e6:.2f} MB, plays back offline)")
    if args.meshcat:
        print(f"Meshcat: {meshcat.web_url()}  (Ctrl-C to quit)")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return EXIT_OK


def register(sub) -> None:
    """Add the command to the sub-parsers ``sub``."""
    sim = _command(
        sub, "simulate",
        "simulate SGI commanding the hand in a Drake Diagram, optionally recorded in Meshcat",
        "Build the Diagram (hand on an actuated wrist, fixed object, SGI controller with PD "
        "and Jᵀf feedforward), simulate until SGI ends or --time-cap, and report tracking errors. "
        "--html writes the Meshcat recording as a self-contained HTML file that plays back offline; "
        "--meshcat also keeps the live server open and prints its URL.")
    sim.add_argument("scenario", metavar="SCENARIO")
    sim.add_argument("--mode", choices=("paper", "corrected"), default="corrected")
    sim.add_argument("--html", metavar="FILE")
    sim.add_argument("--meshcat", action="store_true")
    sim.add_argument("--period", type=float, default=0.05, help="SGI update period [s]")
    sim.add_argument("--time-cap", type=float, default=60.0, help="simulated seconds at most")
    sim.add_argument("--max-iterations", type=int, metavar="N")
    sim.set_defaults(func=cmd_simulate)

