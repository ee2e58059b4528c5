"""Joint torques and torque limits (#15): τ = Jᵀf against Drake's generalized forces, the
torque-limited GFO against cvxpy, its sensitivities against finite differences."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from test_sensitivity import assert_close, finite_differences

from sgi_drake.scenario import load_scenario

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"
HEAVY_ROCK_KG = 2.0  # the rock grasp at 2 kg: its free GFO optimum needs 1.05× little j0's limit


def _scenario(tmp_path, name: str, **changes):
    data = yaml.safe_load((DIAGRAMS / f"{name}.yaml").read_text())
    if data["object"].get("file"):
        data["object"]["file"] = str((DIAGRAMS / data["object"]["file"]).resolve())
    for key, value in changes.items():
        if key == "mass":
            data["object"]["mass"] = value
        else:
            data[key] = value
    path = tmp_path / f"{name}_{abs(hash(repr(sorted(changes.items()))))}.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_scenario(path)


def cvxpy_torque_gfo(G, w_ext, friction, T, tau_max):
    """min √Σfn² s.t. G f + w = 0, cones, |T f| ≤ τ_max, in cvxpy + Clarabel: (status, F, f).
    Solved for the unit load (forces in units of ‖w_ext‖, torque limits divided by it)."""
    import cvxpy as cp

    load = float(np.linalg.norm(w_ext))
    nc = G.shape[1] // 3
    f = cp.Variable(3 * nc)
    constraints = [G @ f + w_ext / load == 0, cp.abs(T @ f) <= tau_max / load]
    constraints += [cp.SOC(friction * f[3 * i + 2], f[3 * i : 3 * i + 2]) for i in range(nc)]
    problem = cp.Problem(cp.Minimize(cp.norm(f[2::3])), constraints)
    problem.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    return problem.status, problem.value * load, f.value * load


def test_joint_torques_are_drakes_generalized_forces_of_the_contact_forces():
    """τ = Jᵀf equals minus the generalized forces of the reactions −f applied at the contact
    points on the distal links (MultibodyPlant.CalcGeneralizedForces), coupled joints summed."""
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.tree import MultibodyForces

    from sgi_drake.evaluation import evaluate, rpy_matrix

    scenario = load_scenario(DIAGRAMS / "cylinder.yaml")
    ev = evaluate(scenario)
    kin = scenario.problem().kinematics
    plant, context = kin.plant, kin.context
    kin.set(ev.q)
    forces = MultibodyForces(plant)
    R_HO = rpy_matrix(*ev.p[-3:]).T
    t_H = kin.centers(ev.q) + kin.radius[:, None] * ev.directions  # the contact points in H
    for f, finger in enumerate(kin.fingers):
        body = plant.GetBodyByName(finger.tip_link)
        p_BP_H = t_H[f] - body.body_frame().CalcPose(context, kin.hand_frame).translation()
        reaction_H = -(R_HO @ ev.forces_world[f])
        body.AddInForce(context, p_BP_H, SpatialForce(np.zeros(3), reaction_H), kin.hand_frame, forces)
    generalized = plant.CalcGeneralizedForces(context, forces)
    tau_plant = -generalized
    tau = np.concatenate([finger.coupling.T @ tau_plant[idx] for finger, idx
                          in zip(kin.fingers, kin.plant_index, strict=True)])
    np.testing.assert_allclose(ev.torques, tau, rtol=0, atol=1e-12 * np.abs(tau).max())
    assert ev.torque_ratio == pytest.approx(np.max(np.abs(tau) / kin.effort))


def test_torque_limited_gfo_respects_the_limits_and_matches_cvxpy(tmp_path):
    from sgi_drake.evaluation import rpy_matrix, torque_map

    free = _scenario(tmp_path, "rock", mass=HEAVY_ROCK_KG)
    limited = _scenario(tmp_path, "rock", mass=HEAVY_ROCK_KG, torque_limits=True)
    ev_free = free.problem().evaluate(free.initial_parameters)
    ev = limited.problem().evaluate(limited.initial_parameters)
    assert ev_free.torque_ratio > 1.04 and not ev_free.torques_within_limits
    assert ev.torques_within_limits and ev.torque_ratio == pytest.approx(1.0, abs=1e-12)
    assert ev.gfo.torque_active and ev.F > ev_free.F
    np.testing.assert_allclose(ev.q, ev_free.q, atol=1e-12)  # the same grasp
    # The oracle: the same program in cvxpy, built from the evaluation's G, T and limits.
    problem = limited.problem()
    T = torque_map(ev.jacobians.J_contact, rpy_matrix(*ev.p[-3:]), ev.R_OC)
    np.testing.assert_allclose(T @ ev.forces_local.ravel(), ev.torques, atol=1e-13)
    effort = problem.kinematics.effort
    status, F, f = cvxpy_torque_gfo(ev.G, problem.w_ext, limited.object.friction, T, effort)
    assert status == "optimal"
    assert ev.F == pytest.approx(F, rel=1e-8)
    np.testing.assert_allclose(ev.forces_local.ravel(), f, atol=1e-5 * np.abs(f).max())
    # The KKT certificate (gap F − (λᵀw − ξᵀb)) and the multiplier signs.
    assert ev.gfo.certificate.ok and ev.gfo.kkt_residual <= 1e-12
    for j in ev.gfo.torque_active:
        assert np.sign(ev.gfo.torque_multipliers[j]) == np.sign(ev.torques[j]) != 0
    # Inactive limits leave the paper's GFO untouched (the fast certified path).
    light = _scenario(tmp_path, "rock", torque_limits=True)
    ev_light = light.problem().evaluate(light.initial_parameters)
    assert not ev_light.gfo.torque_active and ev_light.gfo.solver == "interior point"


def test_a_planner_can_add_the_torque_limits_to_its_own_program(tmp_path):
    """``add_grasp_force_optimization`` with a torque map, in a user's MathematicalProgram."""
    from pydrake.solvers import MathematicalProgram, Solve

    from sgi_drake.evaluation import rpy_matrix, torque_map
    from sgi_drake.gfo import add_grasp_force_optimization

    limited = _scenario(tmp_path, "rock", mass=HEAVY_ROCK_KG, torque_limits=True)
    problem = limited.problem()
    ev = problem.evaluate(limited.initial_parameters)
    T = torque_map(ev.jacobians.J_contact, rpy_matrix(*ev.p[-3:]), ev.R_OC)
    prog = MathematicalProgram()
    effort = problem.kinematics.effort
    b = add_grasp_force_optimization(prog, ev.G, problem.w_ext, problem.friction, T, effort)
    result = Solve(prog)
    assert result.is_success() and b.torque_limits is not None
    assert result.get_optimal_cost() == pytest.approx(ev.F, rel=1e-6)
    assert np.all(np.abs(T @ result.GetSolution(b.forces).reshape(-1)) <= effort * (1 + 1e-6))


def test_torque_limited_sensitivities_match_finite_differences(tmp_path):
    """With a torque row active the GFO depends on the wrist and, through q, on every
    parameter: df, dλ, dμ, dF and dz against re-solved differences."""
    from sgi_drake.sensitivities import sensitivity_at

    limited = _scenario(tmp_path, "rock", mass=HEAVY_ROCK_KG, torque_limits=True)
    problem = limited.problem()
    problem.reset_charts()
    ev = problem.evaluate(limited.initial_parameters)
    assert ev.gfo.torque_active
    s = sensitivity_at(problem, ev)
    assert np.abs(s.df_dp[:, -6:]).max() > 1e-3  # the wrist moves the forces now
    fd = finite_differences(problem, ev.p, ev.q)
    assert_close(s.df_dp, fd["f"], "df/dp")
    assert_close(s.dlam_dp, fd["lam"], "dλ/dp")
    assert_close(s.dmu_dp, fd["mu"], "dμ/dp")
    assert_close(s.dF_dp, fd["F"], "dF/dp")
    assert_close(s.dz_dp, fd["z"], "dz/dp")


def test_grasps_beyond_the_limits_are_never_valid(tmp_path):
    from sgi_drake.grasp_search import verify
    from sgi_drake.sgi import Sgi

    free = _scenario(tmp_path, "rock", mass=HEAVY_ROCK_KG)
    why, numbers = verify(free, hold=False)
    assert why is not None and "effort limit" in why
    limited = _scenario(tmp_path, "rock", mass=HEAVY_ROCK_KG, torque_limits=True)
    with pytest.raises(ValueError, match="paper mode"):
        Sgi(limited, "paper")
    result = Sgi(limited, "corrected", max_iterations=5).run()
    assert all(r.z <= result.records[0].z + 1e-12 for r in result.records)
    assert result.final.torques_within_limits


def test_the_hold_check_holds_within_the_limits_where_free_torques_would_clip(tmp_path):
    """A DLR/HIT II with 18.7 % of its actuators' effort on the paper's sphere: the free GFO's
    commanded torques (μ/1.25) need 1.047× the limit, which Drake's SAP clips; the torque-
    limited GFO commands forces within every limit and the hold check holds them."""
    from sgi_drake.hold import hold_check

    data = yaml.safe_load((DIAGRAMS.parent / "models" / "sdf" / "dlr_hit_ii.hand.yaml").read_text())
    data["model"] = str(DIAGRAMS.parent / "models" / "sdf" / data["model"])
    for finger in data["fingers"].values():
        finger["effort_limits"] = [round(0.187 * e, 6) for e in (1.0, 1.05, 0.75)]
    hand = tmp_path / "weak.hand.yaml"
    hand.write_text(yaml.safe_dump(data))
    free = _scenario(tmp_path, "sphere", hand=str(hand))
    limited = _scenario(tmp_path, "sphere", hand=str(hand), torque_limits=True)
    free_report = hold_check(free, grasp="initial")
    limited_report = hold_check(limited, grasp="initial")
    assert free_report.commanded_torque_ratio > 1.04  # beyond the actuators: clipped
    assert limited_report.commanded_torque_ratio <= 1 + 1e-9
    assert limited_report.held, limited_report
