"""`sgi-drake demo`: the paper's cylinder and sphere, both modes, hold checks and a recording."""

from __future__ import annotations

import json

from .common import (
    EXIT_OK,
    InputError,
    _command,
    _load_scenario,
    _print_result,
    run_one,
)


def cmd_demo(args) -> int:
    from pathlib import Path

    from ..hold import hold_check
    from ..report import SCHEMA_VERSION, atomic_write, check_writable_file
    from ..resources import diagrams_dir

    root = diagrams_dir()
    if not str(args.out).strip():
        raise InputError("--out: an empty path")
    html = Path(args.out) / "cylinder" / "recording.html"
    check_writable_file(Path(args.out) / ".probe", "--out")
    for name in ("cylinder", "sphere"):
        for mode in ("corrected", "paper"):
            scenario = _load_scenario(str(root / f"{name}.yaml"))
            out = Path(args.out) / (name if mode == "corrected" else f"{name}-paper")
            messages = []

            def hold_files(folder, result, scenario=scenario, messages=messages):
                # Do the initial and the improved grasp hold the object? (into the run's folder)
                reports = {g: hold_check(scenario, ev, g).to_json()
                           for g, ev in (("initial", result.initial), ("final", result.final))}
                atomic_write(folder / "hold.json",
                             json.dumps({"schema_version": SCHEMA_VERSION, **reports}, indent=1) + "\n")
                parts = [f"{g} {'held' if h['held'] else 'NOT held'} (drift "
                         f"{h['translation_drift_m'] * 1e3:.2f} mm, Σ τ² {h['joint_effort']:.4g})"
                         for g, h in reports.items()]
                messages.append(f"{scenario.name} hold check: {'; '.join(parts)}")

            result, files = run_one(scenario, mode, out, args.quiet,
                                    extra=hold_files if mode == "corrected" else None)
            _print_result(result, files)
            for message in messages:
                print(f"{message}; wrote {out / 'hold.json'}")
    # The cylinder's simulated run, recorded for offline viewing next to its figures.
    from pydrake.geometry import StartMeshcat

    from ..systems import simulate

    scenario = _load_scenario(str(root / "cylinder.yaml"))
    report = simulate(scenario, meshcat=StartMeshcat(), html_path=html)
    print(f"cylinder simulated: {report.termination} after {report.iterations} iterations, "
          f"{report.sim_time:.2f} s simulated in {report.wall_time:.2f} s; wrote {html}")
    return EXIT_OK


def register(sub) -> None:
    """Add the command to the sub-parsers ``sub``."""
    demo = _command(sub, "demo", "the main job: SGI on the paper's cylinder and sphere, both modes, "
                    "the hold check of their initial and final grasps, and the cylinder's simulated "
                    "run recorded as HTML")
    demo.add_argument("--out", metavar="DIR", default="results")
    demo.add_argument("--quiet", action="store_true")
    demo.set_defaults(func=cmd_demo)
