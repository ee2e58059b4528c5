"""The compiled paths (interior point, Newton kernels) against the MathematicalProgram path
and the NumPy reference, on the same grasps."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import cvxpy_gfo, random_convex_grasp

from sgi_drake.gfo import GfoSolver
from sgi_drake.gfo_ipm import _max_step, _nt, _smv


def _grasps(seed: int, count: int):
    rng = np.random.default_rng(seed)
    return [random_convex_grasp(rng, int(rng.integers(3, 13))) for _ in range(count)]


@pytest.mark.parametrize("seed", [0, 1])
def test_interior_point_agrees_with_the_program_and_cvxpy(seed):
    used = {"interior point": 0}
    for grasp in _grasps(seed, 80):
        G, w = grasp.G(), grasp.w_ext()
        fast = GfoSolver(grasp.num_contacts, grasp.friction).solve(G, w)
        program = GfoSolver(grasp.num_contacts, grasp.friction, fast=False).solve(G, w)
        reference = GfoSolver(grasp.num_contacts, grasp.friction, compiled=False).solve(G, w)
        assert fast.status == program.status == reference.status
        if not fast.optimal:
            continue
        used[fast.solver] = used.get(fast.solver, 0) + 1
        assert program.solver == "Clarabel" and reference.solver == "Clarabel"
        for other in (program, reference):
            assert fast.F == pytest.approx(other.F, rel=1e-12)
            np.testing.assert_allclose(fast.forces_local, other.forces_local, rtol=0, atol=1e-10 * fast.F)
            assert fast.contacts == other.contacts
            if fast.kkt_regular:
                np.testing.assert_allclose(fast.lam, other.lam, rtol=1e-8,
                                           atol=1e-10 * np.abs(fast.lam).max())
        status, F, *_ = cvxpy_gfo(G, w, grasp.friction)
        assert fast.F == pytest.approx(F, rel=1e-7)
    # The interior point answers nearly all feasible grasps without a conic solver call.
    assert used["interior point"] >= 0.9 * sum(used.values())


def test_warm_newton_along_a_path_matches_cold_solves():
    rng = np.random.default_rng(4)
    grasp = random_convex_grasp(rng, 5)
    solver = GfoSolver(5, grasp.friction)
    cold_solver = GfoSolver(5, grasp.friction, fast=False)
    last = solver.solve(grasp.G(), grasp.w_ext())
    assert last.optimal
    warm_used = 0
    for step in range(60):
        p = grasp.p_OC + 2e-5 * step * np.array([1.0, -0.5, 0.3])
        G = type(grasp)(p_OC=p, R_OC=grasp.R_OC, mass=grasp.mass, gravity=grasp.gravity,
                        friction=grasp.friction, p_OCm=grasp.p_OCm).G()
        last = solver.solve(G, grasp.w_ext(), warm=last)
        cold = cold_solver.solve(G, grasp.w_ext())
        assert last.optimal and cold.optimal
        warm_used += last.solver == "warm Newton"
        assert last.F == pytest.approx(cold.F, rel=1e-12)
        np.testing.assert_allclose(last.lam, cold.lam, rtol=1e-8, atol=1e-10 * np.abs(cold.lam).max())
    assert warm_used >= 55


def test_the_fused_warm_kernel_is_the_step_by_step_warm_path_bit_for_bit():
    """``kkt_compiled.warm_newton`` (one call) against the kernels it fuses, called one by one
    as ``GfoSolver._warm_solve`` does (scaling, polish and checks, SI results), and the NumPy
    reference solver's warm answers; also where the warm attempt must fail (another active
    set) and for a zero load."""
    from sgi_drake import kkt_compiled
    from sgi_drake.gfo import Scaling

    rng = np.random.default_rng(4)
    grasp = random_convex_grasp(rng, 5)
    solver = GfoSolver(5, grasp.friction)
    reference = GfoSolver(5, grasp.friction, compiled=False)
    last = solver.solve(grasp.G(), grasp.w_ext())
    fields = ("F", "forces_local", "forces_world", "lam", "mu", "contacts", "kkt_residual", "kkt_condition",
              "polish_iterations", "certificate")
    compared = 0
    for step in range(40):
        p = grasp.p_OC + 2e-5 * step * np.array([1.0, -0.5, 0.3])
        G = type(grasp)(p_OC=p, R_OC=grasp.R_OC, mass=grasp.mass, gravity=grasp.gravity,
                        friction=grasp.friction, p_OCm=grasp.p_OCm).G()
        fused = solver._compiled_warm_solve(G, grasp.w_ext(), last)
        Gs, ws, force, length = kkt_compiled.scaled_problem(G, grasp.w_ext())
        solver._scaling = Scaling(force, length)
        by_step = solver._warm_solve(Gs, ws, last)
        assert (fused is None) == (by_step is None)
        last = solver.solve(G, grasp.w_ext(), warm=last)
        if fused is None:
            continue
        compared += 1
        for name in fields:
            a, b = getattr(fused, name), getattr(by_step, name)
            assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b, name
        ours = reference.solve(G, grasp.w_ext(), warm=last)
        assert ours.solver == "warm Newton" and ours.F == pytest.approx(fused.F, rel=1e-12)
        np.testing.assert_allclose(fused.forces_local, ours.forces_local, rtol=0, atol=1e-12 * fused.F)
        assert last.F == fused.F
    assert compared >= 35
    # A warm start from another active set fails, as the step-by-step path does, and the cold
    # solve answers; a zero load is refused by the cold path's message.
    wrong = type(last)(**{**last.__dict__, "contacts": ("inactive",) * 5})
    assert solver._compiled_warm_solve(G, grasp.w_ext(), wrong) is None
    assert solver.solve(G, grasp.w_ext(), warm=wrong).solver != "warm Newton"
    assert solver._compiled_warm_solve(G, np.zeros(6), last) is None
    assert "zero" in solver.solve(G, np.zeros(6), warm=last).reason


def test_nesterov_todd_scaling_and_step_to_the_boundary():
    rng = np.random.default_rng(9)
    for _ in range(50):
        x = np.concatenate([[0.0], rng.normal(size=2)])
        x[0] = np.linalg.norm(x[1:]) + rng.uniform(0.01, 2)
        s = np.concatenate([[0.0], rng.normal(size=2)])
        s[0] = np.linalg.norm(s[1:]) + rng.uniform(0.01, 2)
        W, Wi, lam = _nt(*x, *s)
        full = np.array([[W[0], W[1], W[2]], [W[1], W[3], W[4]], [W[2], W[4], W[5]]])
        inverse = np.array([[Wi[0], Wi[1], Wi[2]], [Wi[1], Wi[3], Wi[4]], [Wi[2], Wi[4], Wi[5]]])
        np.testing.assert_allclose(full @ inverse, np.eye(3), atol=1e-10)
        np.testing.assert_allclose(full @ x, lam, atol=1e-12)  # W x = λ …
        np.testing.assert_allclose(inverse @ s, lam, atol=1e-10)  # … = W⁻¹ s
        np.testing.assert_allclose(_smv(W, *x), lam, atol=1e-12)
        d = rng.normal(size=3)
        alpha = _max_step(*x, *d)
        y = x + alpha * d
        if alpha < 1.0:  # exactly on the boundary
            assert y[0] == pytest.approx(np.linalg.norm(y[1:]), abs=1e-9)
        for a in np.linspace(0, alpha, 7)[:-1]:
            z = x + a * d
            assert z[0] > np.linalg.norm(z[1:]) - 1e-12


def test_the_polish_reaches_machine_precision_near_a_cone_apex():
    """The Shadow cylinder's grasp with a contact at the apex and one at 4 % of F on its cone
    (#25): the interior point's answer is far enough from the optimum that chord steps stalled
    at a KKT residual of 2.6e-7; the polish now ends at a few ulps, as the program's does."""
    import json
    from pathlib import Path

    data = json.loads((Path(__file__).parent / "data" / "apex_grasp.json").read_text())
    G, w, friction = np.array(data["G"]), np.array(data["w_ext"]), data["friction"]
    fast = GfoSolver(5, friction).solve(G, w)
    program = GfoSolver(5, friction, fast=False).solve(G, w)
    assert fast.solver == "interior point" and program.solver == "Clarabel"
    assert fast.contacts == program.contacts
    assert "zero_force" in fast.contacts
    assert fast.kkt_residual < 1e-14 and program.kkt_residual < 1e-14
    assert fast.F == pytest.approx(program.F, rel=1e-14)
    np.testing.assert_allclose(fast.forces_local, program.forces_local, rtol=0, atol=1e-13 * fast.F)
    status, F, *_ = cvxpy_gfo(G, w, np.full(5, friction))
    assert status == "optimal" and fast.F == pytest.approx(F, rel=1e-7)
