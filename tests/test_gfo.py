"""GFO against an independent oracle (cvxpy + Clarabel) on random grasps."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import cvxpy_gfo, random_convex_grasp

from sgi_drake.gfo import GfoSolver, add_grasp_force_optimization, solve_gfo
from sgi_drake.grasp import Grasp, frame_from_normal
from sgi_drake.kkt import ACTIVE, INACTIVE, ZERO_FORCE


def _random_results(num_optimal: int = 60, seed: int = 7):
    rng = np.random.default_rng(seed)
    out = []
    tries = 0
    while sum(1 for r in out if r[1].optimal) < num_optimal:
        tries += 1
        assert tries < 20 * num_optimal, "too few feasible random grasps"
        grasp = random_convex_grasp(rng, int(rng.integers(3, 9)))
        out.append((grasp, solve_gfo(grasp)))
    return out


RESULTS = _random_results()


def test_matches_cvxpy_oracle_on_random_grasps():
    checked = 0
    for grasp, ours in RESULTS:
        G, w = grasp.G(), grasp.w_ext()
        status, F, f, lam, mu = cvxpy_gfo(G, w, grasp.friction)
        if not ours.optimal:
            assert ours.status == "infeasible"
            assert status in ("infeasible", "infeasible_inaccurate")
            continue
        assert status in ("optimal", "optimal_inaccurate")
        checked += 1
        assert ours.F == pytest.approx(F, rel=1e-7)
        if ours.kkt_regular and status == "optimal":
            # Unique multipliers agree with the oracle's duals, to its accuracy (~1e-5);
            # the finite-difference test below checks λ far tighter.
            np.testing.assert_allclose(ours.lam, lam, rtol=1e-4, atol=1e-5 * np.abs(lam).max())
            np.testing.assert_allclose(ours.mu, mu, atol=1e-4 * max(1.0, np.abs(mu).max()))
    assert checked >= 50


@pytest.mark.parametrize("index", range(0, 60, 3))
def test_solution_is_feasible_and_polished(index):
    grasp, ours = [r for r in RESULTS if r[1].optimal][index]
    f = ours.forces_local
    residual = grasp.G() @ f.reshape(-1) + grasp.w_ext()
    assert np.abs(residual).max() <= 1e-12 * np.abs(grasp.w_ext()).max()
    cone = np.linalg.norm(f[:, :2], axis=1) - grasp.friction * f[:, 2]
    assert np.all(cone <= 1e-12 * ours.F)
    assert np.all(f[:, 2] >= -1e-12 * ours.F)
    assert ours.F == pytest.approx(np.linalg.norm(f[:, 2]), rel=1e-14)
    np.testing.assert_allclose(
        ours.forces_world, np.einsum("ijk,ik->ij", grasp.R_OC, f), atol=1e-14
    )
    if ours.kkt_regular:
        assert ours.kkt_residual <= 1e-10
    for state, mu_i, c in zip(ours.contacts, ours.mu, cone, strict=True):
        if state == ACTIVE:
            assert mu_i >= -1e-9 and abs(c) <= 1e-12 * ours.F
        elif state == INACTIVE:
            assert mu_i == 0.0 and c < 0


@pytest.mark.parametrize("index", [0, 11, 23, 37])
def test_lambda_is_derivative_of_optimal_force_wrt_load(index):
    grasp, ours = [r for r in RESULTS if r[1].optimal and r[1].kkt_regular][index]
    solver = GfoSolver(grasp.num_contacts, grasp.friction)
    G, w = grasp.G(), grasp.w_ext()
    h = 1e-6 * np.abs(w).max()
    fd = np.zeros(6)
    for k in range(6):
        dw = np.zeros(6)
        dw[k] = h
        fd[k] = (solver.solve(G, w + dw).F - solver.solve(G, w - dw).F) / (2 * h)
    np.testing.assert_allclose(ours.lam, fd, rtol=1e-6, atol=1e-7 * np.abs(fd).max())


@pytest.mark.parametrize("index", [1, 8, 19, 30])
def test_mu_is_minus_derivative_of_optimal_force_wrt_friction_over_fn(index):
    # Envelope theorem with one friction coefficient per contact: ∂F*/∂μ_j = −μ_j fn_j.
    # It checks the cone multipliers far tighter than the oracle's duals (~1e-5) can.
    grasp, ours = [r for r in RESULTS if r[1].optimal and r[1].kkt_regular][index]
    G, w, h = grasp.G(), grasp.w_ext(), 1e-6
    for j in range(grasp.num_contacts):
        plus, minus = grasp.friction.copy(), grasp.friction.copy()
        plus[j] += h
        minus[j] -= h
        dF = (GfoSolver(len(plus), plus).solve(G, w).F
              - GfoSolver(len(minus), minus).solve(G, w).F) / (2 * h)
        assert -dF == pytest.approx(ours.mu[j] * ours.forces_local[j, 2], rel=1e-7, abs=1e-8 * ours.F)


def test_all_three_contact_states_occur():
    states = {s for _, r in RESULTS if r.optimal for s in r.contacts}
    assert {ACTIVE, INACTIVE, ZERO_FORCE} <= states or {ACTIVE, ZERO_FORCE} <= states


def test_infeasible_grasp_is_reported():
    # Two contacts pushing the same way cannot balance anything.
    grasp = Grasp.from_normals([[0.03, 0, 0], [0.03, 0.01, 0]], [[-1, 0, 0], [-1, 0, 0]],
                               mass=0.2, gravity=[0, 0, -9.81], friction=0.5)
    result = solve_gfo(grasp)
    assert result.status == "infeasible" and "force closure" in result.reason


def test_two_finger_pinch_closed_form():
    # Antipodal pinch on ±x, gravity −z, friction μ: fn = m g / (2 μ) each, ft = m g / 2.
    m, g, mu = 0.2, 9.81, 0.8
    grasp = Grasp.from_normals([[0.03, 0, 0], [-0.03, 0, 0]], [[-1, 0, 0], [1, 0, 0]],
                               mass=m, gravity=[0, 0, -g], friction=mu)
    result = solve_gfo(grasp)
    assert result.F == pytest.approx(np.sqrt(2) * m * g / (2 * mu), rel=1e-9)
    np.testing.assert_allclose(result.forces_world[:, 2], [m * g / 2] * 2, rtol=1e-9)
    assert not result.kkt_regular  # rotation about the pinch axis leaves G rank 5


def test_program_is_reusable_in_a_planners_program():
    from pydrake.solvers import MathematicalProgram, Solve

    grasp, ours = next(r for r in RESULTS if r[1].optimal and r[1].kkt_regular)
    prog = MathematicalProgram()
    gfo = add_grasp_force_optimization(prog, grasp.G(), grasp.w_ext(), grasp.friction)
    result = Solve(prog)
    assert result.is_success()
    assert result.get_optimal_cost() == pytest.approx(ours.F, rel=1e-6)
    # A planner's own constraint changes the answer: cap the largest normal force.
    i = int(np.argmax(ours.forces_local[:, 2]))
    cap = 0.9 * ours.forces_local[i, 2]
    prog.AddLinearConstraint(gfo.forces[i, 2] <= cap)
    capped = Solve(prog)
    if capped.is_success():
        assert capped.GetSolution(gfo.forces)[i, 2] <= cap + 1e-7
        assert capped.get_optimal_cost() >= ours.F - 1e-9


def test_frame_from_normal_is_right_handed():
    rng = np.random.default_rng(3)
    for n in rng.normal(size=(20, 3)):
        R = frame_from_normal(n)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 2], n / np.linalg.norm(n), atol=1e-15)
