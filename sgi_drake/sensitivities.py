"""First-order sensitivity of the optimal grasp (paper section III, eqs. 17-25).

Differentiating the KKT conditions of the GFO at (f*, λ*, μ*) with the active set held
gives K dx = −(∂r/∂p) dp, where r is the reduced KKT residual (``kkt.kkt_residual``),
x = [f (loaded contacts), λ, μ (active cones)] and K its Jacobian. This is the paper's
U⁻¹S with the rows of zero-force contacts and inactive cones removed (their forces and
multipliers stay at zero; a zero-force contact's cone multiplier follows from λ). ∂r/∂p
comes from AutoDiffXd through the grasp matrix; only the contact coordinates enter the
GFO, the wrist pose does not. M and Q are differentiated through the inverse kinematics
by the implicit function theorem: dq = J_c⁻¹ dt, t the fingertip-sphere targets.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .evaluation import Evaluation, fingertip_targets, split_parameters
from .grasp import grasp_matrix
from .kinematics import contact_jacobian_derivative
from .kkt import LU, ZERO_FORCE, kkt_matrix, kkt_residual
from .surfaces import surface_frames

# Above this condition number K is treated as singular: least squares, flagged.
ILL_CONDITIONED = 1e12


@dataclass
class Sensitivity:
    """Derivatives with respect to p (16,) at ``evaluation`` (each array's last axis is p).

    ``df_dp`` (15, 16) of the forces [ft1, ft2, fn] in the contact frames;
    ``dlam_dp`` (6, 16); ``dmu_dp`` (5, 16); ``dF_dp``, ``dinv_manipulability_dp``,
    ``djoint_limit_measure_dp`` and ``dz_dp`` (16,); ``dq_dp`` (15, 16).
    ``kkt_condition`` is κ₁ of K; ``least_squares`` is True when K was singular or
    ill conditioned and a minimum-norm solution was used (then the force derivatives
    are not unique and ``warnings`` says so).
    """

    evaluation: Evaluation
    df_dp: np.ndarray
    dlam_dp: np.ndarray
    dmu_dp: np.ndarray
    dF_dp: np.ndarray
    dq_dp: np.ndarray
    dinv_manipulability_dp: np.ndarray
    djoint_limit_measure_dp: np.ndarray
    dz_dp: np.ndarray
    kkt_condition: float
    least_squares: bool = False
    warnings: list[str] = field(default_factory=list)

    @property
    def D(self) -> np.ndarray:
        """The paper's D (eq. 24): rows [∂f/∂p; ∂λ/∂p; ∂μ/∂p; ∂z/∂p], (27, 16)."""
        return np.vstack([self.df_dp, self.dlam_dp, self.dmu_dp, self.dz_dp[None, :]])

    def to_json(self) -> dict:
        return {
            "dz_dp": self.dz_dp.tolist(), "dF_dp": self.dF_dp.tolist(),
            "dinv_manipulability_dp": self.dinv_manipulability_dp.tolist(),
            "djoint_limit_measure_dp": self.djoint_limit_measure_dp.tolist(),
            "df_dp": self.df_dp.tolist(), "dlam_dp": self.dlam_dp.tolist(),
            "dmu_dp": self.dmu_dp.tolist(), "dq_dp": self.dq_dp.tolist(),
            "kkt_condition": self.kkt_condition, "least_squares": self.least_squares,
            "warnings": self.warnings,
        }


def _autodiff(values: np.ndarray) -> np.ndarray:
    from pydrake.autodiffutils import InitializeAutoDiff

    return InitializeAutoDiff(np.asarray(values, dtype=float)).flatten()


def _gradient(values) -> np.ndarray:
    from pydrake.autodiffutils import ExtractGradient

    return ExtractGradient(np.asarray(values, dtype=object))


def gfo_sensitivity(problem, p, f, lam, mu, active_set, G=None):
    """(df/duv (15, 10), dλ/duv (6, 10), dμ/duv (5, 10), κ, least squares?) of the GFO,
    linearised at the state (f (3nc,), λ, μ) with ``active_set`` held; ``G``, the grasp
    matrix at p, is computed when not given."""
    nc = len(active_set.states)
    uv, _, _ = split_parameters(np.asarray(p, dtype=float))
    uv_ad = _autodiff(uv.reshape(-1)).reshape(uv.shape)
    G_ad = grasp_matrix(*surface_frames(problem.surface, uv_ad))
    G = problem.grasp_matrix(p) if G is None else G
    K = kkt_matrix(f, lam, mu, G, problem.friction, active_set)
    r_ad = kkt_residual(f, lam, mu, G_ad, problem.w_ext, problem.friction, active_set)
    dr = _gradient(r_ad)
    lu = LU(K)
    condition = lu.condition()
    least_squares = condition > ILL_CONDITIONED
    dx = -(np.linalg.lstsq(K, dr, rcond=1e-14)[0] if least_squares else lu.solve(dr))
    n_f = active_set.force_indices.size
    m = dr.shape[1]
    df = np.zeros((3 * nc, m))
    df[active_set.force_indices] = dx[:n_f]
    dlam = dx[n_f : n_f + 6]
    dmu = np.zeros((nc, m))
    dmu[active_set.active_indices] = dx[n_f + 6 :]
    # A contact at the apex: μ_i = (G_iᵀλ)_n / μ, so dμ_i = (dG_iᵀλ + G_iᵀ dλ)_n / μ.
    for i, state in enumerate(active_set.states):
        if state == ZERO_FORCE:
            dG_n = _gradient(G_ad[:, 3 * i + 2])  # (6, m)
            dmu[i] = (lam @ dG_n + G[:, 3 * i + 2] @ dlam) / problem.friction[i]
    return df, dlam, dmu, condition, least_squares


def kinematic_sensitivity(problem, ev: Evaluation):
    """(dq/dp (15, 16), d(1/M)/dp (16,), dQ/dp (16,)) through the IK."""
    kin = problem.kinematics
    p_ad = _autodiff(ev.p)
    t_ad, d_ad = fingertip_targets(problem.surface, p_ad, kin.radius)
    n = ev.p.size
    dt = _gradient(t_ad.reshape(-1)).reshape(5, 3, n)
    dd = _gradient(d_ad.reshape(-1)).reshape(5, 3, n)
    jac = ev.jacobians
    dq = np.linalg.solve(jac.J_center, dt).reshape(15, n)
    dJ = contact_jacobian_derivative(jac, kin.radius, ev.directions, dq, dd)
    dlogM = np.einsum("fij,fjim->m", np.linalg.inv(jac.J_contact), dJ)
    dinvM = -ev.inv_manipulability * dlogM
    dQ = kin.joint_limit_gradient(ev.q) @ dq
    return dq, dinvM, dQ


def sensitivity_at(problem, ev: Evaluation, state=None, active_set=None) -> Sensitivity:
    """The sensitivity at an evaluation already made by ``problem``.

    The GFO part is linearised at ``state`` = (f (3nc,), λ, μ) with ``active_set`` held,
    by default ev's own optimum; SGI's paper mode passes its propagated state instead.
    """
    n = ev.p.size
    gfo = ev.gfo
    if state is None:
        state = (gfo.forces_local.reshape(-1), gfo.lam, gfo.mu)
    f, lam, mu = state
    active_set = gfo.active_set if active_set is None else active_set
    df_uv, dlam_uv, dmu_uv, condition, least_squares = gfo_sensitivity(
        problem, ev.p, f, lam, mu, active_set, ev.G)
    m = df_uv.shape[1]
    pad = np.zeros((1, n - m))
    df = np.hstack([df_uv, np.repeat(pad, df_uv.shape[0], axis=0)])
    dlam = np.hstack([dlam_uv, np.repeat(pad, 6, axis=0)])
    dmu = np.hstack([dmu_uv, np.repeat(pad, dmu_uv.shape[0], axis=0)])
    fn = np.reshape(f, (-1, 3))[:, 2]
    dF = (fn / np.linalg.norm(fn)) @ df[2::3]
    dq, dinvM, dQ = kinematic_sensitivity(problem, ev)
    w = problem.weights
    dz = w.w1 * dF + w.w2 * dinvM + w.w3 * dQ
    warnings = []
    if least_squares:
        warnings.append(f"KKT matrix ill conditioned (κ₁ = {condition:.3g}): least-squares sensitivities")
    for name, values in (("dz_dp", dz), ("df_dp", df), ("dq_dp", dq)):
        if not np.all(np.isfinite(values)):
            raise FloatingPointError(f"sensitivity: non-finite {name} at p = {ev.p.tolist()}")
    return Sensitivity(ev, df, dlam, dmu, dF, dq, dinvM, dQ, dz, condition, least_squares, warnings)


def sensitivity(scenario, p=None, q_guess=None) -> Sensitivity:
    """Derivatives of (f*, λ*, μ*, z*) and their parts w.r.t. p for ``scenario``."""
    problem = scenario.problem()
    ev = problem.evaluate(scenario.initial_parameters if p is None else p, q_guess)
    return sensitivity_at(problem, ev)
