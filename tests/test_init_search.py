"""`sgi-drake init`'s contact-first search (#21): the fit's exact Jacobians against finite
differences, rounds that depend on (seed, round) alone, the same grasps whatever the number of
workers, `--count` grasps distinct and each re-checked independently (SceneGraph, the hold
check), troubled draws counted as reasons (thin parts, sharp creases), never a crash."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import cli, run_cli

from sgi_drake.hands import load_hand
from sgi_drake.resources import diagrams_dir
from sgi_drake.scenario import load_object_file, load_scenario

SPHERE = diagrams_dir() / "sphere.yaml"
THREE = ["thumb", "index", "middle"]


def _search(path, fingers=None, hold=False):
    from sgi_drake.grasp_search import GraspSearch

    spec, _, gravity = load_object_file(path)
    return GraspSearch(spec, load_hand(None), fingers, gravity, hold=hold)


@pytest.mark.parametrize("name, tolerance", [("ellipsoid", 1e-5), ("rock", 1e-3)])
def test_the_fit_jacobian_matches_finite_differences(name, tolerance):
    """Every term of the fit (fingertip gaps; the pads' misalignments and opposition, with the
    surface's shape operator; the spacings: pad cones, contacts off creases (exact where the
    surface normal m is fixed in O: an analytic surface's equals n, a flat facet's), fingertips
    apart, palm points and link proxies off the object, the hand's SceneGraph part distances)
    against central differences in (q, δ, p), at a committed grasp with the joints moved so
    that spacings are active. A
    mesh's distance is that of its fitted local patch, whose weights move with the query point:
    its differences agree to ~5e-4."""
    from sgi_drake.evaluation import rpy_matrix
    from sgi_drake.grasp_search import _rotation

    s = load_scenario(diagrams_dir() / f"{name}.yaml")
    search = _search(diagrams_dir() / "objects" / f"{name}.yaml")
    fit = search.fitter
    R_OH = rpy_matrix(*s.wrist_rpy)
    R, p = R_OH.T, -R_OH.T @ np.array(s.wrist_xyz)
    q = np.clip(np.array(s.initial_q) + 0.03, search.q_lower, search.q_upper)
    model = fit._model(q, R, p)
    n, h = q.size, 1e-7

    def terms(x):
        m = fit._model(q + x[:n], _rotation(x[n:n + 3]) @ R, p + x[n + 3:])
        return np.concatenate([m.gaps, m.misalign, m.spacing])

    A = np.vstack([model.J_gap, model.J_misalign, model.J_spacing])
    F = np.zeros_like(A)
    for k in range(n + 6):
        e = np.zeros(n + 6)
        e[k] = h
        F[:, k] = (terms(e) - terms(-e)) / (2 * h)
    busy = np.abs(A).max(axis=1) > 0
    # all gaps, misalignments, cones and some of the other spacings carry gradients
    assert busy[:len(search.names) * 5 + 3].all() and busy.sum() > len(search.names) * 5 + 3 + 3
    scale = np.maximum(1.0, np.abs(F).max(axis=1))
    error = np.abs(A - F).max(axis=1) / scale
    hand_rows = slice(len(error) - fit.hand_rows, len(error))
    # SceneGraph's witness points move with the pair's closest features: differences of a
    # minimum over geometry pairs agree to ~1e-3 there, the rest to rounding. A mesh's patch
    # is fitted near the surface: for link and palm points millimetres off it (the other
    # spacing rows) its distance is not a distance function (gradients up to ~2), so the
    # mesh is checked on the contact rows: gaps, pads, cones.
    contact_rows = len(search.names) * 5 + 3
    checked = slice(0, hand_rows.start if name == "ellipsoid" else contact_rows)
    assert error[checked].max() < tolerance, error
    assert name != "ellipsoid" or error[hand_rows].max() < 1e-2, error


def test_the_fit_puts_the_pads_on_the_paper_sphere():
    """The search's own placements of the five fingers on the paper's sphere, whose closest
    points are known in closed form: every fit's contacts lie on the sphere (|x| = r) with
    inward directions −x/r; a fit that closes its gaps (< 0.1 mm) and keeps its spacings has
    every contact inside its pad's cone; and at least a quarter of the draws pass all the cheap
    checks (6 of these 12 here; the old least-squares fit passed none of 48 on the paper's
    cylinder)."""
    search = _search(SPHERE)
    fits = []
    real = search.fitter.fit
    search.fitter.fit = lambda *a: fits.append(real(*a)) or fits[-1]
    rng = np.random.default_rng([0, 0])
    passed = sum(search._screen(i, rng)[0] is not None for i in range(12))
    radius = search.spec.radius
    for fit in fits:
        np.testing.assert_allclose(np.linalg.norm(fit.points_O, axis=1), radius, atol=1e-9)
        np.testing.assert_allclose(fit.normals_O, -fit.points_O / radius, atol=1e-6)
        model = search.fitter._model(fit.q, fit.R_HO, fit.p_HO)
        if np.abs(fit.gaps).max() < 1e-4 and model.spacing.min() > -1e-6:
            assert (fit.pad_angles <= search.kin.pad_half_angles).all()
    assert len(fits) == 12 and passed >= 3, passed


def test_a_round_depends_on_its_seed_and_number_alone():
    search = _search(SPHERE, THREE)
    first = search.run_round(3, 1)
    search.run_round(3, 0)  # another round between changes nothing
    again = search.run_round(3, 1)
    fresh = _search(SPHERE, THREE).run_round(3, 1)
    for other in (again, fresh):
        assert other.reasons == first.reasons and other.samples == first.samples
        assert (other.grasp is None) == (first.grasp is None)
        if first.grasp is not None:
            np.testing.assert_array_equal(other.grasp.contact_points, first.grasp.contact_points)
            np.testing.assert_array_equal(other.grasp.q, first.grasp.q)


def test_the_same_seed_gives_the_same_grasps_whatever_the_workers():
    """Rounds on two spawned workers against one process (the static checks; the hold check is
    the last check of a round either way)."""
    from sgi_drake.grasp_search import find_initial_grasps

    spec, block, gravity = load_object_file(SPHERE)
    runs = [find_initial_grasps(spec, block, 2, gravity, count=2, attempts=3, fingers=THREE, workers=w,
                                hold=False) for w in (1, 2)]
    (one, tally_one), (two, tally_two) = runs
    assert len(one) == 2 and tally_one == tally_two
    for (a, data_a), (b, data_b) in zip(one, two, strict=True):
        assert data_a == data_b and a.attempt == b.attempt


@pytest.fixture(scope="module")
def counted(tmp_path_factory):
    """`init --count 2 --workers 2` of the three-finger sphere."""
    folder = tmp_path_factory.mktemp("count")
    proc = run_cli("init", SPHERE, "--fingers", ",".join(THREE), "--count", 2, "--workers", 2, "--seed", 1,
                   "--attempts", 12, "--out", folder, timeout=900)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("attempt ") >= 2  # a progress line per round
    assert sorted(p.name for p in folder.iterdir()) == ["grasp_000.yaml", "grasp_001.yaml"]
    return folder


def test_count_grasps_are_distinct_and_each_holds_checked_independently(counted):
    """Each written grasp, re-checked without the search: every fingertip touches the object in
    SceneGraph (0 ± 0.1 mm), links ≥ 1 mm clear, joints ≥ 0.1 rad inside their limits, pads in
    their cones, the GFO optimal at μ/1.25 (cvxpy), and the simulated hold check holds it; two
    grasps differ by ≥ 1 cm at some finger."""
    from conftest import cvxpy_gfo

    from sgi_drake.collision import CollisionChecker
    from sgi_drake.evaluation import evaluate
    from sgi_drake.hold import hold_check
    from sgi_drake.sgi import object_pose_in_hand

    folder = counted
    contacts = []
    for name in ("grasp_000.yaml", "grasp_001.yaml"):
        s = load_scenario(folder / name)
        ev = evaluate(s)
        checker = CollisionChecker(s.object, hand=s.problem().hand, fingers=s.fingers)
        pairs = checker.pair_distances(ev.q, object_pose_in_hand(ev.p))
        tips = [pairs.get(("tip", f), np.inf) for f in THREE]
        assert np.all(np.abs(tips) <= 1e-4), tips
        report = checker.check(ev.q, object_pose_in_hand(ev.p))
        assert report.min_distance >= 1e-3 and report.tip_penetration <= 1e-4
        kin = s.problem().kinematics
        assert kin.limit_margin(ev.q).min() >= 0.1 - 1e-9
        assert (kin.pad_angles(ev.q, ev.directions) <= kin.pad_half_angles).all()
        status, F, *_ = cvxpy_gfo(ev.G, s.problem().w_ext, np.full(3, s.object.friction / 1.25))
        assert status == "optimal" and F > 0
        assert hold_check(s, ev, grasp="initial").held
        contacts.append(ev.p_OC)
    assert np.linalg.norm(contacts[0] - contacts[1], axis=1).max() >= 0.01


def test_troubled_draws_are_counted_never_a_crash(tmp_path):
    """A thin plate with sharp 90° creases (6 × 4 cm, 3 mm thick): init exits 0 (what it wrote
    loads) or 3 with counted reasons, never a traceback; nothing written on 3. (The 40 cm ball
    of tests/test_objects.py is the case where no grasp exists.)"""
    import trimesh

    mesh_path = tmp_path / "plate.obj"
    trimesh.creation.box(extents=[0.06, 0.04, 0.003]).export(mesh_path)
    cases = [f"object: {{shape: mesh, file: {mesh_path}, mass: 0.05, friction: 0.8}}\n"]
    for k, text in enumerate(cases):
        obj = tmp_path / f"o{k}.yaml"
        obj.write_text(text)
        proc = run_cli("init", obj, "--out", tmp_path / f"s{k}.yaml", "--attempts", 1, "--quiet", timeout=600)
        assert "Traceback" not in proc.stderr, proc.stderr
        if proc.returncode == 3:
            assert "no feasible grasp in 1 attempts (seed 0): " in proc.stderr and "×" in proc.stderr
            assert not (tmp_path / f"s{k}.yaml").exists()
        else:  # the plate may be grasped; then what was written loads
            assert proc.returncode == 0, proc.stderr
            load_scenario(tmp_path / f"s{k}.yaml")


def test_count_refuses_a_file_as_its_folder(tmp_path):
    target = tmp_path / "a.yaml"
    target.write_text("x")
    proc = cli("init", SPHERE, "--count", 2, "--out", target, "--quiet")
    assert proc.returncode == 2 and "with --count, --out is a folder" in proc.stderr
    for option, value, fragment in (("--count", 0, "--count: must be between 1 and 10000"),
                                    ("--workers", 0, "--workers: must be between 1 and 256"),
                                    ("--gravity-directions", 7, "--gravity-directions: expected 0 to 6")):
        proc = cli("init", SPHERE, option, value, "--out", tmp_path / "d", "--quiet")
        assert proc.returncode == 2 and fragment in proc.stderr and "Traceback" not in proc.stderr


def test_gravity_directions_screen_contact_sets_as_the_validation_will(tmp_path):
    """#23: with gravity_directions=6 the cheap checks refuse a contact set that no forces at
    μ/1.25 hold against gravity along one of ±x, ±y, ±z (the committed three-finger sphere
    grasp: cvxpy finds it infeasible in 5 of 6), and every grasp found so is feasible in all
    six for cvxpy, an independent solver."""
    import yaml
    from conftest import cvxpy_gfo

    from sgi_drake.evaluation import evaluate
    from sgi_drake.grasp import external_wrench
    from sgi_drake.grasp_search import GraspSearch, find_initial_grasps
    from sgi_drake.hold import GRAVITY_DIRECTIONS

    def feasible_in(G) -> list[bool]:
        return [cvxpy_gfo(G, external_wrench(0.2, 9.81 * np.asarray(d, float)), np.full(3, 0.8 / 1.25))[0]
                in ("optimal", "optimal_inaccurate") for d in GRAVITY_DIRECTIONS]

    committed = evaluate(load_scenario(diagrams_dir() / "sphere_three.yaml"))
    assert sum(feasible_in(committed.G)) == 1
    spec, block, gravity = load_object_file(SPHERE)
    six = GraspSearch(spec, load_hand(None), THREE, gravity, hold=False, gravity_directions=6)
    F, why = six.loads_held(committed.G)
    assert why is not None and "against gravity along +x" in why and F > 0
    planned = GraspSearch(spec, load_hand(None), THREE, gravity, hold=False)
    assert planned.loads_held(committed.G)[1] is None
    found, _ = find_initial_grasps(spec, block, 0, gravity, count=2, attempts=20, fingers=THREE, hold=False,
                                   gravity_directions=6)
    assert len(found) == 2
    for k, (_, data) in enumerate(found):
        path = tmp_path / f"g{k}.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        assert all(feasible_in(evaluate(load_scenario(path)).G))


BOTTLE = diagrams_dir().parent / "tests" / "data" / "robosuite" / "bottle.yaml"


def test_a_contact_where_a_meshs_facet_flips_is_on_an_edge():
    """robosuite's bottle: on the rim of its bottom's recess, the chart at the contact takes the
    wall's facet and the chart rebuilt at that chart's centre (1e-18 m away) the ceiling's, 90°
    apart; `verify` calls it a contact on an edge. A contact amid a face of its body is not."""
    from sgi_drake.grasp_search import _on_an_edge
    from sgi_drake.objects.spec import build_object

    surface = build_object(load_object_file(BOTTLE)[0]).surface
    rim = np.array([-0.015126083648612778, -0.004009843587180446, -0.06172983781270275])
    chart = surface.local_chart(rim)
    assert abs(surface.local_chart(chart.frame(0.0, 0.0)[0]).frame(0.0, 0.0)[1][:, 2]
               @ chart.frame(0.0, 0.0)[1][:, 2]) < 0.1  # the flip itself
    why = _on_an_edge([chart], ["index"], surface)
    assert why is not None and why.startswith("the index contact sits on an edge") and "90°" in why
    face = surface.closest(np.array([0.05, 0.0, -0.02]))[0]  # the middle of the body's +x face
    assert _on_an_edge([surface.local_chart(face)], ["index"], surface) is None


def test_the_scenario_init_writes_is_the_one_it_verified(tmp_path):
    """A round's grasp of robosuite's milk carton (a coarse mesh whose charts are its facets'
    planes; seed 0, round 2; thumb, index, middle; no hold check), written as init writes it and
    read back, passes the same checks at the same joints. (Written with its charts' centres
    instead, a grasp of robosuite's bottle once missed a contact by 2.7 mm when read back.)"""
    import yaml

    from sgi_drake.grasp_search import _scenario_data, verify

    milk = BOTTLE.parent / "milk.yaml"
    search = _search(milk, THREE)
    grasp = search.run_round(0, 2).grasp
    assert grasp is not None
    block = yaml.safe_load(milk.read_text())["object"] | {"file": str(search.spec.path)}
    data = _scenario_data(block, grasp, (1.0, 1.0, 1.0), search.gravity, "milk", THREE, subset=True)
    (tmp_path / "milk.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    why, numbers = verify(load_scenario(tmp_path / "milk.yaml"), hold=False)
    assert why is None
    np.testing.assert_allclose(numbers["evaluation"].q, grasp.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(numbers["evaluation"].F, grasp.F, rtol=1e-12)


def test_the_fit_keeps_contacts_off_a_boxs_edges():
    """robosuite's 5 cm cube, five fingers: the mesh's crease distances equal the closed form
    on a box face (the nearer of its two edges' distances); a fit that closes its gaps and keeps
    its spacings leaves every contact EDGE_MARGIN or more from the cube's edges (the crease rows
    alone let contacts end on a face's border); and the edge rows' gradients match central
    differences where they are active."""
    from sgi_drake.grasp_fit import EDGE_MARGIN, NEAR
    from sgi_drake.grasp_search import _rotation

    search = _search(BOTTLE.parent / "cube.yaml")
    half, nc = 0.025, len(search.names)
    rng = np.random.default_rng(7)
    on_faces = rng.uniform(-half, half, (200, 3))
    axis = rng.integers(0, 3, 200)
    on_faces[np.arange(200), axis] = np.where(rng.random(200) < 0.5, -half, half)
    d, _ = search.obj.surface.crease_distances(on_faces, 1.0)
    in_face = np.where(np.arange(3)[None] == axis[:, None], np.inf, half - np.abs(on_faces))
    np.testing.assert_allclose(d, in_face.min(axis=1), rtol=0, atol=1e-12)

    fits = []
    real = search.fitter.fit
    search.fitter.fit = lambda *a: fits.append(real(*a)) or fits[-1]
    draws = np.random.default_rng([0, 0])
    for i in range(16):
        search._screen(i, draws)
    closed = 0
    for fit in fits:
        model = search.fitter._model(fit.q, fit.R_HO, fit.p_HO)
        if np.abs(fit.gaps).max() < 1e-5 and model.spacing.min() > -1e-5:
            closed += 1
            d, _ = search.obj.surface.crease_distances(fit.points_O, 1.0)
            assert d.min() >= EDGE_MARGIN - 1e-5, d
    assert closed >= 4, closed  # 6 of the 16 (1 without the edge rows, whose contacts sat on edges)

    # The gradients: at a fit whose contacts are 0.1 mm or more inside their faces (where x
    # slides in its facet's plane; on the edge itself d stays 0 whichever way the tip moves).
    def inside(f):
        d = search.obj.surface.crease_distances(f.points_O, 1.0)[0]
        return d.min() > 1e-4 and (d < EDGE_MARGIN + NEAR - 1e-4).any()

    fit = next(f for f in fits if inside(f))
    q, R, p = fit.q, fit.R_HO, fit.p_HO
    model = search.fitter._model(q, R, p)
    rows = slice(2 * nc, 3 * nc)
    active = model.spacing[rows] < NEAR
    assert active.any()
    n, h = q.size, 1e-7
    F = np.zeros((nc, n + 6))
    for k in range(n + 6):
        e = np.zeros(n + 6)
        e[k] = h
        plus, minus = (search.fitter._model(q + s * e[:n], _rotation(s * e[n:n + 3]) @ R, p + s * e[n + 3:])
                       for s in (1.0, -1.0))
        F[:, k] = (plus.spacing[rows] - minus.spacing[rows]) / (2 * h)
    np.testing.assert_allclose(model.J_spacing[rows][active], F[active], rtol=0, atol=1e-6)


def test_the_fit_leaves_redundant_fingers_where_their_ik_puts_them():
    """The Shadow hand's thumb (5 joints) and little finger (4): the fit's null rows
    (``ContactFit._null_rows``: the distance from the IK's stated problem, nearest the finger's
    ``ik_start``) have the Jacobian of central differences, and the fits end where the exact IK
    that follows (and that SGI uses) leaves the joints: within 0.03 rad, the room between the
    fit's joint bounds and the acceptance margin. Without the rows the IK moved them 0.22–0.42
    rad, past a joint's margin in 8 of 12 draws on the bottle."""
    pytest.importorskip("gymnasium_robotics")
    from sgi_drake.grasp_search import ACCEPT_MARGIN, JOINT_MARGIN, GraspSearch

    spec, _, gravity = load_object_file(diagrams_dir() / "objects" / "bottle.yaml")
    search = GraspSearch(spec, load_hand("shadow"), None, gravity, hold=False)
    kin, fit = search.kin, search.fitter
    rng = np.random.default_rng(1)
    q = rng.uniform(kin.lower + 0.2, kin.upper - 0.2)
    rows, J = fit._null_rows(q, kin.jacobians(q))
    assert rows.size == 5 + 4
    h, F = 1e-6, np.zeros((rows.size, kin.num_joints))
    for k in range(kin.num_joints):
        e = np.zeros(kin.num_joints)
        e[k] = h
        F[:, k] = (fit._null_rows(q + e, kin.jacobians(q + e))[0]
                   - fit._null_rows(q - e, kin.jacobians(q - e))[0]) / (2 * h)
    np.testing.assert_allclose(J[:, :kin.num_joints], F, rtol=0, atol=1e-7 * np.abs(F).max())
    assert not J[:, kin.num_joints:].any()

    moves, real = [], kin.newton_ik

    def ik(targets, q0, *args, **kwargs):
        q1, err = real(targets, q0, *args, **kwargs)
        if err.max() <= 1e-9:
            moves.append(np.abs(q1 - q0).max())
        return q1, err

    kin.newton_ik = ik
    draws = np.random.default_rng([0, 0])
    reasons = [search._screen(i, draws)[1] for i in range(8)]
    assert len(moves) >= 4 and max(moves) <= JOINT_MARGIN - ACCEPT_MARGIN, moves
    assert "a joint is too near its limit" not in reasons, reasons
