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
EXIT_BUSY = 5
EXIT_INTERRUPTED = 130

EPILOG = """exit codes:
  0  success (for `run`: a finished run, whatever its termination reason; for `hold`:
     the check ran, whether or not the object was held)
  2  bad input: unreadable file, malformed JSON/YAML, a missing, unknown or ill-typed
     field, an out-of-range value; the message names the file, line and field
  3  gfo: the single grasp given is infeasible (no force closure for its load);
     init: no feasible grasp was found (the message counts why the draws failed)
     (for `hold`, no forces holding the object at the --friction-margin given is exit 2)
  4  gfo: the solver failed on the single grasp given;
     batch: jobs were left without a row because their worker died (--resume runs them)
  5  run/demo: another run is writing the same --out folder now (nothing was done)
  130  interrupted (Ctrl-C or SIGTERM); no half-written output file or folder is left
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

    from .gfo import GfoSolver
    from .grasp_io import GraspInputError, grasp_from_json, parse_json
    from .report import SCHEMA_VERSION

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


def _load_scenario(path: str):
    """The scenario at ``path``, with its initial joint angles inside the joint limits."""
    from .scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(path)
    except ScenarioError as err:
        raise InputError(str(err)) from None
    if scenario.initial_q:
        import numpy as np

        kin = scenario.problem().kinematics
        q = np.asarray(scenario.initial_q)
        bad = np.flatnonzero((q < kin.lower) | (q > kin.upper))
        if bad.size:
            i = int(bad[0])
            raise InputError(f"{path}: initial_q[{i}]: {q[i]:.4g} rad is outside the joint's limits "
                             f"[{kin.lower[i]:.4g}, {kin.upper[i]:.4g}]")
    return scenario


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
    from .evaluation import GfoInfeasibleError
    from .hands.kinematics import IkError
    from .sensitivities import sensitivity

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
        from .report import SCHEMA_VERSION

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


class Progress:
    """A one-line progress bar on stderr (only on a terminal)."""

    def __init__(self, total: int, label: str, enabled: bool):
        self.total, self.label = total, label
        self.enabled = enabled and sys.stderr.isatty()

    def __call__(self, i: int, record) -> None:
        if not self.enabled:
            return
        done = int(30 * i / self.total)
        bar = "#" * done + "." * (30 - done)
        sys.stderr.write(f"\r{self.label} [{bar}] {i}/{self.total} z={record.z:.5g}")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def run_one(scenario, mode: str, out_dir, quiet: bool, max_iterations: int | None = None, extra=None):
    """SGI on ``scenario`` into ``out_dir``, written whole or not at all (``run_directory``);
    ``extra(folder, result)`` may add files to it before it is published."""
    from pathlib import Path

    from .report import run_directory, verify_final, write_outputs
    from .sgi import Sgi

    out_dir = Path(out_dir)
    with run_directory(out_dir) as folder:  # OutputError: exit 2, OutputBusy: exit 5 (main)
        total = max_iterations or scenario.sgi.max_iterations
        progress = Progress(total, f"{scenario.name} ({mode})", not quiet)
        sgi = Sgi(scenario, mode, max_iterations, progress)
        try:
            sgi.start()
            if sgi.done:  # the initial grasp already breaks the scenario's margins
                raise InputError(f"{scenario.source or scenario.name}: {sgi.detail}")
            while sgi.step() is not None:
                pass
        finally:
            progress.close()
        result = sgi.result()
        verification = verify_final(scenario, result)
        files = write_outputs(folder, scenario, result, verification)
        if extra is not None:
            extra(folder, result)
    return result, {name: out_dir / path.name for name, path in files.items()}


def _print_result(result, files) -> None:
    i, f = result.initial, result.final
    print(f"{result.scenario} ({result.mode}): {result.termination} after {result.iterations} iterations "
          f"in {result.wall_time_s:.2f} s; z {i.z:.5g} -> {f.z:.5g}, F {i.F:.4g} -> {f.F:.4g} N, "
          f"1/M {i.inv_manipulability:.4g} -> {f.inv_manipulability:.4g}, "
          f"Q {i.joint_limit_measure:.4g} -> {f.joint_limit_measure:.4g}; "
          f"wrote {files['summary'].parent}/")


# Signals: SIGTERM and SIGINT end a command as Ctrl-C does (KeyboardInterrupt: exit 130,
# the atomic writes clean up). While the heavy modules load they are only recorded, then
# raised: a KeyboardInterrupt inside pydrake's C++ module initialisation comes out as
# "ImportError: initialization failed" (measured), a traceback instead of exit 130.
_SIGNALS = {"deferring": False, "pending": None}
# What each command imports; loaded up front, under the deferral (pydrake's and numba's
# initialisation is what a signal must not interrupt).
_DRAKE_MODULES = ("pydrake.common.value", "pydrake.math", "pydrake.autodiffutils", "pydrake.solvers",
                  "pydrake.geometry", "pydrake.multibody.tree", "pydrake.multibody.math",
                  "pydrake.multibody.plant", "pydrake.multibody.parsing",
                  "pydrake.multibody.inverse_kinematics", "pydrake.systems.framework",
                  "pydrake.systems.analysis", "pydrake.systems.primitives", "numba")
_HEAVY_IMPORTS = {"gfo": ("pydrake.solvers", "numba"), "object": ("numba", "trimesh")}


def _on_sigterm(signum, frame):
    if _SIGNALS["deferring"]:
        _SIGNALS["pending"] = signum
        return
    raise KeyboardInterrupt


def _load_heavy_modules(command: str) -> None:
    """Import what ``command`` needs with signals deferred; a signal that came meanwhile
    is raised (as KeyboardInterrupt) once the imports are complete."""
    import importlib

    _SIGNALS["deferring"] = True
    try:
        for name in _HEAVY_IMPORTS.get(command, _DRAKE_MODULES):
            importlib.import_module(name)
    finally:
        _SIGNALS["deferring"] = False
    if _SIGNALS["pending"] is not None:
        raise KeyboardInterrupt


def cmd_init(args) -> int:
    import math
    import os
    from pathlib import Path

    import yaml

    from . import __version__
    from .grasp_search import find_initial_grasps
    from .hands import HandError, load_hand
    from .report import atomic_write, check_writable_file
    from .scenario import ScenarioError, load_object_file, load_scenario

    if args.seed < 0:
        raise InputError(f"--seed: must be >= 0, got {args.seed}")
    if not 1 <= args.attempts <= 100_000:
        raise InputError(f"--attempts: must be between 1 and 100000, got {args.attempts}")
    if not (math.isfinite(args.time_limit) and 0 < args.time_limit <= 36000):
        raise InputError(f"--time-limit: must be in (0, 36000] s, got {args.time_limit}")
    if args.count is not None and not 1 <= args.count <= 10_000:
        raise InputError(f"--count: must be between 1 and 10000, got {args.count}")
    if not 1 <= args.workers <= 256:
        raise InputError(f"--workers: must be between 1 and 256, got {args.workers}")
    if not 0 <= args.gravity_directions <= 6:
        raise InputError(f"--gravity-directions: expected 0 to 6, got {args.gravity_directions}")
    count = args.count or 1
    out = Path(args.out)
    if args.count is None:
        check_writable_file(out, "--out")
        outputs = [out]
    else:  # --out is a folder: DIR/grasp_000.yaml, …
        if out.exists() and not out.is_dir():
            raise InputError(f"--out {out}: with --count, --out is a folder (this is a file)")
        outputs = [out / f"grasp_{k:03d}.yaml" for k in range(count)]
        check_writable_file(outputs[0], "--out")
    try:
        spec, block, gravity = load_object_file(args.object)
    except ScenarioError as err:
        raise InputError(str(err)) from None
    if spec.shape == "mesh":  # the written scenario's mesh path is relative to it
        block["file"] = os.path.relpath(spec.path.resolve(), outputs[0].resolve().parent)
    fingers = [f.strip() for f in args.fingers.split(",")] if args.fingers else None
    try:
        hand = load_hand(args.hand)
        hand.select(fingers)
    except HandError as err:
        option = "--fingers" if str(err).startswith("fingers:") else "--hand"
        raise InputError(f"{option}: {err}") from None
    if fingers is not None and len(fingers) < 2:
        raise InputError("--fingers: a grasp needs at least 2 fingers")
    name = args.name or (out.stem if args.count is None else "grasp")
    progress = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    found, tally = find_initial_grasps(spec, block, args.seed, gravity, count=count, attempts=args.attempts,
                                       time_limit=args.time_limit, name=name, progress=progress,
                                       hand=args.hand, fingers=fingers, workers=args.workers,
                                       gravity_directions=args.gravity_directions)
    options = ((f" --hand {args.hand}" if args.hand else "")
               + (f" --fingers {args.fingers}" if fingers else "")
               + (f" --gravity-directions {args.gravity_directions}" if args.gravity_directions else "")
               + (f" --count {args.count}" if args.count else ""))
    for path, (grasp, data) in zip(outputs, found, strict=False):
        if os.path.isabs(data.get("hand", "")):  # a hand YAML: relative to the written scenario
            data["hand"] = os.path.relpath(data["hand"], path.resolve().parent)
        header = (f"# Found by `sgi-drake init {args.object} --seed {args.seed}{options}` "
                  f"(sgi-drake {__version__}):\n"
                  f"# attempt {grasp.attempt} of a seeded contact-first search ({grasp.wall_time_s:.1f} s): "
                  "every fingertip\n"
                  f"# on the surface on its pad, joints >= 0.1 rad inside their limits, clearance "
                  f"{grasp.clearance * 1e3:.2f} mm, GFO feasible (also at mu/1.25), the hold check "
                  "holds it.\n"
                  f"# At the initial grasp F = {grasp.F:.6g} N, 1/M = {grasp.inv_manipulability:.6g}, "
                  f"Q = {grasp.joint_limit_measure:.6g};\n"
                  "# the weights make each term of z equal to 1 there (w1 = 1/F0, w2 = M0, w3 = 1/Q0).\n")
        text = header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
        atomic_write(path, text)
        try:
            load_scenario(path)  # what `run` will read
        except ScenarioError as err:  # a bug, not bad input: say so and keep nothing
            path.unlink()
            raise RuntimeError(f"init wrote a scenario that does not load: {err}") from None
        print(f"{path}: grasp found at attempt {grasp.attempt} in {grasp.wall_time_s:.1f} s "
              f"(F = {grasp.F:.4g} N, clearance {grasp.clearance * 1e3:.2f} mm)")
    if len(found) < count:
        what = "no feasible grasp" if not found else f"{len(found)} of {count} distinct grasps only"
        print(f"sgi-drake init: {args.object}: {what} in {tally}", file=sys.stderr)
        return EXIT_INFEASIBLE
    return EXIT_OK


def _check_mode(scenario, mode: str) -> None:
    from .sgi import PAPER_TORQUE_LIMITS

    if mode == "paper" and scenario.torque_limits:
        raise InputError(f"--mode paper: {scenario.source}: {PAPER_TORQUE_LIMITS}")


def cmd_object(args) -> int:
    import time

    from .objects.overview import object_overview, overview_lines, overview_png
    from .report import SCHEMA_VERSION, atomic_write, check_writable_file
    from .scenario import ScenarioError, load_object_file

    if args.png is not None:
        check_writable_file(args.png, "--png")
    try:
        t = time.perf_counter()
        spec, _, _ = load_object_file(args.object)  # builds the object
        data = object_overview(spec, time.perf_counter() - t)
    except (ScenarioError, ValueError) as err:
        raise InputError(str(err)) from None
    if args.png is not None:
        atomic_write(args.png, overview_png(spec))
    if args.json:
        print(json.dumps({"schema_version": SCHEMA_VERSION, **data}, indent=1))
    else:
        print("\n".join(overview_lines(spec, data)))
        if args.png is not None:
            print(f"wrote {args.png}")
    return EXIT_OK


def cmd_batch(args) -> int:
    import math

    from .batch import BatchError, ManifestError, run_batch
    from .batch.engines import WorkersLost

    if args.workers is not None and not 1 <= args.workers <= 4096:
        raise InputError(f"--workers: must be between 1 and 4096, got {args.workers}")
    if args.job_timeout is not None and not (math.isfinite(args.job_timeout) and args.job_timeout > 0):
        raise InputError(f"--job-timeout: must be a positive number of seconds, got {args.job_timeout}")
    if args.ray is not None:
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise InputError("--ray: Ray is not installed (pip install sgi-drake[ray])")
    try:
        stats = run_batch(args.manifest, args.out, args.workers, args.ray, args.resume, args.job_timeout,
                          progress=None if not args.quiet else False)
    except (ManifestError, BatchError) as err:
        raise InputError(str(err)) from None
    except WorkersLost as err:
        print(f"sgi-drake batch: {err}", file=sys.stderr)
        return EXIT_SOLVER_FAILED
    rate = stats["ran"] / stats["wall_time_s"] if stats["wall_time_s"] > 0 else 0.0
    print(f"{args.out}: {stats['rows']}/{stats['jobs']} jobs have rows ({stats['ran']} ran now, "
          f"{stats['ok_this_run']} ok, {stats['held_this_run']} held; {stats['wall_time_s']:.1f} s, "
          f"{rate:.3g} jobs/s on {stats['workers']} worker(s), {stats['engine']}); see {args.out}/summary.md")
    return EXIT_OK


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


def cmd_demo(args) -> int:
    from pathlib import Path

    from .hold import hold_check
    from .report import SCHEMA_VERSION, atomic_write, check_writable_file
    from .resources import diagrams_dir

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

    from .systems import simulate

    scenario = _load_scenario(str(root / "cylinder.yaml"))
    report = simulate(scenario, meshcat=StartMeshcat(), html_path=html)
    print(f"cylinder simulated: {report.termination} after {report.iterations} iterations, "
          f"{report.sim_time:.2f} s simulated in {report.wall_time:.2f} s; wrote {html}")
    return EXIT_OK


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
        from .report import check_writable_file

        check_writable_file(args.html, "--html")  # OutputError: exit 2 (main)
    meshcat = None
    if args.html or args.meshcat:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
    from .systems import simulate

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


def cmd_diagram(args) -> int:
    import shutil
    import subprocess
    from pathlib import Path

    from .report import atomic_write, check_writable_file
    from .resources import diagrams_dir
    from .systems import build_sgi_diagram

    scenario = _load_scenario(args.scenario or str(diagrams_dir() / "cylinder.yaml"))
    out = Path(args.out)
    check_writable_file(out.with_suffix(".svg"), "--out")
    diagram, _, _ = build_sgi_diagram(scenario, max_iterations=1)
    dot = diagram.GetGraphvizString(max_depth=1)
    if shutil.which("dot"):
        svg = subprocess.run(["dot", "-Tsvg"], input=dot.encode(), capture_output=True, check=True).stdout
        atomic_write(out.with_suffix(".svg"), svg)
        print(f"wrote {out.with_suffix('.svg')}")
    else:
        atomic_write(out.with_suffix(".dot"), dot)
        print(f"wrote {out.with_suffix('.dot')} (install Graphviz for an SVG)")
    return EXIT_OK


def cmd_hold(args) -> int:
    scenario = _load_scenario(args.scenario)
    from .evaluation import GfoInfeasibleError
    from .hold import (
        TIME_STEP,
        HoldInputError,
        InfeasibleDirection,
        check_arguments,
        grasp_evaluation,
        hold_check,
        hold_check_directions,
    )
    from .report import SCHEMA_VERSION, check_writable_file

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


def _command(sub, name: str, help: str, description: str | None = None):
    """A sub-command whose --help ends with the exit codes."""
    return sub.add_parser(name, help=help, description=description or help, epilog=EPILOG,
                          formatter_class=argparse.RawDescriptionHelpFormatter)


def _check_max_iterations(value) -> None:
    if value is not None and value < 1:
        raise InputError("--max-iterations: must be >= 1")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sgi-drake",
        description="Sequential Grasp Improvement (SGI) by sensitivity analysis, on Drake.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    gfo = _command(
        sub, "gfo", "grasping force optimization of grasps given as JSON",
        "Solve the GFO (min √Σfn², hard-finger friction cones) for each grasp "
        "and print one JSON object per grasp on stdout. FILE is .json (one grasp), "
        ".jsonl (one grasp a line; valid lines are answered even if others are bad) "
        "or - (one grasp on stdin).")
    gfo.add_argument("file", metavar="FILE")
    gfo.set_defaults(func=cmd_gfo)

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

    init = _command(sub, "init", "search a feasible pad grasp of an object (all the hand's fingers, or "
                    "--fingers) and write a complete scenario (exit 3 when none is found)")
    init.add_argument("object", metavar="OBJECT", help="YAML with an object: block, or a scenario whose "
                      "object (and gravity) is used")
    init.add_argument("--out", metavar="SCENARIO|DIR", required=True,
                      help="the scenario YAML to write (with --count: the folder for DIR/grasp_000.yaml, …)")
    init.add_argument("--seed", type=int, default=0, help="the search's seed (default 0): same seed, "
                      "same grasp")
    init.add_argument("--attempts", type=int, default=200,
                      help="rounds of the search to try (default 200; a round places the hand up to 48 "
                      "times)")
    init.add_argument("--count", type=int, default=None,
                      help="write N distinct grasps (some finger's contact 1 cm or more from every other "
                      "grasp's) as DIR/grasp_000.yaml, … (exit 3 when fewer are found; those are written)")
    init.add_argument("--workers", type=int, default=1,
                      help="processes to run rounds on (default 1); the grasps do not depend on it")
    init.add_argument("--time-limit", type=float, default=900.0, help="seconds (default 900)")
    init.add_argument("--name", help="the scenario's name (default: the --out file's stem)")
    init.add_argument("--hand", metavar="NAME|FILE", default=None,
                      help="a packaged hand (dlr_hit_ii, the default) or a hand description YAML")
    init.add_argument("--fingers", metavar="A,B,C", default=None,
                      help="the fingers to grasp with, comma-separated (default: all the hand's)")
    init.add_argument("--gravity-directions", type=int, default=0, metavar="N",
                      help="also ask that the contacts can hold the object against gravity along each of "
                      "the first N of +x, -x, +y, -y, +z, -z of O (the GFO, as `hold --gravity-directions "
                      "N` tests it; default 0: the object file's gravity only)")
    init.add_argument("--quiet", action="store_true")
    init.set_defaults(func=cmd_init)

    batch = _command(sub, "batch", "make a validated grasp dataset: init, SGI and the hold check for every "
                     "object and seed of a manifest, on a process pool or a Ray cluster",
                     "Each job (object, seed) runs `init` with its seed, SGI on the scenario it writes "
                     "and the hold check of the final grasp (1-6 gravity directions); its row is written "
                     "to DIR/parts/ the moment it finishes, and DIR/grasps.parquet, grasps.jsonl and "
                     "summary.md are rebuilt from the parts at the end. A job that raises or runs past "
                     "--job-timeout is a failed row; a killed batch loses only the jobs in flight: "
                     "--resume runs the rest.")
    batch.add_argument("manifest", metavar="MANIFEST", help="the manifest YAML (sgi_drake/batch/manifest.py)")
    batch.add_argument("--out", metavar="DIR", required=True, help="the dataset folder")
    batch.add_argument("--workers", type=int, default=None, help="processes (default: the number of "
                       "cores) or, with --ray, actors (default: the cluster's CPUs)")
    batch.add_argument("--ray", metavar="auto|ADDRESS", default=None,
                       help="run on Ray: auto joins or starts a local instance, ADDRESS joins a cluster")
    batch.add_argument("--resume", action="store_true", help="run only the jobs DIR has no row for")
    batch.add_argument("--job-timeout", type=float, default=None, metavar="S",
                       help="seconds a job may take (default: the manifest's job_timeout, 3600)")
    batch.add_argument("--quiet", action="store_true", help="no progress bar")
    batch.set_defaults(func=cmd_batch)

    obj = _command(sub, "object", "what sgi-drake makes of an object: size, how its mesh was read, mass "
                   "properties, convex pieces",
                   "Build the object of OBJECT (a YAML with an object: block, or a scenario) as every "
                   "command does and say what came of it: its extents; for a mesh, how the file was read "
                   "(closed, merged by position, repaired, or open, and what was done), its volume against "
                   "its convex hull and its convex pieces; the mass properties and where they came from. "
                   "--json prints the same as one JSON object.")
    obj.add_argument("object", metavar="OBJECT")
    obj.add_argument("--png", metavar="FILE", help="also draw the surface and the convex pieces into FILE")
    obj.add_argument("--json", action="store_true", help="print JSON instead of lines")
    obj.set_defaults(func=cmd_object)

    dia = _command(sub, "diagram", "write the Diagram's Graphviz picture (SVG, or .dot without Graphviz)")
    dia.add_argument("scenario", metavar="SCENARIO", nargs="?", default=None,
                     help="default: the shipped cylinder scenario")
    dia.add_argument("--out", default="diagrams/sgi_diagram", help="output path without extension")
    dia.set_defaults(func=cmd_diagram)

    demo = _command(sub, "demo", "the main job: SGI on the paper's cylinder and sphere, both modes, "
                    "the hold check of their initial and final grasps, and the cylinder's simulated "
                    "run recorded as HTML")
    demo.add_argument("--out", metavar="DIR", default="results")
    demo.add_argument("--quiet", action="store_true")
    demo.set_defaults(func=cmd_demo)
    return parser


def _is_grasp_error(err: Exception) -> bool:
    """An infeasible GFO or a failed IK at a scenario's own grasp (bad input, exit 2)."""
    evaluation = sys.modules.get("sgi_drake.evaluation")
    kinematics = sys.modules.get("sgi_drake.hands.kinematics")
    return ((evaluation is not None and isinstance(err, evaluation.GfoInfeasibleError))
            or (kinematics is not None and isinstance(err, kinematics.IkError)))


def _negative_values(argv: list[str]) -> list[str]:
    """``--p -0.5,…`` as ``--p=-0.5,…``: argparse takes a value that starts with "-" and is
    not a plain number for an option."""
    out = []
    i = 0
    while i < len(argv):
        if argv[i] == "--p" and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            out.append(f"--p={argv[i + 1]}")
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    import signal

    # First, before any heavy import (see _SIGNALS).
    for signum in (signal.SIGTERM, signal.SIGINT):
        if signal.getsignal(signum) in (signal.SIG_DFL, signal.default_int_handler, None):
            signal.signal(signum, _on_sigterm)
    try:
        parser = build_parser()
        args = parser.parse_args(_negative_values(sys.argv[1:] if argv is None else list(argv)))
        _load_heavy_modules(args.command)
        return args.func(args)
    except InputError as err:
        print(f"sgi-drake: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("sgi-drake: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as err:
        report = sys.modules.get("sgi_drake.report")
        if report is not None and isinstance(err, report.OutputError):  # an output path
            print(f"sgi-drake: {err}", file=sys.stderr)
            return EXIT_BUSY if isinstance(err, report.OutputBusy) else EXIT_BAD_INPUT
        if not _is_grasp_error(err):
            raise
        where = getattr(args, "scenario", None) or "the scenario"
        print(f"sgi-drake: {where}: its initial grasp is not valid: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT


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


if __name__ == "__main__":
    run()
