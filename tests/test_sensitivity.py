"""Sensitivities against central finite differences of re-solved GFO and IK.

Central differences with Richardson extrapolation, (4·D(h/2) − D(h))/3, h = 2e-6 (rad
for angles, m for lengths): the re-solves are exact to ~1e-14 (Newton-polished KKT, IK
to 1e-13 m), so the error is ~h⁴·|f⁽⁵⁾| + 1e-14/h. Plain central differences at h = 1e-5
were off by up to 7e-4 where a nearly straight finger makes q(p) strongly curved; that
error fell as h², which is how we know the analytic side is right. At one perturbed
sphere grasp even the extrapolated 1e-5 left 1.2e-4 in d(1/M)/dp, 1.8e-7 at 2e-6 and
4e-10 at 5e-7: truncation, not the derivative.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sgi_drake.kkt import ACTIVE, INACTIVE, ZERO_FORCE
from sgi_drake.scenario import load_scenario
from sgi_drake.sensitivities import sensitivity_at

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"
H = 2e-6


def finite_differences(problem, p, q, h=H):
    """Richardson-extrapolated central differences of every quantity, by full re-solves."""
    coarse, fine = central_differences(problem, p, q, h), central_differences(problem, p, q, h / 2)
    return {k: (4 * fine[k] - coarse[k]) / 3 for k in coarse}


def central_differences(problem, p, q, h):
    """Central differences of every quantity the sensitivity gives, by full re-solves."""
    keys = ("F", "z", "inv_manipulability", "joint_limit_measure")
    out = {k: np.zeros(p.size) for k in keys}
    nc, n = problem.num_contacts, problem.kinematics.num_joints
    out.update(f=np.zeros((3 * nc, p.size)), lam=np.zeros((6, p.size)), mu=np.zeros((nc, p.size)),
               q=np.zeros((n, p.size)))
    states = None
    for j in range(p.size):
        e = np.zeros(p.size)
        e[j] = h
        plus, minus = problem.evaluate(p + e, q), problem.evaluate(p - e, q)
        states = states or plus.gfo.contacts
        assert plus.gfo.contacts == minus.gfo.contacts == states, "active set changed within ±h"
        for k in keys:
            out[k][j] = (getattr(plus, k) - getattr(minus, k)) / (2 * h)
        out["f"][:, j] = (plus.forces_local - minus.forces_local).reshape(-1) / (2 * h)
        out["lam"][:, j] = (plus.lam - minus.lam) / (2 * h)
        out["mu"][:, j] = (plus.mu - minus.mu) / (2 * h)
        out["q"][:, j] = (plus.q - minus.q) / (2 * h)
    return out


def assert_close(ours, fd, name, rel=1e-5):
    scale = max(np.abs(fd).max(), 1e-12)
    err = np.abs(ours - fd).max() / scale
    assert err <= rel, f"{name}: relative error {err:.2e} > {rel:.0e}"


def check_against_fd(scenario, p):
    problem = scenario.problem()
    ev = problem.evaluate(p)
    s = sensitivity_at(problem, ev)
    fd = finite_differences(problem, p, ev.q)
    assert_close(s.dF_dp, fd["F"], "dF/dp")
    assert_close(s.dz_dp, fd["z"], "dz/dp")
    assert_close(s.dinv_manipulability_dp, fd["inv_manipulability"], "d(1/M)/dp")
    assert_close(s.djoint_limit_measure_dp, fd["joint_limit_measure"], "dQ/dp")
    assert_close(s.df_dp, fd["f"], "df/dp")
    assert_close(s.dlam_dp, fd["lam"], "dλ/dp")
    assert_close(s.dmu_dp, fd["mu"], "dμ/dp")
    assert_close(s.dq_dp, fd["q"], "dq/dp")
    return s


@pytest.fixture(scope="module", params=["cylinder", "sphere"])
def scenario(request):
    return load_scenario(DIAGRAMS / f"{request.param}.yaml")


def test_initial_grasp_against_finite_differences(scenario):
    s = check_against_fd(scenario, scenario.initial_parameters)
    assert not s.least_squares


@pytest.mark.parametrize("seed", [1, 2])
def test_perturbed_grasps_against_finite_differences(scenario, seed):
    # Random perturbations of a few SGI steps, kept where the grasp exists (every
    # fingertip reaches and the GFO holds).
    from sgi_drake.evaluation import GfoInfeasibleError
    from sgi_drake.kinematics import IkError

    rng = np.random.default_rng(seed)
    for _ in range(50):
        p = scenario.initial_parameters + rng.normal(scale=3.0, size=16) * scenario.epsilon
        try:
            scenario.problem().evaluate(p)
            break
        except (IkError, GfoInfeasibleError):
            continue
    else:
        pytest.fail("no reachable perturbed grasp in 50 draws")
    check_against_fd(scenario, p)


def test_envelope_theorem(scenario):
    # dF*/dp = λᵀ ∂(G f + w_ext)/∂p at fixed f*: an independent route to dF/dp.
    problem = scenario.problem()
    ev = problem.evaluate(scenario.initial_parameters)
    s = sensitivity_at(problem, ev)
    f = ev.forces_local.reshape(-1)
    envelope = np.zeros(16)
    for j in range(10):
        e = np.zeros(16)
        e[j] = H
        dG = (problem.grasp_matrix(ev.p + e) - problem.grasp_matrix(ev.p - e)) / (2 * H)
        envelope[j] = ev.lam @ dG @ f
    np.testing.assert_allclose(s.dF_dp, envelope, rtol=1e-6, atol=1e-7 * np.abs(envelope).max())
    np.testing.assert_array_equal(s.dF_dp[10:], 0.0)  # the wrist does not enter the GFO


def test_paper_D_stacks_the_sensitivities(scenario):
    problem = scenario.problem()
    s = sensitivity_at(problem, problem.evaluate(scenario.initial_parameters))
    assert s.D.shape == (27, 16)
    np.testing.assert_array_equal(s.D[-1], s.dz_dp)


def _find_grasp_with_state(scenario, state, seeds=range(200)):
    problem = scenario.problem()
    p0 = scenario.initial_parameters
    for seed in seeds:
        rng = np.random.default_rng(seed)
        p = p0.copy()
        p[:10] += rng.normal(scale=0.25, size=10) * np.tile([1.0, 0.01], 5)
        try:
            ev = problem.evaluate(p)
        except Exception:
            continue
        if state in ev.gfo.contacts:
            return p
    pytest.skip(f"no perturbed grasp with a {state} contact found")


@pytest.mark.parametrize("state", [INACTIVE, ZERO_FORCE])
def test_degenerate_contact_states_against_finite_differences(state):
    scenario = load_scenario(DIAGRAMS / "cylinder.yaml")
    p = _find_grasp_with_state(scenario, state)
    s = check_against_fd(scenario, p)
    states = s.evaluation.gfo.contacts
    assert state in states
    for i, st in enumerate(states):
        if st == ZERO_FORCE:
            np.testing.assert_array_equal(s.df_dp[3 * i : 3 * i + 3], 0.0)
        if st == INACTIVE:
            np.testing.assert_array_equal(s.dmu_dp[i], 0.0)
    assert ACTIVE in states


def test_chained_derivatives_equal_autodiff_through_everything(scenario):
    """The fast path chains the surface frames' AutoDiffXd derivatives through G and the
    targets in floats; AutoDiffXd through the whole KKT residual and the whole
    ``fingertip_targets`` must give the same numbers to rounding."""
    from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

    from sgi_drake.evaluation import fingertip_targets, split_parameters
    from sgi_drake.grasp import grasp_matrix
    from sgi_drake.kkt import LU, kkt_matrix, kkt_residual
    from sgi_drake.sensitivities import gfo_sensitivity, target_derivatives
    from sgi_drake.surfaces import surface_frames

    problem = scenario.problem()
    rng = np.random.default_rng(7)
    p = scenario.initial_parameters + rng.normal(scale=2e-4, size=16)
    ev = problem.evaluate(p)
    f, lam, mu, active = ev.forces_local.reshape(-1), ev.lam, ev.mu, ev.gfo.active_set
    uv, _, _ = split_parameters(ev.p)
    uv_ad = InitializeAutoDiff(uv.reshape(-1)).flatten().reshape(uv.shape)
    G_ad = grasp_matrix(*surface_frames(problem.surface, uv_ad))
    dr = ExtractGradient(kkt_residual(f, lam, mu, G_ad, problem.w_ext, problem.friction, active))
    dx = -LU(kkt_matrix(f, lam, mu, ev.G, problem.friction, active)).solve(dr)
    df, dlam, _, _, _ = gfo_sensitivity(problem, ev.p, f, lam, mu, active, ev.G)
    n_f = active.force_indices.size
    scale = np.abs(dx).max()
    np.testing.assert_allclose(df[active.force_indices], dx[:n_f], rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(dlam, dx[n_f : n_f + 6], rtol=0, atol=1e-12 * scale)

    t_ad, d_ad = fingertip_targets(problem.surface, InitializeAutoDiff(ev.p).flatten(),
                                   problem.kinematics.radius)
    dt, dd = target_derivatives(problem, ev.p)
    np.testing.assert_allclose(dt, ExtractGradient(t_ad.reshape(-1)).reshape(5, 3, 16), rtol=0, atol=1e-13)
    np.testing.assert_allclose(dd, ExtractGradient(d_ad.reshape(-1)).reshape(5, 3, 16), rtol=0, atol=1e-13)


@pytest.mark.parametrize("state", [ACTIVE, INACTIVE, ZERO_FORCE])
def test_the_compiled_gfo_sensitivity_is_the_numpy_one(state):
    """``gfo_sensitivity``'s compiled linear algebra (``kkt_compiled.sensitivity``: its own K, LU
    and condition estimate) against the NumPy path (``kkt_matrix``, LAPACK's LU and dgecon) at
    grasps with a contact in each state: the derivatives to 1e-12 relative, κ₁ within 3×
    (both are estimates of the 1-norm condition)."""
    from sgi_drake.evaluation import split_parameters
    from sgi_drake.sensitivities import frame_derivatives, gfo_sensitivity

    scenario = load_scenario(DIAGRAMS / "cylinder.yaml")
    p = scenario.initial_parameters if state == ACTIVE else _find_grasp_with_state(scenario, state)
    problem = scenario.problem()
    ev = problem.evaluate(p)
    assert state in ev.gfo.contacts
    f, lam, mu, active = ev.forces_local.reshape(-1), ev.lam, ev.mu, ev.gfo.active_set
    frames = frame_derivatives(problem.charts, split_parameters(ev.p)[0])
    compiled = gfo_sensitivity(problem, ev.p, f, lam, mu, active, ev.G, frames)
    problem.gfo.compiled = False
    try:
        reference = gfo_sensitivity(problem, ev.p, f, lam, mu, active, ev.G, frames)
    finally:
        problem.gfo.compiled = True
    for a, b in zip(compiled[:3], reference[:3], strict=True):
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
    assert compiled[4] is reference[4] is False
    assert reference[3] / 3 <= compiled[3] <= 3 * reference[3]


def _autodiff_frames(chart, u, v):
    """(p, R, ∂p/∂(u, v) (2, 3), ∂R/∂(u, v) (2, 3, 3)) by AutoDiffXd through ``chart.frame``."""
    from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

    ad = InitializeAutoDiff(np.array([u, v])).flatten()
    p, R = chart.frame(ad[0], ad[1])
    p, R = np.asarray(p, dtype=object), np.asarray(R, dtype=object)
    dR = np.moveaxis(ExtractGradient(R.reshape(-1)).reshape(3, 3, 2), -1, 0)
    return (ExtractValue(p).ravel(), ExtractValue(R.reshape(-1)).reshape(3, 3), ExtractGradient(p).T, dR)


def test_closed_form_frame_and_wrist_rotation_derivatives_are_autodiffs():
    """The cylinder's, sphere's, the mesh and point-cloud patches' (``HeightFieldChart``) and the
    analytic shapes' local charts' ``frame_derivatives`` and ``rotation_derivatives`` (closed
    form) against AutoDiffXd through ``frame`` and ``rpy_matrix``; a chart without the closed
    form (the ellipsoid's global one) among them sends ``frame_derivatives`` back to AutoDiffXd."""
    from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

    from sgi_drake.evaluation import rpy_matrix
    from sgi_drake.objects.analytic import Cylinder, Ellipsoid, Sphere
    from sgi_drake.objects.charts import HeightFieldChart, basis_from_normal
    from sgi_drake.sensitivities import frame_derivatives, rotation_derivatives

    rng = np.random.default_rng(5)
    shapes = (Cylinder(0.03, 0.15), Sphere(0.02))
    for shape in shapes:
        for _ in range(30):
            u, v = rng.uniform(-3.0, 3.0), rng.uniform(0.1, 3.0)
            reference = _autodiff_frames(shape, u, v)
            for ours, ref in zip(shape.frame_derivatives(u, v), reference, strict=True):
                np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-15)
        # All contacts of one global chart at once (frames_at, frame_derivatives_at): the
        # per-contact numbers, to the bit.
        from sgi_drake.objects.charts import chart_frames

        uv = np.column_stack([rng.uniform(-3.0, 3.0, 7), rng.uniform(0.1, 3.0, 7)])
        batch = frame_derivatives(shape, uv)
        single = [shape.frame_derivatives(u, v) for u, v in uv]
        for k, name in enumerate(("p_OC", "R_OC", "dp", "dR")):
            np.testing.assert_array_equal(getattr(batch, name), np.array([part[k] for part in single]))
        for ours, ref in zip(chart_frames((shape,) * 7, uv), (batch.p_OC, batch.R_OC), strict=True):
            np.testing.assert_array_equal(ours, ref)
    patches, uv, references = [], rng.uniform(-0.008, 0.008, (100, 2)), []
    for u, v in uv:  # quadric patches of curvatures up to ~40 /m, tilted at random
        n = rng.normal(size=3)
        patch = HeightFieldChart(rng.normal(size=3) * 0.05, basis_from_normal(n / np.linalg.norm(n)),
                                 rng.normal(size=6) * [1e-3, 0.2, 0.2, 20.0, 20.0, 20.0], 0.01)
        reference = _autodiff_frames(patch, u, v)
        for ours, ref in zip(patch.frame_derivatives(u, v), reference, strict=True):
            np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-14 * max(1.0, np.abs(ref).max()))
        patches.append(patch)
        references.append(reference)
    # Every patch at once (objects.height_fields, compiled: what chart_frames and frame_derivatives
    # use for a mesh's or a cloud's contacts): AutoDiffXd's numbers, and the patches' own
    # methods' up to the rounding of their dot products.
    batch = frame_derivatives(patches, uv)
    assert batch.dp.flags.c_contiguous  # (the kernels' own arrays, not the per-patch ones stacked)
    for k, name in enumerate(("p_OC", "R_OC", "dp", "dR")):
        ref = np.array([r[k] for r in references])
        own = np.array([patch.frame_derivatives(u, v)[k] for patch, (u, v) in zip(patches, uv, strict=True)])
        scale = np.abs(ref).reshape(len(uv), -1).max(axis=1).reshape((-1,) + (1,) * (ref.ndim - 1))
        assert np.all(np.abs(getattr(batch, name) - ref) <= 1e-14 * np.maximum(1.0, scale)), name
        assert np.all(np.abs(getattr(batch, name) - own) <= 1e-15 * np.maximum(1.0, scale)), name
    for ours, name in zip(chart_frames(patches, uv), ("p_OC", "R_OC"), strict=True):
        np.testing.assert_array_equal(ours, getattr(batch, name))
    for _ in range(50):
        rpy = rng.uniform(-3.0, 3.0, 3)
        ad = InitializeAutoDiff(rpy).flatten()
        reference = np.moveaxis(ExtractGradient(np.ravel(rpy_matrix(*ad))).reshape(3, 3, 3), -1, 0)
        np.testing.assert_allclose(rotation_derivatives(rpy), reference, rtol=0, atol=1e-15)
    # The analytic shapes' local charts (ImplicitChart: ∇²φ by AutoDiffXd at the point, the rest
    # in closed form), rim and edge regions included where the chart reaches them.
    from sgi_drake.objects.analytic import Capsule, RoundedBox
    from sgi_drake.objects.charts import ChartError

    checked = 0
    for shape in (*shapes, Ellipsoid((0.035, 0.03, 0.05)), Capsule(0.02, 0.06),
                  RoundedBox((0.06, 0.04, 0.03), 0.008)):
        for _ in range(12):
            chart = shape.local_chart(rng.normal(size=3) * 0.05, rng.normal(size=3))
            u, v = rng.uniform(-0.3, 0.3, 2) * chart.radius
            try:
                reference = _autodiff_frames(chart, u, v)
            except ChartError:
                continue  # (not a height field there: neither answers)
            for ours, ref in zip(chart.frame_derivatives(u, v), reference, strict=True):
                np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-14 * max(1.0, np.abs(ref).max()))
            checked += 1
    assert checked >= 40
    charts = (*shapes, Ellipsoid((0.035, 0.03, 0.05)))
    uv = rng.uniform(0.3, 2.5, size=(3, 2))
    frames = frame_derivatives(charts, uv)
    for i, chart in enumerate(charts):
        reference = _autodiff_frames(chart, *uv[i])
        mine = (frames.p_OC[i], frames.R_OC[i], frames.dp[i], frames.dR[i])
        for ours, ref in zip(mine, reference, strict=True):
            np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-15)
