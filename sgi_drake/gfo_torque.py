"""GFO with joint torque limits: the GFO of ``gfo`` plus |τ_j| ≤ τ_max,j, τ = T f.

T (n, 3nc) maps the contact forces (in their frames C_i) to the finger joint torques that
press them onto the object, τ = Σ_i J_iᵀ R_HO R_OC,i f_i (``evaluation.torque_map``): linear
in f, so the program stays an SOCP. With the active torque rows a (T_a f = s_a τ_max,a,
s = ±1) the Lagrangian gains Σ_a ξ_a (T_a f − s_a τ_max,a), ξ_a signed like s_a, and the
reduced KKT system of ``kkt`` grows by those rows:

    [∇_f L + T_aᵀ ξ;  G f + w_ext;  g_active;  T_a f − b_a] = 0,   b_a = s_a τ_max,a.

``TorqueLimitedGfo.solve`` first solves without the limits (``GfoSolver``, fast and
certified): if those forces respect every limit they are the optimum. Otherwise the
program with the limits is solved (Clarabel), the active rows are read from its answer,
and Newton polishes the extended KKT system, dropping a row whose multiplier has the wrong
sign. The answer is certified by the KKT conditions themselves (primal and dual
feasibility, stationarity, complementarity), which make it the optimum of this convex
program.
"""

from __future__ import annotations

import numpy as np

from .gfo import (
    Certificate,
    GfoResult,
    GfoSolver,
    add_grasp_force_optimization,
    classify_contacts,
    cone_multipliers,
    world_forces,
)
from .kkt import ACTIVE, INACTIVE, ZERO_FORCE, ActiveSet, kkt_matrix, kkt_residual, relative_residual

# A torque row is taken as active within this fraction of its limit.
ACTIVE_TOL = 1e-7
POLISH_TOL = 1e-13
FEASIBILITY_TOL = 1e-9


def extended_residual(f, lam, mu, xi, G, w_ext, friction, active_set: ActiveSet, T_a, b_a):
    """The reduced KKT residual with the active torque rows (generic over the scalar)."""
    r = kkt_residual(f, lam, mu, G, w_ext, friction, active_set)
    n_f = active_set.force_indices.size
    if len(b_a):
        r = r.copy() if r.dtype != object else r
        r[:n_f] = r[:n_f] + (T_a.T @ xi)[active_set.force_indices]
    return np.concatenate([r, T_a @ f - b_a])


def extended_matrix(f, lam, mu, G, friction, active_set: ActiveSet, T_a) -> np.ndarray:
    """∂(extended_residual)/∂[f loaded, λ, μ active, ξ] (symmetric)."""
    K = kkt_matrix(f, lam, mu, G, friction, active_set)
    k = T_a.shape[0]
    n = K.shape[0]
    out = np.zeros((n + k, n + k))
    out[:n, :n] = K
    Tf = T_a[:, active_set.force_indices]
    out[n:, : Tf.shape[1]] = Tf
    out[: Tf.shape[1], n:] = Tf.T
    return out


class TorqueLimitedGfo:
    """GFO with torque limits for a fixed number of contacts, joints and friction."""

    def __init__(self, num_contacts: int, friction, num_joints: int, base: GfoSolver | None = None):
        from pydrake.solvers import ClarabelSolver, MathematicalProgram

        self.num_contacts = num_contacts
        self.num_joints = num_joints
        self.friction = np.broadcast_to(np.asarray(friction, dtype=float), (num_contacts,)).copy()
        self.base = base or GfoSolver(num_contacts, self.friction)
        self.prog = MathematicalProgram()
        self.bindings = add_grasp_force_optimization(
            self.prog, np.zeros((6, 3 * num_contacts)), np.zeros(6), self.friction,
            np.zeros((num_joints, 3 * num_contacts)), np.ones(num_joints))
        self.solver = ClarabelSolver()

    def solve(self, G, w_ext, T, tau_max, warm: GfoResult | None = None) -> GfoResult:
        """The optimum with |T f| ≤ ``tau_max`` (inf: unlimited), a ``GfoResult`` whose
        ``torque_multipliers`` (n,) and ``torque_active`` say which limits bind."""
        G, w_ext, T = (np.asarray(a, dtype=float) for a in (G, w_ext, T))
        tau_max = np.asarray(tau_max, dtype=float)
        free = self.base.solve(G, w_ext, warm if warm is not None and not warm.torque_active else None)
        if not free.optimal:
            return free  # infeasible without limits: infeasible with them
        tau = T @ free.forces_local.reshape(-1)
        if np.all(np.abs(tau) <= tau_max * (1 + FEASIBILITY_TOL)):
            free.torque_multipliers = np.zeros(self.num_joints)
            return free
        return self._limited(G, w_ext, T, tau_max)

    def _limited(self, G, w_ext, T, tau_max) -> GfoResult:
        from pydrake.solvers import SolutionResult

        b = self.bindings
        bounded = np.where(np.isfinite(tau_max), tau_max, 1e30)
        b.update(G, w_ext, T, bounded)
        result = self.solver.Solve(self.prog)
        code = result.get_solution_result()
        if code in (SolutionResult.kInfeasibleConstraints, SolutionResult.kInfeasibleOrUnbounded):
            return GfoResult("infeasible", "no contact forces inside the friction cones balance the load "
                             "within the joint torque limits", solver="Clarabel")
        if not result.is_success():
            return GfoResult("failed", f"Clarabel returned {code.name} (torque-limited GFO)",
                             solver="Clarabel")
        f = result.GetSolution(b.forces).reshape(-1)
        lam = -result.GetDualSolution(b.equilibrium)
        xi_all = -result.GetDualSolution(b.torque_limits)
        tau = T @ f
        active = [j for j in range(self.num_joints)
                  if np.isfinite(tau_max[j]) and abs(tau[j]) >= tau_max[j] * (1 - ACTIVE_TOL) - 1e-12]
        mu = cone_multipliers(f, lam, G, self.friction)
        states = classify_contacts(f.reshape(-1, 3), mu, self.friction)
        for _ in range(self.num_joints + 1):
            out = self._polish(f, lam, xi_all, G, w_ext, T, tau_max, states, active)
            if isinstance(out, GfoResult):
                return out
            active = out  # a row left the active set: polish again
        return GfoResult("failed", "the torque-limited GFO's active set did not settle", solver="Clarabel")

    def _polish(self, f, lam, xi_all, G, w_ext, T, tau_max, states, active):
        """Newton on the extended KKT system; a GfoResult, or the active rows to try next."""
        active_set = ActiveSet(tuple(states))
        f = f.copy()
        f[np.repeat(~active_set.loaded, 3)] = 0.0
        T_a = T[active]
        signs = np.sign(T_a @ f)
        b_a = signs * tau_max[active]
        mu = cone_multipliers(f, lam, G, self.friction)
        x = np.concatenate([active_set.pack(f, lam, mu), xi_all[active]])
        n0 = x.size - len(active)

        def residual(x):
            f_, lam_, mu_ = active_set.unpack(x[:n0])
            return extended_residual(f_, lam_, mu_, x[n0:], G, w_ext, self.friction, active_set, T_a, b_a)

        r = residual(x)
        res = relative_residual(r[:n0], active_set, w_ext)
        for _ in range(30):
            res = max(relative_residual(r[:n0], active_set, w_ext),
                      float(np.abs(r[n0:]).max(initial=0.0)) / max(tau_max[active].max(initial=1.0), 1e-300))
            if res <= POLISH_TOL:
                break
            K = extended_matrix(*active_set.unpack(x[:n0]), G, self.friction, active_set, T_a)
            step = np.linalg.lstsq(K, r, rcond=1e-14)[0]
            alpha = 1.0
            while alpha > 1e-4:
                x_new = x - alpha * step
                r_new = residual(x_new)
                if np.all(np.isfinite(r_new)) and np.abs(r_new).max() < np.abs(r).max():
                    break
                alpha /= 4
            else:
                break
            x, r = x_new, r_new
        f, lam, mu = active_set.unpack(x[:n0])
        xi_a = x[n0:]
        wrong = [j for j, xi_j, s in zip(active, xi_a, signs, strict=True) if xi_j * s < -1e-10]
        if wrong:
            return [j for j in active if j not in wrong]
        why = self._check(f, lam, mu, xi_a, G, w_ext, T, tau_max, active_set, res)
        if why:
            return GfoResult("failed", f"torque-limited GFO: {why}", solver="Clarabel")
        xi = np.zeros(self.num_joints)
        xi[active] = xi_a
        f3 = f.reshape(-1, 3)
        mu_out = mu.copy()
        for i, state in enumerate(active_set.states):  # an apex contact's cone multiplier
            if state == ZERO_FORCE:
                mu_out[i] = (G[:, 3 * i + 2] @ lam + T[:, 3 * i + 2] @ xi) / self.friction[i]
        K = extended_matrix(f, lam, mu, G, self.friction, active_set, T_a)
        F = float(np.linalg.norm(f3[:, 2]))
        return GfoResult("optimal", "", F, f3, world_forces(G, f3), lam, mu_out, active_set.states, res,
                         float(np.linalg.cond(K)), "Clarabel + Newton (torque limits)", 0,
                         _certificate(f3, lam, mu_out, xi_a, signs, b_a, G, w_ext, self.friction),
                         xi, tuple(active))

    def _check(self, f, lam, mu, xi_a, G, w_ext, T, tau_max, active_set, res) -> str:
        """Why (f, λ, μ, ξ) is not the optimum, or "" when every KKT condition holds."""
        f3 = f.reshape(-1, 3)
        scale = max(np.abs(w_ext).max(), 1e-300)
        if res > 1e-9:
            return f"the KKT residual stayed at {res:.2e}"
        if np.abs(G @ f + w_ext).max() > 1e-9 * scale:
            return "the forces do not balance the load"
        tangential = np.linalg.norm(f3[:, :2], axis=1)
        if np.any(tangential > self.friction * f3[:, 2] + 1e-9 * scale):
            return "a force leaves its friction cone"
        if np.any(np.abs(T @ f) > tau_max * (1 + 1e-9) + 1e-12):
            return "a joint torque exceeds its limit"
        if np.any(mu[active_set.active] < -1e-9):
            return "a friction-cone multiplier is negative"
        return ""


def _certificate(f3, lam, mu, xi_a, signs, b_a, G, w_ext, friction) -> Certificate:
    """The optimality certificate with torque rows: equilibrium, cones, dual signs (μ ≥ 0, ξ
    signed like its row) and the gap |F − (λᵀw_ext − ξᵀb_a)| / F (F is homogeneous of degree
    1, so fᵀ∇_f L = 0 gives F* = λᵀw_ext − ξᵀb_a at the optimum)."""
    F = float(np.linalg.norm(f3[:, 2]))
    scale = max(float(np.abs(w_ext).max()), 1e-300)
    equilibrium = float(np.abs(G @ f3.reshape(-1) + w_ext).max()) / scale
    cone = float(np.maximum(np.linalg.norm(f3[:, :2], axis=1) - friction * f3[:, 2], 0).max()) / F
    dual = float(max(0.0, -mu.min(initial=0.0), -(np.asarray(xi_a) * signs).min(initial=0.0)))
    gap = abs(F - (lam @ w_ext - np.asarray(xi_a) @ b_a)) / F
    return Certificate(equilibrium, cone, dual, gap)


__all__ = ["ACTIVE", "INACTIVE", "ZERO_FORCE", "TorqueLimitedGfo", "extended_matrix", "extended_residual"]
