"""First-order sensitivity of the optimal grasp (paper section III, eqs. 17-25).

Differentiating the KKT conditions of the GFO at (f*, λ*, μ*) with the active set held
gives K dx = −(∂r/∂p) dp, where r is the reduced KKT residual (``kkt.kkt_residual``),
x = [f (loaded contacts), λ, μ (active cones)] and K its Jacobian. This is the paper's
U⁻¹S with the rows of zero-force contacts and inactive cones removed (their forces and
multipliers stay at zero; a zero-force contact's cone multiplier follows from λ). Only
the contact coordinates enter the GFO, through G, and r is linear in G: ∂r/∂p is
assembled from ∂G, whose geometry (the surface frames' ∂p_OC, ∂R_OC) comes from
AutoDiffXd through the surfaces' own functions. M and Q are differentiated through the
inverse kinematics by the implicit function theorem: dq = J_c⁻¹ dt, t the fingertip-sphere
targets (a redundant finger: through its IK problem's optimality conditions), with the
wrist rotation's ∂R_OH also from AutoDiffXd. (The tests check all of this against
AutoDiffXd through the whole residual and against finite differences.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .evaluation import Evaluation, as_charts, rpy_matrix, split_parameters, tip_radii
from .hands.kinematics import contact_jacobian_derivative, ik_derivative, log_manipulability_derivative
from .jit import kernel
from .kkt import LU, ZERO_FORCE, kkt_matrix
from .objects import height_fields
from .objects.charts import chart_frames, shared_chart, stacked_patches

# Above this condition number K is treated as singular: least squares, flagged.
ILL_CONDITIONED = 1e12


@dataclass
class Sensitivity:
    """Derivatives with respect to p (2·nc + 6,) at ``evaluation`` (each array's last axis is p;
    the sizes below are the five-contact, 15-joint DLR/HIT grasp's).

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
    frames: Frames | None = field(default=None, repr=False)  # the contact frames and ∂/∂(u, v)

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
    """Gradients (len, num_derivatives) of an object array (float entries count as constants)."""
    from pydrake.autodiffutils import ExtractGradient

    return ExtractGradient(np.asarray(values, dtype=object))


@dataclass(frozen=True)
class Frames:
    """The contact frames at uv (nc, 2) and their derivatives: ``p_OC`` (nc, 3), ``R_OC``
    (nc, 3, 3), ``dp`` = ∂p_OC/∂(u, v) (nc, 2, 3), ``dR`` = ∂R_OC/∂(u, v) (nc, 2, 3, 3)."""

    p_OC: np.ndarray
    R_OC: np.ndarray
    dp: np.ndarray
    dR: np.ndarray

    def arrays(self) -> tuple:
        """(p_OC, R_OC, dp, dR) as C-contiguous float arrays, as the compiled kernels take them."""
        return tuple(np.ascontiguousarray(a, dtype=float) for a in (self.p_OC, self.R_OC, self.dp, self.dR))


def frame_derivatives(charts, uv) -> Frames:
    """The contact frames at ``uv`` (contact i in ``charts[i]``, or one surface for all) and
    their derivatives (contact i's frame depends on (u_i, v_i) only): from the charts'
    ``frame_derivatives`` where every chart has one (closed form: the cylinder's and sphere's
    global charts, quadric patches, the analytic shapes' local charts; quadric patches all at
    once, compiled: ``objects.height_fields``), otherwise by AutoDiffXd through the charts'
    own ``frame``."""
    uv = np.asarray(uv, dtype=float)
    nc = len(uv)
    charts = as_charts(charts, nc)
    shared = shared_chart(charts, "frame_derivatives_at")
    if shared is not None:
        return Frames(*shared.frame_derivatives_at(uv))  # one global chart, all contacts at once
    patches = stacked_patches(charts)
    if patches is not None:  # quadric patches (a mesh's, a cloud's): compiled, all at once
        return Frames(*height_fields.frame_derivatives(*patches, np.ascontiguousarray(uv)))
    closed = [getattr(chart, "frame_derivatives", None) for chart in charts]
    if all(closed):  # every chart has them in closed form (``frame_derivatives``)
        parts = [fn(u, v) for fn, (u, v) in zip(closed, uv, strict=True)]
        return Frames(*(np.array([part[k] for part in parts]) for k in range(4)))
    p_ad, R_ad = chart_frames(charts, _autodiff(uv.reshape(-1)).reshape(uv.shape))
    rows = np.arange(nc)
    grad_p = _gradient(p_ad.reshape(-1)).reshape(nc, 3, nc, 2)
    grad_R = _gradient(R_ad.reshape(-1)).reshape(nc, 3, 3, nc, 2)
    from pydrake.autodiffutils import ExtractValue

    p_OC = ExtractValue(p_ad.reshape(-1)).reshape(nc, 3)
    R_OC = ExtractValue(R_ad.reshape(-1)).reshape(nc, 3, 3)
    return Frames(p_OC, R_OC, np.moveaxis(grad_p[rows, :, rows], -1, 1),
                  np.moveaxis(grad_R[rows, :, :, rows], -1, 1))


def rotation_derivatives(rpy) -> np.ndarray:
    """∂R/∂(roll, pitch, yaw) (3, 3, 3) of ``rpy_matrix`` (R = Rz(y)·Ry(p)·Rx(r)), in closed
    form (tests/test_sensitivity.py checks it against AutoDiffXd through ``rpy_matrix``)."""
    roll, pitch, yaw = (float(a) for a in rpy)
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array([
        [[0.0, cy * sp * cr + sy * sr, -(cy * sp * sr) + sy * cr],
         [0.0, sy * sp * cr - cy * sr, -(sy * sp * sr) - cy * cr],
         [0.0, cp * cr, -(cp * sr)]],
        [[-(cy * sp), cy * cp * sr, cy * cp * cr],
         [-(sy * sp), sy * cp * sr, sy * cp * cr],
         [-cp, -(sp * sr), -(sp * cr)]],
        [[-(sy * cp), -(sy * sp * sr) - cy * cr, -(sy * sp * cr) + cy * sr],
         [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
         [0.0, 0.0, 0.0]],
    ])


def grasp_matrix_derivatives(frames: Frames) -> np.ndarray:
    """∂G_i/∂(u_i, v_i) (nc, 2, 6, 3): G_i = [R_i; [p_i]× R_i] (COM at O), so
    ∂G_i = [∂R_i; [∂p_i]× R_i + [p_i]× ∂R_i] (compiled: ``_grasp_matrix_derivatives``)."""
    return _grasp_matrix_derivatives(*frames.arrays())


@kernel
def _grasp_matrix_derivatives(p_OC, R_OC, dp, dR):
    nc = p_OC.shape[0]
    dG = np.empty((nc, 2, 6, 3))
    for i in range(nc):
        px, py, pz = p_OC[i, 0], p_OC[i, 1], p_OC[i, 2]
        for k in range(2):
            ax, ay, az = dp[i, k, 0], dp[i, k, 1], dp[i, k, 2]
            for c in range(3):
                rx, ry, rz = R_OC[i, 0, c], R_OC[i, 1, c], R_OC[i, 2, c]
                sx, sy, sz = dR[i, k, 0, c], dR[i, k, 1, c], dR[i, k, 2, c]
                dG[i, k, 0, c], dG[i, k, 1, c], dG[i, k, 2, c] = sx, sy, sz
                dG[i, k, 3, c] = (ay * rz - az * ry) + (py * sz - pz * sy)
                dG[i, k, 4, c] = (az * rx - ax * rz) + (pz * sx - px * sz)
                dG[i, k, 5, c] = (ax * ry - ay * rx) + (px * sy - py * sx)
    return dG


def gfo_sensitivity(problem, p, f, lam, mu, active_set, G=None, frames: Frames | None = None):
    """(df/duv (3nc, 2nc), dλ/duv (6, 2nc), dμ/duv (nc, 2nc), κ, least squares?) of the GFO,
    linearised at the state (f (3nc,), λ, μ) with ``active_set`` held; ``G``, the grasp
    matrix at p, and ``frames`` are computed when not given.

    The KKT residual depends on p only through G, linearly: ∂r = [∂Gᵀλ (loaded rows);
    ∂G f; 0], with ∂G from the surface frames' AutoDiffXd derivatives.
    """
    nc = len(active_set.states)
    uv, _, _ = split_parameters(np.asarray(p, dtype=float))
    dG = grasp_matrix_derivatives(frame_derivatives(problem.charts, uv) if frames is None else frames)
    G = problem.grasp_matrix(p) if G is None else G
    if getattr(problem.gfo, "compiled", False):
        from . import kkt_compiled

        df, dlam, dmu, condition, least_squares = kkt_compiled.sensitivity(
            np.ascontiguousarray(f, dtype=float).reshape(-1), np.asarray(lam, dtype=float),
            np.asarray(mu, dtype=float), np.ascontiguousarray(G, dtype=float), problem.friction,
            kkt_compiled.codes(active_set.states), dG, ILL_CONDITIONED)
        if not least_squares:
            return df, dlam, dmu, condition, least_squares
    K = kkt_matrix(f, lam, mu, G, problem.friction, active_set)
    m = 2 * nc
    contact = np.repeat(np.arange(nc), 2)  # column 2i + k belongs to contact i
    d_stationarity = np.zeros((nc, 3, m))
    d_stationarity[contact, :, np.arange(m)] = np.einsum("ikrc,r->ikc", dG, lam).reshape(m, 3)
    d_equilibrium = np.einsum("ikrc,ic->rik", dG, np.reshape(f, (nc, 3))).reshape(6, m)
    dr = np.vstack([d_stationarity.reshape(3 * nc, m)[active_set.force_indices], d_equilibrium,
                    np.zeros((active_set.active_indices.size, m))])
    lu = LU(K)
    condition = lu.condition()
    least_squares = condition > ILL_CONDITIONED
    dx = -(np.linalg.lstsq(K, dr, rcond=1e-14)[0] if least_squares else lu.solve(dr))
    n_f = active_set.force_indices.size
    df = np.zeros((3 * nc, m))
    df[active_set.force_indices] = dx[:n_f]
    dlam = dx[n_f : n_f + 6]
    dmu = np.zeros((nc, m))
    dmu[active_set.active_indices] = dx[n_f + 6 :]
    # A contact at the apex: μ_i = (G_iᵀλ)_n / μ, so dμ_i = (dG_iᵀλ + G_iᵀ dλ)_n / μ.
    for i, state in enumerate(active_set.states):
        if state == ZERO_FORCE:
            dmu[i] = G[:, 3 * i + 2] @ dlam / problem.friction[i]
            dmu[i, 2 * i : 2 * i + 2] += dG[i, :, :, 2] @ lam / problem.friction[i]
    return df, dlam, dmu, condition, least_squares


def target_derivatives(problem, p, frames: Frames | None = None) -> tuple[np.ndarray, np.ndarray]:
    """∂t_H/∂p and ∂d_H/∂p (nc, 3, 2nc + 6) of ``fingertip_targets``: t_H = R_OHᵀ x,
    x = p_OC − r·n − p_OH, and d_H = R_OHᵀ n, chained from the frames' derivatives
    (compiled: ``_target_derivatives``)."""
    uv, p_OH, rpy = split_parameters(np.asarray(p, dtype=float))
    nc = len(uv)
    frames = frame_derivatives(problem.charts, uv) if frames is None else frames
    radius = np.ascontiguousarray(tip_radii(problem.kinematics.radius, nc)[:, 0])
    return _target_derivatives(*frames.arrays(), radius, rpy_matrix(*rpy), np.ascontiguousarray(p_OH),
                               rotation_derivatives(rpy))


@kernel
def _target_derivatives(p_OC, R_OC, dp, dR, radius, R_OH, p_OH, dR_OH):
    """(dt, dd) of ``target_derivatives``: the contact's own (u, v) columns (row vector @ R_OH),
    the wrist's translation (−R_OHᵀ) and rotation (x @ ∂R_OH/∂rpy_j, n @ ∂R_OH/∂rpy_j)."""
    nc = p_OC.shape[0]
    m = 2 * nc + 6
    dt = np.zeros((nc, 3, m))
    dd = np.zeros((nc, 3, m))
    x = np.empty(3)
    for i in range(nc):
        r = radius[i]
        for a in range(3):
            x[a] = p_OC[i, a] - r * R_OC[i, a, 2] - p_OH[a]
        for k in range(2):
            for b in range(3):
                acc_t = 0.0
                acc_d = 0.0
                for a in range(3):
                    dn = dR[i, k, a, 2]
                    acc_t += (dp[i, k, a] - r * dn) * R_OH[a, b]
                    acc_d += dn * R_OH[a, b]
                dt[i, b, 2 * i + k] = acc_t
                dd[i, b, 2 * i + k] = acc_d
        for b in range(3):
            for a in range(3):
                dt[i, b, 2 * nc + a] = -R_OH[a, b]
            for j in range(3):
                acc_t = 0.0
                acc_d = 0.0
                for a in range(3):
                    acc_t += x[a] * dR_OH[j, a, b]
                    acc_d += R_OC[i, a, 2] * dR_OH[j, a, b]
                dt[i, b, 2 * nc + 3 + j] = acc_t
                dd[i, b, 2 * nc + 3 + j] = acc_d
    return dt, dd


def kinematic_sensitivity(problem, ev: Evaluation, frames: Frames | None = None):
    """(dq/dp (n, m), d(1/M)/dp (m,), dQ/dp (m,)) through the IK (q = T(p), redundant
    fingers by their stated problem's optimality conditions)."""
    return _kinematic_sensitivity(problem, ev, frames)[:3]


def _kinematic_sensitivity(problem, ev: Evaluation, frames: Frames | None = None):
    """``kinematic_sensitivity`` and dJ_f (3, n_f, m) per finger of the contact Jacobians."""
    kin = problem.kinematics
    dt, dd = target_derivatives(problem, ev.p, frames)
    jac = ev.jacobians
    if jac.padded is not None and kin.chains.square:  # square fingers: compiled
        dq = kin.chains.ik_derivative(jac.J_center, dt)
    else:
        dq = ik_derivative(jac, dt, ev.q, kin.ik_start, kin.slices)
    if jac.padded is not None:  # the chains answered: compiled, from their arrays
        radii = np.broadcast_to(np.asarray(kin.radius, float), (len(jac.axes),))
        dJ, dlogM = kin.chains.jacobian_derivative(*jac.padded, radii, ev.directions, dq, dd)
    else:
        dJ = contact_jacobian_derivative(jac, kin.radius, ev.directions, dq, dd, kin.slices)
        dlogM = log_manipulability_derivative(jac.J_contact, dJ)
    dinvM = -ev.inv_manipulability * dlogM
    dQ = kin.joint_limit_gradient(ev.q) @ dq
    return dq, dinvM, dQ, dJ


def torque_map_derivatives(ev: Evaluation, frames: Frames, dJ) -> np.ndarray:
    """∂T/∂p (n, 3nc, m) of ``evaluation.torque_map``: block (i, i) = J_iᵀ R_OHᵀ R_OC,i, so
    ∂ = ∂J_iᵀ R_OHᵀ R_i + J_iᵀ ∂R_OHᵀ R_i + J_iᵀ R_OHᵀ ∂R_i (∂R_i on contact i's (u, v) only,
    ∂R_OH on the wrist's rpy only)."""
    p = ev.p
    m = p.size
    nc = len(dJ)
    R_OH = rpy_matrix(*p[-3:])
    dR_OH = rotation_derivatives(p[-3:])  # (3 [rpy], 3, 3)
    J = ev.jacobians.J_contact
    n = sum(j.shape[1] for j in J)
    dT = np.zeros((n, 3 * nc, m))
    start = 0
    for i in range(nc):
        R = frames.R_OC[i]
        rows = slice(start, start + J[i].shape[1])
        block = np.einsum("akm,ba,bc->kcm", dJ[i], R_OH, R)  # ∂Jᵀ R_OHᵀ R: (n_i, 3, m)
        for k in range(3):
            block[:, :, m - 3 + k] += J[i].T @ dR_OH[k].T @ R
        for k in range(2):
            block[:, :, 2 * i + k] += J[i].T @ R_OH.T @ frames.dR[i, k]
        dT[rows, 3 * i : 3 * i + 3] = block
        start += J[i].shape[1]
    return dT


def torque_gfo_sensitivity(problem, ev: Evaluation, frames: Frames, dJ):
    """(df/dp (3nc, m), dλ/dp (6, m), dμ/dp (nc, m), κ, least squares?) of the torque-limited
    GFO at ev's optimum, its active set and active torque rows held (``gfo_torque``).

    The residual depends on p through G (contacts) and through T = Jᵀ R_HO R_OC (contacts,
    wrist, and the joints q(p)): ∂r = [∂Gᵀλ + ∂T_aᵀξ_a (loaded rows); ∂G f; 0; ∂T_a f]."""
    from .evaluation import torque_map
    from .gfo_torque import extended_matrix

    gfo = ev.gfo
    active_set = gfo.active_set
    nc = len(active_set.states)
    m = ev.p.size
    f = gfo.forces_local.reshape(-1)
    lam, mu = gfo.lam, gfo.mu
    rows = list(gfo.torque_active)
    xi_a = gfo.torque_multipliers[rows]
    T = torque_map(ev.jacobians.J_contact, rpy_matrix(*ev.p[-3:]), frames.R_OC)
    dT = torque_map_derivatives(ev, frames, dJ)
    T_a, dT_a = T[rows], dT[rows]
    dG = np.zeros((nc, 6, 3, m))  # ∂G_i/∂p: contact i's (u, v) columns only
    dG_uv = grasp_matrix_derivatives(frames)  # (nc, 2, 6, 3)
    for i in range(nc):
        dG[i, :, :, 2 * i : 2 * i + 2] = np.moveaxis(dG_uv[i], 0, -1)
    d_stationarity = np.einsum("irkm,r->ikm", dG, lam).reshape(3 * nc, m)
    d_stationarity += np.einsum("akm,a->km", dT_a, xi_a)
    d_equilibrium = np.einsum("irkm,ik->rm", dG, f.reshape(nc, 3))
    K = extended_matrix(f, lam, mu, ev.G, problem.friction, active_set, T_a)
    dr = np.vstack([d_stationarity[active_set.force_indices], d_equilibrium,
                    np.zeros((active_set.active_indices.size, m)), np.einsum("akm,k->am", dT_a, f)])
    lu = LU(K)
    condition = lu.condition()
    least_squares = condition > ILL_CONDITIONED
    dx = -(np.linalg.lstsq(K, dr, rcond=1e-14)[0] if least_squares else lu.solve(dr))
    n_f = active_set.force_indices.size
    n_a = active_set.active_indices.size
    df = np.zeros((3 * nc, m))
    df[active_set.force_indices] = dx[:n_f]
    dlam = dx[n_f : n_f + 6]
    dmu = np.zeros((nc, m))
    dmu[active_set.active_indices] = dx[n_f + 6 : n_f + 6 + n_a]
    dxi = dx[n_f + 6 + n_a :]
    for i, state in enumerate(active_set.states):  # μ_i = (G_iᵀλ + T_iᵀξ)_n / μ at an apex
        if state == ZERO_FORCE:
            c = 3 * i + 2
            dmu[i] = (ev.G[:, c] @ dlam + np.einsum("rm,r->m", dG[i, :, 2], lam)
                      + T_a[:, c] @ dxi + dT_a[:, c].T @ xi_a) / problem.friction[i]
    return df, dlam, dmu, condition, least_squares


def sensitivity_at(problem, ev: Evaluation, state=None, active_set=None) -> Sensitivity:
    """The sensitivity at an evaluation already made by ``problem``.

    The GFO part is linearised at ``state`` = (f (3nc,), λ, μ) with ``active_set`` held,
    by default ev's own optimum; SGI's paper mode passes its propagated state instead.
    """
    n = ev.p.size
    gfo = ev.gfo
    own_state = state is None
    if own_state:
        state = (gfo.forces_local.reshape(-1), gfo.lam, gfo.mu)
    f, lam, mu = state
    active_set = gfo.active_set if active_set is None else active_set
    frames = frame_derivatives(ev.charts or problem.charts, split_parameters(ev.p)[0])
    dq, dinvM, dQ, dJ = _kinematic_sensitivity(problem, ev, frames)
    if gfo.torque_active and own_state:  # torque rows bind: the GFO depends on all of p
        df, dlam, dmu, condition, least_squares = torque_gfo_sensitivity(problem, ev, frames, dJ)
    else:
        df_uv, dlam_uv, dmu_uv, condition, least_squares = gfo_sensitivity(
            problem, ev.p, f, lam, mu, active_set, ev.G, frames)
        m = df_uv.shape[1]  # (the wrist's columns are zero: the GFO sees the contacts only)
        df, dlam, dmu = (np.zeros((a.shape[0], n)) for a in (df_uv, dlam_uv, dmu_uv))
        df[:, :m], dlam[:, :m], dmu[:, :m] = df_uv, dlam_uv, dmu_uv
    fn = np.reshape(f, (-1, 3))[:, 2]
    dF = (fn / np.linalg.norm(fn)) @ df[2::3]
    w = problem.weights
    dz = w.w1 * dF + w.w2 * dinvM + w.w3 * dQ
    warnings = []
    if least_squares:
        warnings.append(f"KKT matrix ill conditioned (κ₁ = {condition:.3g}): least-squares sensitivities")
    for name, values in (("dz_dp", dz), ("df_dp", df), ("dq_dp", dq)):
        if not np.all(np.isfinite(values)):
            raise FloatingPointError(f"sensitivity: non-finite {name} at p = {ev.p.tolist()}")
    return Sensitivity(ev, df, dlam, dmu, dF, dq, dinvM, dQ, dz, condition, least_squares, warnings,
                       frames)


def sensitivity(scenario, p=None, q_guess=None) -> Sensitivity:
    """Derivatives of (f*, λ*, μ*, z*) and their parts w.r.t. p for ``scenario``."""
    problem = scenario.problem()
    problem.reset_charts()  # p is in the scenario's initial charts
    ev = problem.evaluate(scenario.initial_parameters if p is None else p, q_guess)
    return sensitivity_at(problem, ev)
