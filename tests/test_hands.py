"""Hand descriptions (#15): the DLR/HIT II through its description against the hard-wired
code it replaced, bad descriptions, redundant fingers, and finger subsets."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import cli
from test_sensitivity import assert_close, finite_differences

from sgi_drake.hands import HandError, load_hand
from sgi_drake.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[1]
DIAGRAMS = ROOT / "diagrams"
DLR_YAML = ROOT / "models" / "sdf" / "dlr_hit_ii.hand.yaml"
# Recorded by the hard-wired DLR/HIT code at commit 4e8d6e9 (before the hand description):
# per run the z of every iteration, the final p and q, and at the initial grasp z's parts,
# f*, λ*, μ*, τ and the sensitivities dz/dp, dq/dp, df/dp (tests/data/README.md).
HARDWIRED = json.loads((ROOT / "tests" / "data" / "dlr_hardwired_4e8d6e9.json").read_text())


@pytest.mark.parametrize("key", sorted(HARDWIRED))
def test_the_dlr_description_reproduces_the_hard_wired_code(key):
    from sgi_drake.evaluation import evaluate, joint_torques
    from sgi_drake.sensitivities import sensitivity
    from sgi_drake.sgi import run_sgi

    old = HARDWIRED[key]
    name, mode = key.split("/")
    scenario = load_scenario(DIAGRAMS / f"{name}.yaml")
    ev = evaluate(scenario)
    s = sensitivity(scenario)
    result = run_sgi(scenario, mode=mode, max_iterations=12 if name == "bottle" else None)
    assert result.termination == old["termination"]
    z = np.array([r.z for r in result.records])
    assert z.shape == np.shape(old["z"])
    np.testing.assert_allclose(z, old["z"], rtol=1e-9, atol=0)  # every iteration
    np.testing.assert_allclose([r.z_true for r in result.records], old["z_true"], rtol=1e-9, atol=0)
    np.testing.assert_allclose(result.final.p, old["p_final"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.final.q, old["q_final"], rtol=0, atol=1e-9)
    initial = old["initial"]
    for ours, theirs in ((ev.z, initial["z"]), (ev.F, initial["F"]), (ev.manipulability, initial["M"]),
                         (ev.joint_limit_measure, initial["Q"])):
        assert ours == pytest.approx(theirs, rel=1e-9)
    for ours, theirs in ((ev.q, "q"), (ev.forces_local.ravel(), "f"), (ev.lam, "lam"), (ev.mu, "mu"),
                         (joint_torques(ev), "tau")):
        np.testing.assert_allclose(ours, initial[theirs], rtol=1e-9, atol=1e-12)
    for ours, theirs in ((s.dz_dp, "dz_dp"), (s.dq_dp, "dq_dp"), (s.df_dp, "df_dp")):
        scale = np.abs(old[theirs]).max()
        np.testing.assert_allclose(np.ravel(ours), old[theirs], rtol=0, atol=1e-9 * scale)


def _description(tmp_path, edit) -> Path:
    """The DLR/HIT description, edited by ``edit(data)``, as a file naming the shipped model."""
    data = yaml.safe_load(DLR_YAML.read_text())
    data["model"] = str(DLR_YAML.parent / data["model"])
    edit(data)
    path = tmp_path / "hand.hand.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _set(path, value):
    def edit(data):
        node = data
        for key in path[:-1]:
            node = node[key]
        if value is None:
            del node[path[-1]]
        else:
            node[path[-1]] = value
    return edit


def _both(*edits):
    def edit(data):
        for e in edits:
            e(data)
    return edit


@pytest.mark.parametrize("edit, fragment", [
    (_set(["fingers", "index", "joints", 2], "index_j9"),
     "fingers.index.joints[2]: no joint 'index_j9'"),
    (_set(["fingers", "ring", "tip_frame"], "ring_nowhere"),
     "fingers.ring.tip_frame: no frame 'ring_nowhere'"),
    (_set(["fingers", "thumb", "tip_link"], "index_distal"),
     "fingers.thumb.tip_frame: thumb_fingertip_center is not attached to the tip link index_distal"),
    (_both(_set(["fingers", "thumb", "tip_link"], "index_distal"),
           _set(["fingers", "thumb", "tip_frame"], "index_fingertip_center")),
     "fingers.thumb.joints[0]: thumb_j0 does not move index_distal"),
    (_set(["palm_frame"], "wrist"), "palm_frame: no frame 'wrist'"),
    (_set(["fingers", "middle", "couplings"], {"middle_j3": {"joint": "middle_j2"},
                                               "middle_j2": {"joint": "middle_j3"}}),
     "fingers.middle.couplings: coupling cycle middle_j2 → middle_j3 → middle_j2"),
    (_set(["fingers", "little", "joints"], ["little_j1", "little_j2", "little_j3"]),
     "fingers.little.joints: a point contact needs at least 3 independent joints; little has 2"),
    (_set(["fingers", "index", "couplings", "index_j3", "ratio"], "one"),
     "fingers.index.couplings.index_j3.ratio"),
    (_set(["fingers", "index", "effort_limits"], [1.0, 2.0]),
     "fingers.index.effort_limits: expected 3 numbers"),
    (_set(["fingers", "index", "grip"], 1), "fingers.index.grip: unknown key"),
    (_set(["model"], "/nonexistent/hand.urdf"), "model: no such model file"),
    (_set(["fingers"], None), "fingers: missing"),
    (_set(["reach"], {"hand": 0.3}), "reach.finger: missing"),
    (_set(["reach"], {"hand": 0.3, "finger": -1}), "reach: expected lengths > 0"),
])
def test_bad_hand_descriptions_name_the_key(tmp_path, edit, fragment):
    path = _description(tmp_path, edit)
    with pytest.raises(HandError) as err:
        load_hand(str(path))
    assert fragment in str(err.value) and str(path) in str(err.value)


def test_unknown_hands_and_fingers_are_refused_with_exit_2(tmp_path):
    with pytest.raises(HandError, match="unknown hand 'shadw'"):
        load_hand("shadw")
    scenario = yaml.safe_load((DIAGRAMS / "sphere.yaml").read_text())
    for key, value, fragment in (("hand", "shadw", "hand: unknown hand 'shadw'"),
                                 ("fingers", ["thumb", "pinky"],
                                  "fingers: 'pinky' is not a finger of dlr_hit_ii"),
                                 ("fingers", ["thumb"], "fingers: a grasp needs at least 2 fingers")):
        path = tmp_path / f"{key}.yaml"
        path.write_text(yaml.safe_dump({**scenario, key: value}))
        with pytest.raises(ScenarioError, match=fragment):
            load_scenario(path)
        proc = cli("sensitivity", path)
        assert proc.returncode == 2 and fragment in proc.stderr and "Traceback" not in proc.stderr
    obj = tmp_path / "o.yaml"
    obj.write_text("object: {shape: sphere, radius: 0.02, mass: 0.2, friction: 0.8}\n")
    bad_hand = _description(tmp_path, _set(["fingers", "index", "tip_frame"], "nowhere"))
    for option, value, fragment in (("--hand", "shadw", "--hand: hand: unknown hand"),
                                    ("--hand", bad_hand, "fingers.index.tip_frame: no frame 'nowhere'"),
                                    ("--fingers", "thumb,pinky", "--fingers: fingers: 'pinky'")):
        proc = cli("init", obj, "--out", tmp_path / "s.yaml", option, value, "--quiet")
        assert proc.returncode == 2, proc.stderr
        assert fragment in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "s.yaml").exists()


def test_a_hand_is_plain_data():
    import pickle

    hand = load_hand()
    again = pickle.loads(pickle.dumps(hand))
    assert again.finger_names == hand.finger_names
    np.testing.assert_array_equal(again.fingers[0].coupling, hand.fingers[0].coupling)


# --- a redundant finger: the DLR/HIT II with its J3 = J2 wires cut (4 joints a finger) ---------
@pytest.fixture(scope="module")
def redundant(tmp_path_factory):
    def uncouple(data):
        data["name"] = "dlr_uncoupled"
        for finger in data["fingers"].values():
            finger.pop("couplings")
            finger["ik_start"] = [0.0, 0.6, 0.6, 0.6]

    hand_file = _description(tmp_path_factory.mktemp("hand"), uncouple)
    data = yaml.safe_load((DIAGRAMS / "cylinder.yaml").read_text())
    data.pop("initial_q")
    data["hand"] = str(hand_file)
    path = hand_file.parent / "cylinder_uncoupled.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_scenario(path)


def test_redundant_ik_solves_its_stated_problem(redundant):
    problem = redundant.problem()
    kin = problem.kinematics
    assert kin.num_joints == 20 and [s.stop - s.start for s in kin.slices] == [4] * 5
    ev = problem.evaluate(redundant.initial_parameters)
    from sgi_drake.evaluation import fingertip_targets

    t_H, _ = fingertip_targets(ev.charts, ev.p, kin.radius)
    assert np.abs(kin.centers(ev.q) - t_H).max() <= 1e-12
    _, J = kin.center_jacobians(ev.q)
    for f, s in enumerate(kin.slices):  # optimality: q − q_ref ∈ range(Jᵀ)
        pull = ev.q[s] - kin.ik_start[s]
        null = np.eye(4) - np.linalg.pinv(J[f]) @ J[f]
        assert np.linalg.norm(null @ pull) <= 1e-10 * max(1.0, np.linalg.norm(pull))
    # M = Π √det(J Jᵀ) with 3×4 blocks.
    M = np.prod([np.sqrt(np.linalg.det(Jc @ Jc.T)) for Jc in ev.jacobians.J_contact])
    assert ev.manipulability == pytest.approx(M, rel=1e-12)


def test_redundant_sensitivities_match_finite_differences(redundant):
    from sgi_drake.sensitivities import sensitivity_at

    problem = redundant.problem()
    problem.reset_charts()
    ev = problem.evaluate(redundant.initial_parameters)
    s = sensitivity_at(problem, ev)
    fd = finite_differences(problem, ev.p, ev.q)
    assert_close(s.dq_dp, fd["q"], "dq/dp")
    assert_close(s.dinv_manipulability_dp, fd["inv_manipulability"], "d(1/M)/dp")
    assert_close(s.djoint_limit_measure_dp, fd["joint_limit_measure"], "dQ/dp")
    assert_close(s.dz_dp, fd["z"], "dz/dp")


def test_a_three_finger_dlr_grasp_of_the_sphere_runs_and_holds():
    """diagrams/sphere_three.yaml (`sgi-drake init diagrams/sphere.yaml --fingers
    thumb,index,middle`): SGI lowers z, and the hold check holds the initial and final grasps
    with the ring and little fingers at rest, clear of everything."""
    from sgi_drake.hold import hold_check
    from sgi_drake.sgi import Sgi, object_pose_in_hand

    scenario = load_scenario(DIAGRAMS / "sphere_three.yaml")
    assert scenario.finger_names == ("thumb", "index", "middle") and scenario.num_parameters == 12
    sgi = Sgi(scenario, "corrected", max_iterations=100)
    result = sgi.run()
    assert result.final.z < result.initial.z - 0.1
    assert result.final.q.size == 9 and result.final.p_OC.shape == (3, 3)
    report = sgi.checker.check(result.final.q, object_pose_in_hand(result.final.p))
    assert report.min_distance >= scenario.sgi.collision_margin  # ring and little included
    for grasp, ev in (("initial", result.initial), ("final", result.final)):
        held = hold_check(scenario, ev, grasp=grasp)
        assert held.held, (grasp, held)
        assert np.asarray(held.contact_forces).shape == (3, 3)


@pytest.mark.parametrize("name", ["dlr_hit_ii", "shadow"])
def test_the_reach_bounds_every_motion_of_the_hand(name):
    """SGI's motion bound, d = ‖Δp_xyz‖ + hand·Σ|Δrpy| + finger·Σ|Δq| (HandKinematics.reach),
    against real motions: random joint steps move no fingertip centre or joint farther than
    finger·Σ|Δq|, and no such point is farther than hand from the palm frame's origin. The
    DLR/HIT II's description gives 0.3 m and 0.12 m, its chains' own bound 0.24 m and 0.1215 m
    (the thickness margin included)."""
    from sgi_drake.hands.kinematics import HandKinematics

    if name == "shadow":
        pytest.importorskip("gymnasium_robotics")
    hand = load_hand(name)
    kin = HandKinematics(hand)
    R_hand, R_finger = kin.reach()
    if name == "dlr_hit_ii":
        assert (R_hand, R_finger) == (0.3, 0.12)
        computed = HandKinematics(dataclasses.replace(hand, reach=None)).reach()
        assert computed[0] <= 0.3 and abs(computed[1] - 0.12) < 0.005, computed
    rng = np.random.default_rng(7)
    plant, ctx, H = kin.plant, kin.context, kin.hand_frame

    def points(q):
        kin.set(q)
        frames = [plant.GetJointByName(j).frame_on_child() for f in kin.fingers for j in f.joints]
        frames += kin.center_frames
        return np.array([fr.CalcPose(ctx, H).translation() for fr in frames])

    for _ in range(40):
        q = kin.lower + rng.uniform(0, 1, kin.num_joints) * (kin.upper - kin.lower)
        dq = rng.normal(0, 0.02, kin.num_joints)
        moved = np.linalg.norm(points(q + dq) - points(q), axis=1).max()
        assert moved <= R_finger * np.abs(dq).sum(), (moved, R_finger * np.abs(dq).sum())
        assert np.linalg.norm(points(q), axis=1).max() <= R_hand


@pytest.mark.parametrize("name", ["dlr_hit_ii", "shadow"])
def test_the_closed_form_chains_give_the_plants_kinematics(name):
    """hands/chains.py against the MultibodyPlant (the independent oracle): at random joint
    angles and contact directions, every centre, axis and Jacobian ``jacobians`` and
    ``center_jacobians`` give equals the plant's to 1e-14 m; a chain that does not have the
    revolute form is refused (None), and the plant answers."""
    from sgi_drake.hands.chains import FingerChains
    from sgi_drake.hands.kinematics import HandKinematics

    if name == "shadow":
        pytest.importorskip("gymnasium_robotics")
    kin = HandKinematics(load_hand(name))
    chains = kin.chains
    assert chains is not None
    rng = np.random.default_rng(11)
    for _ in range(25):
        q = rng.uniform(kin.lower, kin.upper)
        d = rng.normal(size=(len(kin.fingers), 3))
        d /= np.linalg.norm(d, axis=1)[:, None]
        kin.chains = chains
        ours, (c_ours, J_ours) = kin.jacobians(q, d), kin.center_jacobians(q)
        # The plant's context holds q afterwards, as with the plant path (callers read it).
        np.testing.assert_array_equal(kin.plant.GetPositions(kin.context), kin.plant_positions(q))
        kin.chains, kin._q_set = None, None
        plant, (c_plant, J_plant) = kin.jacobians(q, d), kin.center_jacobians(q)
        np.testing.assert_allclose(ours.centers, plant.centers, rtol=0, atol=1e-14)
        np.testing.assert_allclose(c_ours, c_plant, rtol=0, atol=1e-14)
        for field in ("J_center", "axes", "J_point", "J_center_plant"):
            for a, b in zip(getattr(ours, field), getattr(plant, field), strict=True):
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-14, err_msg=field)
        for a, b in zip(J_ours, J_plant, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-14)
    kin.chains = chains
    broken = FingerChains(chains.fixed_R, chains.fixed_p, chains.axes[:, :, ::-1].copy(), chains.counts,
                          chains.p_DC, kin.couplings, [f.offset for f in kin.fingers], kin.slices)
    assert not broken.matches(kin)


@pytest.mark.parametrize("name", ["dlr_hit_ii", "shadow"])
def test_the_compiled_jacobian_derivative_is_the_numpy_one(name):
    """``FingerChains.jacobian_derivative`` (compiled, the sensitivities' path) against the NumPy
    ``contact_jacobian_derivative`` and ``log_manipulability_derivative`` (a Hessian einsum and
    matrix inverses, written independently) at random joints, contact directions and
    changes: dJ and d log M to 1e-13 relative, square and redundant fingers."""
    from sgi_drake.hands.kinematics import (
        HandKinematics,
        contact_jacobian_derivative,
        log_manipulability_derivative,
    )

    if name == "shadow":
        pytest.importorskip("gymnasium_robotics")
    kin = HandKinematics(load_hand(name))
    rng = np.random.default_rng(11)
    nf, m = len(kin.fingers), 9
    for _ in range(5):
        q = rng.uniform(kin.lower, kin.upper)
        d = rng.normal(size=(nf, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        jac = kin.jacobians(q, d)
        dq, dd = rng.normal(size=(kin.num_joints, m)), rng.normal(size=(nf, 3, m))
        reference = contact_jacobian_derivative(jac, kin.radius, d, dq, dd, kin.slices)
        dJ, dlogM = kin.chains.jacobian_derivative(*jac.padded, kin.radius, d, dq, dd)
        for a, b in zip(reference, dJ, strict=True):
            assert a.shape == b.shape
            assert np.abs(a - b).max() <= 1e-13 * np.abs(a).max()
        expected = log_manipulability_derivative(jac.J_contact, reference)
        assert np.abs(dlogM - expected).max() <= 1e-13 * np.abs(expected).max()


@pytest.mark.parametrize("hand", ["dlr_hit_ii", "shadow"])
def test_the_compiled_newton_ik_is_the_numpy_one(hand):
    """``FingerChains.newton_ik`` (compiled) against HandKinematics' NumPy Newton (the same
    chains' Jacobians, batched LAPACK solves, the SVD's pseudo-inverse for the Shadow hand's
    redundant little finger and thumb), the same iteration: from the same start, reachable
    targets (random joint angles' centres) give the same joints to 1e-12 rad (the redundant
    fingers' stated problem: to 1e-11 rad) and remaining distances below the tolerance,
    targets out of reach the same distances to 1e-12 m after the same iterations."""
    from sgi_drake.hands.kinematics import HandKinematics

    if hand == "shadow":
        pytest.importorskip("gymnasium_robotics", reason="the shadow extra is not installed")
    kin = HandKinematics(load_hand(hand))
    chains = kin.chains
    assert chains is not None and chains.square == (hand == "dlr_hit_ii")
    rng = np.random.default_rng(13)
    converged = 0
    for far in (0.0, 0.0, 0.0, 0.0, 0.05):
        q_true = rng.uniform(kin.lower, kin.upper)
        targets = kin.centers(q_true) + far * rng.normal(size=(5, 3))
        # (Newton on the Shadow hand's fingers converges from nearer; from some starts neither
        # iteration does, the same way.)
        spread = 0.2 if chains.square else 0.05
        q0 = np.clip(q_true + rng.normal(0, spread, q_true.size), kin.lower, kin.upper)
        compiled = kin.newton_ik(targets, q0, 1e-13, 40)
        reference = kin.newton_ik(targets, q0, 1e-13, 40, compiled=False)
        assert np.abs(compiled[0] - reference[0]).max() <= (1e-12 if chains.square else 1e-11)
        np.testing.assert_allclose(compiled[1], reference[1], rtol=0, atol=1e-12)
        if far == 0.0:
            converged += compiled[1].max() <= 1e-13
        else:
            assert compiled[1].max() > 1e-6  # some out of reach (the others may still reach)
    assert converged >= 3


