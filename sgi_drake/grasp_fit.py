"""Putting a hand on an object: the joints and the object's pose with every fingertip on the
surface and its pad facing it (the fit of ``init``'s search, issue #21).

The unknowns are x = (q, δ, p_HO): the independent joints, a rotation of the object in the hand
frame H (R_HO ← exp([δ]×) R_HO) and its position. At a fingertip centre c (H) the surface's
closest point x_O and the inward unit direction n from c to it (O; the surface normal there on
a smooth surface) give the fingertip's gap sd(c) − r and the pad's misalignment m = n̂_pad − n.

Each iteration solves one convex QP in dx, the model linearised at x (Clarabel):

    min  ½‖A_m dx + m‖² + ½‖W_opp (A_o dx + Σn)‖² + ½ μ‖dx / s‖² + ρ (1ᵀσ_g + 1ᵀσ_d)
    s.t. g + J_g dx = σ_g⁺ − σ_g⁻          every fingertip on the surface,
         d + J_d dx + σ_d ≥ d_min           each pad's cone (its cosine, in CONE_LENGTH units),
                                            each contact off edges and creases (n within 4° of
                                            the surface's normal there, m: a flat face's, which
                                            turns with the object only; and on a mesh
                                            EDGE_MARGIN from its crease edges, the contact
                                            sliding in its facet's plane),
                                            fingertips apart, palm points and finger links off
                                            the object, the hand's parts apart (SceneGraph),
         joint bounds, a trust region, σ ≥ 0,

an exact-penalty (ρ) SQP: the gaps and spacings are constraints, the pads' alignment and
opposition (Σn = 0: pads facing each other) the objective. The step is kept when it lowers
the merit ½‖m‖² + ½‖W_opp Σn‖² + ρ(Σ|g| + Σ shortfall); otherwise the trust region shrinks.

Derivatives: the hand's are closed form (``HandKinematics``); a signed distance moves with its
outward direction; a point of the object (and so its closest point) with [p − p_HO]× δ and −p;
the inward direction n moves with the surface's shape operator ∂n/∂c, which is taken by
central differences of ``surface.closest`` (``CURVATURE_STEP``): the only difference quotient,
of a geometric field, 6 surface queries per fingertip and iteration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .grasp import skew
from .hands.kinematics import point_hessian

ITERATIONS = 25  # QPs per fit, at most
PENALTY = 1.0e4  # ρ [1/m]: a gap or spacing shortfall of 1 mm costs what ~4.5 rad of misalignment does
OPPOSITION_WEIGHT = 2.0  # W_opp: the pads' inward directions summing to zero
DAMPING = 1.0e-3  # μ: the step's damping in units of its scale s
STEP_SCALE = (0.3, 1.0, 0.02)  # s: joints [rad], rotation [rad], translation [m]
CURVATURE_STEP = 1.0e-5  # m: central differences of the surface's inward direction
LINK_MARGIN = 5.0e-4  # m: what the fit keeps beyond the links' proxy radii
# The fit keeps each fingertip's direction to its contact within this of the surface's normal
# there (the search's CREASE_ANGLE, 5°, less a margin): contacts off the edges of flat faces.
CREASE_COS = float(np.cos(np.radians(4.0)))
CONE_LENGTH = 0.01  # m: a pad-cone row's cosine shortfall in metres (1 = 1 cm of spacing)
# The fit keeps each contact this far from a mesh's crease edges (``crease_distances``): the
# crease rows alone let a contact end on a face's border, where init refuses it (its chart
# rebuilt 0.1 mm on is the next face's).
EDGE_MARGIN = 3.0e-4  # m
NEAR = 0.006  # m: spacing rows of points farther off the surface than their target + this are idle
MIN_TRUST = 1.0e-4  # the fit stops when the trust region shrinks below this (in units of s)
STALL = 1.0e-3  # the fit stops when three kept steps in a row lower the merit by less than this fraction
CONVERGED_GAP = 1.0e-7  # m: … and the gaps are closed
NULL_WEIGHT = 100.0  # per rad: a redundant finger's distance from its IK's solution, as misalignment


def link_proxy_weights(points: int) -> np.ndarray:
    """W (2(m − 1), m): W @ chain[1:] are a finger's proxy points, for its chain (link origins
    palm → tip, then the fingertip centre) of m + 1 points: the origins past the first with
    the midpoints between them, interleaved, then the midpoint of the distal link. A proxy's
    Jacobian is W's row times the chain points' Jacobians (each proxy is fixed in one link)."""
    inner = points - 1
    W = np.zeros((2 * inner, points))
    for k in range(inner):
        W[2 * k, k] = 1.0
        if k + 1 < inner:
            W[2 * k + 1, [k, k + 1]] = 0.5
    W[-1, [-2, -1]] = 0.5
    return W


def link_proxies(chain: np.ndarray) -> np.ndarray:
    """A finger's proxy points (``link_proxy_weights``) from its chain (m + 1, 3)."""
    return link_proxy_weights(len(chain) - 1) @ chain[1:]


class Degenerate(ArithmeticError):
    """A fit met a point where its terms or their derivatives are not finite (a rejected draw)."""


@dataclass
class Fit:
    """A fit's outcome: joints q, the object pose (R_HO, p_HO), the contacts (nc, 3) in O, the
    inward unit directions (nc, 3) in O from each fingertip centre to its contact and the
    surface's inward normals there (the same unless on an edge or a crease), the fingertips'
    gaps [m], the pads' angles to those directions [rad], its iterations."""

    q: np.ndarray
    R_HO: np.ndarray
    p_HO: np.ndarray
    points_O: np.ndarray
    normals_O: np.ndarray
    surface_normals_O: np.ndarray
    gaps: np.ndarray
    pad_angles: np.ndarray
    iterations: int


@dataclass
class _Model:
    """The fit's terms and their Jacobians in x at one point."""

    merit: float
    gaps: np.ndarray
    J_gap: np.ndarray
    misalign: np.ndarray  # (3nc + 3 + …,) the pads' misalignments, W_opp Σn, the redundant fingers' null rows
    J_misalign: np.ndarray
    spacing: np.ndarray  # d − d_min (≥ 0 wanted)
    J_spacing: np.ndarray
    points_O: np.ndarray
    normals_O: np.ndarray
    surface_normals_O: np.ndarray
    pads: np.ndarray


def _inward_from(c_O, x, n_in) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """``ContactFit._inward`` of c_O from the surface's closest point x and inward normal there."""
    offset = c_O - x
    norm = float(np.linalg.norm(offset))
    sd = norm if offset @ n_in <= 0 else -norm
    return x, sd, (n_in if norm < 1e-12 else -offset / sd), n_in


class ContactFit:
    """The fit for one hand (``HandKinematics`` ``kin``), surface and search bounds: ``q_lower``,
    ``q_upper`` the joints' bounds; ``palm_points`` (k, 3) in H; ``link_clearance`` (one per
    finger-link proxy point, ``link_proxies`` order) [m]; ``tips_needed`` [m] per fingertip pair
    (``tip_pairs``); ``clearance`` [m] what the palm points keep from the surface; ``pad_angles``
    [rad] per finger, the largest angle a contact may make with its pad's normal;
    ``hand_spacing(q)``, if given, the hand's ``hand_rows`` part-to-part distances [m] and their
    gradients (rows, n) in q, kept ≥ ``clearance`` (SceneGraph: fingers and palm apart)."""

    def __init__(self, kin, surface, q_lower, q_upper, palm_points, link_clearance, tip_pairs, tips_needed,
                 clearance: float, pad_angles, hand_spacing=None, hand_rows: int = 0):
        from pydrake.solvers import ClarabelSolver, MathematicalProgram

        self.kin, self.surface = kin, surface
        self.q_lower, self.q_upper = np.asarray(q_lower, float), np.asarray(q_upper, float)
        self.palm_points = np.asarray(palm_points, float).reshape(-1, 3)
        self.link_target = np.asarray(link_clearance, float) + LINK_MARGIN
        self.tip_pairs, self.tips_needed = tip_pairs, np.asarray(tips_needed, float)
        self.clearance = clearance
        self.nc, self.n = len(kin.fingers), kin.num_joints
        self.N = self.n + 6
        self.scale = np.concatenate([np.full(self.n, STEP_SCALE[0]), np.full(3, STEP_SCALE[1]),
                                     np.full(3, STEP_SCALE[2])])
        self.link_frames = [[kin.plant.GetFrameByName(name) for name in f.links[1:]] for f in kin.fingers]
        self.proxy_weights = [link_proxy_weights(len(frames) + 1) for frames in self.link_frames]
        self.cone_cos = np.cos(np.asarray(pad_angles, float))
        self.hand_spacing, self.hand_rows = hand_spacing, hand_rows if hand_spacing else 0
        self._creases = getattr(surface, "crease_distances", None)  # a mesh's
        m = (3 * self.nc + len(self.tips_needed) + len(self.palm_points) + len(self.link_target)
             + self.hand_rows)
        prog = self.prog = MathematicalProgram()
        dx = self.dx = prog.NewContinuousVariables(self.N, "dx")
        gp, gm = prog.NewContinuousVariables(self.nc, "gp"), prog.NewContinuousVariables(self.nc, "gm")
        sd = prog.NewContinuousVariables(m, "sd")
        slacks = np.concatenate([gp, gm, sd])
        prog.AddBoundingBoxConstraint(0.0, np.inf, slacks)
        prog.AddLinearCost(np.full(len(slacks), PENALTY), 0.0, slacks)
        self._cost = prog.AddQuadraticCost(np.eye(self.N), np.zeros(self.N), dx, is_convex=True)
        eye = np.eye(self.nc)
        self._gap_A = np.hstack([np.zeros((self.nc, self.N)), -eye, eye])
        self._gaps = prog.AddLinearEqualityConstraint(self._gap_A, np.zeros(self.nc),
                                                      np.concatenate([dx, gp, gm]))
        self._space_A = np.hstack([np.zeros((m, self.N)), np.eye(m)])
        self._spaces = prog.AddLinearConstraint(self._space_A, np.full(m, -np.inf), np.full(m, np.inf),
                                                np.concatenate([dx, sd]))
        self._box = prog.AddBoundingBoxConstraint(np.full(self.N, -1.0), np.full(self.N, 1.0), dx)
        self.solver = ClarabelSolver()

    # --- the surface near a point ----------------------------------------------------------
    def _inward(self, c_O) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
        """The closest point x_O to c_O, the signed distance [m] (> 0 outside), the inward
        unit direction n_O (from c towards x outside; the outward normal's opposite inside) and
        the surface's inward normal at x (n_O's equal but on an edge or a crease)."""
        return _inward_from(c_O, *self.surface.closest(c_O))

    def _inward_and_shape(self, C_O) -> list:
        """(``_inward``, ∂n_O/∂c_O (3, 3) by central differences of ``_inward``) at each of the
        points C_O (n, 3), the surface asked about all 7n points at once where it can
        (``closest_many``: the same answers)."""
        steps = CURVATURE_STEP * np.eye(3)
        P = np.concatenate([np.vstack([c, c + steps, c - steps]) for c in C_O])  # (7n, 3)
        closest_many = getattr(self.surface, "closest_many", None)
        found = closest_many(P) if closest_many is not None else [self.surface.closest(p) for p in P]
        inward = [_inward_from(p, x, n_in) for p, (x, n_in) in zip(P, found, strict=True)]
        out = []
        for i in range(len(C_O)):
            at = inward[7 * i : 7 * i + 7]
            D = np.empty((3, 3))
            for k in range(3):
                D[:, k] = (at[1 + k][2] - at[4 + k][2]) / (2 * CURVATURE_STEP)
            out.append((at[0], D))
        return out

    def _distance_row(self, p_H, R_HO, p_HO, J_q=None, cols=None) -> tuple[float, np.ndarray]:
        """A point's signed distance from the surface and its gradient in x (the point fixed in
        H, or moving with the joints ``cols`` by ``J_q`` (3, len(cols)))."""
        _, sd, n_O, _ = self._inward((p_H - p_HO) @ R_HO)
        return sd, self._distance_gradient(p_H, R_HO @ n_O, p_HO, J_q, cols)

    def _distance_gradient(self, p_H, n_H, p_HO, J_q=None, cols=None) -> np.ndarray:
        """The gradient in x of the signed distance of a point p_H whose inward direction is
        n_H (H): the outward one −n_H times the point's motion."""
        row = np.zeros(self.N)
        if J_q is not None:
            row[cols] = -n_H @ J_q
        row[self.n:self.n + 3] = -n_H @ skew(p_H - p_HO)
        row[self.n + 3:] = n_H
        return row

    # --- the model at x --------------------------------------------------------------------
    def _model(self, q, R_HO, p_HO) -> _Model:
        kin, n, nc = self.kin, self.n, self.nc
        jac = kin.jacobians(q)  # sets q
        ctx, H = kin.context, kin.hand_frame
        gaps, J_gap = np.empty(nc), np.zeros((nc, self.N))
        mis, J_mis = np.zeros(3 * nc + 3), np.zeros((3 * nc + 3, self.N))
        points, normals, pads = np.empty((nc, 3)), np.empty((nc, 3)), np.empty((nc, 3))
        surface_normals = np.empty((nc, 3))
        cone, J_cone = np.empty(nc), np.zeros((nc, self.N))
        crease, J_crease = np.empty(nc), np.zeros((nc, self.N))
        surface_at = self._inward_and_shape([(c - p_HO) @ R_HO for c in jac.centers])
        for f, s in enumerate(kin.slices):
            c = jac.centers[f]
            R_HD = kin.distal_frames[f].CalcPose(ctx, H).rotation().matrix()
            pads[f] = R_HD @ kin.fingers[f].pad_normal
            (x, sd, n_O, surface_normals[f]), D_O = surface_at[f]
            points[f], normals[f] = x, n_O
            n_H = R_HO @ n_O
            gaps[f] = sd - kin.radius[f]
            J_gap[f] = self._distance_gradient(c, n_H, p_HO, jac.J_center[f], s)
            D_H = R_HO @ D_O @ R_HO.T  # ∂n_H/∂c_H, the object fixed
            J_n = np.zeros((3, self.N))
            J_n[:, s] = D_H @ jac.J_center[f]
            J_n[:, n:n + 3] = -skew(n_H) + D_H @ skew(c - p_HO)
            J_n[:, n + 3:] = -D_H
            rows = slice(3 * f, 3 * f + 3)
            J_pad = -skew(pads[f]) @ jac.axes[f] @ jac.couplings[f]  # ∂n̂_pad/∂q
            mis[rows] = pads[f] - n_H
            J_mis[rows] = -J_n
            J_mis[rows, s] += J_pad
            cone[f] = CONE_LENGTH * (pads[f] @ n_H - self.cone_cos[f])
            J_cone[f] = CONE_LENGTH * (pads[f] @ J_n)
            J_cone[f, s] += CONE_LENGTH * (n_H @ J_pad)
            # Off edges and creases: n along the surface normal m there (m fixed in O, as on a
            # flat facet: it turns with the object only).
            m_H = R_HO @ surface_normals[f]
            crease[f] = CONE_LENGTH * (m_H @ n_H - CREASE_COS)
            J_crease[f] = CONE_LENGTH * (m_H @ J_n)
            J_crease[f, n:n + 3] += CONE_LENGTH * np.cross(m_H, n_H)
            mis[3 * nc:] += OPPOSITION_WEIGHT * n_H
            J_mis[3 * nc:] += OPPOSITION_WEIGHT * J_n
        null, J_null = self._null_rows(q, jac)
        mis, J_mis = np.concatenate([mis, null]), np.vstack([J_mis, J_null])
        edge, J_edge = self._edge_rows(points, surface_normals, R_HO, p_HO, jac)
        spacing, J_spacing = self._spacings(q, R_HO, p_HO, jac)
        spacing = np.concatenate([cone, crease, edge, spacing])
        J_spacing = np.vstack([J_cone, J_crease, J_edge, J_spacing])
        merit = (0.5 * mis @ mis + PENALTY * (np.abs(gaps).sum() + np.maximum(0.0, -spacing).sum()))
        if not all(np.isfinite(a).all() for a in (merit, J_gap, J_mis, J_spacing)):
            raise Degenerate("the fit's terms are not finite there")
        return _Model(float(merit), gaps, J_gap, mis, J_mis, spacing, J_spacing, points, normals,
                      surface_normals, pads)

    def _null_rows(self, q, jac) -> tuple[np.ndarray, np.ndarray]:
        """A redundant finger's distance from its IK's stated problem (``HandKinematics``: the
        solution nearest its ``ik_start`` q_ref), r = NULL_WEIGHT·N(q_f − q_ref) with N = I − J⁺J
        (J the centre's Jacobian in the finger's joints), and its Jacobian in q_f:
        ∂r/∂q_k = NULL_WEIGHT·(N e_k − ∂P/∂q_k (q_f − q_ref)), P = J⁺J, ∂P = N ∂Jᵀ J⁺ᵀ + J⁺ ∂J N.
        Without it the fit leaves the finger anywhere along its null space, and the exact IK
        that follows (and that SGI uses) moves it to the stated solution, often past a joint's
        margin (the Shadow hand's thumb: 167 rejections in 8 rounds)."""
        kin = self.kin
        rows, J = [], []
        for f, s in enumerate(kin.slices):
            J_c = jac.J_center[f]
            n_f = J_c.shape[1]
            if n_f <= 3:
                continue
            C = jac.couplings[f]
            pinv = np.linalg.pinv(J_c)
            null = np.eye(n_f) - pinv @ J_c
            offset = q[s] - kin.ik_start[s]
            hessian = point_hessian(jac.axes[f], jac.J_center_plant[f])  # ∂J_plant[:, k]/∂θ_j
            block = np.zeros((n_f, self.N))
            for k in range(n_f):
                dJ = np.einsum("xmj,j->xm", hessian, C[:, k]) @ C  # ∂J_c/∂q_k (3, n_f)
                dP = null @ dJ.T @ pinv.T + pinv @ dJ @ null
                block[:, s.start + k] = NULL_WEIGHT * (null[:, k] - dP @ offset)
            rows.append(NULL_WEIGHT * null @ offset)
            J.append(block)
        if not rows:
            return np.zeros(0), np.zeros((0, self.N))
        return np.concatenate(rows), np.vstack(J)

    def _edge_rows(self, points_O, normals_O, R_HO, p_HO, jac) -> tuple[np.ndarray, np.ndarray]:
        """Each contact's distance from the mesh's nearest crease edge less EDGE_MARGIN (idle,
        NEAR and no gradient, farther off or on a surface without creases) and its gradient in
        x: the contact slides in its facet's plane (normal m) as the fingertip centre moves
        relative to the object, v_H = J_c dq + [c − p_HO]× δ − dp."""
        nc, n = self.nc, self.n
        rows, J = np.full(nc, NEAR), np.zeros((nc, self.N))
        if self._creases is None:
            return rows, J
        d, u_O = self._creases(points_O, EDGE_MARGIN + NEAR, normals_O)
        for f, s in enumerate(self.kin.slices):
            if d[f] - EDGE_MARGIN >= NEAR:
                continue
            m = normals_O[f]
            u_H = R_HO @ (u_O[f] - (u_O[f] @ m) * m)
            rows[f] = d[f] - EDGE_MARGIN
            J[f, s] = u_H @ jac.J_center[f]
            J[f, n:n + 3] = u_H @ skew(jac.centers[f] - p_HO)
            J[f, n + 3:] = -u_H
        return rows, J

    def _spacings(self, q, R_HO, p_HO, jac) -> tuple[np.ndarray, np.ndarray]:
        """d − d_min for each fingertip pair, palm point and finger-link proxy (idle rows,
        far from their targets, read NEAR with no gradient), then each pair of the hand's parts
        (``hand_spacing``), and their gradients in x."""
        from pydrake.multibody.tree import JacobianWrtVariable

        kin = self.kin
        rows, J = [], []
        pairs = self.tip_pairs
        for k, (i, j) in enumerate(zip(*pairs, strict=True)):
            apart = jac.centers[i] - jac.centers[j]
            d = float(np.linalg.norm(apart))
            row = np.zeros(self.N)
            if d - self.tips_needed[k] < NEAR:
                u = apart / d
                row[kin.slices[i]] = u @ jac.J_center[i]
                row[kin.slices[j]] = -u @ jac.J_center[j]
            rows.append(min(d - self.tips_needed[k], NEAR))
            J.append(row)
        if len(self.palm_points):
            rough = self.surface.rough_distances((self.palm_points - p_HO) @ R_HO)
            for p_H, d in zip(self.palm_points, rough, strict=True):
                if d - self.clearance < NEAR:
                    sd, row = self._distance_row(p_H, R_HO, p_HO)
                    rows.append(sd - self.clearance)
                    J.append(row)
                else:
                    rows.append(NEAR)
                    J.append(np.zeros(self.N))
        plant, ctx, H = kin.plant, kin.context, kin.hand_frame
        k = 0
        fingers = zip(self.link_frames, self.proxy_weights, kin.slices, strict=True)
        for f, (frames, W, s) in enumerate(fingers):
            chain = np.array([fr.CalcPose(ctx, H).translation() for fr in frames] + [jac.centers[f]])
            proxies = W @ chain
            rough = self.surface.rough_distances((proxies - p_HO) @ R_HO)
            J_chain = None  # (points, 3, n_f), computed once a proxy is near
            for weights, p_H, d in zip(W, proxies, rough, strict=True):
                target = self.link_target[k]
                k += 1
                if d - target >= NEAR:
                    rows.append(NEAR)
                    J.append(np.zeros(self.N))
                    continue
                if J_chain is None:
                    J_chain = np.array([plant.CalcJacobianTranslationalVelocity(
                        ctx, JacobianWrtVariable.kQDot, fr, np.zeros(3), H, H)[:, kin.plant_index[f]]
                        @ kin.couplings[f] for fr in frames] + [jac.J_center[f]])
                sd, row = self._distance_row(p_H, R_HO, p_HO, np.tensordot(weights, J_chain, axes=1), s)
                rows.append(sd - target)
                J.append(row)
        if self.hand_spacing is not None:
            distance, gradient = self.hand_spacing(q)
            rows.extend(distance - self.clearance)
            J.extend(np.hstack([gradient, np.zeros((len(distance), 6))]))
        return np.array(rows), np.array(J)

    # --- the iteration ---------------------------------------------------------------------
    def _step(self, model: _Model, q, radius: float) -> np.ndarray | None:
        """The QP's step dx within ``radius`` times the step scale (None if Clarabel fails)."""
        N, A, scale = self.N, model.J_misalign, self.scale
        H = A.T @ A + DAMPING * np.diag(1 / scale ** 2)
        self._cost.evaluator().UpdateCoefficients(H, A.T @ model.misalign)
        self._gap_A[:, :N] = model.J_gap
        self._gaps.evaluator().UpdateCoefficients(self._gap_A, -model.gaps)
        self._space_A[:, :N] = model.J_spacing
        m = len(model.spacing)
        self._spaces.evaluator().UpdateCoefficients(self._space_A, -model.spacing, np.full(m, np.inf))
        lower, upper = -radius * scale, radius * scale
        lower[:self.n] = np.maximum(lower[:self.n], self.q_lower - q)
        upper[:self.n] = np.minimum(upper[:self.n], self.q_upper - q)
        self._box.evaluator().set_bounds(np.minimum(lower, 0.0), np.maximum(upper, 0.0))
        result = self.solver.Solve(self.prog)
        if not result.is_success():
            return None
        return result.GetSolution(self.dx)

    def fit(self, q, R_HO, p_HO) -> Fit:
        """The fit from joints q and the object pose X_HO = (R_HO, p_HO) (see the module)."""
        from scipy.spatial.transform import Rotation

        q = np.clip(np.asarray(q, float), self.q_lower, self.q_upper)
        model = self._model(q, R_HO, p_HO)
        radius, stalls, iterations = 1.0, 0, 0
        while iterations < ITERATIONS and radius >= MIN_TRUST:
            iterations += 1
            dx = self._step(model, q, radius)
            if dx is None:
                break
            q_new = np.clip(q + dx[:self.n], self.q_lower, self.q_upper)
            R_new = Rotation.from_rotvec(dx[self.n:self.n + 3]).as_matrix() @ R_HO
            p_new = p_HO + dx[self.n + 3:]
            trial = self._model(q_new, R_new, p_new)
            if trial.merit >= model.merit:
                radius *= 0.3
                continue
            stalls = stalls + 1 if trial.merit > (1 - STALL) * model.merit else 0
            q, R_HO, p_HO, model = q_new, R_new, p_new, trial
            radius = min(2 * radius, 1.0)
            if stalls >= 3 and np.abs(model.gaps).max() < CONVERGED_GAP:
                break
        cos = np.einsum("fi,fi->f", model.normals_O @ R_HO.T, model.pads)
        return Fit(q, R_HO, p_HO, model.points_O, model.normals_O, model.surface_normals_O, model.gaps,
                   np.arccos(np.clip(cos, -1.0, 1.0)), iterations)
