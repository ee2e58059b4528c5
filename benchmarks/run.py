"""Benchmarks: speed and accuracy beside the alternatives, and how the cost grows.

Run: ``.venv/bin/python benchmarks/run.py [--quick] [--json FILE] [--update]``. Writes
``results/bench/results.md`` (tables and ``scaling.png``) and, with --json, the same numbers
as JSON; ``--update`` writes the committed ``benchmarks/results.md``, ``scaling.png`` and
``results.json`` instead. Everything is measured side by side in one run on this machine;
``--quick`` uses fewer samples (under two minutes) and is the test suite's smoke test.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

# Issue #11's targets (ratios from one run, side by side), and #3's for the sensitivities.
TARGETS = {"gfo_cold_speedup_vs_cvxpy": 8.0, "gfo_warm_median_us": 30.0, "cli_batch_speedup_vs_cvxpy": 4.0,
           "sensitivity_speedup_vs_fd": 10.0, "sensitivity_rel_error": 1e-5, "sgi_iteration_median_ms": 1.0,
           # #14: any object
           "mesh_query_median_us": 50.0, "sgi_mesh_over_analytic": 2.0, "init_median_s": 60.0,
           # #25, as ratios to a cvxpy re-solve of the same run (machine-independent): a warm GFO
           # ≤ 20 µs and an SGI iteration (whole run / iterations) ≤ 1 ms on a 990 µs machine.
           "gfo_warm_over_cvxpy": 20 / 990, "sgi_iteration_over_cvxpy": 1.0,
           # #25: the bottle (a mesh, local charts) ≤ 1.5 ms an iteration; the whole command ≤ 3 s.
           "sgi_bottle_iteration_ms": 1.5, "sgi_command_s": 3.0}
AT_MOST = ("gfo_warm_median_us", "sensitivity_rel_error", "sgi_iteration_median_ms", "mesh_query_median_us",
           "sgi_mesh_over_analytic", "init_median_s", "gfo_warm_over_cvxpy", "sgi_iteration_over_cvxpy",
           "sgi_bottle_iteration_ms", "sgi_command_s")


CVXPY = "cvxpy + Clarabel, DPP parameters, re-solve"  # the yardstick of every ratio
SGI_RUNS = 5  # whole SGI runs timed per scenario (the median run is reported)
YARDSTICK_SOLVES = 20  # cvxpy re-solves timed before each of them


def _stats(times_s) -> dict:
    t = np.asarray(times_s) * 1e6
    return {"median_us": float(np.median(t)), "p95_us": float(np.percentile(t, 95))}


def _timed(fn, items):
    out, times = [], []
    for item in items:
        t0 = time.perf_counter()
        out.append(fn(*item))
        times.append(time.perf_counter() - t0)
    return out, times


# --- 1. GFO --------------------------------------------------------------------------------
# The 5-contact cylinder grasp the GFO benchmarks perturb: (θ, z) per contact.
_UV0 = np.array([[np.pi, 0.0], [0.25, 0.035], [0.05, 0.005], [-0.15, -0.025], [-0.35, -0.05]])


def _cylinder_grasp(uv):
    """(G, w_ext) of the paper's cylinder (200 g, gravity −z) with contacts at ``uv``."""
    from sgi_drake.grasp import external_wrench, grasp_matrix
    from sgi_drake.surfaces import Cylinder, surface_frames

    return grasp_matrix(*surface_frames(Cylinder(0.03, 0.15), uv)), external_wrench(0.2, [0, 0, -9.81])


def gfo_grasps(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return [_cylinder_grasp(_UV0 + rng.normal(scale=[0.05, 0.003], size=_UV0.shape)) for _ in range(n)]


def _cvxpy_parametric(nc, friction, tol=None):
    import cvxpy as cp

    G = cp.Parameter((6, 3 * nc))
    w = cp.Parameter(6)
    f = cp.Variable((nc, 3))
    cons = [G @ cp.reshape(f, (3 * nc,), order="C") + w == 0]
    cons += [cp.SOC(friction * f[i, 2], f[i, :2]) for i in range(nc)]
    problem = cp.Problem(cp.Minimize(cp.norm(f[:, 2])), cons)
    options = {} if tol is None else {"tol_gap_abs": tol, "tol_gap_rel": tol, "tol_feas": tol}

    def solve(G_value, w_value):
        G.value, w.value = G_value, w_value
        problem.solve(solver="CLARABEL", **options)
        return problem.value, f.value.reshape(-1)

    return solve


def _slsqp(nc, friction):
    from scipy.optimize import minimize

    def solve(G, w):
        def F(x):
            fn = x[2::3]
            return np.sqrt(fn @ fn + 1e-300)

        def grad(x):
            g = np.zeros_like(x)
            g[2::3] = x[2::3] / F(x)
            return g

        def cone(x):
            f3 = x.reshape(-1, 3)
            return friction * f3[:, 2] - np.sqrt(np.sum(f3[:, :2] ** 2, axis=1) + 1e-300)

        x0 = np.linalg.lstsq(G, -w, rcond=None)[0] + np.tile([0, 0, 1.0], nc)
        res = minimize(F, x0, jac=grad, method="SLSQP",
                       constraints=[{"type": "eq", "fun": lambda x: G @ x + w, "jac": lambda x: G},
                                    {"type": "ineq", "fun": cone}],
                       options={"ftol": 1e-12, "maxiter": 500})
        return float(F(res.x)), res.x

    return solve


def bench_gfo(n: int) -> dict:
    from pydrake.solvers import ScsSolver

    from sgi_drake.gfo import GfoSolver

    grasps = gfo_grasps(n)
    reference = _cvxpy_parametric(5, 0.8, tol=1e-12)
    F_ref = np.array([reference(G, w)[0] for G, w in grasps])
    reused = GfoSolver(5, 0.8)
    program = GfoSolver(5, 0.8, fast=False)
    numpy_reference = GfoSolver(5, 0.8, compiled=False)
    scs = GfoSolver(5, 0.8, solver=ScsSolver(), fast=False)

    def ours(G, w):
        r = reused.solve(G, w)
        return r.F, r.forces_local.reshape(-1)

    def ours_program(G, w):
        r = program.solve(G, w)
        return r.F, r.forces_local.reshape(-1)

    def ours_numpy(G, w):
        r = numpy_reference.solve(G, w)
        return r.F, r.forces_local.reshape(-1)

    def cold(G, w):
        r = GfoSolver(5, 0.8).solve(G, w)
        return r.F, r.forces_local.reshape(-1)

    def drake_scs(G, w):
        r = scs.solve(G, w)
        return r.F, r.forces_local.reshape(-1)

    # SGI's case: small steps along a path, each solve warm-started from the previous optimum.
    rng = np.random.default_rng(1)
    uv = _UV0
    path = []
    for _ in range(n):
        uv = uv + rng.normal(scale=[0.002, 0.0002], size=uv.shape)
        path.append(_cylinder_grasp(uv))
    path_ref = np.array([reference(G, w)[0] for G, w in path])
    warm_solver = GfoSolver(5, 0.8)
    state = {"last": warm_solver.solve(*path[0])}

    def warm(G, w):
        r = warm_solver.solve(G, w, warm=state["last"])
        state["last"] = r
        return r.F, r.forces_local.reshape(-1)

    methods = {
        "sgi-drake, cold: compiled interior point + Newton polish": (ours, grasps, F_ref),
        "sgi-drake, cold: reused MathematicalProgram (Clarabel) + compiled polish": (ours_program, grasps,
                                                                                     F_ref),
        "sgi-drake, cold: reused MathematicalProgram + NumPy polish (reference)": (ours_numpy, grasps, F_ref),
        "sgi-drake, cold: new GfoSolver per grasp": (cold, grasps, F_ref),
        "sgi-drake, warm Newton along an SGI-like path": (warm, path, path_ref),
        "cvxpy + Clarabel, DPP parameters, re-solve": (_cvxpy_parametric(5, 0.8), grasps, F_ref),
        "Drake + SCS, reused program + Newton polish": (drake_scs, grasps, F_ref),
        "scipy SLSQP, analytic gradients": (_slsqp(5, 0.8), grasps, F_ref),
    }
    out = {}
    for name, (fn, items, ref) in methods.items():
        fn(*items[0])
        results, times = _timed(fn, items)
        # An answer that is not optimal (our solvers say `failed` rather than pass on an
        # uncertified point) has no forces: it is counted, not compared.
        ok = [i for i, r in enumerate(results) if r[1].size]
        F = np.array([results[i][0] for i in ok])
        residual = [np.abs(items[i][0] @ results[i][1] + items[i][1]).max() for i in ok]
        rel = np.abs(F - ref[ok]) / ref[ok]
        out[name] = {**_stats(times), "median_rel_error_F": float(np.median(rel)),
                     "max_rel_error_F": float(rel.max()), "max_equilibrium_residual": float(max(residual)),
                     "off_by_more_than_1e-4": int(np.sum(rel > 1e-4)), "not_optimal": len(results) - len(ok)}
    return out


def bench_cli_batch(lines: int) -> dict:
    """`sgi-drake gfo` on a .jsonl of ``lines`` perturbed cylinder grasps, end to end, minus
    the time of a one-line run (start-up), per grasp; beside cvxpy's re-solve per grasp."""
    import subprocess
    import tempfile

    from sgi_drake.grasp import Grasp
    from sgi_drake.surfaces import Cylinder, surface_frames

    rng = np.random.default_rng(3)
    rows = []
    for _ in range(lines):
        uv = _UV0 + rng.normal(scale=[0.05, 0.003], size=_UV0.shape)
        p_OC, R_OC = surface_frames(Cylinder(0.03, 0.15), uv)
        rows.append(json.dumps({"mass": 0.2, "gravity": [0, 0, -9.81], "com": [0, 0, 0], "friction": 0.8,
                                "contacts": [{"position": p.tolist(), "normal": R[:, 2].tolist()}
                                             for p, R in zip(p_OC, R_OC, strict=True)]}))
    command = [sys.executable, "-m", "sgi_drake.cli", "gfo"]
    with tempfile.TemporaryDirectory() as tmp:
        one, many = Path(tmp, "one.jsonl"), Path(tmp, "many.jsonl")
        one.write_text(rows[0] + "\n")
        many.write_text("\n".join(rows) + "\n")
        subprocess.run([*command, str(one)], capture_output=True, check=True)  # compile caches
        walls = {}
        for name, path in (("one", one), ("many", many)):
            t0 = time.perf_counter()
            out = subprocess.run([*command, str(path)], capture_output=True, text=True, check=True)
            walls[name] = time.perf_counter() - t0
            answers = [json.loads(a) for a in out.stdout.splitlines()]
    assert len(answers) == lines and all(a["status"] == "optimal" for a in answers)
    solve = _cvxpy_parametric(5, 0.8)
    cvx_times = []
    for row in rows[: min(lines, 300)]:
        grasp = json.loads(row)
        g = Grasp.from_normals([c["position"] for c in grasp["contacts"]],
                               [c["normal"] for c in grasp["contacts"]], mass=0.2, gravity=[0, 0, -9.81],
                               friction=0.8)
        t0 = time.perf_counter()
        solve(g.G(), g.w_ext())
        cvx_times.append(time.perf_counter() - t0)
    per_grasp = (walls["many"] - walls["one"]) / (lines - 1)
    cvx = float(np.median(cvx_times))
    return {"lines": lines, "wall_s": walls["many"], "startup_s": walls["one"],
            "per_grasp_us": per_grasp * 1e6,
            "cvxpy_per_grasp_us": cvx * 1e6, "speedup_vs_cvxpy": cvx / per_grasp}


# --- 2. Sensitivities -------------------------------------------------------------------------
def bench_sensitivity(n: int) -> dict:
    from test_sensitivity import finite_differences

    from sgi_drake.evaluation import GfoInfeasibleError
    from sgi_drake.kinematics import IkError
    from sgi_drake.scenario import load_scenario
    from sgi_drake.sensitivities import sensitivity_at

    scenario = load_scenario(ROOT / "diagrams" / "cylinder.yaml")
    problem = scenario.problem()
    rng = np.random.default_rng(0)
    points = []
    while len(points) < n:
        try:
            p = scenario.initial_parameters + rng.normal(size=16) * scenario.epsilon
            points.append(problem.evaluate(p))
        except (IkError, GfoInfeasibleError):
            continue
    ours, fd_times, errors = [], [], []
    for ev in points:
        t0 = time.perf_counter()
        s = sensitivity_at(problem, ev)
        ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        # Richardson-extrapolated central differences; h = 2e-6 because at some perturbed
        # cylinder grasps q(p) is so curved that h = 1e-5 leaves a 2e-5 truncation error.
        fd = finite_differences(problem, ev.p, ev.q, h=2e-6)
        fd_times.append(time.perf_counter() - t0)
        errors.append(float(np.abs(s.dz_dp - fd["z"]).max() / np.abs(fd["z"]).max()))
    return {"ours": _stats(ours), "finite_differences": _stats(fd_times),
            "speedup": float(np.median(fd_times) / np.median(ours)),
            "max_rel_error": float(max(errors)), "median_rel_error": float(np.median(errors))}


# --- 3. SGI ------------------------------------------------------------------------------------
def bench_sgi() -> dict:
    from sgi_drake.scenario import load_scenario
    from sgi_drake.sgi import Sgi

    out = {}
    # The yardstick beside every run: this machine's speed drifts within minutes, so a ratio
    # to section 1's cvxpy re-solve, timed earlier, can be off by as much.
    yardstick, grasps = _cvxpy_parametric(5, 0.8), gfo_grasps(YARDSTICK_SOLVES)
    yardstick(*grasps[0])
    runs = [(name, mode) for name in ("cylinder", "sphere") for mode in ("corrected", "paper")]
    for name, mode in runs + [("bottle", "corrected")]:
        scenario = load_scenario(ROOT / "diagrams" / f"{name}.yaml")
        scenario.problem()
        Sgi(scenario, mode).run()  # warm-up: models built, kernels loaded
        # Five whole runs, each after its own yardstick: the median run's time and ratio (one
        # run is at the mercy of the machine's moments), every run's iterations for the median
        # and p95.
        results, ratios, yards = [], [], []
        for _ in range(SGI_RUNS):
            yard = float(np.median(_timed(yardstick, grasps)[1]))
            result = Sgi(scenario, mode).run()
            results.append(result)
            yards.append(yard)
            ratios.append(result.wall_time_s / max(result.iterations, 1) / yard)
        result = sorted(results, key=lambda r: r.wall_time_s)[len(results) // 2]
        times = [r.wall_time_s for run in results for r in run.records[1:]] or [float("nan")]
        in_ms = {k.replace("_us", "_ms"): v / 1e3 for k, v in _stats(times).items()}
        out[f"{name}/{mode}"] = {**in_ms,
                                 "iterations": result.iterations, "termination": result.termination,
                                 "run_s": result.wall_time_s, "runs": len(results), "z0": result.initial.z,
                                 "per_iteration_ms": 1e3 * result.wall_time_s / max(result.iterations, 1),
                                 "yardstick_ms": 1e3 * float(np.median(yards)),
                                 "over_cvxpy": float(np.median(ratios)), "z": result.final.z}
    return out


def bench_sgi_phases(repeats: int) -> dict:
    """Where an SGI iteration's time goes (cylinder: global charts; bottle: a mesh, local
    charts): each phase's time summed over ``repeats`` whole runs after a warm-up, per
    iteration [ms], with what is left (the loop, the line search, re-centring the charts)."""
    import sgi_drake.sgi as sgi_module
    from sgi_drake.scenario import load_scenario

    out = {}
    for name in ("cylinder", "bottle"):
        scenario = load_scenario(ROOT / "diagrams" / f"{name}.yaml")
        problem = scenario.problem()
        sgi_module.Sgi(scenario, "corrected").run()  # warm-up
        spent = dict.fromkeys(("clearance", "sensitivity", "trial_evaluation"), 0.0)

        def timed(phase, fn, spent=spent):
            def call(*args, **kwargs):
                t0 = time.perf_counter()
                try:
                    return fn(*args, **kwargs)
                finally:
                    spent[phase] += time.perf_counter() - t0
            return call

        sensitivity_at, evaluate = sgi_module.sensitivity_at, problem.evaluate
        sgi_module.sensitivity_at = timed("sensitivity", sensitivity_at)
        problem.evaluate = timed("trial_evaluation", evaluate)  # (re-centring's evaluations too)
        total, iterations = 0.0, 0
        try:
            for _ in range(repeats):
                sgi = sgi_module.Sgi(scenario, "corrected")
                sgi.clearance = timed("clearance", sgi.clearance)
                result = sgi.run()
                total += result.wall_time_s
                iterations += result.iterations
        finally:
            sgi_module.sensitivity_at = sensitivity_at
            del problem.evaluate  # the bound method again
        per = {phase: 1e3 * t / iterations for phase, t in spent.items()}
        per["rest"] = 1e3 * total / iterations - sum(per.values())
        out[name] = {"per_iteration_ms": 1e3 * total / iterations, "phases_ms": per, "runs": repeats}
    return out


def bench_sgi_command(repeats: int) -> dict:
    """``sgi-drake run diagrams/cylinder.yaml`` whole (a fresh interpreter: imports, models,
    kernels loaded from the cache, the run, its figures and files) [s wall], and in this
    process with the models built (load_scenario, problem, run) after a first run."""
    import subprocess
    import sys
    import tempfile

    from sgi_drake.scenario import load_scenario
    from sgi_drake.sgi import Sgi

    walls = []
    with tempfile.TemporaryDirectory() as folder:
        for k in range(repeats):
            t0 = time.perf_counter()
            cylinder = str(ROOT / "diagrams" / "cylinder.yaml")
            subprocess.run([sys.executable, "-m", "sgi_drake.cli", "run", cylinder,
                            "--out", str(Path(folder) / f"r{k}"), "--quiet"],
                           check=True, capture_output=True)
            walls.append(time.perf_counter() - t0)
    with_models = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        scenario = load_scenario(ROOT / "diagrams" / "cylinder.yaml")
        scenario.problem()
        Sgi(scenario, "corrected").run()
        with_models.append(time.perf_counter() - t0)
    return {"command_median_s": float(np.median(walls)), "command_s": walls,
            "in_process_with_models_median_s": float(np.median(with_models))}


# --- 3b. Objects: mesh queries, SGI on a mesh, init ----------------------------------------------
def _local_cylinder_scenarios(folder: Path):
    """The paper's cylinder grasp with local charts on the analytic cylinder and on a 20 736-
    triangle tessellation of it (the same contact points)."""
    import yaml

    from sgi_drake.objects.analytic import Cylinder
    from sgi_drake.objects.mesh import write_obj
    from sgi_drake.objects.mesh_shapes import tessellated_cylinder
    from sgi_drake.scenario import load_scenario

    write_obj(tessellated_cylinder(0.03, 0.15, triangles=20_000), folder / "cylinder.obj")
    data = yaml.safe_load((ROOT / "diagrams" / "cylinder.yaml").read_text())
    c = Cylinder(0.03, 0.15)
    data["contact_points"] = {f: c.frame(*uv)[0].tolist() for f, uv in data.pop("contacts").items()}
    data["sgi"]["epsilon_contact"] = [0.00012, 0.0004]
    (folder / "analytic.yaml").write_text(yaml.safe_dump(data))
    data["object"] = {"shape": "mesh", "file": "cylinder.obj", "mass": 0.2, "friction": 0.8}
    (folder / "mesh.yaml").write_text(yaml.safe_dump(data))
    return load_scenario(folder / "analytic.yaml"), load_scenario(folder / "mesh.yaml")


def bench_objects(queries: int, with_init: bool) -> dict:
    import tempfile

    from sgi_drake.objects.mesh import MeshSurface
    from sgi_drake.objects.mesh_shapes import tessellated_sphere
    from sgi_drake.sgi import Sgi

    out = {}
    mesh = tessellated_sphere(0.02, triangles=20_000)
    surface = MeshSurface(mesh)
    rng = np.random.default_rng(0)
    points = rng.normal(size=(queries, 3))
    points = 0.0201 * points / np.linalg.norm(points, axis=1, keepdims=True)
    surface.local_chart(points[0])  # compile
    _, times = _timed(surface.local_chart, [(p,) for p in points])
    out["mesh_query"] = {"triangles": len(mesh.faces), **_stats(times)}
    with tempfile.TemporaryDirectory() as folder:
        for name, scenario in zip(("analytic", "mesh"), _local_cylinder_scenarios(Path(folder)), strict=True):
            scenario.problem()
            result = Sgi(scenario, "corrected", max_iterations=40).run()
            times = [r.wall_time_s for r in result.records[1:]]
            in_ms = {k.replace("_us", "_ms"): v / 1e3 for k, v in _stats(times).items()}
            out[f"sgi_local/{name}"] = {**in_ms, "iterations": result.iterations, "z0": result.initial.z,
                                        "z": result.final.z}
    ratio = out["sgi_local/mesh"]["median_ms"] / out["sgi_local/analytic"]["median_ms"]
    out["sgi_mesh_over_analytic"] = ratio
    if with_init:
        from sgi_drake.grasp_search import NoGraspFound, find_initial_grasp
        from sgi_drake.scenario import load_object_file

        times = {}
        for path in sorted((ROOT / "diagrams" / "objects").glob("*.yaml")):
            spec, block, gravity = load_object_file(path)
            t0 = time.perf_counter()
            try:
                find_initial_grasp(spec, block, 0, gravity, attempts=200, time_limit=900)
                times[path.stem] = time.perf_counter() - t0
            except NoGraspFound:
                times[path.stem] = float("nan")
        out["init_s"] = times
        found = [t for t in times.values() if np.isfinite(t)]
        out["init_median_s"] = float(np.median(found)) if found else float("nan")
    return out


# --- 4. Scaling --------------------------------------------------------------------------------
def bench_scaling(repeats: int) -> dict:
    from conftest import random_convex_grasp
    from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

    from sgi_drake.gfo import GfoSolver
    from sgi_drake.grasp import grasp_matrix
    from sgi_drake.kkt import LU, kkt_matrix, kkt_residual

    out = {}
    for nc in (3, 5, 8, 12, 20):
        rng = np.random.default_rng(nc)
        grasps = []
        while len(grasps) < repeats:
            g = random_convex_grasp(rng, nc)
            g.mass, g.friction = 0.2, np.full(nc, 0.8)
            solver = GfoSolver(nc, g.friction)
            r = solver.solve(g.G(), g.w_ext())
            if r.optimal and r.kkt_regular:
                grasps.append((g, solver, r))
        gfo_t, sens_t = [], []
        for g, solver, _ in grasps:
            t0 = time.perf_counter()
            r = solver.solve(g.G(), g.w_ext())
            gfo_t.append(time.perf_counter() - t0)
            # GFO sensitivity to all contact positions (3 nc parameters), the KKT way.
            t0 = time.perf_counter()
            p_ad = InitializeAutoDiff(g.p_OC.reshape(-1)).flatten().reshape(-1, 3)
            G_ad = grasp_matrix(p_ad, g.R_OC, g.p_OCm)
            f = r.forces_local.reshape(-1)
            dr = ExtractGradient(kkt_residual(f, r.lam, r.mu, G_ad, g.w_ext(), g.friction, r.active_set))
            LU(kkt_matrix(f, r.lam, r.mu, g.G(), g.friction, r.active_set)).solve(dr)
            sens_t.append(time.perf_counter() - t0)
        out[str(nc)] = {"gfo": _stats(gfo_t), "gfo_sensitivity": _stats(sens_t)}
    ns = np.array([3, 5, 8, 12, 20])
    for key in ("gfo", "gfo_sensitivity"):
        med = np.array([out[str(n)][key]["median_us"] for n in ns])
        out[f"{key}_growth_exponent"] = float(np.polyfit(np.log(ns), np.log(med), 1)[0])
    return out


# --- 5. Quality against black-box search -------------------------------------------------------
def bench_black_box(budget: int) -> dict:
    from scipy.optimize import differential_evolution, minimize

    from sgi_drake.collision import CollisionChecker
    from sgi_drake.evaluation import GfoInfeasibleError, GraspProblem
    from sgi_drake.kinematics import IkError
    from sgi_drake.scenario import load_scenario
    from sgi_drake.sgi import QUERY_DISTANCE, Sgi, object_pose_in_hand

    scenario = load_scenario(ROOT / "diagrams" / "cylinder.yaml")
    out = {}

    def counting(problem):
        original = problem.gfo.solve
        count = {"n": 0}

        def solve(*args, **kwargs):
            count["n"] += 1
            return original(*args, **kwargs)

        problem.gfo.solve = solve
        return count

    problem = scenario.problem()
    count = counting(problem)
    t0 = time.perf_counter()
    result = Sgi(scenario, "corrected").run()
    out["SGI corrected"] = {"z": result.final.z, "gfo_solves": count["n"], "wall_s": time.perf_counter() - t0}

    p0 = scenario.initial_parameters
    scale = scenario.epsilon * 20
    problem = GraspProblem(scenario)
    kin = problem.kinematics
    checker = CollisionChecker(scenario.object, query_distance=QUERY_DISTANCE)

    def z_of(x):
        p = p0 + x * scale
        try:
            ev = problem.evaluate(p)
        except (IkError, GfoInfeasibleError):
            return 10.0
        report = checker.check(ev.q, object_pose_in_hand(p))
        if kin.limit_margin(ev.q).min() < scenario.sgi.joint_margin or report.collides(
                scenario.sgi.collision_margin):
            return 10.0
        return ev.z

    for name, run in (
        ("scipy Nelder-Mead", lambda: minimize(z_of, np.zeros(16), method="Nelder-Mead",
                                               options={"maxfev": budget, "xatol": 1e-3, "fatol": 1e-6})),
        ("scipy differential evolution", lambda: differential_evolution(
            z_of, [(-3, 3)] * 16, maxiter=max(1, budget // 160), popsize=10, seed=0, polish=False,
            init="latinhypercube", x0=np.zeros(16))),
    ):
        count = counting(problem)
        t0 = time.perf_counter()
        res = run()
        out[name] = {"z": float(res.fun), "gfo_solves": count["n"], "wall_s": time.perf_counter() - t0}
    return out


def plot_scaling(scaling: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ns = [3, 5, 8, 12, 20]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for key, label in (("gfo", "GFO solve"), ("gfo_sensitivity", "GFO sensitivity (KKT)")):
        ax.loglog(ns, [scaling[str(n)][key]["median_us"] for n in ns], "o-",
                  label=f"{label}, exponent {scaling[key + '_growth_exponent']:.2f}")
    ax.set_xlabel("contacts")
    ax.set_ylabel("median µs")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def markdown(results: dict) -> str:
    quick = " --quick" if results["quick"] else ""
    lines = [f"# Benchmarks ({'quick' if quick else 'full'} run)", "",
             f"Machine: {results['machine']}. Command: `python benchmarks/run.py{quick}`.", "",
             "## 1. GFO (5-contact cylinder grasps)", "",
             "| method | median µs | p95 µs | median rel. err F | max rel. err F | max ‖Gf + w‖ "
             "| off > 1e-4 | not optimal |", "|---|---|---|---|---|---|---|---|"]
    for name, r in results["gfo"].items():
        lines.append(f"| {name} | {r['median_us']:.0f} | {r['p95_us']:.0f} | {r['median_rel_error_F']:.1e} | "
                     f"{r['max_rel_error_F']:.1e} | {r['max_equilibrium_residual']:.1e} | "
                     f"{r['off_by_more_than_1e-4']} | {r['not_optimal']} |")
    s = results["sensitivity"]
    lines += ["", "Accuracy is against cvxpy + Clarabel at 1e-12 tolerances.", "",
              "## 2. Sensitivities (cylinder, all 16 parameters)", "",
              f"ours {s['ours']['median_us'] / 1e3:.2f} ms median (p95 {s['ours']['p95_us'] / 1e3:.2f}); "
              f"Richardson central differences {s['finite_differences']['median_us'] / 1e3:.1f} ms; "
              f"speed-up {s['speedup']:.0f}×; relative error of dz/dp max {s['max_rel_error']:.1e}, "
              f"median {s['median_rel_error']:.1e}.", "", "## 3. SGI", "",
              "| run | iterations | end | median ms/it | p95 ms/it | run s | run / it, ms | ÷ cvxpy re-solve "
              "| z0 → z |", "|---|---|---|---|---|---|---|---|---|"]
    cvxpy_ms = results["gfo"][CVXPY]["median_us"] / 1e3
    for name, r in results["sgi"].items():
        lines.append(f"| {name} | {r['iterations']} | {r['termination']} | {r['median_ms']:.2f} | "
                     f"{r['p95_ms']:.2f} | {r['run_s']:.2f} | {r['per_iteration_ms']:.2f} | "
                     f"{r['over_cvxpy']:.2f} | {r['z0']:.4f} → {r['z']:.4f} |")
    first = next(iter(results["sgi"].values()))
    lines += ["", f"Whole run / iterations of the median of {first['runs']} runs, in-process after a warm-up "
              f"run (median and p95 over all their iterations); ÷ cvxpy re-solve: the median over the "
              f"runs of each one's time an iteration over the median of {YARDSTICK_SOLVES} cvxpy + Clarabel "
              f"GFO re-solves timed just before it ({first['yardstick_ms']:.2f} ms beside the cylinder's "
              f"runs; {cvxpy_ms:.2f} ms in section 1)."]
    ph = results["sgi_phases"]
    lines += ["", "Where an iteration's time goes (corrected, summed over "
              f"{ph['cylinder']['runs']} runs, ms an iteration; re-centring's evaluations count as "
              "trials):", "",
              "| scenario | per iteration | clearance | sensitivity | trial evaluations | rest |",
              "|---|---|---|---|---|---|"]
    for name, r in ph.items():
        q = r["phases_ms"]
        lines.append(f"| {name} | {r['per_iteration_ms']:.2f} | {q['clearance']:.2f} | "
                     f"{q['sensitivity']:.2f} | {q['trial_evaluation']:.2f} | {q['rest']:.2f} |")
    c = results["sgi_command"]
    lines += ["", f"`sgi-drake run diagrams/cylinder.yaml`, the whole command (a fresh interpreter, the "
              f"figures and files included): {c['command_median_s']:.2f} s wall (median of "
              f"{len(c['command_s'])}); in process, building the models again: "
              f"{c['in_process_with_models_median_s']:.2f} s."]
    o = results["objects"]
    lines += ["", "## 3b. Objects", "",
              f"Local surface query (fitted patch) on a {o['mesh_query']['triangles']}-triangle sphere: "
              f"{o['mesh_query']['median_us']:.0f} µs median (p95 {o['mesh_query']['p95_us']:.0f}).", "",
              "| SGI corrected, local charts, paper cylinder grasp | iterations | median ms/it | z0 → z |",
              "|---|---|---|---|"]
    for name in ("analytic", "mesh"):
        r = o[f"sgi_local/{name}"]
        lines.append(f"| {name} | {r['iterations']} | {r['median_ms']:.2f} | {r['z0']:.4f} → {r['z']:.4f} |")
    lines += ["", f"Mesh over analytic, per iteration: {o['sgi_mesh_over_analytic']:.2f}×."]
    if "init_s" in o:
        lines += ["", "`init` (seed 0): " + ", ".join(f"{k} {v:.0f} s" for k, v in o["init_s"].items())
                  + f"; median {o['init_median_s']:.0f} s."]
    b = results["cli_batch"]
    lines += ["", f"## 1b. `sgi-drake gfo` on a {b['lines']}-line .jsonl", "",
              f"{b['wall_s']:.2f} s end to end, {b['startup_s']:.2f} s for a one-line run: "
              f"{b['per_grasp_us']:.0f} µs a grasp, against {b['cvxpy_per_grasp_us']:.0f} µs for a cvxpy + "
              f"Clarabel DPP re-solve: {b['speedup_vs_cvxpy']:.1f}× faster."]
    sc = results["scaling"]
    lines += ["", "## 4. Scaling (random convex grasps)", "",
              "| contacts | GFO median µs | GFO sensitivity µs |", "|---|---|---|"]
    for n in (3, 5, 8, 12, 20):
        row = sc[str(n)]
        lines.append(f"| {n} | {row['gfo']['median_us']:.0f} | {row['gfo_sensitivity']['median_us']:.0f} |")
    lines += ["", f"Fitted growth exponents: GFO {sc['gfo_growth_exponent']:.2f}, sensitivity "
              f"{sc['gfo_sensitivity_growth_exponent']:.2f}. ![scaling](scaling.png)", "",
              "## 5. Quality against black-box search (cylinder, same objective, full re-solves)", "",
              "| method | final z | GFO solves | wall s |", "|---|---|---|---|"]
    for name, r in results["black_box"].items():
        lines.append(f"| {name} | {r['z']:.4f} | {r['gfo_solves']} | {r['wall_s']:.1f} |")
    lines += ["", "## Targets", "", "| target | goal | measured | met |", "|---|---|---|---|"]
    for name, t in results["targets"].items():
        lines.append(f"| {name} | {t['goal']} | {t['measured']:.3g} | {'yes' if t['met'] else 'no'} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="few samples; under two minutes")
    parser.add_argument("--json", metavar="FILE")
    parser.add_argument("--out", default=None,
                        help="folder for results.md, the plot and results.json (default results/bench)")
    parser.add_argument("--update", action="store_true",
                        help="write the committed benchmarks/results.md, scaling.png and results.json")
    parser.add_argument("--init", action="store_true",
                        help="also time `sgi-drake init` (seed 0) on every diagrams/objects file (~30 min)")
    parser.add_argument("--only", choices=("gfo", "cli_batch", "sensitivity", "sgi", "sgi_phases",
                                           "sgi_command", "objects", "scaling", "black_box"),
                        help="run one part and print its numbers (writes no files)")
    args = parser.parse_args(argv)
    n = 30 if args.quick else 200
    parts = {"gfo": lambda: bench_gfo(n), "cli_batch": lambda: bench_cli_batch(300 if args.quick else 3000),
             "sensitivity": lambda: bench_sensitivity(5 if args.quick else 40),
             "sgi": bench_sgi, "sgi_phases": lambda: bench_sgi_phases(2 if args.quick else 5),
             "sgi_command": lambda: bench_sgi_command(1 if args.quick else 3),
             "objects": lambda: bench_objects(300 if args.quick else 3000, args.init),
             "scaling": lambda: bench_scaling(5 if args.quick else 30),
             "black_box": lambda: bench_black_box(300 if args.quick else 3000)}
    if args.only:
        print(json.dumps({args.only: parts[args.only]()}, indent=2))
        return 0
    results = {"quick": args.quick, "machine": f"{platform.machine()}, {platform.python_version()}",
               **{name: run() for name, run in parts.items()}}
    gfo = results["gfo"]
    cvx = gfo[CVXPY]["median_us"]
    measured = {
        "gfo_cold_speedup_vs_cvxpy": cvx / gfo["sgi-drake, cold: compiled interior point + Newton polish"][
            "median_us"],
        "gfo_warm_median_us": gfo["sgi-drake, warm Newton along an SGI-like path"]["median_us"],
        "cli_batch_speedup_vs_cvxpy": results["cli_batch"]["speedup_vs_cvxpy"],
        "sensitivity_speedup_vs_fd": results["sensitivity"]["speedup"],
        "sensitivity_rel_error": results["sensitivity"]["max_rel_error"],
        "sgi_iteration_median_ms": results["sgi"]["cylinder/corrected"]["median_ms"],
        "mesh_query_median_us": results["objects"]["mesh_query"]["median_us"],
        "sgi_mesh_over_analytic": results["objects"]["sgi_mesh_over_analytic"],
        "gfo_warm_over_cvxpy": gfo["sgi-drake, warm Newton along an SGI-like path"]["median_us"] / cvx,
        "sgi_iteration_over_cvxpy": results["sgi"]["cylinder/corrected"]["over_cvxpy"],
        "sgi_bottle_iteration_ms": results["sgi"]["bottle/corrected"]["per_iteration_ms"],
        "sgi_command_s": results["sgi_command"]["command_median_s"]}
    if "init_median_s" in results["objects"]:
        measured["init_median_s"] = results["objects"]["init_median_s"]
    results["targets"] = {
        k: {"goal": ("≤ " if k in AT_MOST else "≥ ") + f"{TARGETS[k]:g}", "measured": v,
            "met": bool(v <= TARGETS[k] if k in AT_MOST else v >= TARGETS[k])}
        for k, v in measured.items()}
    from sgi_drake.report import atomic_write

    out = Path(args.out) if args.out else ROOT / ("benchmarks" if args.update else "results/bench")
    out.mkdir(parents=True, exist_ok=True)
    plot_scaling(results["scaling"], out / "scaling.png")
    atomic_write(out / "results.md", markdown(results))
    if args.json or args.update:
        target = Path(args.json) if args.json else out / "results.json"
        atomic_write(target, json.dumps(results, indent=2) + "\n")
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
