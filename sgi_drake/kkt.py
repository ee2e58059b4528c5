"""KKT conditions of the grasping force optimization (GFO) and their Newton polish.

Problem (paper eqs. 3, 6-8), forces f = [f_1 … f_nc], f_i = [ft1, ft2, fn] in C_i:

    min F(f) = √Σ fn_i²   s.t.  h = G f + w_ext = 0,   g_i = ‖ft_i‖ − μ fn_i ≤ 0.

Lagrangian L = F + λᵀ h + Σ μ_i g_i. Each contact is in one of three states:
``active`` (g_i = 0, μ_i ≥ 0), ``inactive`` (g_i < 0, μ_i = 0) or ``zero_force``
(f_i = 0 at the cone's apex, where g_i is not differentiable: f_i is fixed at zero and
its rows are dropped). The reduced KKT system is then square in
x = [f of the loaded contacts, λ, μ of the active contacts].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import lapack

from . import blas  # noqa: F401  (one BLAS thread: the systems are small)

ACTIVE, INACTIVE, ZERO_FORCE = "active", "inactive", "zero_force"
# Full Newton refactors K only while the relative residual is above this: below it one
# chord step with the last factorisation already reaches machine precision.
CHORD_BELOW = 1e-8


@dataclass(frozen=True)
class ActiveSet:
    """The state of each contact: ``ACTIVE``, ``INACTIVE`` or ``ZERO_FORCE``.

    Index arrays into f (3nc) and x are precomputed: Newton steps reuse them.
    """

    states: tuple[str, ...]
    loaded: np.ndarray = field(init=False, repr=False, compare=False)
    active: np.ndarray = field(init=False, repr=False, compare=False)
    force_indices: np.ndarray = field(init=False, repr=False, compare=False)
    active_indices: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        bad = set(self.states) - {ACTIVE, INACTIVE, ZERO_FORCE}
        if bad:
            raise ValueError(f"unknown contact state(s) {sorted(bad)}")
        loaded = np.array([s != ZERO_FORCE for s in self.states])
        active = np.array([s == ACTIVE for s in self.states])
        object.__setattr__(self, "loaded", loaded)
        object.__setattr__(self, "active", active)
        object.__setattr__(self, "force_indices", np.flatnonzero(np.repeat(loaded, 3)))
        object.__setattr__(self, "active_indices", np.flatnonzero(active))

    def pack(self, f, lam, mu) -> np.ndarray:
        """x = [f (loaded), λ, μ (active)] from full f (3nc,), λ (6,), μ (nc,)."""
        return np.concatenate([np.asarray(f)[self.force_indices], lam, np.asarray(mu)[self.active_indices]])

    def unpack(self, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Full f (3nc,), λ (6,), μ (nc,) from x (zero-force f and inactive μ are 0)."""
        nc = len(self.states)
        n_f = self.force_indices.size
        dtype = np.asarray(x).dtype
        f = np.zeros(3 * nc, dtype=dtype)
        f[self.force_indices] = x[:n_f]
        mu = np.zeros(nc, dtype=dtype)
        mu[self.active_indices] = x[n_f + 6 :]
        return f, np.asarray(x[n_f : n_f + 6]), mu


def kkt_residual(f, lam, mu, G, w_ext, friction, active_set: ActiveSet) -> np.ndarray:
    """The reduced KKT residual [∇_f L (loaded); h; g (active)], generic over the scalar.

    ``f`` (3nc,), ``lam`` (6,), ``mu`` (nc,), ``G`` (6, 3nc): floats or AutoDiffXd
    (object arrays). Zero-force contacts must have f_i = 0; their rows are left out.
    """
    nc = len(friction)
    a = active_set.active_indices
    f3 = np.reshape(f, (nc, 3))
    fn = f3[:, 2]
    F = np.sqrt(fn @ fn)
    ft = f3[a, :2]
    norm_t = np.sqrt(np.sum(ft * ft, axis=1))
    # An object array as soon as one input is AutoDiffXd (AD cannot enter a float array).
    grad = (G.T @ lam).reshape(nc, 3)
    if grad.dtype != object and object in (np.asarray(f).dtype, np.asarray(mu).dtype):
        grad = grad.astype(object)
    grad[:, 2] += fn / F
    mu_a = np.asarray(mu)[a]
    grad[a, :2] += (mu_a / norm_t)[:, None] * ft
    grad[a, 2] -= mu_a * friction[a]
    g = norm_t - friction[a] * fn[a]
    h = G @ f + w_ext
    return np.concatenate([grad.reshape(-1)[active_set.force_indices], h, g])


def kkt_matrix(f, lam, mu, G, friction, active_set: ActiveSet) -> np.ndarray:
    """∂(kkt_residual)/∂x at a float point, x = [f loaded, λ, μ active] (symmetric)."""
    nc = len(friction)
    f3 = f.reshape(nc, 3)
    fn = f3[:, 2]
    F = np.sqrt(fn @ fn)
    fi, a = active_set.force_indices, active_set.active_indices
    n_f, n_a = fi.size, a.size
    n = 3 * nc
    K = np.zeros((n + 6 + n_a, n + 6 + n_a))
    # Hessian of F = ‖fn‖ on the normal components …
    normal = slice(2, n, 3)
    K[normal, normal] = (np.eye(nc) - np.outer(fn / F, fn / F)) / F
    # … and of μ_i ‖ft_i‖ on the tangential ones; ∇g_i as the last rows/columns.
    ft = f3[a, :2]
    norm_t = np.sqrt(np.sum(ft * ft, axis=1))
    t_hat = ft / norm_t[:, None]
    scale = mu[a] / norm_t
    i0, i1 = 3 * a, 3 * a + 1
    K[i0, i0] += scale * t_hat[:, 1] ** 2
    K[i1, i1] += scale * t_hat[:, 0] ** 2
    K[i0, i1] -= scale * t_hat[:, 0] * t_hat[:, 1]
    K[i1, i0] = K[i0, i1]
    K[n : n + 6, :n] = G
    rows = n + 6 + np.arange(n_a)
    K[rows, i0] = t_hat[:, 0]
    K[rows, i1] = t_hat[:, 1]
    K[rows, 3 * a + 2] = -friction[a]
    K[:n, n:] = K[n:, :n].T
    keep = np.concatenate([fi, np.arange(n, n + 6 + n_a)])
    return K[np.ix_(keep, keep)] if n_f < n else K


def relative_residual(r: np.ndarray, active_set: ActiveSet, w_ext: np.ndarray) -> float:
    """max(‖∇L‖∞, ‖[h; g]‖∞ / ‖w_ext‖∞); stationarity is relative already (‖∇F‖ = 1)."""
    n_f = active_set.force_indices.size
    abs_r = np.abs(r)
    rest = abs_r[n_f:].max() / max(np.abs(w_ext).max(), 1e-300)
    return float(max(abs_r[:n_f].max(), rest)) if n_f else float(rest)


class LU:
    """LAPACK LU of a square matrix (scipy.linalg's wrappers cost ~25 µs a call here)."""

    def __init__(self, K: np.ndarray):
        self.K = K
        self.lu, self.piv, info = lapack.dgetrf(K)
        self.singular = info != 0

    def solve(self, r: np.ndarray) -> np.ndarray:
        x, _ = lapack.dgetrs(self.lu, self.piv, r)
        return x

    def condition(self) -> float:
        """κ₁ estimate (LAPACK dgecon); inf when singular."""
        if self.singular:
            return float("inf")
        rcond, _ = lapack.dgecon(self.lu, np.abs(self.K).sum(axis=0).max(), norm="1")
        return float("inf") if rcond <= 0 or not np.isfinite(rcond) else 1.0 / rcond


def _damped(x, step, res, fresh, G, w_ext, friction, active_set):
    """x − α·step for α = 1, and (with a fresh K only) halved while the residual does not
    fall: near a cone's apex the full Newton step overshoots."""
    alpha = 1.0
    while True:
        x_new = x - alpha * step
        r_new = kkt_residual(*active_set.unpack(x_new), G, w_ext, friction, active_set)
        res_new = relative_residual(r_new, active_set, w_ext)
        if (np.isfinite(res_new) and res_new < res) or not fresh or alpha < 1e-3:
            return x_new, r_new, res_new
        alpha /= 4


@dataclass
class PolishResult:
    f: np.ndarray
    lam: np.ndarray
    mu: np.ndarray
    residual: float
    iterations: int
    condition: float


def newton_polish(f, lam, mu, G, w_ext, friction, active_set: ActiveSet,
                  tol: float = 1e-13, max_iterations: int = 12, chord: bool = True) -> PolishResult:
    """Newton steps on the reduced KKT system from a solver's (f, λ, μ).

    With ``chord`` the KKT matrix is factored once and refreshed only when a step stalls
    (from an interior-point answer, two or three steps reach ~1e-12); without it every
    step refactors (full Newton, for starts farther away such as a previous optimum). Stops at relative
    residual ``tol``, or when neither a chord nor a full Newton step helps.
    """
    x = active_set.pack(f, lam, mu)
    r = kkt_residual(*active_set.unpack(x), G, w_ext, friction, active_set)
    res = relative_residual(r, active_set, w_ext)
    K = kkt_matrix(*active_set.unpack(x), G, friction, active_set)
    lu = None
    fresh = False  # K (and its LU) were evaluated at the current x
    least_squares = False  # after a failed fresh LU step: K is singular
    iterations = 0
    while res > tol and iterations < max_iterations:
        if least_squares:
            step = np.linalg.lstsq(K, r, rcond=1e-12)[0]
        else:
            if lu is None:
                lu = LU(K)
                fresh = True
            step = lu.solve(r)
        x_new, r_new, res_new = _damped(x, step, res, fresh, G, w_ext, friction, active_set)
        if np.isfinite(res_new) and res_new < res:
            x, r, res = x_new, r_new, res_new
            iterations += 1
            fresh = False
            if not chord and not least_squares and res > max(tol, CHORD_BELOW):
                K = kkt_matrix(*active_set.unpack(x), G, friction, active_set)
                lu = None
            if least_squares:
                K = kkt_matrix(*active_set.unpack(x), G, friction, active_set)
                fresh = True
        elif fresh and not least_squares:
            # A singular K (a redundant equilibrium row, say): minimum-norm steps.
            least_squares = True
        elif fresh:
            break
        else:
            K = kkt_matrix(*active_set.unpack(x), G, friction, active_set)
            lu = None
    # κ of the last factored K, at most a few chord steps (~1e-5) from x: good enough
    # to tell a regular system from a singular one.
    condition = (lu or LU(K)).condition()
    return PolishResult(*active_set.unpack(x), res, iterations, condition)
