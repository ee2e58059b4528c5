"""Hand kinematics in the hand frame H: fingertip-sphere IK q = T(targets), the hand
Jacobian J, manipulability M (eq. 4), joint-limit measure Q (eq. 5) and their derivatives.

The 15 independent joint angles are ordered finger by finger (thumb, index, middle,
ring, little), each [J0, J1, J2]; the plant's J3 equals J2 (1:1 wire coupling).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .grasp import cross
from .models import FINGERS, FINGERTIP_RADIUS, add_hand

# The fingertip pad: contact directions within 60° of (−x + y)/√2 in the distal frame
# (x dorsal, y along the finger): the palmar-distal part of the end cap, reaching at most
# 15° past the fingertip's axis onto the dorsal side.
PAD_NORMAL = np.array([-1.0, 1.0, 0.0]) / np.sqrt(2.0)
PAD_HALF_ANGLE = np.radians(60.0)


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
    """At a configuration, per finger f (arrays indexed [f, ...], H frame):

    ``centers`` (5, 3) fingertip-sphere centres; ``J_center`` (5, 3, 3) their Jacobians
    w.r.t. the finger's independent joints; ``axes`` (5, 3, 4) the plant joint axes
    a_k of J0..J3; ``J_point`` (5, 3, 4) the plant-joint Jacobian columns a_k × (P − o_k)
    of the contact points P (sphere centre + r·d).
    """

    centers: np.ndarray
    J_center: np.ndarray
    axes: np.ndarray
    J_point: np.ndarray

    @property
    def J_contact(self) -> np.ndarray:
        """(5, 3, 3) contact-point Jacobians in independent joints (J2 column = J2 + J3)."""
        return self.J_point @ COUPLING


# Plant joints [J0, J1, J2, J3] of one finger from its independent [J0, J1, J2].
COUPLING = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [0, 0, 1.0]])


def finger_position_indices(plant, instance=None) -> np.ndarray:
    """(5, 4) indices into the plant's positions of each finger's J0..J3."""
    def joint(name):
        return plant.GetJointByName(name, instance) if instance is not None else plant.GetJointByName(name)

    return np.array([[joint(f"{f}_j{k}").position_start() for k in range(4)] for f in FINGERS])


def set_finger_positions(plant, plant_context, q: np.ndarray, indices: np.ndarray) -> None:
    """Write the 15 independent joint angles (J3 = J2) into ``plant_context``."""
    positions = plant.GetPositions(plant_context)
    positions[indices] = np.reshape(q, (5, 3)) @ COUPLING.T
    plant.SetPositions(plant_context, positions)


class HandKinematics:
    """The hand alone, palm welded: world = hand frame H. Float computations only."""

    def __init__(self):
        from pydrake.multibody.plant import MultibodyPlant

        plant = MultibodyPlant(time_step=0.0)
        add_hand(plant)
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("hand"))
        plant.Finalize()
        self.plant = plant
        self.context = plant.CreateDefaultContext()
        self.hand_frame = plant.GetFrameByName("hand")
        self.center_frames = [plant.GetFrameByName(f"{f}_fingertip_center") for f in FINGERS]
        self.distal_frames = [plant.GetFrameByName(f"{f}_distal") for f in FINGERS]
        self.plant_index = finger_position_indices(plant)
        self.lower = np.array([plant.GetJointByName(f"{f}_j{k}").position_lower_limits()[0]
                               for f in FINGERS for k in range(3)])
        self.upper = np.array([plant.GetJointByName(f"{f}_j{k}").position_upper_limits()[0]
                               for f in FINGERS for k in range(3)])
        self.radius = FINGERTIP_RADIUS
        self._q_set = None

    # --- configurations -------------------------------------------------------------
    def plant_positions(self, q: np.ndarray) -> np.ndarray:
        """The plant's 20 positions from the 15 independent joint angles."""
        q_plant = np.zeros(self.plant.num_positions())
        q_plant[self.plant_index] = (np.reshape(q, (5, 3)) @ COUPLING.T)
        return q_plant

    def set(self, q: np.ndarray) -> None:
        q = np.asarray(q, dtype=float)
        if self._q_set is None or not np.array_equal(q, self._q_set):
            self.plant.SetPositions(self.context, self.plant_positions(q))
            self._q_set = q.copy()

    def centers(self, q: np.ndarray) -> np.ndarray:
        """(5, 3) fingertip-sphere centres in H [m]."""
        self.set(q)
        return np.array([
            self.plant.CalcPointsPositions(self.context, frame, np.zeros(3), self.hand_frame)[:, 0]
            for frame in self.center_frames
        ])

    def center_jacobians(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sphere centres (5, 3) and their Jacobians (5, 3, 3) in H: what IK needs."""
        from pydrake.multibody.tree import JacobianWrtVariable

        self.set(q)
        plant, ctx, H = self.plant, self.context, self.hand_frame
        centers = np.empty((5, 3))
        J = np.empty((5, 3, 3))
        for f, frame in enumerate(self.center_frames):
            centers[f] = plant.CalcPointsPositions(ctx, frame, np.zeros(3), H)[:, 0]
            J_all = plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kQDot, frame,
                                                            np.zeros(3), H, H)
            J[f] = J_all[:, self.plant_index[f]] @ COUPLING
        return centers, J

    def jacobians(self, q: np.ndarray, directions: np.ndarray | None = None) -> FingerJacobians:
        """Jacobians at q; ``directions`` (5, 3), unit vectors in H from each sphere centre
        to its contact point (default: the centres themselves are the points)."""
        from pydrake.multibody.tree import JacobianWrtVariable

        self.set(q)
        plant, ctx, H = self.plant, self.context, self.hand_frame
        centers, J_center, axes, J_point = [], [], [], []
        for f, (center, distal) in enumerate(zip(self.center_frames, self.distal_frames, strict=True)):
            idx = self.plant_index[f]
            X_HD = distal.CalcPose(ctx, H)
            c = plant.CalcPointsPositions(ctx, center, np.zeros(3), H)[:, 0]
            offset = np.zeros(3) if directions is None else self.radius * directions[f]
            p_DP = X_HD.inverse().multiply(c + offset)
            Js = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kQDot, distal, p_DP, H, H)
            Js = Js[:, idx]
            a = Js[:3]
            J_P = Js[3:]
            centers.append(c)
            axes.append(a)
            J_point.append(J_P)
            # Centre Jacobian: J_P minus the rotational lever of the offset, ω × offset.
            J_center.append((J_P - cross(a.T, offset).T) @ COUPLING)
        return FingerJacobians(np.array(centers), np.array(J_center), np.array(axes), np.array(J_point))

    # --- inverse kinematics ---------------------------------------------------------
    def solve_ik(self, targets: np.ndarray, q0: np.ndarray, tol: float = 1e-13,
                 max_iterations: int = 40, fallback: bool = True) -> np.ndarray:
        """q = T(targets): independent joints putting each sphere centre on ``targets``
        (5, 3) in H, by Newton on each finger's 3×3 system from ``q0``.

        Falls back to Drake's InverseKinematics (SNOPT, joint limits) for a finger whose
        Newton iteration fails, then polishes by Newton. Raises ``IkError`` naming the
        finger when a target stays out of reach. Joint limits are not enforced by the
        Newton iteration: check them with ``limit_margin``.
        """
        q = np.array(q0, dtype=float)
        q, err = self.newton_ik(targets, q, tol, max_iterations)
        bad = [f for f in range(5) if err[f] > 1e-9]
        if bad and fallback:
            q = self._drake_ik(targets, q, bad)
            q, err = self.newton_ik(targets, q, tol, max_iterations)
        for f in range(5):
            if not err[f] <= 1e-9:
                raise IkError(FINGERS[f], float(err[f]))
        return q

    def newton_ik(self, targets: np.ndarray, q: np.ndarray, tol: float = 1e-13,
                  max_iterations: int = 40) -> tuple[np.ndarray, np.ndarray]:
        """Newton on each finger from q; returns q and each finger's remaining distance."""
        q = q.copy()
        err = np.full(5, np.inf)
        for _ in range(max_iterations):
            centers, J_center = self.center_jacobians(q)
            residual = centers - targets
            err = np.linalg.norm(residual, axis=1)
            if err.max() <= tol:
                break
            step = np.zeros((5, 3))
            for f in range(5):
                if err[f] > tol:
                    try:
                        step[f] = np.linalg.solve(J_center[f], residual[f])
                    except np.linalg.LinAlgError:
                        step[f] = np.linalg.lstsq(J_center[f], residual[f], rcond=None)[0]
            # Limit the step: Newton far from a solution overshoots on these chains.
            scale = np.minimum(1.0, 0.3 / np.maximum(np.abs(step).max(axis=1), 1e-300))
            q_new = q - (step * scale[:, None]).reshape(-1)
            if not np.all(np.isfinite(q_new)):
                break
            q = q_new
        else:
            err = np.linalg.norm(self.centers(q) - targets, axis=1)
        return q, err

    def _drake_ik(self, targets, q, fingers) -> np.ndarray:
        from pydrake.multibody.inverse_kinematics import InverseKinematics
        from pydrake.solvers import Solve

        ik = InverseKinematics(self.plant, with_joint_limits=True)
        for f in fingers:
            ik.AddPositionCost(self.hand_frame, targets[f], self.center_frames[f], np.zeros(3), np.eye(3))
        guess = self.plant_positions(np.clip(q, self.lower, self.upper))
        result = Solve(ik.prog(), guess)
        q_plant = result.GetSolution(ik.q())
        out = q.copy().reshape(5, 3)
        for f in fingers:
            out[f] = q_plant[self.plant_index[f][:3]]
        return out.reshape(-1)

    def pad_angles(self, q: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Angle [rad] per finger between the contact direction d (H, centre → contact)
        and the pad normal, (−x + y)/√2 in the distal frame (palmar and distal at 45°).
        A contact is on the pad when this is at most ``PAD_HALF_ANGLE``."""
        self.set(q)
        angles = []
        for f, distal in enumerate(self.distal_frames):
            R_DH = distal.CalcPose(self.context, self.hand_frame).rotation().matrix().T
            angles.append(np.arccos(np.clip((R_DH @ directions[f]) @ PAD_NORMAL, -1, 1)))
        return np.array(angles)

    def finger_chains(self, q: np.ndarray) -> list[np.ndarray]:
        """Per finger, the points base → J1 → J2 → J3 → fingertip centre in H (for drawing)."""
        self.set(q)
        plant, ctx, H = self.plant, self.context, self.hand_frame
        chains = []
        for finger, center in zip(FINGERS, self.center_frames, strict=True):
            links = [f"{finger}_{name}" for name in ("knuckle", "proximal", "medial", "distal")]
            pts = [plant.GetFrameByName(n).CalcPose(ctx, H).translation() for n in links]
            pts.append(center.CalcPose(ctx, H).translation())
            chains.append(np.array(pts))
        return chains

    @staticmethod
    def palm_outline() -> np.ndarray:
        """The palm box's palmar face as a closed polyline in H (spec §6)."""
        x, y0, y1, z1 = 0.033, -0.056, 0.048, 0.095
        return np.array([[x, y0, 0], [x, y1, 0], [x, y1, z1], [x, y0, z1], [x, y0, 0]])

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


def manipulability(J_contact: np.ndarray) -> float:
    """M = √det(J Jᵀ) (eq. 4) for the block-diagonal 15×15 hand Jacobian: Π |det J_f|."""
    return float(np.prod(np.abs(np.linalg.det(J_contact))))


# Levi-Civita symbol: (a × b)_i = ε_ijk a_j b_k.
_EPS = np.zeros((3, 3, 3))
_EPS[0, 1, 2] = _EPS[1, 2, 0] = _EPS[2, 0, 1] = 1.0
_EPS[0, 2, 1] = _EPS[2, 1, 0] = _EPS[1, 0, 2] = -1.0


def contact_jacobian_derivative(jac: FingerJacobians, radius: float, directions: np.ndarray,
                                dq: np.ndarray, d_directions: np.ndarray) -> np.ndarray:
    """dJ_f (5, 3, 3, m) of the contact-point Jacobians for m changes at once: dq (15, m)
    of the joints and d_directions (5, 3, m) of the contact directions d (in H).

    Revolute chains: ∂J_k/∂q_j = a_min(j,k) × J_max(j,k) for a point fixed in the distal
    link; moving the point by δP (in H) adds a_k × δP. The contact point moves within
    the distal link by r·dd − ω × r·d, with ω = Σ a_j dq_j.
    """
    m = dq.shape[1]
    dq_plant = np.einsum("kl,flm->fkm", COUPLING, dq.reshape(5, 3, m))  # (5, 4, m)
    a, J = jac.axes, jac.J_point  # (5, 3, 4)
    lo = np.minimum.outer(np.arange(4), np.arange(4))  # [k, j]
    hi = np.maximum.outer(np.arange(4), np.arange(4))
    hessian = cross(a[:, :, lo], J[:, :, hi], axis=1)  # (5, 3, 4[k], 4[j])
    dJ = np.einsum("fikj,fjm->fikm", hessian, dq_plant)
    omega = np.einsum("fij,fjm->fim", a, dq_plant)
    shift = radius * (d_directions - cross(omega, directions[:, :, None], axis=1))
    dJ += np.einsum("ijk,fjK,fkm->fiKm", _EPS, a, shift)
    return np.einsum("fikm,kl->film", dJ, COUPLING)
