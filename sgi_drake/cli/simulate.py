"""`sgi-drake simulate SCENARIO`: SGI commanding the hand in a simulated Diagram."""

from __future__ import annotations

from .common import (
    EXIT_INFEASIBLE,
    EXIT_OK,
    InputError,
    _check_max_iterations,
    _check_mode,
    _command,
    _load_scenario,
)


def cmd_simulate(args) -> int:
    import math
    import sys
    import time

    scenario = _load_scenario(args.scenario)
    if not (math.isfinite(args.time_cap) and 0 < args.time_cap <= 3600):
        raise InputError("--time-cap: must be > 0 and at most 3600 s")
    if not (math.isfinite(args.period) and 1e-3 <= args.period <= 10):
        raise InputError("--period: must be in [0.001, 10] s")
    _check_max_iterations(args.max_iterations)
    cameras = None
    if args.cameras is not None or args.noise is not None:
        from ..cameras import CameraSettings

        cameras = CameraSettings(count=3 if args.cameras is None else args.cameras, noise=args.noise or 0.0)
        try:
            cameras.check()
        except ValueError as err:
            raise InputError(f"--{err}") from None
    if args.html is not None:
        from ..report import check_writable_file

        check_writable_file(args.html, "--html")  # OutputError: exit 2 (main)
    meshcat = None
    if args.html or args.meshcat:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
    from ..systems import CloudPlanningError, simulate

    _check_mode(scenario, args.mode)
    try:
        report = simulate(scenario, args.mode, args.period, args.max_iterations, args.time_cap,
                          meshcat=meshcat, html_path=args.html, cameras=cameras)
    except CloudPlanningError as err:
        print(f"sgi-drake simulate: {args.scenario}: SGI cannot start on the cameras' cloud: {err}",
              file=sys.stderr)
        return EXIT_INFEASIBLE
    tips = max(report.fingertip_errors, default=float("nan"))
    wrist = max(report.wrist_errors, default=float("nan"))
    print(f"{scenario.name} ({args.mode}): SGI {report.termination} after {report.iterations} iterations; "
          f"simulated {report.sim_time:.2f} s in {report.wall_time:.2f} s wall; worst tracking before an "
          f"update: fingertips {tips * 1000:.3f} mm, wrist {wrist * 1000:.3f} mm")
    if report.cloud is not None:
        c = report.cloud
        print(f"cameras: {cameras.count} saw {c['points']} points of the object (depth noise "
              f"{cameras.noise * 1e3:g} mm; {c['file']}); the final grasp: z {c['z_cloud']:.5g} on the "
              f"cloud, {c['z_true']:.5g} on the true object, contacts within "
              f"{c['contact_distance'] * 1e3:.3g} mm of its surface")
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
        "--meshcat also keeps the live server open and prints its URL. With --cameras, SGI plans on the "
        "point cloud the cameras see (the recording shows it) and the summary says how the final grasp "
        "does on the true object.")
    sim.add_argument("scenario", metavar="SCENARIO")
    sim.add_argument("--mode", choices=("paper", "corrected"), default="corrected")
    sim.add_argument("--html", metavar="FILE")
    sim.add_argument("--meshcat", action="store_true")
    sim.add_argument("--period", type=float, default=0.05, help="SGI update period [s]")
    sim.add_argument("--time-cap", type=float, default=60.0, help="simulated seconds at most")
    sim.add_argument("--max-iterations", type=int, metavar="N")
    sim.add_argument("--cameras", type=int, metavar="N",
                     help="SGI plans on what N simulated depth cameras see of the object (1-12; a ring "
                          "around it, 0.35 m away, 30° up (from 3 on, every other one 30° down); the hand "
                          "hidden from them)")
    sim.add_argument("--noise", type=float, metavar="SIGMA",
                     help="the cameras' depth noise σ along each ray [m] (default 0; implies --cameras 3)")
    sim.set_defaults(func=cmd_simulate)

