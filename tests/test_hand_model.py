"""The hand and object SDFs against the spec (shared/specs/dlr_hit_hand_ii.md)."""

from __future__ import annotations

import numpy as np
import pytest

from sgi_drake.models import add_hand, add_object

# The spec's fingers and fingertip sphere (spec §1, §6).
FINGERS = ("thumb", "index", "middle", "ring", "little")
FINGERTIP_RADIUS = 0.0105

# Spec §3: tip frame positions at q = 0 in the hand frame [mm].
SPEC_TIPS_MM = {
    "thumb": (107.6, 64.2, 172.8),
    "index": (-2.5, 36.8, 213.7),
    "middle": (-3.7, 10.0, 224.0),
    "ring": (-2.5, -16.8, 219.0),
    "little": (1.0, -43.4, 200.0),
}
SPEC_LIMITS = {"j0": (-0.261799, 0.261799), "j1": (0.0, 1.483530),
               "j2": (0.0, 1.134464), "j3": (0.0, 1.134464)}


@pytest.fixture(scope="module")
def hand():
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    add_hand(plant)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("hand"))
    plant.Finalize()
    diagram = builder.Build()
    return plant, scene_graph, diagram


def test_fifteen_independent_dof_with_coupled_dip(hand):
    import xml.etree.ElementTree as ET

    from sgi_drake.models import models_dir

    plant, _, _ = hand
    assert plant.num_positions() == 20
    assert plant.num_actuators() == 15
    assert plant.num_constraints() == 5
    ns = {"drake": "http://drake.mit.edu"}
    root = ET.parse(models_dir() / "sdf" / "dlr_hit_hand_ii.sdf").getroot()
    mimics = {j.get("name"): j.find("drake:mimic", ns) for j in root.iter("joint")}
    coupled = {name: (m.get("joint"), m.get("multiplier"), m.get("offset"))
               for name, m in mimics.items() if m is not None}
    assert coupled == {f"{f}_j3": (f"{f}_j2", "1", "0") for f in FINGERS}
    # The hand description states the same couplings, fingers and fingertip sphere.
    from sgi_drake.hands import load_hand

    hand = load_hand("dlr_hit_ii")
    assert hand.finger_names == FINGERS
    for finger in hand.fingers:
        described = {j: (finger.independent[int(np.argmax(row))], row.max(), c)
                     for j, row, c in zip(finger.joints, finger.coupling, finger.offset, strict=True)
                     if j not in finger.independent}
        assert described == {f"{finger.name}_j3": (f"{finger.name}_j2", 1.0, 0.0)}
        assert finger.radius == FINGERTIP_RADIUS


def test_inverse_kinematics_keeps_dip_equal_to_pip(hand):
    # Drake's IK adds the plant's coupler constraints: a solved pose has J3 = J2.
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve

    plant, _, _ = hand
    context = plant.CreateDefaultContext()
    ik = InverseKinematics(plant, context, with_joint_limits=True)
    target = np.array([0.04, 10.0e-3, 0.19])
    ik.AddPositionConstraint(plant.GetFrameByName("middle_tip"), np.zeros(3),
                             plant.world_frame(), target - 1e-6, target + 1e-6)
    result = Solve(ik.prog(), np.full(20, 0.3))
    assert result.is_success()
    q = result.GetSolution(ik.q())
    j2 = plant.GetJointByName("middle_j2").position_start()
    j3 = plant.GetJointByName("middle_j3").position_start()
    assert q[j3] == pytest.approx(q[j2], abs=1e-6)


def test_joint_limits_match_spec(hand):
    plant, _, _ = hand
    for finger in FINGERS:
        for j, (lo, hi) in SPEC_LIMITS.items():
            joint = plant.GetJointByName(f"{finger}_{j}")
            assert joint.position_lower_limits()[0] == pytest.approx(lo, abs=1e-9)
            assert joint.position_upper_limits()[0] == pytest.approx(hi, abs=1e-9)


def test_tip_frames_at_zero_match_spec_fk_table(hand):
    plant, _, _ = hand
    context = plant.CreateDefaultContext()
    for finger, tip_mm in SPEC_TIPS_MM.items():
        p = plant.GetFrameByName(f"{finger}_tip").CalcPoseInWorld(context).translation()
        assert np.linalg.norm(p * 1000 - tip_mm) < 0.5, finger


def test_flexion_is_palmar_and_abduction_toward_little_finger(hand):
    # Spec §7 sign check: +J0 moves a finger tip toward hand −y, +J1 toward +x.
    plant, _, _ = hand
    context = plant.CreateDefaultContext()
    tip = plant.GetFrameByName("index_tip")
    p0 = tip.CalcPoseInWorld(context).translation()
    plant.GetJointByName("index_j0").set_angle(context, 0.1)
    assert tip.CalcPoseInWorld(context).translation()[1] < p0[1]
    plant.GetJointByName("index_j0").set_angle(context, 0.0)
    plant.GetJointByName("index_j1").set_angle(context, 0.3)
    assert tip.CalcPoseInWorld(context).translation()[0] > p0[0]


def test_masses_match_spec(hand):
    plant, _, _ = hand
    context = plant.CreateDefaultContext()
    instance = plant.GetModelInstanceByName("dlr_hit_hand_ii")
    bodies = [plant.get_body(i) for i in plant.GetBodyIndices(instance)]
    masses = {b.name(): b.get_mass(context) for b in bodies}
    assert masses["index_proximal"] == pytest.approx(0.044370598)
    assert masses["index_medial"] == pytest.approx(0.027110192)
    assert masses["index_distal"] == pytest.approx(0.018179709)
    assert sum(masses.values()) == pytest.approx(1.5, abs=0.01)  # spec §4: about 1.5 kg


def test_no_self_collision_in_the_open_hand(hand):
    plant, scene_graph, diagram = hand
    context = diagram.CreateDefaultContext()
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    assert not query.HasCollisions()


def test_flexed_neighbours_collide(hand):
    # The check can fail: the index abducted toward the middle finger, both flexed.
    plant, scene_graph, diagram = hand
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyContextFromRoot(context)
    for finger in ("index", "middle"):
        plant.GetJointByName(f"{finger}_j1").set_angle(plant_context, 0.8)
    plant.GetJointByName("index_j0").set_angle(plant_context, 0.26)
    plant.GetJointByName("middle_j0").set_angle(plant_context, -0.26)
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    assert query.HasCollisions()


def test_fingertip_sphere_is_the_distal_capsule_end_cap(hand):
    plant, scene_graph, diagram = hand
    context = diagram.CreateDefaultContext()
    inspector = scene_graph.model_inspector()
    distal = plant.GetBodyByName("index_distal")
    (geometry,) = plant.GetCollisionGeometriesForBody(distal)
    capsule = inspector.GetShape(geometry)
    X_DG = inspector.GetPoseInFrame(geometry)
    assert capsule.radius() == pytest.approx(FINGERTIP_RADIUS)
    # The end cap farther along +y is the fingertip sphere's centre.
    tip_cap = X_DG.translation() + X_DG.rotation().matrix() @ [0, 0, capsule.length() / 2]
    far_cap = tip_cap if tip_cap[1] > X_DG.translation()[1] else (
        2 * X_DG.translation() - tip_cap)
    center = plant.GetFrameByName("index_fingertip_center")
    X_DC = center.CalcPose(plant.GetMyContextFromRoot(context), distal.body_frame())
    np.testing.assert_allclose(far_cap, X_DC.translation(), atol=1e-12)


@pytest.mark.parametrize("name, inertia", [("cylinder", (4.2e-4, 4.2e-4, 9e-5)),
                                           ("sphere", (3.2e-5, 3.2e-5, 3.2e-5))])
def test_objects_mass_and_inertia(name, inertia):
    from pydrake.multibody.plant import MultibodyPlant

    from sgi_drake.resources import diagrams_dir
    from sgi_drake.scenario import load_scenario

    plant = MultibodyPlant(0.0)
    add_object(plant, load_scenario(diagrams_dir() / f"{name}.yaml").object)
    plant.Finalize()
    body = plant.GetBodyByName(name)
    context = plant.CreateDefaultContext()
    assert body.get_mass(context) == pytest.approx(0.2)
    M = body.CalcSpatialInertiaInBodyFrame(context)
    np.testing.assert_allclose(M.get_com(), 0, atol=1e-15)
    I = M.CalcRotationalInertia().CopyToFullMatrix3()
    # Closed forms: cylinder R = 3 cm, h = 15 cm; sphere R = 2 cm, all 200 g.
    np.testing.assert_allclose(np.diag(I), inertia, rtol=1e-12)


def test_unknown_object_is_a_clear_error():
    from pydrake.multibody.plant import MultibodyPlant

    with pytest.raises(ValueError, match="unknown object 'cube'"):
        add_object(MultibodyPlant(0.0), "cube")


def test_generated_sdf_is_up_to_date():
    import importlib.util
    from pathlib import Path

    sdf_dir = Path(__file__).resolve().parents[1] / "models" / "sdf"
    spec = importlib.util.spec_from_file_location("generate_hand", sdf_dir / "generate_hand.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert (sdf_dir / "dlr_hit_hand_ii.sdf").read_text() == module.hand_sdf()
