"""Scenario files: both paper scenarios load; each malformed file gives a clear error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from sgi_drake.scenario import ScenarioError, load_scenario

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"


@pytest.mark.parametrize("name", ["cylinder", "sphere"])
def test_paper_scenarios_load(name):
    s = load_scenario(DIAGRAMS / f"{name}.yaml")
    assert s.object.shape == name and s.object.mass == 0.2 and s.object.friction == 0.8
    assert s.initial_parameters.shape == (16,) and s.epsilon.shape == (16,)
    assert len(s.parameter_names()) == 16


def _write(tmp_path, data) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def _cylinder():
    return yaml.safe_load((DIAGRAMS / "cylinder.yaml").read_text())


def _set(data, dotted, value):
    *parents, last = dotted.split(".")
    for key in parents:
        data = data[key]
    if value is KeyError:
        del data[last]
    else:
        data[last] = value


CASES = [
    ("object.mass", -0.2, "object.mass: must be > 0"),
    ("object.mass", "heavy", "object.mass: expected a number"),
    ("object.shape", "cube", "object.shape: must be one of cylinder, sphere, ellipsoid"),
    ("object.size", [0.1, 0.1, 0.1], "object.size: not a key of a cylinder"),
    ("object.radius", 2.0, "object.radius: must be between 0.001 and 1 m"),
    ("sgi.chart", "polar", "sgi.chart: must be global or local"),
    ("object.colour", "red", "object.colour: unknown key"),
    ("weights.w2", KeyError, "weights.w2: missing"),
    ("sgi.max_iterations", 2.5, "sgi.max_iterations: expected an integer"),
    ("sgi.delta", 0, "sgi.delta: must be > 0"),
    ("sgi.epsilon_contact", [0.01], "sgi.epsilon_contact: expected 2 positive steps"),
    ("contacts.thumb", [0.1, 0.5], "contacts.thumb: z = 0.5 m is beyond"),
    ("contacts.index", KeyError, "contacts: needs exactly the fingers"),
    ("wrist_xyz", [0, 0], "wrist_xyz: expected 3 numbers"),
    ("wrist_rpy", [0, "x", 0], "wrist_rpy[1]: expected a number"),
    ("initial_q", [0.1] * 3, "initial_q: expected 15 joint angles"),
    ("gravity", [0, 0, 0], "gravity: expected 3 numbers, not all zero"),
]


@pytest.mark.parametrize("key, value, message", CASES, ids=[c[0] + ":" + str(c[1])[:8] for c in CASES])
def test_malformed_scenarios_name_the_key(tmp_path, key, value, message):
    data = _cylinder()
    _set(data, key, value)
    path = _write(tmp_path, data)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(err.value).startswith(f"{path}: ")
    assert message in str(err.value)


def test_unreadable_and_malformed_yaml(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.yaml")
    with pytest.raises(ScenarioError, match="malformed YAML"):
        load_scenario(_write(tmp_path, "name: [unclosed"))
    with pytest.raises(ScenarioError, match="expected a mapping"):
        load_scenario(_write(tmp_path, "- just\n- a list\n"))


def test_unknown_top_level_key(tmp_path):
    data = _cylinder()
    data["wrist"] = [0, 0, 0]
    with pytest.raises(ScenarioError, match="wrist: unknown key"):
        load_scenario(_write(tmp_path, data))


def test_initial_grasp_is_feasible():
    from sgi_drake.collision import CollisionChecker
    from sgi_drake.evaluation import evaluate, fingertip_targets

    for name in ("cylinder", "sphere"):
        s = load_scenario(DIAGRAMS / f"{name}.yaml")
        ev = evaluate(s)
        kin = s.problem().kinematics
        # Every fingertip reaches its contact, within joint limits with margin …
        targets, directions = fingertip_targets(s.surface, ev.p, kin.radius)
        np.testing.assert_allclose(kin.centers(ev.q), targets, atol=1e-9)
        assert kin.limit_margin(ev.q).min() >= s.sgi.joint_margin
        # … on the fingertip pad, without collisions, and the GFO holds the object.
        assert np.all(kin.pad_angles(ev.q, directions) <= kin.pad_half_angles)
        from pydrake.math import RigidTransform, RollPitchYaw

        X_OH = RigidTransform(RollPitchYaw(s.wrist_rpy), s.wrist_xyz)
        report = CollisionChecker(s.object).check(ev.q, X_OH.inverse())
        assert not report.collides(s.sgi.collision_margin), report
        assert ev.gfo.optimal and ev.F > 0


def test_the_scenarios_object_is_the_one_every_model_sees():
    """One object, one truth (#14): a scenario with a 4 cm cylinder puts a 4 cm cylinder in
    SceneGraph, so the fingertips the IK placed on it touch it (with the fixed 3 cm SDF they
    were 10 mm away)."""
    import dataclasses

    from pydrake.geometry import Role

    from sgi_drake.models import add_object
    from sgi_drake.sgi import Sgi, object_pose_in_hand

    base = load_scenario(DIAGRAMS / "cylinder.yaml")
    for radius, mass in ((0.03, 0.2), (0.04, 0.35)):
        s = dataclasses.replace(base, object=dataclasses.replace(base.object, radius=radius, mass=mass),
                                _problem=None)
        ev = s.problem().evaluate(s.initial_parameters)
        checker = Sgi(s).checker
        checker.set_state(ev.q, object_pose_in_hand(ev.p))
        query = checker.scene_graph.get_query_output_port().Eval(checker.sg_context)
        proximity = query.inspector().GetAllGeometryIds(Role.kProximity)
        (cylinder,) = [g for g in proximity if checker._body_of[g] == "cylinder"]
        tips = [query.ComputeSignedDistancePairClosestPoints(cylinder, g).distance
                for g in proximity if checker._body_of[g].endswith("_distal")]
        assert len(tips) == 5 and max(abs(d) for d in tips) < 1e-4
        # The plant's body carries the scenario's mass and a uniform cylinder's inertia.
        from pydrake.multibody.plant import MultibodyPlant

        plant = MultibodyPlant(0.0)
        add_object(plant, s.object)
        plant.Finalize()
        body = plant.GetBodyByName("cylinder")
        assert body.default_mass() == mass
        I = body.default_rotational_inertia().CalcPrincipalMomentsOfInertia()
        expected = sorted([mass * radius**2 / 2, mass * (3 * radius**2 + 0.15**2) / 12] * 2)[1:]
        np.testing.assert_allclose(sorted(I), sorted(expected), rtol=1e-12)


def test_a_grasp_carried_to_local_charts_keeps_its_z_and_its_steps_on_the_surface():
    """Scenario.with_grasp: the cylinder's initial grasp as contact points in local charts is
    the same grasp (z to 1e-12); its steps are the global steps' lengths on the surface, in
    closed form R·ε_θ and ε_z."""
    from sgi_drake.evaluation import evaluate

    s = load_scenario(DIAGRAMS / "cylinder.yaml")
    ev = evaluate(s)
    local = s.with_grasp(ev)
    assert local.chart == "local" and not local.contacts
    assert local.sgi.epsilon_contact == pytest.approx([0.03 * 0.004, 0.0004], rel=1e-6)
    assert evaluate(local).z == pytest.approx(ev.z, abs=1e-12)
