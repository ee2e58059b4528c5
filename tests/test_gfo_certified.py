"""#11: every `optimal` answer is certified, the answer does not depend on units, and
degenerate grasps never get a wrong `optimal` (checked against cvxpy)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import cvxpy_gfo, random_convex_grasp

from sgi_drake.gfo import CERTIFY_TOL, GfoSolver, certify, solve_gfo
from sgi_drake.grasp import Grasp


def degenerate_grasp(rng: np.random.Generator) -> Grasp:
    """Duplicated contacts, antipodal pairs, coplanar rings or nearly collinear contacts;
    3–12 contacts, μ log-uniform in [0.01, 3], random gravity direction."""
    nc = int(rng.integers(3, 13))
    kind = int(rng.integers(4))
    g = rng.normal(size=3)
    g *= 9.81 / np.linalg.norm(g)
    if kind == 0:  # contacts drawn from 3 base points, with repeats
        base, base_normals = rng.normal(scale=0.03, size=(3, 3)), rng.normal(size=(3, 3))
        pick = rng.integers(3, size=nc)
        p, n = base[pick], base_normals[pick]
    elif kind == 1:  # antipodal pairs ±u
        u = rng.normal(size=(nc, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        u = np.repeat(u[::2], 2, axis=0)[:nc] * np.where(np.arange(nc) % 2 == 0, 1.0, -1.0)[:, None]
        p, n = 0.03 * u, -u
    elif kind == 2:  # a ring z = 0, gravity along its axis
        theta = rng.uniform(0, 2 * np.pi, nc)
        p = 0.03 * np.column_stack([np.cos(theta), np.sin(theta), np.zeros(nc)])
        n = -p / 0.03
        g = np.array([0.0, 0.0, rng.choice([-1.0, 1.0]) * 9.81])
    else:  # nearly collinear contacts, random normals
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        p = rng.uniform(-0.05, 0.05, nc)[:, None] * d + rng.normal(scale=1e-4, size=(nc, 3))
        n = rng.normal(size=(nc, 3))
    friction = float(np.exp(rng.uniform(np.log(0.01), np.log(3.0))))
    return Grasp.from_normals(p, n, mass=0.2, gravity=g, friction=friction)


def _check_against_physics(grasp: Grasp, result) -> None:
    """Equilibrium and cones recomputed from forces_world (not from our own residuals)."""
    f_O = result.forces_world
    n = grasp.R_OC[:, :, 2]
    force = f_O.sum(axis=0) + grasp.w_ext()[:3]
    torque = np.cross(grasp.p_OC - grasp.p_OCm, f_O).sum(axis=0)
    load = np.linalg.norm(grasp.w_ext())
    arm = np.linalg.norm(grasp.p_OC - grasp.p_OCm, axis=1).max()
    assert np.abs(force).max() <= 1e-9 * load
    assert np.abs(torque).max() <= 1e-9 * load * arm
    fn = np.einsum("ij,ij->i", f_O, n)
    ft = np.linalg.norm(f_O - fn[:, None] * n, axis=1)
    assert np.all(ft - grasp.friction * fn <= 1e-9 * result.F)


def test_degenerate_grasps_are_never_wrongly_optimal():
    rng = np.random.default_rng(11)
    counts = {"optimal": 0, "infeasible": 0, "failed": 0}
    for _ in range(600):
        grasp = degenerate_grasp(rng)
        ours = GfoSolver(grasp.num_contacts, grasp.friction).solve(grasp.G(), grasp.w_ext())
        counts[ours.status] += 1
        status, F, *_ = cvxpy_gfo(grasp.G(), grasp.w_ext(), grasp.friction)
        if ours.optimal:
            assert status in ("optimal", "optimal_inaccurate")
            assert ours.F == pytest.approx(F, rel=1e-6)
            assert ours.certificate.ok
            assert np.all(ours.mu >= -CERTIFY_TOL)
            _check_against_physics(grasp, ours)
        elif ours.status == "infeasible":
            assert status in ("infeasible", "infeasible_inaccurate"), "a feasible grasp called infeasible"
        else:
            assert ours.reason
    assert counts["optimal"] >= 300 and counts["infeasible"] >= 100
    assert counts["failed"] <= 6  # reported, never passed on as optimal


def test_certificate_rejects_wrong_points():
    rng = np.random.default_rng(5)
    grasp = random_convex_grasp(rng, 5)
    while not (result := solve_gfo(grasp)).optimal:
        grasp = random_convex_grasp(rng, 5)
    G, w, mu_c = grasp.G(), grasp.w_ext(), grasp.friction
    f, lam, mu = result.forces_local, result.lam, result.mu
    assert certify(f, lam, mu, G, w, mu_c).ok
    # Off equilibrium.
    assert certify(1.01 * f, lam, mu, G, w, mu_c).equilibrium > 1e-3
    # Feasible but not optimal: add internal forces (null space of G) that stay in the cones.
    null = np.linalg.svd(G)[2][6:].T
    for k in range(null.shape[1]):
        g = f.reshape(-1) + 0.05 * result.F * null[:, k]
        g3 = g.reshape(-1, 3)
        if np.all(np.linalg.norm(g3[:, :2], axis=1) <= mu_c * g3[:, 2]):
            c = certify(g, lam, mu, G, w, mu_c)
            assert c.equilibrium < 1e-12 and not c.ok
            break
    # A cone multiplier of the wrong sign is dual infeasible.
    assert certify(f, lam, -np.abs(mu), G, w, mu_c).dual > 1e-3
    # An answer is optimal only with a passing certificate.
    assert result.certificate.worst <= CERTIFY_TOL


@pytest.mark.parametrize("compiled", [True, False])
def test_an_uncertified_polish_is_not_called_optimal(monkeypatch, compiled):
    """Break the Newton polish (it returns a point off the optimum, with its sign checks
    passing): the solver must fall back to a certified point (the solver's own) or say
    `failed`, never report the wrong point as optimal."""
    from sgi_drake.gfo import certify as real_certify

    real = GfoSolver._newton

    def sabotaged(self, f, lam, mu, G, w_ext, states, *args, **kwargs):
        attempt = real(self, f, lam, mu, G, w_ext, states, *args, **kwargs)
        res = replace(attempt.res, f=1.05 * attempt.res.f, mu=-attempt.res.mu)
        return attempt._replace(res=res, mu=-attempt.mu, corrected=None,
                                certificate=real_certify(res.f, res.lam, -attempt.mu, G, w_ext,
                                                         self.friction))

    monkeypatch.setattr(GfoSolver, "_newton", sabotaged)
    rng = np.random.default_rng(2)
    optimal = 0
    for _ in range(20):
        grasp = random_convex_grasp(rng, 5)
        result = GfoSolver(5, grasp.friction, compiled=compiled).solve(grasp.G(), grasp.w_ext())
        if result.optimal:
            optimal += 1
            assert result.certificate.ok and result.solver == "Clarabel"
            status, F, *_ = cvxpy_gfo(grasp.G(), grasp.w_ext(), grasp.friction)
            assert result.F == pytest.approx(F, rel=1e-6)
        else:
            assert result.status in ("infeasible", "failed") and result.reason
    assert optimal >= 5  # the tight re-solve's own point certifies


def _feasible(rng, n):
    out = []
    while len(out) < n:
        grasp = random_convex_grasp(rng, int(rng.integers(3, 8)))
        result = solve_gfo(grasp)
        if result.optimal:
            out.append((grasp, result))
    return out


@pytest.mark.parametrize("mass", [1e-6, 1e-3, 1.0, 1e3, 1e6])
@pytest.mark.parametrize("length", [1e-3, 1e-1, 1.0, 1e2])
def test_units_do_not_change_the_answer(mass, length):
    rng = np.random.default_rng(8)
    for grasp, reference in _feasible(rng, 4):
        scaled = Grasp(p_OC=grasp.p_OC * length, R_OC=grasp.R_OC, mass=mass, gravity=grasp.gravity,
                       friction=grasp.friction, p_OCm=grasp.p_OCm * length)
        result = solve_gfo(scaled)
        assert result.optimal, result.reason
        weight, weight0 = mass * 9.81, grasp.mass * 9.81
        assert result.F / weight == pytest.approx(reference.F / weight0, rel=1e-9)
        np.testing.assert_allclose(result.forces_local / weight, reference.forces_local / weight0,
                                   rtol=0, atol=1e-9 * reference.F / weight0)
        # λ: force rows are dimensionless, torque rows scale as 1/length.
        np.testing.assert_allclose(result.lam * np.repeat([1.0, length], 3), reference.lam,
                                   rtol=1e-7, atol=1e-9 * np.abs(reference.lam).max())


@pytest.mark.parametrize("mass", [1e-30, 1e9, 1e12])
def test_extreme_masses_stay_optimal(mass):
    grasp, reference = _feasible(np.random.default_rng(3), 1)[0]
    result = solve_gfo(replace(grasp, mass=mass))
    assert result.optimal, result.reason
    assert result.F / mass == pytest.approx(reference.F / grasp.mass, rel=1e-9)
    _check_against_physics(replace(grasp, mass=mass), result)


def test_non_finite_or_zero_load_is_failed_not_optimal():
    grasp, _ = _feasible(np.random.default_rng(4), 1)[0]
    solver = GfoSolver(grasp.num_contacts, grasp.friction)
    G = grasp.G()
    G[0, 0] = np.nan
    assert solver.solve(G, grasp.w_ext()).status == "failed"
    zero = solver.solve(grasp.G(), np.zeros(6))
    assert zero.status == "failed" and "undefined" in zero.reason
