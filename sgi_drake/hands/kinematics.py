"""Hand kinematics in the hand frame H for any hand description: fingertip-sphere IK
q = T(targets), the hand Jacobian J, manipulability M (eq. 4), joint-limit measure Q (eq. 5)
and their derivatives.

q is the used fingers' independent joints, finger by finger in the hand's order; a finger's
plant joints are C·q_f + c (its couplings). A finger with 3 independent joints has a square
3×3 contact Jacobian and IK is Newton's method on it. A redundant finger (n > 3) reaches its
target by the stated problem

    q_f = argmin ½‖q − q_ref‖²  subject to  tip(q) = t,   q_ref the finger's ``ik_start``,

whose optimality conditions q − q_ref = Jᵀν, tip(q) = t define q_f = T(t) and, differentiated,
dq_f/dt (``redundant_ik_derivative``). Joints are revolute.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .. import blas  # noqa: F401  (one BLAS thread: the systems are small)
from ..grasp import cross

REACH_MARGIN = 0.015  # m: the links' half thickness and more, in HandKinematics.reach


class IkError(RuntimeError):
    """A fingertip cannot reach its target: names the finger and the remaining distance."""

    def __init__(self, finger: str, distance: float, detail: str = ""):
        self.finger = finger
        self.distance = distance
        super().__init__(
            f"{finger}: fingertip cannot reach its contact point "
            f"(remaining distance {distance * 1000:.3f} mm){detail}"
        )


@dataclass
class FingerJacobians:
    """At a configuration, per used finger f (lists indexed by f, H frame):

    ``centers`` (nc, 3) fingertip-sphere centres; ``J_center[f]`` (3, n_f) their Jacobians
    w.r.t. the finger's independent joints; ``axes[f]`` (3, m_f) the plant joint axes a_k;
    ``J_point[f]`` (3, m_f) the plant-joint Jacobian columns a_k × (P − o_k) of the contact
    point P (sphere centre + r·d); ``couplings[f]`` (m_f, n_f) the finger's C;
    ``J_center_plant[f]`` (3, m_f) the centre's Jacobian in plant joints (J_center = it·C).
    """

    centers: np.ndarray
    J_center: list
    axes: list
    J_point: list
    couplings: list
    J_center_plant: list
    padded: tuple | None = None  # the chains' (axes, J_point) (nf, J, 3), when they answered

    @cached_property
    def J_contact(self) -> list:
        """Per finger (3, n_f): contact-point Jacobians in independent joints (J_point·C;
        computed once: evaluation, sensitivities and torques all read it)."""
        return [J @ C for J, C in zip(self.J_point, self.couplings, strict=True)]


def _position_indices(plant, finger, instance=None) -> np.ndarray:
    def joint(name):
        return plant.GetJointByName(name, instance) if instance is not None else plant.GetJointByName(name)

    return np.array([joint(j).position_start() for j in finger.joints])


def finger_position_indices(plant, fingers, instance=None) -> list:
    """Per finger, the indices into the plant's positions of its plant joints (palm → tip)."""
    return [_position_indices(plant, f, instance) for f in fingers]


def resting_fingers(plant, hand, fingers, instance=None) -> tuple[list, list]:
    """(the fingers of ``hand`` not in ``fingers``, their plant position indices): the ``rest``
    argument of ``fill_positions`` / ``set_finger_positions``, which holds them at rest."""
    unused = [f for f in hand.fingers if f not in fingers]
    return unused, finger_position_indices(plant, unused, instance)


def fill_positions(positions: np.ndarray, q: np.ndarray, fingers, indices, rest=()) -> np.ndarray:
    """``positions`` (a plant's) with the independent joint angles q of ``fingers`` written in
    (couplings applied) and ``rest`` = (fingers, indices) at their rest posture."""
    start = 0
    for finger, idx in zip(fingers, indices, strict=True):
        n = finger.num_joints
        positions[idx] = finger.coupling @ np.asarray(q[start : start + n]) + finger.offset
        start += n
    for finger, idx in zip(*rest, strict=True) if rest else ():
        positions[idx] = finger.coupling @ finger.rest + finger.offset
    return positions


def set_finger_positions(plant, plant_context, q: np.ndarray, fingers, indices, rest=()) -> None:
    """Write the independent joint angles q of ``fingers`` (couplings applied) into
    ``plant_context``; ``rest`` = (fingers, indices) put at their rest posture."""
    positions = fill_positions(plant.GetPositions(plant_context), q, fingers, indices, rest)
    plant.SetPositions(plant_context, positions)


class HandKinematics:
    """The hand alone, palm welded: world = hand frame H. Float computations only.

    ``hand``: a ``Hand`` (default: the DLR/HIT Hand II); ``fingers``: the names of the fingers
    in use (default all); the others stay at their rest posture."""

    def __init__(self, hand=None, fingers=None):
        from pydrake.multibody.plant import MultibodyPlant

        from ..models import add_hand
        from .description import load_hand

        self.hand = hand if hand is not None else load_hand()
        self.fingers = self.hand.select(fingers)
        plant = MultibodyPlant(time_step=0.0)
        add_hand(plant, hand=self.hand)
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(self.hand.palm_frame))
        plant.Finalize()
        self.plant = plant
        self._context = plant.CreateDefaultContext()
        self.hand_frame = plant.GetFrameByName(self.hand.palm_frame)
        self.center_frames = [plant.GetFrameByName(f.tip_frame) for f in self.fingers]
        self.distal_frames = [plant.GetFrameByName(f.tip_link) for f in self.fingers]
        self.plant_index = finger_position_indices(plant, self.fingers)
        self.couplings = [f.coupling for f in self.fingers]
        sizes = [f.num_joints for f in self.fingers]
        self.slices = [slice(s - n, s) for n, s in zip(sizes, np.cumsum(sizes), strict=True)]
        self.num_joints = int(sum(sizes))
        self.lower = np.concatenate([f.lower for f in self.fingers])
        self.upper = np.concatenate([f.upper for f in self.fingers])
        self.effort = np.concatenate([f.effort for f in self.fingers])
        self.ik_start = np.concatenate([f.ik_start for f in self.fingers])
        self.radii = np.array([f.radius for f in self.fingers])
        self.radius = self.radii  # (nc,) the fingertip spheres [m]
        self.joint_names = [f"{f.name}.j{k}" for f in self.fingers for k in range(f.num_joints)]
        self.rest = resting_fingers(plant, self.hand, self.fingers)
        self._q_set = self._q_pending = None
        from .chains import FingerChains

        # The chains in closed form (checked against the plant), or None: then the plant answers.
        self.chains = FingerChains.of(self)

    # --- configurations -------------------------------------------------------------
    def plant_positions(self, q: np.ndarray) -> np.ndarray:
        """The plant's positions from the independent joint angles (unused fingers at rest)."""
        positions = np.zeros(self.plant.num_positions())
        return fill_positions(positions, q, self.fingers, self.plant_index, self.rest)

    def set(self, q: np.ndarray) -> None:
        """Put the plant's ``context`` at the independent joints q: written when ``context`` is
        next read (the compiled chains answer most questions without it)."""
        self._q_pending = np.array(q, dtype=float)

    @property
    def context(self):
        """The plant's context, at the q last ``set``."""
        q = self._q_pending
        if q is not None:
            if self._q_set is None or not np.array_equal(q, self._q_set):
                self.plant.SetPositions(self._context, self.plant_positions(q))
                self._q_set = q
            self._q_pending = None
        return self._context

    def centers(self, q: np.ndarray) -> np.ndarray:
        """(nc, 3) fingertip-sphere centres in H [m]."""
        self.set(q)
        return np.array([
            self.plant.CalcPointsPositions(self.context, frame, np.zeros(3), self.hand_frame)[:, 0]
            for frame in self.center_frames
        ])

    def center_jacobians(self, q: np.ndarray) -> tuple[np.ndarray, list]:
        """Sphere centres (nc, 3) and their Jacobians (3, n_f) per finger in H: what IK needs."""
        if self.chains is not None:
            self.set(q)  # callers may read the plant's context afterwards (the plant path sets it)
        return self._center_jacobians(q)

    def _center_jacobians(self, q: np.ndarray) -> tuple[np.ndarray, list]:
        """``center_jacobians`` without setting the plant's context when the chains answer."""
        if self.chains is not None:
            _, centers, _, J_plant, _ = self.chains.forward(np.asarray(q, dtype=float))
            return centers, [J_plant[f, : C.shape[0]].T @ C for f, C in enumerate(self.couplings)]
        from pydrake.multibody.tree import JacobianWrtVariable

        self.set(q)
        plant, ctx, H = self.plant, self.context, self.hand_frame
        centers = np.empty((len(self.fingers), 3))
        J = []
        for f, frame in enumerate(self.center_frames):
            centers[f] = plant.CalcPointsPositions(ctx, frame, np.zeros(3), H)[:, 0]
            J_all = plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kQDot, frame,
                                                            np.zeros(3), H, H)
            J.append(J_all[:, self.plant_index[f]] @ self.couplings[f])
        return centers, J

    def jacobians(self, q: np.ndarray, directions: np.ndarray | None = None) -> FingerJacobians:
        """Jacobians at q; ``directions`` (nc, 3), unit vectors in H from each sphere centre
        to its contact point (default: the centres themselves are the points)."""
        if self.chains is not None:
            return self._chain_jacobians(np.asarray(q, dtype=float), directions)
        from pydrake.multibody.tree import JacobianWrtVariable

        self.set(q)
        plant, ctx, H = self.plant, self.context, self.hand_frame
        centers, J_center, axes, J_point, J_plant = [], [], [], [], []
        for f, (center, distal) in enumerate(zip(self.center_frames, self.distal_frames, strict=True)):
            idx = self.plant_index[f]
            X_HD = distal.CalcPose(ctx, H)
            c = plant.CalcPointsPositions(ctx, center, np.zeros(3), H)[:, 0]
            offset = np.zeros(3) if directions is None else self.radii[f] * directions[f]
            p_DP = X_HD.inverse().multiply(c + offset)
            Js = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kQDot, distal, p_DP, H, H)
            Js = Js[:, idx]
            a = Js[:3]
            J_P = Js[3:]
            centers.append(c)
            axes.append(a)
            J_point.append(J_P)
            # Centre Jacobian: J_P minus the rotational lever of the offset, ω × offset.
            J_plant.append(J_P - cross(a.T, offset).T)
            J_center.append(J_plant[-1] @ self.couplings[f])
        return FingerJacobians(np.array(centers), J_center, axes, J_point, list(self.couplings), J_plant)

    def _chain_jacobians(self, q: np.ndarray, directions) -> FingerJacobians:
        """``jacobians`` from the closed-form chains: the same quantities, column k of a point
        P's Jacobian a_k × (P − o_k)."""
        self.set(q)  # as the plant path does: callers read the plant's context afterwards
        offsets = None if directions is None else self.radii[:, None] * directions
        _, centers, axes_H, J_center_all, J_point_all = self.chains.forward(q, offsets)
        axes, J_point, J_plant, J_center = [], [], [], []
        for f, C in enumerate(self.couplings):
            m = C.shape[0]
            axes.append(axes_H[f, :m].T)
            J_point.append(J_point_all[f, :m].T)
            J_plant.append(J_center_all[f, :m].T)
            J_center.append(J_plant[-1] @ C)
        return FingerJacobians(centers, J_center, axes, J_point, list(self.couplings), J_plant,
                               (axes_H, J_point_all))

    # --- inverse kinematics ---------------------------------------------------------
    def solve_ik(self, targets: np.ndarray, q0: np.ndarray, tol: float = 1e-13,
                 max_iterations: int = 40, fallback: bool = True) -> np.ndarray:
        """q = T(targets): independent joints putting each sphere centre on ``targets``
        (nc, 3) in H, by Newton on each finger from ``q0`` (redundant fingers: the module's
        stated problem).

        Falls back to Drake's InverseKinematics (SNOPT, joint limits) for a finger whose
        Newton iteration fails, then polishes by Newton. Raises ``IkError`` naming the
        finger when a target stays out of reach. Joint limits are not enforced by the
        Newton iteration: check them with ``limit_margin``.
        """
        q = np.array(q0, dtype=float)
        q, err = self.newton_ik(targets, q, tol, max_iterations)
        bad = [f for f in range(len(self.fingers)) if err[f] > 1e-9]
        if bad and fallback:
            q = self._drake_ik(targets, q, bad)
            q, err = self.newton_ik(targets, q, tol, max_iterations)
        for f, finger in enumerate(self.fingers):
            if not err[f] <= 1e-9:
                raise IkError(finger.name, float(err[f]))
        return q

    def newton_ik(self, targets: np.ndarray, q: np.ndarray, tol: float = 1e-13,
                  max_iterations: int = 40, compiled: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Newton on each finger from q; returns q and each finger's remaining distance
        (a redundant finger's counts its distance from optimality too, in m·rad⁻¹ units of
        its null-space residual times 0.1 m). Compiled (``FingerChains.newton_ik``) where the
        chains are, unless ``compiled=False``: the NumPy iteration below, its reference."""
        if self.chains is not None and compiled:
            done = self.chains.newton_ik(targets, q, tol, max_iterations, self.ik_start)
            if done is not None:
                self.set(done[0])  # the plant's context at the answer, as below
                return done
        q = q.copy()
        nc = len(self.fingers)
        err = np.full(nc, np.inf)
        redundant = [f for f, s in enumerate(self.slices) if s.stop - s.start > 3]
        max_iterations = max_iterations if not redundant else 4 * max_iterations
        for _ in range(max_iterations):
            centers, J_center = self._center_jacobians(q)
            residual = centers - targets
            err = np.linalg.norm(residual, axis=1)
            steps = [np.zeros(s.stop - s.start) for s in self.slices]
            for f in redundant:
                steps[f], stationarity = self._redundant_step(J_center[f], residual[f], q[self.slices[f]], f)
                err[f] = max(err[f], 0.1 * stationarity)
            if err.max() <= tol:
                break
            square = [f for f in range(nc) if err[f] > tol and f not in redundant]
            if square:  # one batched LAPACK call (numpy's per-call overhead dominates 3 × 3 solves)
                try:
                    stacked = np.array([J_center[f] for f in square])
                    solved = np.linalg.solve(stacked, residual[square, :, None])
                    for f, step in zip(square, solved[:, :, 0], strict=True):
                        steps[f] = step
                except np.linalg.LinAlgError:
                    for f in square:
                        try:
                            steps[f] = np.linalg.solve(J_center[f], residual[f])
                        except np.linalg.LinAlgError:
                            steps[f] = np.linalg.lstsq(J_center[f], residual[f], rcond=None)[0]
            # Limit the step: Newton far from a solution overshoots on these chains.
            q_new = q.copy()
            for f, s in enumerate(self.slices):
                if err[f] > tol:
                    scale = min(1.0, 0.3 / max(np.abs(steps[f]).max(), 1e-300))
                    q_new[s] = q[s] - steps[f] * scale
            if not np.all(np.isfinite(q_new)):
                break
            q = q_new
        else:
            err = np.linalg.norm(self.centers(q) - targets, axis=1)
        self.set(q)  # the plant's context at the answer, as before
        return q, err

    def _redundant_step(self, J, residual, q_f, f) -> tuple[np.ndarray, float]:
        """The step (to subtract) of a redundant finger toward its stated problem's solution:
        the least-norm correction of the tip plus the pull of the null space to q_ref, and the
        size of the stationarity residual (I − J⁺J)(q − q_ref) [rad]."""
        J_pinv = np.linalg.pinv(J)
        null = np.eye(J.shape[1]) - J_pinv @ J
        pull = null @ (q_f - self.ik_start[self.slices[f]])
        return J_pinv @ residual + pull, float(np.linalg.norm(pull))

    def _drake_ik(self, targets, q, fingers) -> np.ndarray:
        from pydrake.multibody.inverse_kinematics import InverseKinematics
        from pydrake.solvers import Solve

        ik = InverseKinematics(self.plant, with_joint_limits=True)
        for f in fingers:
            ik.AddPositionCost(self.hand_frame, targets[f], self.center_frames[f], np.zeros(3), np.eye(3))
        guess = self.plant_positions(np.clip(q, self.lower, self.upper))
        result = Solve(ik.prog(), guess)
        q_plant = result.GetSolution(ik.q())
        out = q.copy()
        for f in fingers:
            finger = self.fingers[f]
            rows = [finger.joints.index(j) for j in finger.independent]
            out[self.slices[f]] = q_plant[self.plant_index[f][rows]]
        return out

    def pad_angles(self, q: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Angle [rad] per finger between the contact direction d (H, centre → contact)
        and the finger's pad normal (in its tip link's frame). A contact is on the pad when
        this is at most the finger's ``pad_half_angle``."""
        self.set(q)
        angles = []
        for f, distal in enumerate(self.distal_frames):
            R_DH = distal.CalcPose(self.context, self.hand_frame).rotation().matrix().T
            angles.append(np.arccos(np.clip((R_DH @ directions[f]) @ self.fingers[f].pad_normal, -1, 1)))
        return np.array(angles)

    @property
    def pad_half_angles(self) -> np.ndarray:
        return np.array([f.pad_half_angle for f in self.fingers])

    def finger_chains(self, q: np.ndarray) -> list[np.ndarray]:
        """Per used finger, the points base → … → fingertip centre in H (for drawing): the
        origins of the links its joints move, then the sphere centre."""
        self.set(q)
        plant, ctx, H = self.plant, self.context, self.hand_frame
        chains = []
        for finger, center in zip(self.fingers, self.center_frames, strict=True):
            pts = [plant.GetFrameByName(n).CalcPose(ctx, H).translation() for n in finger.links]
            pts.append(center.CalcPose(ctx, H).translation())
            chains.append(np.array(pts))
        return chains

    def reach(self) -> tuple[float, float]:
        """(hand, finger) [m], bounds for SGI's motion bound (a point of the hand moves at most
        ‖Δp_xyz‖ + hand·Σ|Δrpy| + finger·Σ|Δq|): the description's ``reach``, or from the
        chains. There a plant joint's lever r_j is the length of the chain from its axis
        (the joint's frame) through the next joints to the fingertip centre, plus the
        fingertip's radius and REACH_MARGIN (the links' thickness); ``finger`` is the largest
        ``Σ_j |coupling_jk|·r_j`` of an independent joint k, ``hand`` the farthest lever end from
        the palm frame's origin (every finger, and the palm outline's corners)."""
        if self.hand.reach is not None:
            return self.hand.reach
        self.set((self.lower + self.upper) / 2)  # unused fingers at rest
        plant, ctx, H = self.plant, self.context, self.hand_frame
        finger = hand = 0.0
        for f in self.hand.fingers:
            chain = [plant.GetJointByName(j).frame_on_child().CalcPose(ctx, H).translation()
                     for j in f.joints]
            chain.append(plant.GetFrameByName(f.tip_frame).CalcPose(ctx, H).translation())
            segments = np.linalg.norm(np.diff(chain, axis=0), axis=1)
            levers = np.cumsum(segments[::-1])[::-1] + f.radius + REACH_MARGIN  # (m,) per plant joint
            finger = max(finger, float((np.abs(f.coupling).T @ levers).max()))
            hand = max(hand, float(np.linalg.norm(chain[0])) + float(levers[0]))
        if self.hand.palm_outline is not None:
            hand = max(hand, float(np.linalg.norm(self.hand.palm_outline, axis=1).max()) + REACH_MARGIN)
        return hand, finger

    def palm_outline(self) -> np.ndarray | None:
        """The palm's outline as a closed polyline in H (the description's), or None."""
        return self.hand.palm_outline

    # --- quality measures -----------------------------------------------------------
    def limit_margin(self, q: np.ndarray) -> np.ndarray:
        """Distance of each joint to its nearer limit [rad] (negative: violated)."""
        return np.minimum(q - self.lower, self.upper - q)

    def joint_limit_measure(self, q: np.ndarray) -> float:
        """Q(q) = Σ ((q_i − q0_i)/(q_max − q_min))² (eq. 5), q0 the mid-range."""
        return float(np.sum(self._scaled(q) ** 2))

    def joint_limit_gradient(self, q: np.ndarray) -> np.ndarray:
        return 2 * self._scaled(q) / (self.upper - self.lower)

    def _scaled(self, q):
        return (q - (self.upper + self.lower) / 2) / (self.upper - self.lower)


def manipulability(J_contact: list) -> float:
    """M = √det(J Jᵀ) (eq. 4) for the block-diagonal hand Jacobian: Π_f √det(J_f J_fᵀ),
    which is ``Π_f |det J_f|`` for square (3×3) J_f (computed so)."""
    square = [J for J in J_contact if J.shape[0] == J.shape[1]]
    dets = iter(np.abs(np.linalg.det(np.stack(square))) if square else ())  # (one batched call)
    out = 1.0
    for J in J_contact:
        out *= next(dets) if J.shape[0] == J.shape[1] else np.sqrt(np.linalg.det(J @ J.T))
    return float(out)


def log_manipulability_derivative(J_contact: list, dJ: list) -> np.ndarray:
    """d log M (m,) from dJ_f (3, n_f, m): Σ_f tr(J_f⁺ dJ_f), J⁺ = J⁻¹ (square) or
    Jᵀ(JJᵀ)⁻¹, since d log √det(JJᵀ) = tr((JJᵀ)⁻¹ J dJᵀ)."""
    total = 0.0
    for J, d in zip(J_contact, dJ, strict=True):
        inverse = np.linalg.inv(J) if J.shape[0] == J.shape[1] else J.T @ np.linalg.inv(J @ J.T)
        total = total + np.einsum("ji,ijm->m", inverse, d)
    return total


# Levi-Civita symbol: (a × b)_i = ε_ijk a_j b_k.
_EPS = np.zeros((3, 3, 3))
_EPS[0, 1, 2] = _EPS[1, 2, 0] = _EPS[2, 0, 1] = 1.0
_EPS[0, 2, 1] = _EPS[2, 1, 0] = _EPS[1, 0, 2] = -1.0


def point_hessian(a, J) -> np.ndarray:
    """∂J_k/∂q_j (3, m[k], m[j]) of a point fixed in the last link of a revolute chain:
    a_min(j,k) × J_max(j,k), from the chain's joint axes a (3, m) and the point's Jacobian J
    (3, m), in the chain's own (plant) joints (the IK's derivative and init's fit use it)."""
    m = a.shape[1]
    lo = np.minimum.outer(np.arange(m), np.arange(m))
    hi = np.maximum.outer(np.arange(m), np.arange(m))
    return cross(a[:, lo], J[:, hi], axis=0)


def contact_jacobian_derivative(jac: FingerJacobians, radii, directions: np.ndarray,
                                dq: np.ndarray, d_directions: np.ndarray, slices) -> list:
    """dJ_f (3, n_f, m) per finger of the contact-point Jacobians for m changes at once: dq
    (n, m) of the joints and d_directions (nc, 3, m) of the contact directions d (in H).

    Revolute chains: ∂J_k/∂q_j = a_min(j,k) × J_max(j,k) for a point fixed in the distal
    link; moving the point by δP (in H) adds a_k × δP. The contact point moves within
    the distal link by r·dd − ω × r·d, with ω = Σ a_j dq_j. (NumPy: the reference of the
    compiled ``FingerChains.jacobian_derivative``, and the path of plant-answered kinematics.)
    """
    out = []
    radii = np.broadcast_to(np.asarray(radii, float), (len(jac.axes),))
    for f, (a, J, C) in enumerate(zip(jac.axes, jac.J_point, jac.couplings, strict=True)):
        dq_plant = C @ dq[slices[f]]  # (m_f, m)
        dJ = np.einsum("ikj,jm->ikm", point_hessian(a, J), dq_plant)
        omega = a @ dq_plant
        shift = radii[f] * (d_directions[f] - cross(omega, directions[f][:, None], axis=0))
        dJ += np.einsum("ijk,jK,km->iKm", _EPS, a, shift)
        out.append(np.einsum("ikm,kl->ilm", dJ, C))
    return out


def ik_derivative(jac: FingerJacobians, dt: np.ndarray, q, ik_start, slices) -> np.ndarray:
    """dq/dp (n, m) of q = T(targets) from dt (nc, 3, m) = ∂targets/∂p.

    A square finger: J_center dq = dt. A redundant finger, from its optimality conditions
    q − q_ref = Jᵀν and c(q) = t differentiated (ν = (JJᵀ)⁻¹J(q − q_ref), ∇²c_i the Hessian of
    the centre's coordinate i in the finger's independent joints):

        [I − Σ_i ν_i ∇²c_i   −Jᵀ] [dq]   [ 0]
        [J                    0 ] [dν] = [dt].
    """
    m = dt.shape[-1]
    dq = np.zeros((int(sum(s.stop - s.start for s in slices)), m))
    square = [f for f, J in enumerate(jac.J_center) if J.shape[1] == 3]
    if square:  # one batched LAPACK call (the same gesv per finger)
        solved = np.linalg.solve(np.stack([jac.J_center[f] for f in square]), dt[square])
        for f, dq_f in zip(square, solved, strict=True):
            dq[slices[f]] = dq_f
    for f, s in enumerate(slices):
        J = jac.J_center[f]
        n = J.shape[1]
        if n == 3:
            continue
        nu = np.linalg.pinv(J).T @ (q[s] - ik_start[s])
        C = jac.couplings[f]
        hessian = point_hessian(jac.axes[f], jac.J_center_plant[f])  # (3, m_f, m_f)
        curvature = C.T @ np.einsum("i,ikj->kj", nu, hessian) @ C
        K = np.block([[np.eye(n) - curvature, -J.T], [J, np.zeros((3, 3))]])
        dq[s] = np.linalg.solve(K, np.vstack([np.zeros((n, m)), dt[f]]))[:n]
    return dq


@dataclass
class Actuation:
    """How the independent joints q (n,) of the fingers in use drive a model instance's
    actuators (in their order): set points q_act = ``positions`` @ q + ``offsets`` (coupled
    joints through their couplings, unused fingers at rest, other actuated joints at 0), and
    torques τ_act = ``torques`` @ τ (an independent joint's torque on its own actuator).
    ``velocities[f]`` are each finger's plant-joint velocity indices."""

    positions: np.ndarray
    offsets: np.ndarray
    torques: np.ndarray
    velocities: list

    def gravity_torques(self, fingers, tau_plant) -> np.ndarray:
        """Independent-joint torques Cᵀτ (n,) from plant generalized forces ``tau_plant``."""
        return np.concatenate([f.coupling.T @ tau_plant[v] for f, v in zip(fingers, self.velocities,
                                                                             strict=True)])


def actuation(plant, instance, hand, fingers) -> Actuation:
    """The ``Actuation`` of ``fingers`` (``Finger`` objects of ``hand``) on ``instance``'s
    actuators (``plant`` finalized)."""
    rows = {}  # plant joint name -> (used finger index or None, finger, row)
    start = 0
    starts = {}
    for f in fingers:
        starts[f.name] = start
        start += f.num_joints
    for f in hand.fingers:
        for row, joint in enumerate(f.joints):
            rows[joint] = (f, row)
    actuators = plant.GetJointActuatorIndices(instance)
    positions = np.zeros((len(actuators), start))
    offsets = np.zeros(len(actuators))
    torques = np.zeros((len(actuators), start))
    used = {f.name for f in fingers}
    for a, index in enumerate(actuators):
        name = plant.get_joint_actuator(index).joint().name()
        if name not in rows:
            continue
        f, row = rows[name]
        if f.name in used:
            s = starts[f.name]
            positions[a, s : s + f.num_joints] = f.coupling[row]
            offsets[a] = f.offset[row]
            if name in f.independent:
                torques[a, s + f.independent.index(name)] = 1.0
        else:
            offsets[a] = f.coupling[row] @ f.rest + f.offset[row]
    velocities = [np.array([plant.GetJointByName(j, instance).velocity_start() for j in f.joints])
                  for f in fingers]
    return Actuation(positions, offsets, torques, velocities)
