"""The fingers' revolute chains in closed form, compiled: the distal link's pose, the
fingertip-sphere centre, and every joint's origin and axis in the hand frame H, without a
MultibodyPlant call per finger (IK and the Jacobians ask for them several times an SGI
iteration; the plant's per-call overhead was most of their cost).

A finger's chain, palm → tip, with plant joints θ_1 … θ_m (revolute, axis u_k in the joint's
frame F_k, which its child frame M_k turns about):

    X_HF_1 = X_0,   X_HM_k = X_HF_k · Rot(u_k, θ_k),   X_HF_k+1 = X_HM_k · X_k,   X_HD = X_HM_m · X_m

The fixed transforms X_k (from one joint's M frame to the next joint's F frame, through
whatever welds lie between) are read from the plant once. ``FingerChains.of`` checks the
closed form against the plant at random joint angles (1e-12 m) and returns None when a chain
does not have this form, so callers keep the plant's answers.
"""

from __future__ import annotations

import numpy as np

from ..jit import kernel


@kernel
def _forward(fixed_R, fixed_p, axes, counts, theta, p_DC, offsets):
    """Per finger, in H: the distal link's rotation R_HD (nf, 3, 3), the sphere centres c
    (nf, 3), the joint axes a_k (nf, J, 3), and the Jacobian columns a_k × (c − o_k) of the
    centres and a_k × (P − o_k) of the points P = c + ``offsets`` (nf, 3), o_k the joints'
    origins. ``fixed_R``/``fixed_p`` (nf, J + 1, ·): X_0, X_1, … X_m; θ (nf, J) padded."""
    nf, J = axes.shape[0], axes.shape[1]
    R_HD = np.empty((nf, 3, 3))
    centers = np.empty((nf, 3))
    origins = np.zeros((J, 3))
    axes_H = np.zeros((nf, J, 3))
    J_center = np.zeros((nf, J, 3))
    J_point = np.zeros((nf, J, 3))
    R = np.empty((3, 3))
    p = np.empty(3)
    Rt = np.empty((3, 3))
    pt = np.empty(3)
    for f in range(nf):
        R[:, :] = fixed_R[f, 0]
        p[:] = fixed_p[f, 0]
        for k in range(counts[f]):
            # At F_k: its origin and axis in H; then M_k = F_k · Rot(u, θ) (Rodrigues).
            ux, uy, uz = axes[f, k, 0], axes[f, k, 1], axes[f, k, 2]
            for i in range(3):
                origins[k, i] = p[i]
                axes_H[f, k, i] = R[i, 0] * ux + R[i, 1] * uy + R[i, 2] * uz
            c, s = np.cos(theta[f, k]), np.sin(theta[f, k])
            v = 1.0 - c
            r00, r01, r02 = c + ux * ux * v, ux * uy * v - uz * s, ux * uz * v + uy * s
            r10, r11, r12 = uy * ux * v + uz * s, c + uy * uy * v, uy * uz * v - ux * s
            r20, r21, r22 = uz * ux * v - uy * s, uz * uy * v + ux * s, c + uz * uz * v
            for i in range(3):
                Rt[i, 0] = R[i, 0] * r00 + R[i, 1] * r10 + R[i, 2] * r20
                Rt[i, 1] = R[i, 0] * r01 + R[i, 1] * r11 + R[i, 2] * r21
                Rt[i, 2] = R[i, 0] * r02 + R[i, 1] * r12 + R[i, 2] * r22
            # Then the fixed transform to the next joint's F (or to D after the last joint).
            for i in range(3):
                pt[i] = p[i]
                for j in range(3):
                    pt[i] += Rt[i, j] * fixed_p[f, k + 1, j]
                    R[i, j] = (Rt[i, 0] * fixed_R[f, k + 1, 0, j] + Rt[i, 1] * fixed_R[f, k + 1, 1, j]
                               + Rt[i, 2] * fixed_R[f, k + 1, 2, j])
            p[:] = pt
        R_HD[f] = R
        for i in range(3):
            centers[f, i] = p[i] + R[i, 0] * p_DC[f, 0] + R[i, 1] * p_DC[f, 1] + R[i, 2] * p_DC[f, 2]
        for k in range(counts[f]):
            ax, ay, az = axes_H[f, k, 0], axes_H[f, k, 1], axes_H[f, k, 2]
            dx = centers[f, 0] - origins[k, 0]
            dy = centers[f, 1] - origins[k, 1]
            dz = centers[f, 2] - origins[k, 2]
            J_center[f, k, 0] = ay * dz - az * dy
            J_center[f, k, 1] = az * dx - ax * dz
            J_center[f, k, 2] = ax * dy - ay * dx
            dx, dy, dz = dx + offsets[f, 0], dy + offsets[f, 1], dz + offsets[f, 2]
            J_point[f, k, 0] = ay * dz - az * dy
            J_point[f, k, 1] = az * dx - ax * dz
            J_point[f, k, 2] = ax * dy - ay * dx
    return R_HD, centers, axes_H, J_center, J_point


@kernel
def _jacobian_derivative(axes, J_point, counts, C, n_counts, starts, radii, directions, dq, dd):
    """dJ (nf, 3, N, m) of the contact points' Jacobians in independent joints, and d log M (m,),
    for m changes at once: dq (n, m) of the joints, dd (nf, 3, m) of the contact directions d
    (in H). ``axes`` and ``J_point`` (nf, J, 3) are ``_forward``'s a_k and a_k × (P − o_k), C
    (nf, J, N) the couplings (padded), ``starts`` each finger's first joint in q.

    For a point fixed in the distal link, ∂J_k/∂θ_j = a_min(j,k) × J_max(j,k); moving the point
    by δP adds a_k × δP, and the contact point moves in the distal link by r·(dd − ω × d),
    ω = Σ a_j dθ_j. d log M = Σ_f tr(J_f⁺ dJ_f), J⁺ = J⁻¹ (square) or Jᵀ(JJᵀ)⁻¹."""
    nf, J = axes.shape[0], axes.shape[1]
    N, m = C.shape[2], dq.shape[1]
    dJ = np.zeros((nf, 3, N, m))
    dlogM = np.zeros(m)
    dtheta = np.zeros((J, m))
    dJp = np.zeros((3, J, m))
    shift = np.zeros((3, m))
    Jc = np.zeros((3, N))
    for f in range(nf):
        M, n, s = counts[f], n_counts[f], starts[f]
        for k in range(M):  # dθ = C dq
            for c in range(m):
                acc = 0.0
                for j in range(n):
                    acc += C[f, k, j] * dq[s + j, c]
                dtheta[k, c] = acc
        dJp[:, :M, :] = 0.0
        for k in range(M):
            for j in range(M):
                lo, hi = min(j, k), max(j, k)
                ax, ay, az = axes[f, lo, 0], axes[f, lo, 1], axes[f, lo, 2]
                bx, by, bz = J_point[f, hi, 0], J_point[f, hi, 1], J_point[f, hi, 2]
                hx, hy, hz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
                for c in range(m):
                    dJp[0, k, c] += hx * dtheta[j, c]
                    dJp[1, k, c] += hy * dtheta[j, c]
                    dJp[2, k, c] += hz * dtheta[j, c]
        dx, dy, dz = directions[f, 0], directions[f, 1], directions[f, 2]
        for c in range(m):
            wx = wy = wz = 0.0
            for j in range(M):
                wx += axes[f, j, 0] * dtheta[j, c]
                wy += axes[f, j, 1] * dtheta[j, c]
                wz += axes[f, j, 2] * dtheta[j, c]
            shift[0, c] = radii[f] * (dd[f, 0, c] - (wy * dz - wz * dy))
            shift[1, c] = radii[f] * (dd[f, 1, c] - (wz * dx - wx * dz))
            shift[2, c] = radii[f] * (dd[f, 2, c] - (wx * dy - wy * dx))
        for k in range(M):
            ax, ay, az = axes[f, k, 0], axes[f, k, 1], axes[f, k, 2]
            for c in range(m):
                sx, sy, sz = shift[0, c], shift[1, c], shift[2, c]
                dJp[0, k, c] += ay * sz - az * sy
                dJp[1, k, c] += az * sx - ax * sz
                dJp[2, k, c] += ax * sy - ay * sx
        for i in range(3):  # dJ_f = dJp C, and J_f = J_point C
            for j in range(n):
                acc = 0.0
                for k in range(M):
                    acc += J_point[f, k, i] * C[f, k, j]
                Jc[i, j] = acc
                for c in range(m):
                    acc = 0.0
                    for k in range(M):
                        acc += dJp[i, k, c] * C[f, k, j]
                    dJ[f, i, j, c] = acc
        A = np.ascontiguousarray(Jc[:, :n])
        if n == 3:
            inverse = np.linalg.inv(A)  # (n, 3)
        else:
            inverse = np.ascontiguousarray(A.T) @ np.linalg.inv(A @ np.ascontiguousarray(A.T))
        for c in range(m):
            acc = 0.0
            for i in range(3):
                for j in range(n):
                    acc += inverse[j, i] * dJ[f, i, j, c]
            dlogM[c] += acc
    return dJ, dlogM


@kernel
def _finger_jacobian(J_center, C, f, count, n, out):
    """out[:, :n] = finger f's centre Jacobian in its n independent joints, Σ_k J_center[f, k]
    C[f, k, :n] over its ``count`` plant joints (``_forward``'s columns, the couplings)."""
    for i in range(3):
        for j in range(n):
            acc = 0.0
            for k in range(count):
                acc += J_center[f, k, i] * C[f, k, j]
            out[i, j] = acc


@kernel
def _newton_ik(fixed_R, fixed_p, axes, counts, p_DC, A, b, C, n_counts, starts, q_ref, targets, q0, tol,
               max_iterations):
    """``HandKinematics.newton_ik`` compiled: Newton on every finger whose sphere centre is
    farther than ``tol`` from its target, its step scaled to at most 0.3 rad. A finger of 3
    independent joints solves J dq = r; a redundant one (more joints) takes the least-norm
    correction J⁺r plus the pull (I − J⁺J)(q − q_ref) of its null space to ``q_ref``, with J⁺ =
    Jᵀ(JJᵀ)⁻¹ (NumPy's iteration: the SVD's pseudo-inverse, the same matrix for a J of full
    rank), and counts 0.1 × the pull's size in its remaining distance. Returns (q, each
    finger's remaining distance, ok); ok is False when a J (or JJᵀ) was singular or nearly
    so (the caller then runs the NumPy iteration)."""
    nf, J = axes.shape[0], axes.shape[1]
    N = C.shape[2]
    q = q0.copy()
    zero = np.zeros((nf, 3))
    err = np.full(nf, np.inf)
    Jc = np.empty((3, 3))
    Jr = np.empty((3, N))
    JJ = np.empty((3, 3))
    inv = np.empty((3, 3))
    r, y, w, Jd = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    d = np.empty(N)
    steps = np.zeros(q.size)
    # max_iterations steps, each after an evaluation, and one more evaluation at the end.
    for iteration in range(max_iterations + 1):
        theta = (A @ q + b).reshape((nf, J))
        _, centers, _, J_center, _ = _forward(fixed_R, fixed_p, axes, counts, theta, p_DC, zero)
        for f in range(nf):
            e = 0.0
            for i in range(3):
                e += (centers[f, i] - targets[f, i]) ** 2
            err[f] = np.sqrt(e)
        if iteration == max_iterations:
            break
        for f in range(nf):  # the redundant fingers' steps first: their pull counts in err
            n, s = n_counts[f], starts[f]
            if n == 3:
                continue
            _finger_jacobian(J_center, C, f, counts[f], n, Jr)
            for i in range(3):
                for j in range(3):
                    acc = 0.0
                    for k in range(n):
                        acc += Jr[i, k] * Jr[j, k]
                    JJ[i, j] = acc
            det = (JJ[0, 0] * (JJ[1, 1] * JJ[2, 2] - JJ[1, 2] * JJ[2, 1])
                   - JJ[0, 1] * (JJ[1, 0] * JJ[2, 2] - JJ[1, 2] * JJ[2, 0])
                   + JJ[0, 2] * (JJ[1, 0] * JJ[2, 1] - JJ[1, 1] * JJ[2, 0]))
            size = (JJ[0, 0] + JJ[1, 1] + JJ[2, 2]) / 3.0
            if not (det > 1e-12 * size * size * size) or not np.isfinite(det):
                return q, err, False  # (nearly) singular: the SVD's pseudo-inverse decides
            # (JJᵀ)⁻¹ by its adjugate (symmetric positive definite, well conditioned here).
            inv[0, 0] = (JJ[1, 1] * JJ[2, 2] - JJ[1, 2] * JJ[2, 1]) / det
            inv[0, 1] = (JJ[0, 2] * JJ[2, 1] - JJ[0, 1] * JJ[2, 2]) / det
            inv[0, 2] = (JJ[0, 1] * JJ[1, 2] - JJ[0, 2] * JJ[1, 1]) / det
            inv[1, 1] = (JJ[0, 0] * JJ[2, 2] - JJ[0, 2] * JJ[2, 0]) / det
            inv[1, 2] = (JJ[0, 2] * JJ[1, 0] - JJ[0, 0] * JJ[1, 2]) / det
            inv[2, 2] = (JJ[0, 0] * JJ[1, 1] - JJ[0, 1] * JJ[1, 0]) / det
            inv[1, 0], inv[2, 0], inv[2, 1] = inv[0, 1], inv[0, 2], inv[1, 2]
            for i in range(3):
                r[i] = centers[f, i] - targets[f, i]
            for j in range(n):
                d[j] = q[s + j] - q_ref[s + j]
            for i in range(3):
                acc = 0.0
                for j in range(n):
                    acc += Jr[i, j] * d[j]
                Jd[i] = acc
            for i in range(3):
                y[i] = inv[i, 0] * r[0] + inv[i, 1] * r[1] + inv[i, 2] * r[2]  # (JJᵀ)⁻¹ r
                w[i] = inv[i, 0] * Jd[0] + inv[i, 1] * Jd[1] + inv[i, 2] * Jd[2]  # (JJᵀ)⁻¹ J d
            pull = 0.0
            for j in range(n):  # J⁺r = Jᵀy, J⁺J d = Jᵀw
                least = 0.0
                back = 0.0
                for i in range(3):
                    least += Jr[i, j] * y[i]
                    back += Jr[i, j] * w[i]
                null = d[j] - back
                steps[s + j] = least + null
                pull += null * null
            err[f] = max(err[f], 0.1 * np.sqrt(pull))
        worst = 0.0
        for f in range(nf):
            worst = max(worst, err[f])
        if worst <= tol:
            break
        q_new = q.copy()
        for f in range(nf):
            if not err[f] > tol:
                continue
            n, s = n_counts[f], starts[f]
            if n == 3:
                _finger_jacobian(J_center, C, f, counts[f], 3, Jc)
                det = (Jc[0, 0] * (Jc[1, 1] * Jc[2, 2] - Jc[1, 2] * Jc[2, 1])
                       - Jc[0, 1] * (Jc[1, 0] * Jc[2, 2] - Jc[1, 2] * Jc[2, 0])
                       + Jc[0, 2] * (Jc[1, 0] * Jc[2, 1] - Jc[1, 1] * Jc[2, 0]))
                hadamard = 1.0  # |det| ≤ the product of the columns' lengths
                for j in range(3):
                    hadamard *= np.sqrt(Jc[0, j] ** 2 + Jc[1, j] ** 2 + Jc[2, j] ** 2)
                if not abs(det) > 1e-12 * hadamard or not np.isfinite(det):
                    return q, err, False  # (nearly) singular, a straight finger: NumPy's lstsq decides
                step = np.linalg.solve(Jc, centers[f] - targets[f])
                for j in range(3):
                    steps[s + j] = step[j]
            biggest = 1e-300
            for j in range(n):
                biggest = max(biggest, abs(steps[s + j]))
            scale = min(1.0, 0.3 / biggest)
            for j in range(n):
                q_new[s + j] = q[s + j] - steps[s + j] * scale
        if not np.all(np.isfinite(q_new)):
            break  # as the NumPy iteration: stop, err from the last evaluation
        q = q_new
    return q, err, True


@kernel
def _square_ik_derivative(J, dt):
    """dq (3·nf, m) with J_f dq_f = dt_f for every finger: J (nf, 3, 3) the centres' Jacobians
    in independent joints, dt (nf, 3, m) ∂targets/∂p (Gaussian elimination, partial
    pivoting; a singular J_f gives inf or nan, which the caller reports)."""
    nf, m = J.shape[0], dt.shape[2]
    dq = np.empty((3 * nf, m))
    A = np.empty((3, 3))
    B = np.empty((3, m))
    for f in range(nf):
        A[:, :] = J[f]
        B[:, :] = dt[f]
        for k in range(3):
            p = k
            for i in range(k + 1, 3):
                if abs(A[i, k]) > abs(A[p, k]):
                    p = i
            if p != k:
                for j in range(3):
                    A[k, j], A[p, j] = A[p, j], A[k, j]
                for c in range(m):
                    B[k, c], B[p, c] = B[p, c], B[k, c]
            for i in range(k + 1, 3):
                factor = A[i, k] / A[k, k]
                for j in range(k, 3):
                    A[i, j] -= factor * A[k, j]
                for c in range(m):
                    B[i, c] -= factor * B[k, c]
        for c in range(m):
            for i in range(2, -1, -1):
                acc = B[i, c]
                for j in range(i + 1, 3):
                    acc -= A[i, j] * dq[3 * f + j, c]
                dq[3 * f + i, c] = acc / A[i, i]
    return dq


class FingerChains:
    """The used fingers' chains as arrays for ``_forward``; ``theta(q)`` maps the independent
    joints q to the padded plant joint angles (couplings and offsets applied)."""

    def __init__(self, fixed_R, fixed_p, axes, counts, p_DC, couplings, offsets, slices):
        self.fixed_R, self.fixed_p, self.axes = fixed_R, fixed_p, axes
        self.counts, self.p_DC = counts, p_DC
        nf, J = axes.shape[:2]
        n = slices[-1].stop
        self._A = np.zeros((nf * J, n))  # θ (padded, flat) = A q + b
        self._b = np.zeros(nf * J)
        for f, (C, c, s) in enumerate(zip(couplings, offsets, slices, strict=True)):
            m = C.shape[0]
            self._A[f * J : f * J + m, s] = C
            self._b[f * J : f * J + m] = c
        self._shape = (nf, J)
        self._zero = np.zeros((nf, 3))
        n_max = max(C.shape[1] for C in couplings)
        self.couplings = np.zeros((nf, J, n_max))  # padded, for _jacobian_derivative
        for f, C in enumerate(couplings):
            self.couplings[f, : C.shape[0], : C.shape[1]] = C
        self.n_counts = np.array([C.shape[1] for C in couplings], dtype=np.int64)
        self.starts = np.array([s.start for s in slices], dtype=np.int64)
        self.square = bool(np.all(self.n_counts == 3))

    def newton_ik(self, targets: np.ndarray, q: np.ndarray, tol: float, max_iterations: int,
                  q_ref: np.ndarray):
        """(q, remaining distances) of ``_newton_ik`` (redundant fingers pulled to ``q_ref``,
        4 × ``max_iterations`` when there are any, as HandKinematics' NumPy Newton), or None
        when a Jacobian was singular or nearly so (then the NumPy Newton)."""
        iterations = int(max_iterations) if self.square else 4 * int(max_iterations)
        q, err, ok = _newton_ik(self.fixed_R, self.fixed_p, self.axes, self.counts, self.p_DC, self._A,
                                self._b, self.couplings, self.n_counts, self.starts,
                                np.asarray(q_ref, dtype=float), np.ascontiguousarray(targets, dtype=float),
                                np.asarray(q, dtype=float), float(tol), iterations)
        return (q, err) if ok else None

    def ik_derivative(self, J_center: list, dt: np.ndarray) -> np.ndarray:
        """dq/dp (n, m) of ``kinematics.ik_derivative`` for fingers of 3 independent joints each
        (``square``): J_center[f] dq_f = dt[f] (``_square_ik_derivative``)."""
        return _square_ik_derivative(np.array(J_center, dtype=float), np.ascontiguousarray(dt, dtype=float))

    def jacobian_derivative(self, axes_H, J_point, radii, directions, dq, dd):
        """(dJ_f (3, n_f, m) per finger, d log M (m,)): ``_jacobian_derivative`` at the axes and
        point Jacobian columns (nf, J, 3) that ``forward`` gave."""
        dJ, dlogM = _jacobian_derivative(axes_H, J_point, self.counts, self.couplings, self.n_counts,
                                         self.starts, np.ascontiguousarray(radii, dtype=float),
                                         np.ascontiguousarray(directions, dtype=float),
                                         np.ascontiguousarray(dq, dtype=float),
                                         np.ascontiguousarray(dd, dtype=float))
        return [dJ[f, :, :n] for f, n in enumerate(self.n_counts)], dlogM

    def theta(self, q: np.ndarray) -> np.ndarray:
        return (self._A @ q + self._b).reshape(self._shape)

    def forward(self, q: np.ndarray, offsets: np.ndarray | None = None):
        """(R_HD, centres, joint axes, centre Jacobian columns, point Jacobian columns), in H,
        at independent joints q, the points at ``offsets`` (nc, 3) from the centres (``_forward``)."""
        offsets = self._zero if offsets is None else np.ascontiguousarray(offsets, dtype=float)
        return _forward(self.fixed_R, self.fixed_p, self.axes, self.counts, self.theta(q), self.p_DC, offsets)

    @classmethod
    def of(cls, kinematics, seed: int = 0) -> FingerChains | None:
        """The chains of ``kinematics`` (a HandKinematics) read from its plant, or None when
        the closed form does not reproduce the plant (a joint that is not revolute, say)."""
        from pydrake.multibody.tree import RevoluteJoint

        plant, ctx, H = kinematics.plant, kinematics.plant.CreateDefaultContext(), kinematics.hand_frame
        fingers = kinematics.fingers
        J = max(len(f.joints) for f in fingers)
        nf = len(fingers)
        fixed_R = np.zeros((nf, J + 1, 3, 3))
        fixed_p = np.zeros((nf, J + 1, 3))
        axes = np.zeros((nf, J, 3))
        counts = np.zeros(nf, dtype=np.int64)
        p_DC = np.zeros((nf, 3))
        for f, finger in enumerate(fingers):
            joints = [plant.GetJointByName(name) for name in finger.joints]
            if not all(isinstance(joint, RevoluteJoint) for joint in joints):
                return None
            previous = H
            for k, joint in enumerate(joints):
                X = plant.CalcRelativeTransform(ctx, previous, joint.frame_on_parent())
                fixed_R[f, k], fixed_p[f, k] = X.rotation().matrix(), X.translation()
                axes[f, k] = joint.revolute_axis()
                previous = joint.frame_on_child()
            D = plant.GetBodyByName(finger.tip_link).body_frame()
            X = plant.CalcRelativeTransform(ctx, previous, D)
            fixed_R[f, len(joints)], fixed_p[f, len(joints)] = X.rotation().matrix(), X.translation()
            counts[f] = len(joints)
            tip = plant.GetFrameByName(finger.tip_frame)
            p_DC[f] = plant.CalcRelativeTransform(ctx, D, tip).translation()
        chains = cls(fixed_R, fixed_p, axes, counts, p_DC, [f.coupling for f in fingers],
                     [f.offset for f in fingers], kinematics.slices)
        return chains if chains.matches(kinematics, seed) else None

    def matches(self, kinematics, seed: int = 0, samples: int = 3, tol: float = 1e-12) -> bool:
        """Whether the closed form gives the plant's distal rotations, sphere centres and
        centre Jacobians at random joint angles within the limits."""
        from pydrake.multibody.tree import JacobianWrtVariable

        plant, ctx, H = kinematics.plant, kinematics.plant.CreateDefaultContext(), kinematics.hand_frame
        rng = np.random.default_rng(seed)
        for _ in range(samples):
            q = rng.uniform(kinematics.lower, kinematics.upper)
            plant.SetPositions(ctx, kinematics.plant_positions(q))
            R_HD, centers, _, J_center, _ = self.forward(q)
            for f, finger in enumerate(kinematics.fingers):
                R = plant.GetBodyByName(finger.tip_link).body_frame().CalcPose(ctx, H).rotation().matrix()
                tip = plant.GetFrameByName(finger.tip_frame)
                c = tip.CalcPose(ctx, H).translation()
                J = plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kQDot, tip, np.zeros(3),
                                                            H, H)[:, kinematics.plant_index[f]]
                errors = (R - R_HD[f], c - centers[f], J - J_center[f, : J.shape[1]].T)
                if max(np.abs(e).max() for e in errors) > tol:
                    return False
        return True
