"""The SGI loop: descent, limits, termination reasons and its output files."""

from __future__ import annotations

import csv
import dataclasses
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import cli, run_cli

from sgi_drake.scenario import load_scenario
from sgi_drake.sgi import TERMINATIONS, Sgi

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"


def _scenario(name, **sgi_changes):
    s = load_scenario(DIAGRAMS / f"{name}.yaml")
    if sgi_changes:
        s = dataclasses.replace(s, sgi=dataclasses.replace(s.sgi, **sgi_changes), _problem=None)
    return s


@pytest.mark.parametrize("name", ["cylinder", "sphere"])
def test_short_corrected_run_lowers_true_z_within_limits(name):
    s = _scenario(name)
    result = Sgi(s, "corrected", max_iterations=12).run()
    z = [r.z_true for r in result.records]
    assert len(z) >= 3, result.termination
    assert all(b < a for a, b in zip(z, z[1:], strict=False)), z
    kin = s.problem().kinematics
    for r in result.records:
        assert kin.limit_margin(r.q).min() >= s.sgi.joint_margin
        assert r.min_collision_distance >= s.sgi.collision_margin
        assert r.equilibrium_residual <= 1e-9
        # The corrected state is the true optimum: z in use equals z re-solved.
        assert r.z == pytest.approx(r.z_true, rel=1e-12)
    assert result.termination in TERMINATIONS


def test_paper_mode_propagates_without_resolving():
    s = _scenario("cylinder")
    result = Sgi(s, "paper", max_iterations=8).run()
    assert result.termination in TERMINATIONS
    if result.iterations >= 2:
        last = result.records[-1]
        # First-order propagation drifts off the optimum: z in use differs from z re-solved.
        assert last.z != last.z_true
        assert last.dz_predicted == pytest.approx(last.z - result.records[-2].z)


@pytest.mark.parametrize("mode", ["paper", "corrected"])
def test_joint_limit_termination_keeps_last_valid_grasp(mode):
    base = _scenario("cylinder")
    start = base.problem().kinematics.limit_margin(base.problem().evaluate(base.initial_parameters).q)
    s = _scenario("cylinder", joint_margin=float(start.min()) + 0.01)
    result = Sgi(s, mode, max_iterations=20).run()
    assert result.termination == "joint_limit"
    np.testing.assert_array_equal(result.final.p, s.initial_parameters)
    assert result.final.gfo.optimal


@pytest.mark.parametrize("mode", ["paper", "corrected"])
def test_collision_termination(mode):
    s = _scenario("cylinder", collision_margin=0.05)  # more than any grasp keeps
    result = Sgi(s, mode, max_iterations=20).run()
    assert result.termination == "collision"
    assert result.final.gfo.optimal


def test_iteration_cap():
    result = Sgi(_scenario("cylinder"), "corrected", max_iterations=3).run()
    assert result.termination == "max_iterations" and result.iterations == 3
    assert result.final.z < result.initial.z


def _run_cli(*args, timeout=600):
    return run_cli(*args, timeout=timeout)


def test_run_writes_summary_trace_and_figures(tmp_path):
    out = tmp_path / "run"
    proc = _run_cli("run", str(DIAGRAMS / "cylinder.yaml"), "--out", str(out), "--max-iterations", "5",
                    "--quiet")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    for key in ("scenario", "mode", "iterations", "termination", "initial", "final", "min_joint_margin",
                "min_collision_distance", "wall_time_s"):
        assert key in summary, key
    for key in ("p", "q", "z", "F", "inv_manipulability", "joint_limit_measure"):
        assert key in summary["initial"] and key in summary["final"]
    assert summary["mode"] == "corrected" and summary["iterations"] == 5
    assert summary["verification"]["z_error"] < 1e-9
    with open(out / "trace.csv") as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 6
    for col in ("iteration", "z", "F", "inv_manipulability", "joint_limit_measure", "dz_predicted",
                "dz_realised", "equilibrium_residual", "wall_time_s", "p.thumb.theta", "q.thumb.j0",
                "f.little.fn", "lambda.5", "mu.ring", "step.yaw"):
        assert col in rows[0], col
    assert float(rows[-1]["z"]) == pytest.approx(summary["final"]["z"])
    for fig in ("costs.png", "hand.png"):
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The command's figure helper drew them: byte for byte what this process draws of the
    # same run (SGI's iterates are the same bits in any process).
    from sgi_drake import figures
    from sgi_drake.report import cost_data, hand_data
    from sgi_drake.sgi import Sgi

    cylinder = load_scenario(DIAGRAMS / "cylinder.yaml")
    result = Sgi(cylinder, "corrected", max_iterations=5).run()
    here = figures.draw_here([("costs", cost_data(result, cylinder.weights)),
                              ("hand", hand_data(cylinder, result))])
    assert [(out / f).read_bytes() for f in ("costs.png", "hand.png")] == here


def test_the_figure_helper_draws_what_this_process_draws_and_a_dead_one_is_replaced_by_it():
    from sgi_drake import figures
    from sgi_drake.report import cost_data
    from sgi_drake.sgi import Sgi

    sphere = load_scenario(DIAGRAMS / "sphere.yaml")
    jobs = [("costs", cost_data(Sgi(sphere, "paper", max_iterations=2).run(), sphere.weights))]
    here = figures.draw_here(jobs)
    figures.start_helper()
    try:
        helper = figures._HELPER["process"]
        assert helper is not None and figures.draw(jobs) == here
        assert figures._HELPER["process"] is helper and helper.poll() is None  # it serves on
        helper.kill()
        helper.wait()
        assert figures.draw(jobs) == here  # drawn here instead
        assert figures._HELPER["process"] is None
    finally:
        figures.stop_helper()


def test_sigterm_leaves_no_half_written_file(tmp_path):
    # `demo` runs four SGI runs and a simulation (several seconds), writing as it goes.
    out = tmp_path / "interrupted"
    proc = subprocess.Popen([sys.executable, "-m", "sgi_drake.cli", "demo", "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    time.sleep(2.5)
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=120)
    if proc.returncode == 0:
        pytest.skip("the demo finished before the signal")
    # 130: our handler turned SIGTERM into a clean stop; −15 only if the signal came before
    # the handler was installed (still importing), when nothing can have been written.
    assert proc.returncode == 130 or (proc.returncode == -15 and not out.exists())
    files = list(out.rglob("*")) if out.exists() else []
    assert not [f for f in files if f.name.endswith(".tmp")]
    for summary in out.rglob("summary.json"):  # each written whole (atomic rename) or not at all
        json.loads(summary.read_text())
    for trace in out.rglob("trace.csv"):
        assert trace.read_text().endswith("\n")


def test_bad_scenario_and_options_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\n")
    proc = cli("run", str(bad))
    assert proc.returncode == 2 and "missing" in proc.stderr and "Traceback" not in proc.stderr
    proc = cli("run", str(DIAGRAMS / "cylinder.yaml"), "--max-iterations", "0")
    assert proc.returncode == 2 and "--max-iterations" in proc.stderr


def test_paper_mode_holds_the_parameters_that_push_a_joint_past_its_limit():
    # Where Alg. 1 would stop at the first touch of a limit, paper mode holds the
    # parameters that would push a joint past it and moves the others.
    s = _scenario("cylinder")
    result = Sgi(s, "paper").run()
    kin = s.problem().kinematics
    held = [r for r in result.records[1:] if np.count_nonzero(r.step == 0.0) > 0]
    assert held, "no step held a parameter"
    assert min(kin.limit_margin(r.q).min() for r in result.records) >= 0.0
    assert result.termination != "joint_limit" and result.final.gfo.optimal


def test_corrected_mode_stops_at_the_collision_margin_mid_run():
    # The sphere's fingertips start 1.03 mm apart: SGI closes that gap to the 0.2 mm
    # margin in a few steps, then no descent direction keeps it.
    s = _scenario("sphere")
    result = Sgi(s, "corrected").run()
    assert result.termination == "converged" and "margins" in result.detail
    assert result.iterations >= 2
    assert result.min_collision_distance >= s.sgi.collision_margin
    assert result.final.z < result.initial.z


def test_cost_figure_shows_true_z_in_paper_mode_and_says_when_nothing_ran():
    import matplotlib.pyplot as plt

    from sgi_drake.report import cost_plot
    from sgi_drake.sgi import Sgi

    cylinder = load_scenario(DIAGRAMS / "cylinder.yaml")
    result = Sgi(cylinder, "paper", max_iterations=3).run()
    fig = cost_plot(result, cylinder.weights)
    lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
    true_z = lines["z (true, re-solved at p)"].get_ydata()
    assert list(true_z) == [r.z_true for r in result.records]
    assert list(lines["z (first-order propagated)"].get_ydata()) == [r.z for r in result.records]
    plt.close(fig)
    sphere = load_scenario(DIAGRAMS / "sphere.yaml")
    # A margin the initial grasp already breaks (1.03 mm clearance): 0 iterations.
    sphere.sgi = dataclasses.replace(sphere.sgi, collision_margin=0.002)
    nothing = Sgi(sphere, "paper").run()
    assert nothing.iterations == 0
    fig = cost_plot(nothing, sphere.weights)
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert any(t.startswith("0 iterations: collision") for t in texts)
    plt.close(fig)


@pytest.mark.parametrize("name", ["cylinder", "bottle"])
def test_check_near_gives_the_full_querys_report(name):
    """``CollisionChecker.check_near`` (a few pair queries, bounded by the motion since the
    last call and since its one full query) against ``check`` (SceneGraph's query of all pairs),
    the oracle: along a random walk of the joints and the object pose from the scenario's
    grasp, small steps and jumps past the bounds, the least distance, its pair and the
    fingertips' penetration are the same, to the last bit."""
    from pydrake.math import RigidTransform, RollPitchYaw

    from sgi_drake.evaluation import evaluate
    from sgi_drake.sgi import object_pose_in_hand

    s = _scenario(name)
    checker = s.problem().collision_checker()
    ev = evaluate(s)
    rng = np.random.default_rng(3)
    q, X = ev.q.copy(), object_pose_in_hand(ev.p)
    for k in range(120):
        scale = 10.0 if k % 25 == 24 else 1.0  # now and then a jump past the bounds
        q = q + rng.normal(0, 0.004 * scale, q.size)
        X = RigidTransform(RollPitchYaw(rng.normal(0, 0.003 * scale, 3)), rng.normal(0, 4e-4 * scale, 3)) @ X
        near, whole = checker.check_near(q, X), checker.check(q, X)
        assert (near.min_distance, near.pair, near.tip_penetration) == (
            whole.min_distance, whole.pair, whole.tip_penetration), k
    # One full query, the first: afterwards every pair is bounded, the far ones too, and a
    # call measures a few of them (the capsule pairs' closed form counted).
    assert checker.full_queries == 1
    assert checker.pair_queries < 0.3 * 120 * len(checker._pairs_table.pairs), checker.pair_queries


def test_a_fingers_motion_bound_holds_for_its_collision_geometry():
    """check_near's bounds: no point of a finger's collision geometry (the capsules, spheres and
    boxes SceneGraph measures) moves more than reach_finger·Σ|Δq_f| over that finger's joints,
    nor more than its own Σ_k lever_k·|Δq_k| (``_geometry_levers``), and the palm's and the
    resting fingers' geometry does not move. The levers are tight: some geometry moves 90 % of
    its bound."""
    from sgi_drake.collision import PALM, _shape_grid

    s = _scenario("cylinder")
    checker = s.problem().collision_checker()
    kin = s.problem().kinematics
    finger_reach = checker.reach[1]
    inspector = checker.scene_graph.model_inspector()
    grids = [(g, checker._mover[g]) for g, b in checker._body_of.items()
             if b != checker.object_body.name() and _shape_grid(inspector.GetShape(g), 6) is not None]
    rng = np.random.default_rng(5)
    tightest = 0.0
    for _ in range(20):
        q = kin.lower + rng.uniform(0.1, 0.9, kin.num_joints) * (kin.upper - kin.lower)
        dq = rng.normal(0, 0.05, kin.num_joints)
        before, after = checker.hand_surfaces(q), checker.hand_surfaces(q + dq)
        assert len(before) == len(grids)
        for (g, mover), a, b in zip(grids, before, after, strict=True):
            moved = np.linalg.norm(b - a, axis=0).max()
            if mover == PALM:
                assert moved == 0.0
                continue
            f = kin.slices[mover]
            assert moved <= finger_reach * np.abs(dq[f]).sum(), (mover, moved)
            own = checker._lever[g] @ np.abs(dq)
            assert moved <= own, (inspector.GetName(g), moved, own)
            tightest = max(tightest, moved / own)
    assert tightest > 0.9, tightest


def test_check_near_bounds_each_geometrys_motion_by_its_bodys_and_its_joints():
    """check_near's bound of how far each geometry moved (``CollisionChecker._motions``: the
    lesser of its body's rigid motion with its farthest point, and its joint levers or the
    object's motion): between random pairs of configurations of the bottle's grasp, no point
    of a hand link's collision geometry (its surface grid) nor a vertex of the bottle's convex
    pieces moved farther, fixed geometry not at all; and the bounds are tight (some geometry
    moves 90 % of its bound)."""
    from pydrake.geometry import Convex
    from pydrake.math import RigidTransform, RollPitchYaw

    from sgi_drake.collision import _shape_grid
    from sgi_drake.evaluation import evaluate
    from sgi_drake.sgi import object_pose_in_hand

    s = _scenario("bottle")
    checker = s.problem().collision_checker()
    inspector = checker.scene_graph.model_inspector()
    movers = checker._movers
    ev = evaluate(s)

    def points_H(g):
        """The points (k, 3) of geometry g in H at the checker's state, or None (no grid)."""
        shape = inspector.GetShape(g)
        if isinstance(shape, Convex):
            hull = shape.GetConvexHull()
            P = np.array([hull.vertex(i) for i in range(hull.num_vertices())])
        else:
            grid = _shape_grid(shape, 6)
            if grid is None:
                return None
            P = grid.reshape(3, -1).T
        body = checker.plant.GetBodyFromFrameId(inspector.GetFrameId(g))
        X_HG = body.EvalPoseInWorld(checker.plant_context) @ inspector.GetPoseInFrame(g)
        return P @ X_HG.rotation().matrix().T + X_HG.translation()

    def state(q, X):
        checker.set_state(q, X)
        return movers.poses(), {g: points_H(g) for g in movers.slot}

    rng = np.random.default_rng(8)
    X_HO = object_pose_in_hand(ev.p)
    tightest, objects = 0.0, 0
    for trial in range(20):
        scale = 0.1 if trial % 2 else 1.0  # SGI's small steps, and larger ones
        q0 = ev.q + rng.normal(0, 0.05, ev.q.size)
        X0 = RigidTransform(RollPitchYaw(rng.normal(0, 0.02, 3)), rng.normal(0, 3e-3, 3)) @ X_HO
        q1 = q0 + rng.normal(0, 0.03 * scale, q0.size)
        X1 = RigidTransform(RollPitchYaw(rng.normal(0, 0.01 * scale, 3)), rng.normal(0, 2e-3 * scale, 3)) @ X0
        (poses0, before), (poses1, after) = state(q0, X0), state(q1, X1)
        bound = checker._motions(q0, X0.GetAsMatrix34(), poses0, q1, X1.GetAsMatrix34(), poses1)
        for g, k in movers.slot.items():
            if before[g] is None:
                continue
            moved = float(np.linalg.norm(after[g] - before[g], axis=1).max())
            assert moved <= bound[k], (inspector.GetName(g), moved, bound[k])
            if movers.fixed[k]:
                assert bound[k] == 0.0 and moved == 0.0
            else:
                tightest = max(tightest, moved / bound[k])
            objects += bool(movers.on_object[k])
    assert objects >= 20 and tightest > 0.9, (objects, tightest)


def _segment_gap(a0, a1, b0, b1) -> float:
    """The least distance between two segments (or a segment and a point, b0 = b1): the
    squared distance of a0 + s·(a1 − a0) and b0 + t·(b1 − b0) is a convex quadratic in
    (s, t) ∈ [0, 1]², minimised exactly by scipy's bounded least squares (BVLS, an active-set
    method): the oracle of the checker's closed form, written independently of it."""
    from scipy.optimize import lsq_linear

    A = np.column_stack([a1 - a0, b0 - b1])
    A = A[:, np.linalg.norm(A, axis=0) > 0]
    r = lsq_linear(A, b0 - a0, bounds=(0.0, 1.0), method="bvls", tol=1e-15)
    return float(np.linalg.norm(A @ r.x - (b0 - a0)))


def _sdf(shape, p_BP) -> float:
    """The signed distance [m] of p_BP to a Box, Cylinder (along z) or Sphere centred at B,
    in closed form."""
    from pydrake.geometry import Box, Cylinder

    if isinstance(shape, Box):
        excess = np.abs(p_BP) - np.array([shape.width(), shape.depth(), shape.height()]) / 2
        return float(np.linalg.norm(np.maximum(excess, 0.0)) + min(excess.max(), 0.0))
    if isinstance(shape, Cylinder):
        dr, dz = np.hypot(p_BP[0], p_BP[1]) - shape.radius(), abs(p_BP[2]) - shape.length() / 2
        return min(max(dr, dz), 0.0) + float(np.hypot(max(dr, 0.0), max(dz, 0.0)))
    return float(np.linalg.norm(p_BP)) - shape.radius()


def least_along(shape, a0, a1) -> float:
    """min over the segment a0–a1 (in B) of ``_sdf(shape, ·)``, by ternary search (φ is convex
    along it)."""
    lo, hi = 0.0, 1.0
    for _ in range(200):
        t1, t2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        lo, hi = (lo, t2) if _sdf(shape, a0 + t1 * (a1 - a0)) < _sdf(shape, a0 + t2 * (a1 - a0)) else (t1, hi)
    return _sdf(shape, a0 + lo * (a1 - a0))


def test_swept_distances_are_the_capsules_signed_distance_to_convex_shapes():
    """``collision.swept_distance`` (the fallback where FCL throws) against each shape's
    signed distance function in closed form, minimised along the capsule's segment by ternary
    search: capsules and a sphere near a box, a cylinder and a sphere, apart and overlapping
    by up to 4 mm, from random directions, to 1e-12 m; and FCL's answer where it is
    reliable (apart, not a cylinder), to its tolerance, 1e-6 m."""
    from pydrake.geometry import Box, Capsule, Cylinder, Sphere
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction
    from pydrake.multibody.tree import SpatialInertia
    from pydrake.systems.framework import DiagramBuilder

    from sgi_drake.collision import swept_distance

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    friction = CoulombFriction(0.8, 0.8)
    objects = {}
    for k, shape in enumerate((Box(0.05, 0.03, 0.08), Cylinder(0.03, 0.15), Sphere(0.02))):
        body = plant.AddRigidBody(f"object{k}", SpatialInertia.SolidSphereWithMass(0.2, 0.02))
        X_WB = RigidTransform(RotationMatrix.MakeXRotation(0.3 * k), [k * 1.0, 0.0, 0.0])
        objects[plant.RegisterCollisionGeometry(body, RigidTransform(), shape, f"o{k}", friction)] = shape
        plant.WeldFrames(plant.world_frame(), body.body_frame(), X_WB)
    tools = {}
    for k, shape in enumerate((Capsule(0.0105, 0.03), Capsule(0.007, 0.024), Sphere(0.0105))):
        body = plant.AddRigidBody(f"tool{k}", SpatialInertia.SolidSphereWithMass(0.02, 0.01))
        id_T = plant.RegisterCollisionGeometry(body, RigidTransform(), shape, f"t{k}", friction)
        tools[body] = (id_T, shape)
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    sg_context = scene_graph.GetMyContextFromRoot(context)
    parked = {body: RigidTransform([0.0, 5.0 + j, 0.0]) for j, body in enumerate(tools)}
    for body, X_WT in parked.items():
        plant.SetFreeBodyPose(plant_context, body, X_WT)
    rng = np.random.default_rng(11)
    checked = overlapping = 0
    for id_B, shape in objects.items():
        for _ in range(12):
            body, (id_A, tool) = list(tools.items())[rng.integers(len(tools))]
            # The tool's centre on a random ray from the object's centre, where the object's
            # signed distance is the tool's radius −4 to +6 mm (bisection: it grows along the ray).
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            target = tool.radius() + rng.uniform(-0.004, 0.006)
            lo, hi = 0.0, 0.2
            for _ in range(60):
                mid = (lo + hi) / 2
                lo, hi = (mid, hi) if _sdf(shape, mid * direction) < target else (lo, mid)
            R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            R *= np.sign(np.linalg.det(R))
            query = scene_graph.get_query_output_port().Eval(sg_context)
            X_WB = query.GetPoseInWorld(id_B)
            X_BT = RigidTransform(RotationMatrix(R), lo * direction)
            plant.SetFreeBodyPose(plant_context, body, X_WB @ X_BT)
            query = scene_graph.get_query_output_port().Eval(sg_context)
            X_BA = X_WB.inverse() @ query.GetPoseInWorld(id_A)
            half = tool.length() / 2 if isinstance(tool, Capsule) else 0.0
            a0 = X_BA.translation() - half * X_BA.rotation().matrix()[:, 2]
            a1 = X_BA.translation() + half * X_BA.rotation().matrix()[:, 2]
            truth = least_along(shape, a0, a1) - tool.radius()
            ours = swept_distance(query, id_A, id_B)
            assert ours == pytest.approx(truth, abs=1e-12), (type(shape).__name__, truth)
            if truth > 0.0 and not isinstance(shape, Cylinder):
                fcl = query.ComputeSignedDistancePairClosestPoints(id_A, id_B).distance
                assert fcl == pytest.approx(truth, abs=1e-6)  # (GJK: its distance tolerance)
            plant.SetFreeBodyPose(plant_context, body, parked[body])
            checked += 1
            overlapping += truth < 0.0
    assert checked == 36 and overlapping >= 6, overlapping


def test_capsule_pairs_are_measured_exactly_where_scenegraph_errs():
    """The checker's capsule–capsule distances (closed form) against bounded least squares on
    the two segments, where Drake's own answer (FCL's GJK) is 16 mm too large: the stored
    configuration of an SGI run on the rounded box (tests/data/capsule_pair_config.json),
    where a pair 2.87 mm apart is reported at 18.9 mm and so missing from a 1 cm query; and
    at random joint angles every weighed capsule pair within 2 cm, to 1e-9 m."""
    import json

    from pydrake.math import RigidTransform

    data = json.loads((Path(__file__).parent / "data" / "capsule_pair_config.json").read_text())
    s = _scenario("rounded_box")
    checker = s.problem().collision_checker()
    q, X = np.array(data["q"]), RigidTransform(np.array(data["X_HO"]))
    capsules = checker._capsules
    inspector = checker.scene_graph.model_inspector()

    def segments(query, k):
        ends = []
        for m in capsules.members[k]:
            X_G = query.GetPoseInWorld(capsules.ids[m])
            axis = capsules.halves[m] * X_G.rotation().matrix()[:, 2]
            ends += [X_G.translation() - axis, X_G.translation() + axis]
        return ends, capsules.radii[capsules.members[k]].sum()

    checker.set_state(q, X)
    query = checker.scene_graph.get_query_output_port().Eval(checker.sg_context)
    k = next(k for k, (a, b) in enumerate(capsules.pairs)
             if {inspector.GetName(a), inspector.GetName(b)} == set(data["pair"]))
    drake = query.ComputeSignedDistancePairClosestPoints(*capsules.pairs[k]).distance
    ends, radii = segments(query, k)
    truth = _segment_gap(*ends) - radii
    assert drake > truth + 0.015  # SceneGraph's error, as stored
    assert capsules.distances(query)[k] == pytest.approx(truth, abs=1e-9)
    pairs = {(a, b): d for _, a, b, d in checker._weighed_pairs(q, X)[1]}
    assert pairs[capsules.pairs[k]] == pytest.approx(truth, abs=1e-9)  # in the full query too

    kin = s.problem().kinematics
    rng = np.random.default_rng(17)
    checked = 0
    for _ in range(4):
        checker.set_state(rng.uniform(kin.lower, kin.upper), X)
        query = checker.scene_graph.get_query_output_port().Eval(checker.sg_context)
        ours = capsules.distances(query)
        witnesses = checker.capsule_witnesses(query)
        for k in np.flatnonzero(ours < 0.02):
            ends, radii = segments(query, k)
            assert ours[k] == pytest.approx(_segment_gap(*ends) - radii, abs=1e-9)
            # The witness points (what the fit's gradients use): on each capsule's surface,
            # the distance apart along n̂_BA.
            _, _, d, p_A, p_B, n_BA = witnesses[k]
            assert d == ours[k]
            np.testing.assert_allclose(p_A - p_B, d * n_BA, atol=1e-12)
            for (a0, a1), p_C, m in ((ends[:2], p_A, 0), (ends[2:], p_B, 1)):
                radius = capsules.radii[capsules.members[k][m]]
                assert _segment_gap(a0, a1, p_C, p_C) == pytest.approx(radius, abs=1e-9)
            checked += 1
    assert checked >= 40
