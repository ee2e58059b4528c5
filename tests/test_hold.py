"""The physical hold check: optimized grasps hold in Drake's contact simulation, weak ones
drop, and bad input is refused by name."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import cli, run_cli

from sgi_drake.grasp import external_wrench
from sgi_drake.hold import (
    FORCE_TOLERANCE_N,
    HOLD_ROTATION_DEG,
    HOLD_TRANSLATION_M,
    HoldInputError,
    grasp_evaluation,
    hold_check,
    load_fraction,
)
from sgi_drake.scenario import load_scenario

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"


@pytest.fixture(scope="module")
def cylinder():
    return load_scenario(DIAGRAMS / "cylinder.yaml")


@pytest.fixture(scope="module")
def final_grasp(cylinder):
    return grasp_evaluation(cylinder, "final")


@pytest.fixture(scope="module")
def final_hold(cylinder, final_grasp):
    return hold_check(cylinder, final_grasp, "final")


def test_final_cylinder_grasp_holds(cylinder, final_hold):
    r = final_hold
    assert r.held
    assert r.translation_drift_m <= HOLD_TRANSLATION_M and r.rotation_drift_deg <= HOLD_ROTATION_DEG
    assert r.dropped_at_s is None and r.held_for_s == r.duration_s == 2.0
    # The hand-over is gentle: the object moves far less than the bound while it happens.
    assert r.handoff_drift_m < 0.1 * HOLD_TRANSLATION_M
    # Newton's law, independent of the GFO: at rest the fingertips carry the whole weight.
    f_sim = np.array(r.contact_forces)
    weight = external_wrench(cylinder.object.mass, cylinder.gravity)[:3]
    np.testing.assert_allclose(f_sim.sum(axis=0), -weight, atol=0.02 * np.linalg.norm(weight))
    assert r.other_contact_force_n == 0.0
    # And each fingertip's force is the commanded one.
    assert r.forces_agree and r.force_error_n <= FORCE_TOLERANCE_N
    np.testing.assert_allclose(f_sim, r.gfo_forces, atol=FORCE_TOLERANCE_N)
    json.dumps(r.to_json())  # JSON-clean


def test_a_held_verdict_still_holds_at_60_s(cylinder, final_grasp, final_hold):
    """The verdict does not depend on how long one looks: the 2 s check's projection of its
    creep to 60 s agrees with a 60 s simulation, which still holds (at 1 ms it would not)."""
    assert final_hold.held and final_hold.creep_rate_m_per_s > 0
    long = hold_check(cylinder, final_grasp, "final", duration=60.0)
    assert long.held and long.in_bounds and long.dropped_at_s is None
    assert long.translation_drift_m <= HOLD_TRANSLATION_M
    # The projection is within 30 % of what the long simulation found.
    assert final_hold.projected_drift_m == pytest.approx(long.history[-1][1], rel=0.3)


def test_creep_grows_with_the_time_step_and_the_projection_uses_it(cylinder, final_grasp, final_hold):
    coarse = hold_check(cylinder, final_grasp, "final", time_step=1e-3)
    assert coarse.creep_rate_m_per_s > 1.5 * final_hold.creep_rate_m_per_s > 0
    for r in (coarse, final_hold):
        t_end, drift_end = r.history[-1][0], r.history[-1][1]
        expected = drift_end + max(r.creep_rate_m_per_s, 0.0) * (r.horizon_s - t_end)
        assert r.projected_drift_m == pytest.approx(expected, rel=1e-12)
        assert r.held == (r.in_bounds and r.projected_drift_m <= HOLD_TRANSLATION_M
                          and r.projected_rotation_deg <= HOLD_ROTATION_DEG)


def test_final_grasp_needs_less_effort_than_initial(cylinder, final_hold):
    initial = hold_check(cylinder, grasp="initial")
    assert initial.held
    assert final_hold.joint_effort < initial.joint_effort
    assert final_hold.feedforward_effort < initial.feedforward_effort


@pytest.mark.parametrize("weakness", [{"friction": 0.3}, {"mass": 0.6}])
def test_weak_grasp_drops(cylinder, final_grasp, weakness):
    """Friction far below what f_cmd needs, or an object three times heavier than planned."""
    r = hold_check(cylinder, final_grasp, "final", **weakness)
    assert not r.held
    assert r.dropped_at_s is not None and r.translation_drift_m > 10 * HOLD_TRANSLATION_M
    assert not r.forces_agree


def test_stop_when_decided_gives_the_whole_checks_verdict(cylinder, final_grasp):
    """stop_when_decided stops at the first sample out of bounds, where the whole check's
    verdict (not held) is already certain; until then both simulate the same thing."""
    whole = hold_check(cylinder, final_grasp, "final", friction=0.9 * cylinder.object.friction / 1.25,
                       duration=1.0)
    stopped = hold_check(cylinder, final_grasp, "final", friction=0.9 * cylinder.object.friction / 1.25,
                         duration=1.0, stop_when_decided=True)
    assert not whole.held and not stopped.held and whole.stopped_at_s is None
    assert stopped.stopped_at_s == whole.held_for_s == stopped.held_for_s < 1.0
    assert stopped.history == whole.history[: len(stopped.history)]
    assert stopped.history[-1][1] > HOLD_TRANSLATION_M or stopped.history[-1][2] > HOLD_ROTATION_DEG


@pytest.mark.parametrize("ratio, holds", [(1.1, True), (0.9, False)])
def test_simulated_friction_threshold_brackets_the_design(cylinder, final_grasp, ratio, holds):
    """f_cmd is planned for μ_design = μ/1.25: the contact simulation holds the object a
    little above μ_design and drops it a little below, as Coulomb's law says it must."""
    design = cylinder.object.friction / 1.25
    r = hold_check(cylinder, final_grasp, "final", friction=ratio * design, duration=1.0)
    assert r.held is holds


def test_zero_margin_optimum_slips(cylinder, final_grasp):
    """The GFO optimum at μ itself sits on the friction cones: no margin, and it drops."""
    r = hold_check(cylinder, final_grasp, "final", friction_margin=1.0)
    assert r.design_friction == cylinder.object.friction
    assert not r.held


def test_hand_over_schedule():
    assert load_fraction(0.0) == 0.0 and load_fraction(0.15) == 0.0
    assert load_fraction(0.30) == 1.0 and load_fraction(5.0) == 1.0
    s = [load_fraction(t) for t in np.linspace(0.15, 0.30, 31)]
    assert all(b >= a for a, b in zip(s, s[1:], strict=False))


def test_the_schedule_in_drake_primitives_is_the_quintic_hand_over(cylinder):
    """The rig's TrajectorySources and fixture, evaluated in the Diagram, against the module
    notes' formulas: the fingers' desired state on the quintic from q_open to q_touch, the
    feedforward faded in by load_fraction, the fixture (a 20 Hz critically damped spring to the
    grasp pose plus the weight, at the object's origin) faded out by it."""
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.multibody.math import SpatialVelocity

    from sgi_drake.hold import CLOSE_TIME, build_hold_diagram, commanded_forces

    ev = grasp_evaluation(cylinder, "initial")
    rig = build_hold_diagram(cylinder, ev, commanded_forces(cylinder, ev).forces_world, 0.8, 0.2)
    act, plant = rig.actuation, rig.plant
    context = rig.diagram.CreateDefaultContext()
    pc = plant.GetMyMutableContextFromRoot(context)
    X_WO = RigidTransform(RollPitchYaw(0.01, -0.02, 0.015), [1e-3, -2e-3, 5e-4])
    plant.SetFreeBodyPose(pc, rig.body, X_WO)
    plant.SetFreeBodySpatialVelocity(pc, rig.body, SpatialVelocity([0.1, 0.2, -0.1], [0.01, 0.0, -0.02]))
    dq = ev.q - rig.q_open
    omega = 2 * np.pi * 20.0
    inertia = rig.body.default_rotational_inertia().CalcPrincipalMomentsOfInertia().max()
    x = plant.GetPositionsAndVelocities(pc, rig.body.model_instance())
    rotvec = X_WO.rotation().ToAngleAxis().angle() * X_WO.rotation().ToAngleAxis().axis()
    spring = np.concatenate([-inertia * omega**2 * rotvec - 2 * inertia * omega * x[7:10],
                             -0.2 * (np.asarray(cylinder.gravity) + omega**2 * x[4:7]
                                     + 2 * omega * x[10:13])])
    v0 = rig.body.floating_velocities_start_in_v()
    torques = []
    for t in (0.0, 0.04, 0.1, CLOSE_TIME, 0.2, 0.26, 0.3, 1.0):
        context.SetTime(t)
        u = min(max(t / CLOSE_TIME, 0), 1)
        s, ds = u**3 * (10 - 15 * u + 6 * u * u), 30 * u * u * (1 - u) ** 2
        desired = plant.get_desired_state_input_port(rig.hand).Eval(pc)
        expected = np.concatenate([act.positions @ (rig.q_open + s * dq) + act.offsets,
                                   act.positions @ (ds / CLOSE_TIME * dq)])
        assert np.allclose(desired, expected, atol=1e-12), t
        torques.append(plant.get_actuation_input_port(rig.hand).Eval(pc))
        wrench = plant.get_applied_generalized_force_input_port().Eval(pc)
        fade = 1 - load_fraction(t)
        # (rtol: the fixture's rotation spring acts on 2·q_xyz, the rotation vector to third order)
        assert np.allclose(wrench[v0 : v0 + 6], fade * spring, rtol=1e-4, atol=1e-9), t
        assert not np.any(np.delete(wrench, range(v0, v0 + 6)))
    feedforward = torques[-1] - torques[0]
    assert np.allclose(feedforward, act.torques @ rig.tau_grasp, atol=1e-12)
    for t, tau in zip((0.0, 0.04, 0.1, CLOSE_TIME, 0.2, 0.26, 0.3, 1.0), torques, strict=True):
        assert np.allclose(tau - torques[0], load_fraction(t) * feedforward, atol=1e-12), t


@pytest.mark.parametrize("kwargs, field", [
    ({"grasp": "middle"}, "grasp"),
    ({"duration": 0.0}, "duration"),
    ({"duration": -1.0}, "duration"),
    ({"duration": float("nan")}, "duration"),
    ({"duration": 1e9}, "duration: at most"),
    ({"friction": 0.0}, "friction"),
    ({"mass": -0.2}, "mass"),
    ({"friction_margin": float("inf")}, "friction_margin"),
])
def test_bad_arguments_are_named(cylinder, kwargs, field):
    with pytest.raises(HoldInputError, match=field):
        hold_check(cylinder, **kwargs)


def _cli(*args):
    return run_cli("hold", *args, timeout=300)


def test_cli_json_report():
    proc = _cli(str(DIAGRAMS / "sphere.yaml"), "--grasp", "initial", "--duration", "0.5", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert {"grasp", "held", "translation_drift_m", "rotation_drift_deg", "joint_effort", "contact_forces",
            "gfo_forces", "max_slip_m"} <= set(report)
    assert report["grasp"] == "initial" and report["in_bounds"] is True and report["duration_s"] == 0.5
    assert np.shape(report["contact_forces"]) == np.shape(report["gfo_forces"]) == (5, 3)
    history = report["history"]
    assert len(history["t_s"]) == len(history["drift_m"]) == 51 and history["t_s"][-1] == 0.5
    assert max(history["drift_m"]) == report["translation_drift_m"]


def test_cli_reports_a_drop_with_exit_zero(tmp_path):
    html = tmp_path / "drop.html"
    proc = _cli(str(DIAGRAMS / "cylinder.yaml"), "--grasp", "initial", "--friction", "0.2",
                "--html", str(html))
    assert proc.returncode == 0, proc.stderr
    assert "NOT held" in proc.stdout and "dropped" in proc.stdout
    text = html.read_text()
    assert text.lstrip().lower().startswith("<!doctype html") or "<html" in text[:1000]
    assert "meshcat" in text.lower() and len(text) > 100_000
    assert [p.name for p in tmp_path.iterdir()] == ["drop.html"]  # no temporary file left


@pytest.mark.parametrize("command", ["hold", "run", "simulate"])
def test_cli_scenario_whose_grasp_cannot_hold_is_bad_input(tmp_path, command):
    """A scenario whose own initial grasp is infeasible (μ = 0.05) is refused by name."""
    text = (DIAGRAMS / "cylinder.yaml").read_text().replace("friction: 0.8", "friction: 0.05")
    path = tmp_path / "slippery.yaml"
    path.write_text(text)
    extra = ["--out", str(tmp_path / "out"), "--quiet"] if command == "run" else []
    proc = cli(command, path, *extra)
    assert proc.returncode == 2
    assert f"{path}: its initial grasp is not valid: GFO infeasible" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("args, message", [
    (["--grasp", "best"], "invalid choice: 'best'"),
    (["--grasp", "initial", "--duration", "0"], "--duration: must be a finite number > 0"),
    (["--grasp", "initial", "--duration", "-2"], "--duration: must be a finite number > 0"),
    (["--grasp", "initial", "--duration", "1e9"], "--duration: at most 600 s"),
    (["--grasp", "initial", "--mass", "nan"], "--mass: must be a finite number > 0"),
    (["--grasp", "initial", "--friction-margin", "40"], "--friction-margin 40: no grasp forces hold"),
])
def test_cli_bad_input_exits_2(args, message):
    proc = cli("hold", DIAGRAMS / "cylinder.yaml", *args)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr
