"""Any object: analytic shapes, their charts, the Drake geometry built from the object block,
local-chart sensitivities, and the scenarios `sgi-drake init` wrote."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import cli

from sgi_drake.objects.analytic import Capsule, Cylinder, Ellipsoid, RoundedBox, Sphere
from sgi_drake.objects.spec import ObjectSpec, build_object
from sgi_drake.resources import diagrams_dir
from sgi_drake.scenario import ScenarioError, load_scenario

SHAPES = [Cylinder(0.03, 0.15), Sphere(0.02), Ellipsoid((0.04, 0.03, 0.05)), Capsule(0.02, 0.08),
          RoundedBox((0.06, 0.04, 0.12), 0.005)]
BLOCKS = [dict(shape="cylinder", radius=0.03, height=0.15), dict(shape="sphere", radius=0.02),
          dict(shape="ellipsoid", radii=[0.04, 0.03, 0.05]), dict(shape="capsule", radius=0.02, length=0.08),
          dict(shape="box", size=[0.06, 0.04, 0.12], edge_radius=0.005)]


def _spec(block: dict) -> ObjectSpec:
    return ObjectSpec(**dict(block, mass=0.2, friction=0.8))  # keys given: those not at their default


def _frame_vector(chart, uv):
    p, R = chart.frame(*uv)
    return np.concatenate([p, np.ravel(R)])


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: type(s).__name__)
def test_local_charts_are_on_the_surface_and_their_autodiff_matches_differences(shape):
    from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

    rng = np.random.default_rng(7)
    for _ in range(15):
        chart = shape.local_chart(rng.normal(size=3) * 0.04)
        p0, R0 = chart.frame(0.0, 0.0)
        assert abs(shape.phi(p0)) < 1e-12 and np.allclose(R0, chart.basis, atol=1e-12)
        uv = rng.normal(size=2) * 0.002
        try:
            p, R = chart.frame(*uv)
        except FloatingPointError:  # off a cylinder's rim: no height field there (reported)
            continue
        assert abs(shape.phi(p)) < 1e-12
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0
        assert shape.phi(p + 1e-5 * R[:, 2]) < 0 < shape.phi(p - 1e-5 * R[:, 2])  # n points inward
        frame_ad = chart.frame(*InitializeAutoDiff(uv).flatten())
        J = ExtractGradient(np.concatenate([a.ravel() for a in frame_ad]))
        h = 1e-6
        fd = np.column_stack([(_frame_vector(chart, uv + h * e) - _frame_vector(chart, uv - h * e)) / (2 * h)
                              for e in np.eye(2)])
        # C¹ shapes (box, capsule): a difference may straddle a seam where the curvature jumps.
        tol = 1e-6 if isinstance(shape, (Cylinder, Sphere, Ellipsoid)) else 1e-4
        assert np.abs(J - fd).max() < tol


def test_ellipsoid_closest_point_matches_an_optimiser():
    """Against SLSQP on the implicit surface Σ (x_i / a_i)² = 1 in Cartesian coordinates (not
    the shape's chart), started from the three nearest of 4 000 points spread over it."""
    from scipy.optimize import minimize

    a = np.array((0.035, 0.03, 0.05))
    e = Ellipsoid(tuple(a))
    k = np.arange(4000) + 0.5  # a Fibonacci lattice on the unit sphere, stretched by a
    polar, azimuth = np.arccos(1 - 2 * k / k.size), np.pi * (1 + 5**0.5) * k
    samples = a * np.column_stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar),
                                   np.cos(polar)])
    surface = {"type": "eq", "fun": lambda y: np.sum((y / a) ** 2) - 1, "jac": lambda y: 2 * y / a**2}
    rng = np.random.default_rng(3)
    for _ in range(20):
        p = rng.normal(size=3) * 0.06
        x, n = e.closest(p)
        best = np.inf
        for x0 in samples[np.argsort(np.linalg.norm(samples - p, axis=1))[:3]]:
            r = minimize(lambda y, p=p: np.sum((y - p) ** 2), x0, jac=lambda y, p=p: 2 * (y - p),
                         method="SLSQP", constraints=surface, options=dict(ftol=1e-16, maxiter=200))
            if abs(surface["fun"](r.x)) < 1e-12:
                best = min(best, np.linalg.norm(r.x - p))
        assert np.isfinite(best)
        assert np.linalg.norm(x - p) <= best + 1e-12
        assert abs(np.sum((x / a) ** 2) - 1) < 1e-12  # on the surface
        # The global chart and the closest point agree on the normal.
        _, R = e.frame(*e.coordinates_of(x))
        assert np.allclose(R[:, 2], n, atol=1e-9)


@pytest.mark.parametrize("block", BLOCKS, ids=lambda b: b["shape"])
def test_drake_geometry_is_the_object_block(block):
    """SceneGraph's signed distance to the registered geometry equals the shape's own φ
    (a signed distance for all but the ellipsoid, which is checked on its surface), and the
    body's inertia is the uniform solid's."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.multibody.tree import SpatialInertia
    from pydrake.systems.framework import DiagramBuilder

    obj = build_object(_spec(block))
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    obj.add_to(plant)
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    rng = np.random.default_rng(1)
    for _ in range(30):
        p = rng.normal(size=3) * 0.05
        x, _ = obj.surface.closest(p)
        outside = x - 0.004 * obj.surface.closest(p)[1]  # 4 mm out along the normal
        for point in (outside, x):
            d = min(r.distance for r in query.ComputeSignedDistanceToPoint(point, 1.0))
            if block["shape"] == "ellipsoid":
                expected = np.linalg.norm(point - obj.surface.closest(point)[0])
                expected *= 1 if obj.surface.phi(point) > 1e-15 else 0
            else:
                expected = obj.surface.phi(point)
            # Drake's point distance to an ellipsoid is approximate off the surface (16 µm at
            # 4 mm, 9 µm on it; our closest point is checked against an optimiser above).
            tol = 2e-9 if block["shape"] != "ellipsoid" else (2e-5 if point is x else 1e-4)
            assert d == pytest.approx(expected, abs=tol), (point, d, expected)
    body = plant.GetBodyByName(block["shape"])
    assert body.default_mass() == 0.2
    I = body.default_rotational_inertia().CopyToFullMatrix3()
    solid = {"cylinder": lambda: SpatialInertia.SolidCylinderWithMass(0.2, 0.03, 0.15, [0, 0, 1]),
             "sphere": lambda: SpatialInertia.SolidSphereWithMass(0.2, 0.02),
             "ellipsoid": lambda: SpatialInertia.SolidEllipsoidWithMass(0.2, 0.04, 0.03, 0.05),
             "capsule": lambda: SpatialInertia.SolidCapsuleWithMass(0.2, 0.02, 0.08, [0, 0, 1]),
             # a box with sharp edges: the rounded box is a little lighter in its corners
             "box": lambda: SpatialInertia.SolidBoxWithMass(0.2, 0.06, 0.04, 0.12)}[block["shape"]]()
    expected = solid.CalcRotationalInertia().CopyToFullMatrix3()
    assert np.allclose(I, expected, rtol=0.03 if block["shape"] == "box" else 1e-12, atol=1e-15)


def _paper_cylinder_data() -> dict:
    return yaml.safe_load((diagrams_dir() / "cylinder.yaml").read_text())


def _write(tmp_path, data, name="s.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _local(tmp_path):
    """The paper's cylinder grasp, its contacts as points in O and local charts."""
    from sgi_drake.objects.analytic import Cylinder

    data = _paper_cylinder_data()
    c = Cylinder(0.03, 0.15)
    data["contact_points"] = {f: c.frame(*uv)[0].tolist() for f, uv in data.pop("contacts").items()}
    data["sgi"]["epsilon_contact"] = [0.00012, 0.0004]  # m: the global steps' lengths
    return load_scenario(_write(tmp_path, data))


def test_local_charts_give_the_same_grasp_and_exact_sensitivities(tmp_path):
    """Points in O with local charts: the same z as the global (u, v), and dz/dp against
    central differences of re-solved evaluations within the same (frozen) charts, with a
    Richardson extrapolation."""
    from sgi_drake.evaluation import evaluate
    from sgi_drake.sensitivities import sensitivity

    s = _local(tmp_path)
    assert s.chart == "local" and s.parameter_names()[:2] == ["thumb.du", "thumb.dv"]
    ev = evaluate(s)
    ev_global = evaluate(load_scenario(diagrams_dir() / "cylinder.yaml"))
    assert ev.z == pytest.approx(ev_global.z, rel=1e-12)
    sens = sensitivity(s)
    problem = s.problem()
    p0 = s.initial_parameters

    def z(p):
        return problem.evaluate(p, ev.q).z

    for i in range(p0.size):
        e = np.zeros_like(p0)
        e[i] = 1.0
        h = 2e-6 if i < 10 else (2e-6 if i < 13 else 2e-5)
        d1 = (z(p0 + h * e) - z(p0 - h * e)) / (2 * h)
        d2 = (z(p0 + h / 2 * e) - z(p0 - h / 2 * e)) / h
        richardson = (4 * d2 - d1) / 3
        scale = max(np.abs(sens.dz_dp).max(), 1e-12)
        assert abs(sens.dz_dp[i] - richardson) <= 1e-5 * scale, (i, sens.dz_dp[i], richardson)


def test_sgi_in_local_charts_recentres_and_lowers_z(tmp_path):
    from sgi_drake.sgi import Sgi

    s = _local(tmp_path)
    result = Sgi(s, "corrected", max_iterations=15).run()
    assert result.final.z < result.initial.z - 0.05
    for r in result.records:  # the contact parameters are re-centred (0) after every step
        assert np.all(r.p[:10] == 0.0)
        for p in r.contact_points:  # and every contact point is on the cylinder
            assert abs(np.hypot(p[0], p[1]) - 0.03) < 1e-12


def test_a_step_whose_recentred_charts_refuse_the_grasp_ends_the_run_at_the_last_grasp(tmp_path):
    """Re-centred on a step's contacts, a coarse mesh's charts may model the surface otherwise
    (a patch before, a facet's plane after) and give a grasp the GFO cannot hold (robosuite's
    can: an uncaught GfoInfeasibleError before): the step is not taken, the run ends as
    surface_edge with the charts and grasp of its last record. Here the real re-centring's
    evaluation in its new charts (the fourth evaluation at contact coordinates 0, after the
    start's and two re-centrings) is made to fail that way."""
    from sgi_drake.evaluation import GfoInfeasibleError
    from sgi_drake.sgi import Sgi

    sgi = Sgi(_local(tmp_path), "corrected", max_iterations=15)
    real, centred = sgi.problem.evaluate, []

    def evaluate(p, *args, **kwargs):
        if not np.any(p[:10]):
            centred.append(p)
            if len(centred) == 4:
                raise GfoInfeasibleError("GFO infeasible: not force closure for this wrench")
        return real(p, *args, **kwargs)

    sgi.problem.evaluate = evaluate
    sgi.start()
    while sgi.step() is not None:
        pass
    result = sgi.result()
    assert result.termination == "surface_edge" and "GfoInfeasibleError" in result.detail
    assert len(result.records) == 3  # the initial grasp and two steps
    assert result.final is sgi.current and np.allclose(result.final.p_OC, result.records[-1].contact_points)
    assert len(centred) == 4
    assert len(sgi.problem.charts) == 5  # the last grasp's charts, not the refused ones
    assert sgi.problem.charts is sgi.current.charts
    assert result.final.z < result.initial.z


@pytest.mark.parametrize("mode", ["corrected", "paper"])
def test_a_step_across_a_meshs_edge_is_not_taken(mode):
    """robosuite's cube with five fingers, the little finger's contact on an edge: SGI's first
    step takes it past the −y face's border, and the chart re-centred there is the top face's
    (its normal 90° away), another grasp: z there was 3.69 against the start's 3.00, and the
    run went on from it. Now the step is not taken: the run ends as surface_edge at the start,
    with its charts."""
    from sgi_drake.sgi import Sgi

    scenario = load_scenario(Path(__file__).parent / "data" / "cube_edge_grasp.yaml")
    sgi = Sgi(scenario, mode)
    result = sgi.run()
    assert result.termination == "surface_edge", result.detail
    assert "the little contact's normal turns 90°" in result.detail
    assert len(result.records) == 1 and result.final.z == result.initial.z
    assert sgi.problem.charts is sgi.current.charts


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["object"].update(shape="box", size=[0.06, 0.04, 0.12]), "object.height: not a key of a box"),
    (lambda d: d["object"].update(radius=1e-5), "object.radius: must be between 0.001 and 1 m"),
    (lambda d: d.update(object={"shape": "box", "size": [0.06, 0.04, 0.12], "mass": 0.2, "friction": 0.8}),
     "has no global (u, v) chart"),
    (lambda d: d.update(object={"shape": "ellipsoid", "radii": [0.04, 0.03], "mass": 0.2, "friction": 0.8}),
     "object.radii: expected 3 semi-axes"),
    (lambda d: d.update(contact_points={f: [0.05, 0.0, 0.0] for f in d["contacts"]}),
     "give exactly one of contacts"),
    (lambda d: d.update(contact_points={f: [0.05, 0.0, 0.0] for f in d.pop("contacts")}),
     "mm from the object's surface"),
    (lambda d: d["sgi"].update(chart="polar"), "sgi.chart: must be global or local"),
    (lambda d: d["object"].update(shape="mesh", file="nowhere.obj"), "object.height: not a key of a mesh"),
])
def test_bad_object_blocks_name_the_key(tmp_path, edit, message):
    data = copy.deepcopy(_paper_cylinder_data())
    edit(data)
    with pytest.raises(ScenarioError, match=".*") as err:
        load_scenario(_write(tmp_path, data))
    assert message in str(err.value)


# The scenarios `sgi-drake init diagrams/objects/NAME.yaml --out diagrams/NAME.yaml` wrote.
INIT_SCENARIOS = ["ellipsoid", "rounded_box", "bottle", "rock"]


@pytest.mark.parametrize("name", INIT_SCENARIOS)
def test_init_scenarios_keep_their_promises(name):
    """The scenarios `sgi-drake init` wrote: re-checked independently of the search —
    every fingertip touches the object in SceneGraph (0 ± 0.1 mm: the object block is the
    geometry), joints ≥ 0.1 rad inside their limits, links ≥ 1 mm clear, the GFO holds, and
    the weights make each term of z equal 1."""
    from sgi_drake.collision import CollisionChecker
    from sgi_drake.evaluation import evaluate
    from sgi_drake.sgi import object_pose_in_hand

    s = load_scenario(diagrams_dir() / f"{name}.yaml")
    ev = evaluate(s)
    checker = CollisionChecker(s.object)
    pairs = checker.pair_distances(ev.q, object_pose_in_hand(ev.p))
    tips = [pairs.get(("tip", f), np.inf) for f in ("thumb", "index", "middle", "ring", "little")]
    assert np.all(np.abs(tips) <= 1e-4), tips
    assert s.problem().kinematics.limit_margin(ev.q).min() >= 0.1 - 1e-9
    report = checker.check(ev.q, object_pose_in_hand(ev.p))
    assert report.min_distance >= 1e-3 and report.tip_penetration <= 1e-4
    w = s.weights
    assert w.w1 * ev.F == pytest.approx(1, rel=1e-5)
    assert w.w2 * ev.inv_manipulability == pytest.approx(1, rel=1e-5)
    assert w.w3 * ev.joint_limit_measure == pytest.approx(1, rel=1e-5)


def _cli(*args, timeout=300):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "sgi_drake.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)


def test_init_exits_3_with_the_reasons_when_it_finds_nothing(tmp_path):
    """A 40 cm ball: no five-finger pad grasp of this hand exists."""
    obj = tmp_path / "ball.yaml"
    obj.write_text("object: {shape: sphere, radius: 0.2, mass: 0.2, friction: 0.8}\n")
    proc = _cli("init", obj, "--out", tmp_path / "s.yaml", "--attempts", 2, "--quiet")
    assert proc.returncode == 3, proc.stderr
    assert "no feasible grasp in 2 attempts (seed 0)" in proc.stderr and "Traceback" not in proc.stderr
    assert "What to try:" in proc.stderr and "another --seed or more --attempts" in proc.stderr
    assert not (tmp_path / "s.yaml").exists()


@pytest.mark.parametrize("text, fragment", [
    ("name: x\n", "object: missing"),
    ("object: {shape: cube, mass: 0.2, friction: 0.8}\n", "object.shape: must be one of"),
    ("object: {shape: mesh, file: none.obj, mass: 0.2, friction: 0.8}\n", "none.obj"),
    ("object: {shape: sphere, radius: 0.02, mass: 0.2, friction: 0.8}\ngravity: [0, 0, 0]\n", "gravity"),
])
def test_init_refuses_bad_object_files(tmp_path, text, fragment):
    obj = tmp_path / "o.yaml"
    obj.write_text(text)
    proc = cli("init", obj, "--out", tmp_path / "s.yaml", "--quiet")
    assert proc.returncode == 2, proc.stderr
    assert fragment in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "s.yaml").exists()


@pytest.fixture(scope="module")
def real_runs():
    from sgi_drake.sgi import Sgi

    return {name: Sgi(load_scenario(diagrams_dir() / f"{name}.yaml"), "corrected").run()
            for name in INIT_SCENARIOS}


@pytest.mark.parametrize("name", INIT_SCENARIOS)
def test_real_objects_sgi_lowers_z_on_the_surface_and_both_grasps_hold(real_runs, name):
    """Each object `init` found a grasp for: SGI lowers z, the final contacts lie on the
    object's surface (≤ 0.5 mm from the mesh's facets, ≤ 1e-9 m from an analytic surface),
    and the hold check holds the initial and the final grasp."""
    import trimesh

    from sgi_drake.hold import hold_check

    s = load_scenario(diagrams_dir() / f"{name}.yaml")
    result = real_runs[name]
    assert result.final.z < result.initial.z - 0.05, (result.termination, result.final.z)
    obj = s.object_model()
    if obj.triangles:
        _, distance, _ = trimesh.proximity.closest_point(trimesh.Trimesh(*obj.triangles), result.final.p_OC)
        assert distance.max() <= 5e-4
    else:
        assert max(abs(obj.surface.phi(p)) for p in result.final.p_OC) <= 1e-9
    for ev in (result.initial, result.final):
        report = hold_check(s, ev)
        assert report.held, report.to_json()


def test_curvature_of_every_chart_kind():
    """The shape operator from the charts' AutoDiffXd: closed forms for the analytic shapes
    (global and local charts) and a fitted patch of a 20 480-triangle sphere within 2 %."""
    from sgi_drake.objects.charts import shape_operator
    from sgi_drake.objects.mesh import MeshSurface
    from sgi_drake.objects.mesh_shapes import tessellated_sphere

    e = Ellipsoid((0.04, 0.03, 0.05))
    for chart, uv in ((e, (0.0, np.pi / 2)), (e.local_chart([0.05, 0.0, 0.0]), (0.0, 0.0))):
        kappa, directions = shape_operator(chart, *uv)
        np.testing.assert_allclose(kappa, [0.04 / 0.03**2, 0.04 / 0.05**2], rtol=1e-9)
        np.testing.assert_allclose(np.abs(directions.T), [[0, 1, 0], [0, 0, 1]], atol=1e-9)
    kappa, _ = shape_operator(Cylinder(0.03, 0.15).local_chart([0.05, 0.01, 0.01]))
    np.testing.assert_allclose(kappa, [1 / 0.03, 0.0], atol=1e-9)
    np.testing.assert_allclose(shape_operator(Sphere(0.02), 0.3, 1.0)[0], [50.0, 50.0], rtol=1e-12)
    kappa, _ = shape_operator(MeshSurface(tessellated_sphere(0.02)).local_chart([0.012, 0.01, 0.013]))
    np.testing.assert_allclose(kappa, [50.0, 50.0], rtol=0.02)
