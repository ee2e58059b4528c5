"""The Shadow Dexterous Hand (#15): a model we did not write (gymnasium-robotics' MJCF, the
optional extra ``shadow``), through its hand description. ``make test`` installs the extra;
without it these tests are skipped, saying so."""

from __future__ import annotations

import importlib.util
import re

import numpy as np
import pytest

pytestmark = pytest.mark.skipif(importlib.util.find_spec("gymnasium_robotics") is None,
                                reason="the shadow extra (pip install sgi-drake[shadow]) is not installed")


@pytest.fixture(scope="module")
def hand():
    from sgi_drake.hands import load_hand

    return load_hand("shadow")


def test_the_converted_model_loads_as_the_description_says(hand):
    from pydrake.multibody.plant import MultibodyPlant

    from sgi_drake.hands.kinematics import HandKinematics
    from sgi_drake.models import add_hand

    assert hand.finger_names == ("thumb", "index", "middle", "ring", "little")
    assert [f.num_joints for f in hand.fingers] == [5, 3, 3, 3, 4]  # thumb and little redundant
    kin = HandKinematics(hand)
    assert kin.plant.num_positions() == 22 and kin.plant.num_actuators() == 18 and kin.num_joints == 18
    # Effort limits from the MJCF's forcerange (not its ctrlrange, a joint-angle range).
    np.testing.assert_allclose(hand.finger("index").effort, [0.9, 0.9, 0.7245])
    np.testing.assert_allclose(hand.finger("thumb").effort, [2.3722, 1.45, 0.99, 0.99, 0.81])
    # A discrete plant gets the DIP = PIP couplers the MJCF's tendons made (Drake ignores tendons).
    plant = MultibodyPlant(1e-3)
    add_hand(plant, hand=hand)
    assert plant.num_constraints() == 4


def test_fingertips_match_mujoco_on_the_original_model(hand):
    """The converted model in Drake against MuJoCo on gymnasium-robotics' own MJCF: the
    fingertip-sphere centres (the description's frames on the distal bodies, which MuJoCo
    poses) in the palm frame, at random joint angles."""
    import mujoco

    from sgi_drake.hands.kinematics import HandKinematics
    from sgi_drake.hands.shadow import installed_hand_dir

    model = mujoco.MjModel.from_xml_path(str(installed_hand_dir() / "reach.xml"))
    data = mujoco.MjData(model)
    kin = HandKinematics(hand)
    plant, context = kin.plant, kin.context
    rng = np.random.default_rng(0)
    palm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "robot0:palm")
    for _ in range(4):
        q_plant = np.zeros(plant.num_positions())
        mujoco.mj_resetData(model, data)
        for index in plant.GetJointIndices():
            joint = plant.get_joint(index)
            if joint.num_positions() != 1:
                continue
            lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
            value = rng.uniform(lo, hi)
            q_plant[joint.position_start()] = value
            address = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint.name())]
            data.qpos[address] = value
        mujoco.mj_kinematics(model, data)
        plant.SetPositions(context, q_plant)
        R_WP, p_WP = data.xmat[palm].reshape(3, 3), data.xpos[palm]
        offsets = {body: np.array(xyz) for _, body, xyz in hand.frames}
        for finger, frame in zip(kin.fingers, kin.center_frames, strict=True):
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, finger.tip_link)
            p_W = data.xpos[body] + data.xmat[body].reshape(3, 3) @ offsets[finger.tip_link]
            mujoco_H = R_WP.T @ (p_W - p_WP)
            drake_H = frame.CalcPose(context, kin.hand_frame).translation()
            np.testing.assert_allclose(drake_H, mujoco_H, atol=1e-12)
    kin._q_set = None


def test_a_shadow_description_without_the_extra_says_how_to_get_it(monkeypatch):
    import importlib.util as util

    from sgi_drake.hands import HandError, shadow

    real = util.find_spec
    monkeypatch.setattr(util, "find_spec",
                        lambda name, *a: None if name == "gymnasium_robotics" else real(name, *a))
    with pytest.raises(HandError, match=r"pip install sgi-drake\[shadow\]"):
        shadow.installed_hand_dir()


# Scenarios `sgi-drake init OBJECT --hand shadow` wrote (diagrams/*.yaml, their headers say how).
SHADOW_SCENARIOS = ("shadow_cylinder", "shadow_bottle")


@pytest.fixture(scope="module")
def runs():
    from sgi_drake.resources import diagrams_dir
    from sgi_drake.scenario import load_scenario
    from sgi_drake.sgi import Sgi

    out = {}
    for name in SHADOW_SCENARIOS:
        scenario = load_scenario(diagrams_dir() / f"{name}.yaml")
        out[name] = (scenario, Sgi(scenario, "corrected").run())
    return out


# Both initial grasps. The cylinder's has its ring finger at the cone's apex and its middle
# finger at 4 % of F on its cone: there one re-solve 1e-6 away used to come back certified but
# unpolished (KKT residual 2.6e-7, chord steps from the interior point's answer), which the
# differences could not tell from a derivative error; the polish now ends with full Newton.
@pytest.mark.parametrize("name", ["shadow_bottle", "shadow_cylinder"])
def test_shadow_sensitivities_match_finite_differences(name):
    """Through two redundant fingers (thumb 5 joints, little 4) and a mesh's fitted patches
    (frozen charts): every derivative against Richardson differences of re-solved problems."""
    from test_sensitivity import assert_close, finite_differences

    from sgi_drake.resources import diagrams_dir
    from sgi_drake.scenario import load_scenario
    from sgi_drake.sensitivities import sensitivity_at

    scenario = load_scenario(diagrams_dir() / f"{name}.yaml")
    problem = scenario.problem()
    problem.reset_charts()
    ev = problem.evaluate(scenario.initial_parameters)
    s = sensitivity_at(problem, ev)
    fd = finite_differences(problem, ev.p, ev.q)
    pairs = ((s.df_dp, "f"), (s.dlam_dp, "lam"), (s.dmu_dp, "mu"), (s.dq_dp, "q"),
             (s.dinv_manipulability_dp, "inv_manipulability"),
             (s.djoint_limit_measure_dp, "joint_limit_measure"), (s.dz_dp, "z"))
    for ours, key in pairs:
        assert_close(ours, fd[key], f"d{key}/dp")


@pytest.mark.parametrize("name", SHADOW_SCENARIOS)
def test_shadow_sgi_lowers_z_and_both_grasps_hold(runs, name):
    from sgi_drake.hold import hold_check

    scenario, result = runs[name]
    assert result.final.z < result.initial.z - 0.1
    for grasp, ev in (("initial", result.initial), ("final", result.final)):
        report = hold_check(scenario, ev, grasp=grasp)
        assert report.held, (grasp, report)
        assert report.commanded_torque_ratio <= 1.0


def test_a_simulated_shadow_run_is_recorded_and_plays_offline(tmp_path):
    """The SGI LeafSystem commanding the Shadow hand (18 joint set points through the
    description's couplings, 18 actuators) on its wrist; Meshcat's recording in a browser."""
    from conftest import assert_browser_shows_a_scene, run_cli

    from sgi_drake.resources import diagrams_dir

    page = tmp_path / "shadow.html"
    proc = run_cli("simulate", diagrams_dir() / "shadow_bottle.yaml", "--html", page, timeout=600)
    assert proc.returncode == 0, proc.stderr
    tracking = re.search(r"fingertips ([\d.]+) mm, wrist ([\d.]+) mm", proc.stdout)
    assert tracking and float(tracking.group(1)) < 1.0 and float(tracking.group(2)) < 1.0, proc.stdout
    assert page.stat().st_size > 1_000_000  # the Shadow hand's meshes are embedded
    assert_browser_shows_a_scene(page, tmp_path)


def test_a_pair_fcl_cannot_measure_is_measured_along_its_capsule():
    """Where FCL gives up on a touching capsule–cylinder pair (libccd: "Error with
    configuration"), the checker measures it along the capsule (``swept_distance``). At the
    stored configuration of a Shadow cylinder run (tests/data/fcl_failure_config.json, the
    middle fingertip on the cylinder), against the cylinder's signed distance function in
    closed form, minimised along the capsule's segment by ternary search: the same to 1e-15 m,
    and the fingertip touches; it had counted as a 10 mm penetration, which stopped SGI on a
    phantom collision at iteration 12."""
    import json
    from pathlib import Path

    from pydrake.math import RigidTransform
    from test_sgi import least_along

    from sgi_drake.collision import swept_distance
    from sgi_drake.resources import diagrams_dir
    from sgi_drake.scenario import load_scenario

    data = json.loads((Path(__file__).parent / "data" / "fcl_failure_config.json").read_text())
    scenario = load_scenario(diagrams_dir() / "shadow_cylinder.yaml")
    checker = scenario.problem().collision_checker()
    q, X_HO = np.array(data["q"]), RigidTransform(np.array(data["X_HO"]))
    checker.set_state(q, X_HO)
    query = checker.scene_graph.get_query_output_port().Eval(checker.sg_context)
    inspector = query.inspector()
    ids = {inspector.GetName(g): g for g in inspector.GetAllGeometryIds()}
    id_A, id_B = (ids[name] for name in data["pair"])
    with pytest.raises(RuntimeError, match="Error with configuration"):
        query.ComputeSignedDistancePairClosestPoints(id_A, id_B)

    capsule, cylinder = inspector.GetShape(id_A), inspector.GetShape(id_B)
    X_BA = query.GetPoseInWorld(id_B).inverse() @ query.GetPoseInWorld(id_A)
    axis = capsule.length() / 2 * X_BA.rotation().matrix()[:, 2]
    ends = X_BA.translation() - axis, X_BA.translation() + axis
    truth = least_along(cylinder, *ends) - capsule.radius()
    assert abs(truth) < 1e-9  # the fingertip touches
    assert swept_distance(query, id_A, id_B) == pytest.approx(truth, abs=1e-15)
    assert swept_distance(query, id_B, id_A) == swept_distance(query, id_A, id_B)
    report = checker.check(q, X_HO)
    assert report.tip_penetration <= report.tip_tolerance and report.clearance > 0.0
    assert checker.fallbacks >= 1
