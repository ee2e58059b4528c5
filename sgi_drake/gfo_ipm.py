"""A compiled primal-dual interior-point method for the cold GFO (no conic solver call).

The GFO's minimiser is also that of ½‖fn‖², so with u_i = [μ_i fn_i, ft1_i, ft2_i] it is
the conic QP

    min ½ uᵀ P u   s.t.  Ā u = −w,  u ∈ Q³ × … × Q³,   P = diag(1/μ_i² on u_i0),  Ā = G M⁻¹,

solved by Mehrotra predictor-corrector steps with Nesterov-Todd scaling (Vandenberghe,
"The CVXOPT linear and quadratic cone program solvers", 2010, §4–5), from u = s = e.
The block-diagonal Hessian P + W² is eliminated in closed form (Sherman–Morrison on
W⁻²), leaving a 6 × 6 Schur complement per iteration. Every 3-vector and 3 × 3 block is
handled as scalars (a symmetric block as its 6 entries 00, 01, 02, 11, 12, 22): heap
allocations, not flops, were the cost of a first version.

``GfoSolver`` polishes the point by Newton on the active set and certifies it; anything
that does not certify (an infeasible grasp, say) goes to the program's solver.
"""

from __future__ import annotations

import numpy as np

from .jit import kernel
from .kkt_compiled import _lu, _lu_solve

# The IPM stops here (relative gap, absolute residuals of the scaled problem): the
# Newton polish takes the point to machine precision, so more IPM accuracy buys nothing.
TOLERANCE = 1e-7
MAX_ITERATIONS = 30


@kernel
def _nt(x0, x1, x2, s0, s1, s2):
    """Nesterov–Todd scaling of x, s in int Q³: W, W⁻¹ (6 entries each) and λ = W x."""
    xn = np.sqrt(x0 * x0 - x1 * x1 - x2 * x2)
    sn = np.sqrt(s0 * s0 - s1 * s1 - s2 * s2)
    a0, a1, a2 = x0 / xn, x1 / xn, x2 / xn
    b0, b1, b2 = s0 / sn, s1 / sn, s2 / sn
    two_gamma = 2.0 * np.sqrt((1.0 + a0 * b0 + a1 * b1 + a2 * b2) / 2.0)
    w0, w1, w2 = (b0 + a0) / two_gamma, (b1 - a1) / two_gamma, (b2 - a2) / two_gamma
    eta = np.sqrt(sn / xn)
    k = 1.0 / (1.0 + w0)
    d11, d12, d22 = 1.0 + w1 * w1 * k, w1 * w2 * k, 1.0 + w2 * w2 * k
    W = (eta * w0, eta * w1, eta * w2, eta * d11, eta * d12, eta * d22)
    # W⁻¹ = J W̄ J / η: the first row and column negated off the diagonal.
    Wi = (w0 / eta, -w1 / eta, -w2 / eta, d11 / eta, d12 / eta, d22 / eta)
    lam = _smv(W, x0, x1, x2)
    return W, Wi, lam


@kernel
def _smv(A, v0, v1, v2):
    """A v for a symmetric 3 × 3 A given as (00, 01, 02, 11, 12, 22)."""
    return (A[0] * v0 + A[1] * v1 + A[2] * v2,
            A[1] * v0 + A[3] * v1 + A[4] * v2,
            A[2] * v0 + A[4] * v1 + A[5] * v2)


@kernel
def _jordan(u0, u1, u2, v0, v1, v2):
    return u0 * v0 + u1 * v1 + u2 * v2, u0 * v1 + v0 * u1, u0 * v2 + v0 * u2


@kernel
def _jordan_solve(l0, l1, l2, v0, v1, v2):
    """z with λ ∘ z = v."""
    z0 = (l0 * v0 - l1 * v1 - l2 * v2) / (l0 * l0 - l1 * l1 - l2 * l2)
    return z0, (v1 - z0 * l1) / l0, (v2 - z0 * l2) / l0


@kernel
def _max_step(x0, x1, x2, d0, d1, d2):
    """The largest α ≤ 1 with x + α d in Q³ (x in its interior)."""
    a = d0 * d0 - d1 * d1 - d2 * d2
    b = 2.0 * (x0 * d0 - x1 * d1 - x2 * d2)
    c = x0 * x0 - x1 * x1 - x2 * x2
    best = np.inf
    if abs(a) < 1e-14 * max(1.0, abs(b), c):
        if b < 0.0:
            best = -c / b
    else:
        disc = b * b - 4.0 * a * c
        if disc >= 0.0:
            q = -0.5 * (b + (np.sqrt(disc) if b >= 0.0 else -np.sqrt(disc)))
            if q / a > 0.0:
                best = min(best, q / a)
            if q != 0.0 and c / q > 0.0:
                best = min(best, c / q)
    if d0 < 0.0:  # nor through the apex side (x0 + α d0 < 0)
        best = min(best, -x0 / d0)
    return min(1.0, best)


@kernel
def _step_length(u, du, s, ds):
    alpha = 1.0
    for i in range(u.shape[0]):
        alpha = min(alpha, _max_step(u[i, 0], u[i, 1], u[i, 2], du[i, 0], du[i, 1], du[i, 2]),
                    _max_step(s[i, 0], s[i, 1], s[i, 2], ds[i, 0], ds[i, 1], ds[i, 2]))
    return alpha


@kernel
def _interior(u, du, s, ds, alpha):
    """Whether u + α du and s + α ds are strictly inside every cone (and finite)."""
    for i in range(u.shape[0]):
        for x, d in ((u, du), (s, ds)):
            a0 = x[i, 0] + alpha * d[i, 0]
            a1 = x[i, 1] + alpha * d[i, 1]
            a2 = x[i, 2] + alpha * d[i, 2]
            if not (a0 > 0.0 and a0 * a0 - a1 * a1 - a2 * a2 > 0.0):
                return False
    return True


@kernel
def _solve_step(Ab, Pd, Wm, lam, Hm, B, S_lu, piv, r_d, r_p, rc, qs, du, dy, ds):
    """Δu, Δy, Δs (into du, dy, ds) of the linearised KKT with complementarity right side
    rc; qs gets λ \\ rc. The Schur complement S = Σ Ā_i H_i⁻¹ Ā_iᵀ is factored in S_lu."""
    nc = lam.shape[0]
    r1 = np.empty((nc, 3))
    for i in range(nc):
        q = _jordan_solve(lam[i, 0], lam[i, 1], lam[i, 2], rc[i, 0], rc[i, 1], rc[i, 2])
        qs[i, 0], qs[i, 1], qs[i, 2] = q
        Wq = _smv(Wm[i], q[0], q[1], q[2])
        for k in range(3):
            r1[i, k] = -r_d[i, k] + Wq[k]
    rhs = np.empty(6)
    for r in range(6):
        acc = -r_p[r]
        for i in range(nc):
            for k in range(3):
                acc -= B[r, 3 * i + k] * r1[i, k]
        rhs[r] = acc
    y = _lu_solve(S_lu, piv, rhs)
    for r in range(6):
        dy[r] = y[r]
    for i in range(nc):
        t0 = t1 = t2 = 0.0
        for r in range(6):
            t0 += Ab[r, 3 * i] * y[r]
            t1 += Ab[r, 3 * i + 1] * y[r]
            t2 += Ab[r, 3 * i + 2] * y[r]
        d = _smv(Hm[i], r1[i, 0] + t0, r1[i, 1] + t1, r1[i, 2] + t2)
        du[i, 0], du[i, 1], du[i, 2] = d
        # Δs from the dual equation P Δu − ĀᵀΔy − Δs = −r_d (not W q − W²Δu, where W²
        # grows like 1/gap and would amplify rounding into the dual residual).
        ds[i, 0] = Pd[i] * d[0] - t0 + r_d[i, 0]
        ds[i, 1] = -t1 + r_d[i, 1]
        ds[i, 2] = -t2 + r_d[i, 2]


@kernel
def ipm_solve(G, w, friction):
    """(f (3nc,), λ (6,), μ (nc,), iterations, converged) for the scaled GFO (G, w)."""
    nc = friction.size
    n = 3 * nc
    # Ā = G M⁻¹: the columns of contact i are [c_n/μ_i, c_t1, c_t2]; P_i = 1/μ_i² on u_i0.
    Ab = np.empty((6, n))
    Pd = np.empty(nc)
    for i in range(nc):
        for r in range(6):
            Ab[r, 3 * i] = G[r, 3 * i + 2] / friction[i]
            Ab[r, 3 * i + 1] = G[r, 3 * i]
            Ab[r, 3 * i + 2] = G[r, 3 * i + 1]
        Pd[i] = 1.0 / friction[i] ** 2
    u = np.zeros((nc, 3))
    s = np.zeros((nc, 3))
    u[:, 0] = 1.0
    s[:, 0] = 1.0
    y = np.zeros(6)
    Wm = np.empty((nc, 6))
    Hm = np.empty((nc, 6))
    lam = np.empty((nc, 3))
    B = np.empty((6, n))
    S = np.empty((6, 6))
    r_d = np.empty((nc, 3))
    r_p = np.empty(6)
    rc = np.empty((nc, 3))
    qs = np.empty((nc, 3))
    du = np.empty((nc, 3))
    ds = np.empty((nc, 3))
    dy = np.empty(6)
    converged = False
    iterations = 0
    for k_iter in range(1, MAX_ITERATIONS + 1):
        iterations = k_iter
        worst_p = 0.0
        for r in range(6):
            acc = w[r]
            for i in range(nc):
                acc += Ab[r, 3 * i] * u[i, 0] + Ab[r, 3 * i + 1] * u[i, 1] + Ab[r, 3 * i + 2] * u[i, 2]
            r_p[r] = acc
            worst_p = max(worst_p, abs(acc))
        worst_d = 0.0
        gap = 0.0
        objective = 0.0
        for i in range(nc):
            for k in range(3):
                acc = -s[i, k]
                for r in range(6):
                    acc -= Ab[r, 3 * i + k] * y[r]
                if k == 0:
                    acc += Pd[i] * u[i, 0]
                r_d[i, k] = acc
                worst_d = max(worst_d, abs(acc))
                gap += u[i, k] * s[i, k]
            objective += 0.5 * Pd[i] * u[i, 0] ** 2
        if not np.isfinite(gap + objective + worst_p + worst_d):
            break
        if worst_p <= TOLERANCE and worst_d <= TOLERANCE and gap <= TOLERANCE * max(objective, 1e-300):
            converged = True
            break
        mu = gap / nc
        S[:, :] = 0.0
        for i in range(nc):
            W, Wi, lam_i = _nt(u[i, 0], u[i, 1], u[i, 2], s[i, 0], s[i, 1], s[i, 2])
            for k in range(6):
                Wm[i, k] = W[k]
            lam[i, 0], lam[i, 1], lam[i, 2] = lam_i
            # H⁻¹ = (W² + p e0 e0ᵀ)⁻¹ = W⁻² − c a aᵀ, v = W⁻¹e0, a = W⁻¹v, c = p/(1 + p‖v‖²)
            # (Sherman–Morrison): no inverse of the ill-conditioned W².
            v0, v1, v2 = Wi[0], Wi[1], Wi[2]
            a0, a1, a2 = _smv(Wi, v0, v1, v2)
            c = Pd[i] / (1.0 + Pd[i] * (v0 * v0 + v1 * v1 + v2 * v2))
            W2 = (Wi[0] * Wi[0] + Wi[1] * Wi[1] + Wi[2] * Wi[2],
                  Wi[0] * Wi[1] + Wi[1] * Wi[3] + Wi[2] * Wi[4],
                  Wi[0] * Wi[2] + Wi[1] * Wi[4] + Wi[2] * Wi[5],
                  Wi[1] * Wi[1] + Wi[3] * Wi[3] + Wi[4] * Wi[4],
                  Wi[1] * Wi[2] + Wi[3] * Wi[4] + Wi[4] * Wi[5],
                  Wi[2] * Wi[2] + Wi[4] * Wi[4] + Wi[5] * Wi[5])
            Hm[i, 0] = W2[0] - c * a0 * a0
            Hm[i, 1] = W2[1] - c * a0 * a1
            Hm[i, 2] = W2[2] - c * a0 * a2
            Hm[i, 3] = W2[3] - c * a1 * a1
            Hm[i, 4] = W2[4] - c * a1 * a2
            Hm[i, 5] = W2[5] - c * a2 * a2
            for r in range(6):
                b = _smv(Hm[i], Ab[r, 3 * i], Ab[r, 3 * i + 1], Ab[r, 3 * i + 2])
                B[r, 3 * i], B[r, 3 * i + 1], B[r, 3 * i + 2] = b
            for r in range(6):
                for q in range(6):
                    S[r, q] += (B[r, 3 * i] * Ab[q, 3 * i] + B[r, 3 * i + 1] * Ab[q, 3 * i + 1]
                                + B[r, 3 * i + 2] * Ab[q, 3 * i + 2])
        S_lu, piv, singular = _lu(S)
        if singular:
            break
        # Predictor (affine scaling): rc = −λ∘λ.
        for i in range(nc):
            rc[i, 0], rc[i, 1], rc[i, 2] = _jordan(lam[i, 0], lam[i, 1], lam[i, 2],
                                                   -lam[i, 0], -lam[i, 1], -lam[i, 2])
        _solve_step(Ab, Pd, Wm, lam, Hm, B, S_lu, piv, r_d, r_p, rc, qs, du, dy, ds)
        alpha = _step_length(u, du, s, ds)
        gap_aff = 0.0
        for i in range(nc):
            for k in range(3):
                gap_aff += (u[i, k] + alpha * du[i, k]) * (s[i, k] + alpha * ds[i, k])
        sigma = (gap_aff / gap) ** 3
        # Corrector: rc = σμe − λ∘λ − (W Δu_aff) ∘ (W⁻¹ Δs_aff), with W⁻¹Δs_aff = q − WΔu_aff.
        for i in range(nc):
            x0, x1, x2 = _smv(Wm[i], du[i, 0], du[i, 1], du[i, 2])
            c0, c1, c2 = _jordan(x0, x1, x2, qs[i, 0] - x0, qs[i, 1] - x1, qs[i, 2] - x2)
            rc[i, 0] += sigma * mu - c0
            rc[i, 1] -= c1
            rc[i, 2] -= c2
        _solve_step(Ab, Pd, Wm, lam, Hm, B, S_lu, piv, r_d, r_p, rc, qs, du, dy, ds)
        alpha = min(1.0, 0.99 * _step_length(u, du, s, ds))
        if not _interior(u, du, s, ds, alpha):  # rounding at the boundary: keep the last point
            break
        for i in range(nc):
            for k in range(3):
                u[i, k] += alpha * du[i, k]
                s[i, k] += alpha * ds[i, k]
        for r in range(6):
            y[r] += alpha * dy[r]
    f = np.empty(n)
    F = 0.0
    for i in range(nc):
        f[3 * i] = u[i, 1]
        f[3 * i + 1] = u[i, 2]
        f[3 * i + 2] = u[i, 0] / friction[i]
        F += f[3 * i + 2] ** 2
    # ½F²'s multipliers are F times the GFO's; its constraint term is −yᵀ(Āu + w), and
    # the cone dual s_i = [μ_i F, …] (as Drake's Lorentz-cone dual y0).
    F = max(np.sqrt(F), 1e-300)
    mu_out = np.empty(nc)
    for i in range(nc):
        mu_out[i] = s[i, 0] / F
    return f, -y / F, mu_out, iterations, converged
