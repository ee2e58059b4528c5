"""The GFO's Newton polish, active-set check and certificate, compiled with numba.

The same algorithm as ``kkt.newton_polish``, ``gfo._check_active_set`` and
``gfo.certify`` (the NumPy reference, which stays for AutoDiffXd and for the tests),
without their Python overhead: on a 5-contact grasp a numpy Newton step costs ~50 µs of
small-array calls for ~10⁴ flops of work. Contact states are coded ``STATE_CODES``.
Compiled on first use and cached on disk, or loaded from the cache the package ships
(``sgi_drake.jit``).
"""

from __future__ import annotations

import numpy as np

from .jit import kernel
from .kkt import ACTIVE, INACTIVE, ZERO_FORCE

STATE_CODES = {ACTIVE: 0, INACTIVE: 1, ZERO_FORCE: 2}
STATE_NAMES = (ACTIVE, INACTIVE, ZERO_FORCE)
_ACTIVE, _INACTIVE, _ZERO = 0, 1, 2


@kernel
def _layout(states):
    """Force indices (loaded contacts' f), active contacts, and the reduced size."""
    nc = states.size
    n_loaded = 0
    n_active = 0
    for i in range(nc):
        if states[i] != _ZERO:
            n_loaded += 1
        if states[i] == _ACTIVE:
            n_active += 1
    force_indices = np.empty(3 * n_loaded, dtype=np.int64)
    active = np.empty(n_active, dtype=np.int64)
    k = 0
    m = 0
    for i in range(nc):
        if states[i] != _ZERO:
            for j in range(3):
                force_indices[k] = 3 * i + j
                k += 1
        if states[i] == _ACTIVE:
            active[m] = i
            m += 1
    return force_indices, active


@kernel
def _unpack(x, nc, force_indices, active):
    n_f = force_indices.size
    f = np.zeros(3 * nc)
    for k in range(n_f):
        f[force_indices[k]] = x[k]
    lam = x[n_f:n_f + 6].copy()
    mu = np.zeros(nc)
    for k in range(active.size):
        mu[active[k]] = x[n_f + 6 + k]
    return f, lam, mu


@kernel
def _pack(f, lam, mu, force_indices, active):
    n_f = force_indices.size
    x = np.empty(n_f + 6 + active.size)
    for k in range(n_f):
        x[k] = f[force_indices[k]]
    x[n_f:n_f + 6] = lam
    for k in range(active.size):
        x[n_f + 6 + k] = mu[active[k]]
    return x


@kernel
def _residual(x, G, w, friction, force_indices, active):
    nc = friction.size
    f, lam, mu = _unpack(x, nc, force_indices, active)
    F = 0.0
    for i in range(nc):
        F += f[3 * i + 2] ** 2
    F = np.sqrt(F)
    grad = G.T @ lam
    for i in range(nc):
        grad[3 * i + 2] += f[3 * i + 2] / F
    n_f = force_indices.size
    r = np.empty(n_f + 6 + active.size)
    for k in range(active.size):
        a = active[k]
        t0, t1 = f[3 * a], f[3 * a + 1]
        nt = np.sqrt(t0 * t0 + t1 * t1)
        grad[3 * a] += mu[a] / nt * t0
        grad[3 * a + 1] += mu[a] / nt * t1
        grad[3 * a + 2] -= mu[a] * friction[a]
        r[n_f + 6 + k] = nt - friction[a] * f[3 * a + 2]
    for k in range(n_f):
        r[k] = grad[force_indices[k]]
    r[n_f:n_f + 6] = G @ f + w
    return r


@kernel
def _relative(r, n_f, w):
    w_max = max(np.max(np.abs(w)), 1e-300)
    rest = np.max(np.abs(r[n_f:])) / w_max
    if n_f == 0:
        return rest
    return max(np.max(np.abs(r[:n_f])), rest)


@kernel
def _matrix(x, G, friction, force_indices, active):
    nc = friction.size
    f, lam, mu = _unpack(x, nc, force_indices, active)
    n = 3 * nc
    na = active.size
    K = np.zeros((n + 6 + na, n + 6 + na))
    F = 0.0
    for i in range(nc):
        F += f[3 * i + 2] ** 2
    F = np.sqrt(F)
    for i in range(nc):
        for j in range(nc):
            K[3 * i + 2, 3 * j + 2] = ((1.0 if i == j else 0.0) - f[3 * i + 2] * f[3 * j + 2] / (F * F)) / F
    for k in range(na):
        a = active[k]
        t0, t1 = f[3 * a], f[3 * a + 1]
        nt = np.sqrt(t0 * t0 + t1 * t1)
        h0, h1 = t0 / nt, t1 / nt
        s = mu[a] / nt
        K[3 * a, 3 * a] += s * h1 * h1
        K[3 * a + 1, 3 * a + 1] += s * h0 * h0
        K[3 * a, 3 * a + 1] -= s * h0 * h1
        K[3 * a + 1, 3 * a] -= s * h0 * h1
        row = n + 6 + k
        K[row, 3 * a] = h0
        K[row, 3 * a + 1] = h1
        K[row, 3 * a + 2] = -friction[a]
        K[3 * a, row] = h0
        K[3 * a + 1, row] = h1
        K[3 * a + 2, row] = -friction[a]
    for r in range(6):
        for c in range(n):
            K[n + r, c] = G[r, c]
            K[c, n + r] = G[r, c]
    n_f = force_indices.size
    if n_f == n:  # no contact at the apex: K is already the reduced matrix
        return K
    m = n_f + 6 + na
    keep = np.empty(m, dtype=np.int64)
    keep[:n_f] = force_indices
    for k in range(6 + na):
        keep[n_f + k] = n + k
    out = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            out[i, j] = K[keep[i], keep[j]]
    return out


@kernel
def _lu(K):
    """LU with partial pivoting: PK = LU in one array; singular when a pivot is 0."""
    n = K.shape[0]
    A = K.copy()
    piv = np.arange(n)
    pivot_row = np.empty(n)
    singular = False
    for k in range(n):
        p = k
        best = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > best:
                best = abs(A[i, k])
                p = i
        if best == 0.0:
            singular = True
            continue
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            piv[k], piv[p] = piv[p], piv[k]
        inv = 1.0 / A[k, k]
        m = n - k - 1
        for j in range(m):  # a separate buffer lets the inner loop vectorise
            pivot_row[j] = A[k, k + 1 + j]
        for i in range(k + 1, n):
            A[i, k] *= inv
            lik = A[i, k]
            if lik != 0.0:
                for j in range(m):
                    A[i, k + 1 + j] -= lik * pivot_row[j]
    return A, piv, singular


@kernel
def _lu_solve(A, piv, b):
    n = b.size
    y = np.empty(n)
    for i in range(n):
        y[i] = b[piv[i]]
    for i in range(n):
        for j in range(i):
            y[i] -= A[i, j] * y[j]
    for i in range(n - 1, -1, -1):
        for j in range(i + 1, n):
            y[i] -= A[i, j] * y[j]
        y[i] /= A[i, i]
    return y


@kernel
def _lu_solve_transposed(A, piv, b):
    """Kᵀ z = b with PK = LU: Uᵀ u = b, Lᵀ v = u, z = Pᵀ v."""
    n = b.size
    u = b.copy()
    for i in range(n):
        for j in range(i):
            u[i] -= A[j, i] * u[j]
        u[i] /= A[i, i]
    for i in range(n - 1, -1, -1):
        for j in range(i + 1, n):
            u[i] -= A[j, i] * u[j]
    z = np.empty(n)
    for i in range(n):
        z[piv[i]] = u[i]
    return z


@kernel
def _condition(K, A, piv, singular):
    """κ₁(K) with Hager's estimate of ‖K⁻¹‖₁ (as LAPACK's dgecon); inf when singular."""
    if singular:
        return np.inf
    n = K.shape[0]
    norm_K = 0.0
    for j in range(n):
        column = 0.0
        for i in range(n):
            column += abs(K[i, j])
        norm_K = max(norm_K, column)
    x = np.full(n, 1.0 / n)
    xi = np.empty(n)
    estimate = 0.0
    for _ in range(5):
        y = _lu_solve(A, piv, x)
        estimate = 0.0
        for i in range(n):
            estimate += abs(y[i])
            xi[i] = 1.0 if y[i] >= 0.0 else -1.0
        z = _lu_solve_transposed(A, piv, xi)
        j = 0
        zx = 0.0
        for i in range(n):
            zx += z[i] * x[i]
            if abs(z[i]) > abs(z[j]):
                j = i
        if abs(z[j]) <= zx:
            break
        x[:] = 0.0
        x[j] = 1.0
    c = norm_K * estimate
    return c if np.isfinite(c) else np.inf


@kernel
def polish(f, lam, mu, G, w, friction, states, tol, max_iterations, chord, chord_below):
    """``kkt.newton_polish`` compiled: (f, λ, μ, residual, iterations, condition).

    Constants come in as arguments: numba's on-disk cache does not see other modules'
    globals change."""
    nc = friction.size
    force_indices, active = _layout(states)
    n_f = force_indices.size
    x = _pack(f, lam, mu, force_indices, active)
    r = _residual(x, G, w, friction, force_indices, active)
    res = _relative(r, n_f, w)
    K = _matrix(x, G, friction, force_indices, active)
    A, piv, singular = _lu(K)
    factored = True  # A, piv hold the LU of the current K …
    fresh = True  # … evaluated at the current x
    least_squares = False
    iterations = 0
    while res > tol and iterations < max_iterations:
        if least_squares:
            step = np.linalg.lstsq(K, r, rcond=1e-12)[0]
        else:
            if not factored:
                A, piv, singular = _lu(K)
                factored = True
                fresh = True
            step = _lu_solve(A, piv, r)
        # Damping: halve (by 4) while the residual does not fall, with a fresh K only.
        alpha = 1.0
        while True:
            x_new = x - alpha * step
            r_new = _residual(x_new, G, w, friction, force_indices, active)
            res_new = _relative(r_new, n_f, w)
            if (np.isfinite(res_new) and res_new < res) or not fresh or alpha < 1e-3:
                break
            alpha /= 4.0
        if np.isfinite(res_new) and res_new < res:
            x, r, res = x_new, r_new, res_new
            iterations += 1
            fresh = False
            if not chord and not least_squares and res > max(tol, chord_below):
                K = _matrix(x, G, friction, force_indices, active)
                factored = False
            if least_squares:
                K = _matrix(x, G, friction, force_indices, active)
                fresh = True
        elif fresh and not least_squares:
            least_squares = True
        elif fresh:
            break
        else:
            K = _matrix(x, G, friction, force_indices, active)
            factored = False
    if not factored:
        A, piv, singular = _lu(K)
    condition = _condition(K, A, piv, singular)
    f_out, lam_out, mu_out = _unpack(x, nc, force_indices, active)
    return f_out, lam_out, mu_out, res, iterations, condition


@kernel
def check(f, lam, mu, G, w, friction, states, tol):
    """Sign checks and certificate of a polished point: (μ with apex duals, corrected
    states, whether they changed, certificate [equilibrium, cone, dual, gap])."""
    nc = friction.size
    F = 0.0
    for i in range(nc):
        F += f[3 * i + 2] ** 2
    F = np.sqrt(F)
    c = G.T @ lam
    new = states.copy()
    mu_out = mu.copy()
    for i in range(nc):
        t = np.sqrt(f[3 * i] ** 2 + f[3 * i + 1] ** 2)
        if states[i] == _ACTIVE and mu[i] < -tol:
            new[i] = _INACTIVE
        elif states[i] == _INACTIVE and t - friction[i] * f[3 * i + 2] > tol * F:
            new[i] = _ACTIVE
        elif states[i] == _ZERO:
            y0 = c[3 * i + 2] / friction[i]
            mu_out[i] = y0
            if y0 < np.sqrt(c[3 * i] ** 2 + c[3 * i + 1] ** 2) - tol * max(1.0, abs(y0)):
                new[i] = _ACTIVE
    changed = False
    for i in range(nc):
        if new[i] != states[i]:
            changed = True
    return mu_out, new, changed, certificate(f, lam, mu_out, G, w, friction)


@kernel
def polish_and_check(f, lam, mu, G, w, friction, states, tol, max_iterations, chord, chord_below,
                     sign_tol):
    """``polish`` then ``check`` in one call (the warm path's whole numerical work)."""
    f, lam, mu, res, iterations, condition = polish(f, lam, mu, G, w, friction, states, tol,
                                                    max_iterations, chord, chord_below)
    mu_out, new, changed, cert = check(f, lam, mu, G, w, friction, states, sign_tol)
    return f, lam, mu, res, iterations, condition, mu_out, new, changed, cert


@kernel
def warm_newton(G, w, f_si, lam_si, mu, friction, states, tol, max_iterations, chord, chord_below,
                sign_tol):
    """The warm path whole, in one call: ``scaled_problem``, Newton from the SI point (f, λ,
    μ) on the active set ``states`` with its checks (``polish_and_check``), and ``unscale``.
    Returns (f (nc, 3), R_OC f (nc, 3), λ, μ, info) in SI units, info = [residual, iterations,
    condition, active set changed (1/0), the certificate's four parts, F, scaled?], scaled? 0
    when G or w is not finite or the load is zero (then nothing else is computed)."""
    nc = friction.size
    info = np.zeros(10)
    Gs, ws, force, length = scaled_problem(G, w)
    if not (force > 0.0):  # nan (non-finite input) or a zero load: the caller's cold path says why
        return np.zeros((nc, 3)), np.zeros((nc, 3)), lam_si.copy(), mu.copy(), info
    lam0 = lam_si.copy()
    for r in range(3, 6):
        lam0[r] *= length  # λ' = D⁻¹ λ
    f, lam, _, res, iterations, condition, mu_out, _, changed, cert = polish_and_check(
        f_si / force, lam0, mu.copy(), Gs, ws, friction, states, tol, max_iterations, chord, chord_below,
        sign_tol)
    f3, world, lam_out, F = unscale(Gs, f, lam, force, length)
    info[0] = res
    info[1] = iterations
    info[2] = condition
    info[3] = 1.0 if changed else 0.0
    info[4:8] = cert
    info[8] = F
    info[9] = 1.0
    return f3, world, lam_out, mu_out, info


@kernel
def unscale(G, f, lam, force, length):
    """SI results from the scaled problem's f, λ: f (nc, 3), R_OC f (nc, 3), λ, F."""
    nc = f.size // 3
    f3 = np.empty((nc, 3))
    world = np.empty((nc, 3))
    F = 0.0
    for i in range(nc):
        for k in range(3):
            f3[i, k] = f[3 * i + k] * force
        F += f3[i, 2] ** 2
        # G's force rows hold the contact frames: R_OC,i f_i is the force in O.
        for r in range(3):
            world[i, r] = G[r, 3 * i] * f3[i, 0] + G[r, 3 * i + 1] * f3[i, 1] + G[r, 3 * i + 2] * f3[i, 2]
    lam_si = lam.copy()
    for r in range(3, 6):
        lam_si[r] /= length
    return f3, world, lam_si, np.sqrt(F)


@kernel
def certificate(f, lam, mu, G, w, friction):
    """``gfo.certify`` compiled: [equilibrium, cone, dual, gap], each relative."""
    out = np.full(4, np.inf)
    nc = friction.size
    F = 0.0
    for i in range(nc):
        F += f[3 * i + 2] ** 2
    F = np.sqrt(F)
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(lam)) and np.all(np.isfinite(mu))) or F <= 0:
        return out
    out[0] = np.max(np.abs(G @ f + w)) / np.max(np.abs(w))
    c = G.T @ lam
    cone = 0.0
    dual = 0.0
    normal = 0.0
    for i in range(nc):
        cone = max(cone, np.sqrt(f[3 * i] ** 2 + f[3 * i + 1] ** 2) - friction[i] * f[3 * i + 2])
        dual = max(dual, np.sqrt(c[3 * i] ** 2 + c[3 * i + 1] ** 2) - mu[i], -mu[i])
        normal += (c[3 * i + 2] - friction[i] * mu[i]) ** 2
    out[1] = cone / F
    out[2] = max(dual, np.sqrt(normal) - 1.0)
    out[3] = abs(F - lam @ w) / F
    return out


@kernel
def classify(f, mu, friction, zero_force_tol):
    """``gfo.classify_contacts`` compiled, as state codes."""
    nc = friction.size
    F = 0.0
    for i in range(nc):
        F += f[3 * i + 2] ** 2
    F = np.sqrt(F)
    out = np.empty(nc, dtype=np.int64)
    for i in range(nc):
        t = np.sqrt(f[3 * i] ** 2 + f[3 * i + 1] ** 2)
        norm = np.sqrt(t * t + f[3 * i + 2] ** 2)
        if norm <= zero_force_tol * F:
            out[i] = _ZERO
        elif mu[i] * F > friction[i] * f[3 * i + 2] - t:
            out[i] = _ACTIVE
        else:
            out[i] = _INACTIVE
    return out


@kernel
def scaled_problem(G, w):
    """``gfo.Scaling`` compiled: (G', w', force, length); force is nan if an entry of G
    or w is not finite, 0 for a zero load."""
    nc = G.shape[1] // 3
    length = 0.0
    finite = np.all(np.isfinite(G)) and np.all(np.isfinite(w))
    for i in range(nc):
        s = 0.0
        for r in range(3, 6):
            for c in range(3 * i, 3 * i + 3):
                s += G[r, c] ** 2
        length = max(length, s)
    length = np.sqrt(length / 2.0)
    if not (length > 0.0 and np.isfinite(length)):
        length = 1.0
    force = max(np.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2),
                np.sqrt(w[3] ** 2 + w[4] ** 2 + w[5] ** 2) / length)
    if not finite or not np.isfinite(force):
        return G.copy(), w.copy(), np.nan, length
    Gs = G.copy()
    ws = w / max(force, 1e-300)
    for r in range(3, 6):
        Gs[r, :] /= length
        ws[r] /= length
    return Gs, ws, force, length


@kernel
def sensitivity(f, lam, mu, G, friction, states, dG, ill_conditioned):
    """``sensitivities.gfo_sensitivity``'s linear algebra: (df (3nc, 2nc), dλ (6, 2nc), dμ (nc, 2nc),
    κ₁, ill conditioned?) from ∂G_i/∂(u_i, v_i) ``dG`` (nc, 2, 6, 3), K dx = −∂r with the active
    set ``states`` held (when κ₁ > ``ill_conditioned`` the derivatives are left at zero: the
    caller solves in least squares)."""
    nc = friction.size
    m = 2 * nc
    force_indices, active = _layout(states)
    K = _matrix(_pack(f, lam, mu, force_indices, active), G, friction, force_indices, active)
    A, piv, singular = _lu(K)
    condition = _condition(K, A, piv, singular)
    n_f = force_indices.size
    dr = np.zeros((K.shape[0], m))
    for k in range(n_f):  # ∂(Gᵀλ) on the loaded rows
        i, c = force_indices[k] // 3, force_indices[k] % 3
        for j in range(2):
            acc = 0.0
            for r in range(6):
                acc += dG[i, j, r, c] * lam[r]
            dr[k, 2 * i + j] = acc
    for r in range(6):  # ∂G f
        for i in range(nc):
            for j in range(2):
                acc = 0.0
                for c in range(3):
                    acc += dG[i, j, r, c] * f[3 * i + c]
                dr[n_f + r, 2 * i + j] = acc
    df = np.zeros((3 * nc, m))
    dlam = np.zeros((6, m))
    dmu = np.zeros((nc, m))
    if not condition <= ill_conditioned:
        return df, dlam, dmu, condition, True
    for col in range(m):
        dx = _lu_solve(A, piv, dr[:, col])
        for k in range(n_f):
            df[force_indices[k], col] = -dx[k]
        for r in range(6):
            dlam[r, col] = -dx[n_f + r]
        for k in range(active.size):
            dmu[active[k], col] = -dx[n_f + 6 + k]
    for i in range(nc):  # a contact at the apex: μ_i = (G_iᵀλ)_n / μ
        if states[i] == _ZERO:
            for col in range(m):
                acc = 0.0
                for r in range(6):
                    acc += G[r, 3 * i + 2] * dlam[r, col]
                dmu[i, col] = acc / friction[i]
            for j in range(2):
                acc = 0.0
                for r in range(6):
                    acc += dG[i, j, r, 2] * lam[r]
                dmu[i, 2 * i + j] += acc / friction[i]
    return df, dlam, dmu, condition, False


def codes(states) -> np.ndarray:
    return np.array([STATE_CODES[s] for s in states], dtype=np.int64)


def names(codes_: np.ndarray) -> tuple[str, ...]:
    return tuple(STATE_NAMES[int(c)] for c in codes_)
