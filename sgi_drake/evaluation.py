"""The grasp objective z(p) = w1·F(f*) + w2/M(q) + w3·Q(q) (eq. 16) at a parameter vector.

p = [u_1, v_1, …, u_nc, v_nc, x, y, z, roll, pitch, yaw]: each finger's contact in its
chart (the scenario's fingers in the hand's order) and the pose X_OH of the hand frame H in the object
frame O. A chart is the object's global (u, v) or a local (du, dv) chart centred on the
contact (``objects.charts``); an evaluation keeps the charts its p refers to. The object is
fixed; gravity is constant in O. The geometry functions here are generic over float and
AutoDiffXd.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .gfo import GfoResult, GfoSolver
from .grasp import external_wrench, grasp_matrix
from .hands.kinematics import FingerJacobians, HandKinematics, manipulability
from .objects.charts import CREASE_ANGLE, ChartError, chart_frames

# |τ| may exceed its limit by this fraction and still count as within it (the torque-
# limited GFO puts active rows on the limit to ~1e-13).
TORQUE_TOLERANCE = 1e-9
# A contact normal that turns more than this between a contact's chart and the chart re-centred
# on it has crossed an edge: the new chart is another face's.
RECENTER_MAX_TURN = CREASE_ANGLE


class GfoInfeasibleError(RuntimeError):
    """The contacts at p cannot hold the object (or the solver failed)."""


def rpy_matrix(roll, pitch, yaw) -> np.ndarray:
    """R = Rz(yaw)·Ry(pitch)·Rx(roll), Drake's RollPitchYaw convention (generic scalar)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def split_parameters(p):
    """(uv (nc, 2), p_OH (3,), rpy (3,)) from p (2·nc + 6,)."""
    n = len(p) - 6
    return np.reshape(p[:n], (n // 2, 2)), p[n : n + 3], p[n + 3 : n + 6]


def as_charts(charts, count: int) -> tuple:
    """``charts`` as one chart per contact (a single surface is used for every contact)."""
    return tuple(charts) if isinstance(charts, (tuple, list)) else (charts,) * count


def fingertip_targets(charts, p, radius: float, frames=None):
    """Sphere-centre targets t_H (nc, 3) and contact directions d_H (nc, 3) in H, with contact
    i at p's coordinates in ``charts[i]`` (or one surface for all); ``radius`` [m], one for
    every fingertip or one per contact.

    The fingertip sphere touches the surface at x_i when its centre is
    x_i + r·n_out = x_i − r·n_i (n_i the inward normal); d_H = R_HO n_i points from the
    centre to the contact. ``frames`` = (p_OC, R_OC) at p, when already computed.
    """
    uv, p_OH, rpy = split_parameters(p)
    p_OC, R_OC = chart_frames(as_charts(charts, len(uv)), uv) if frames is None else frames
    n_O = R_OC[:, :, 2]
    R_OH = rpy_matrix(*rpy)
    t_H = (p_OC - tip_radii(radius, len(uv)) * n_O - p_OH) @ R_OH  # rows: R_OHᵀ (x − p_OH)
    d_H = n_O @ R_OH
    return t_H, d_H


def tip_radii(radius, count: int) -> np.ndarray:
    """(count, 1) fingertip radii from one radius or one per contact."""
    if isinstance(radius, np.ndarray) and radius.shape == (count,) and radius.dtype == float:
        return radius[:, None]  # (the hands' own radii: a view, without broadcast_to's ~3 µs)
    return np.broadcast_to(np.asarray(radius, dtype=float), (count,))[:, None]


@dataclass
class Evaluation:
    """z and its parts at p (SI units, radians), with what sensitivities reuse.

    ``q`` (n,) the fingers' independent joint angles; ``forces_local`` (nc, 3) [ft1, ft2, fn]
    in C_i; ``forces_world`` (nc, 3) in O; ``lam`` (6,), ``mu`` (nc,) the GFO multipliers.
    """

    p: np.ndarray
    q: np.ndarray
    z: float
    F: float
    manipulability: float
    inv_manipulability: float
    joint_limit_measure: float
    gfo: GfoResult
    G: np.ndarray
    directions: np.ndarray
    jacobians: FingerJacobians
    charts: tuple = ()
    p_OC: np.ndarray | None = None  # (nc, 3) contact points in O [m]
    R_OC: np.ndarray | None = None  # (nc, 3, 3) contact frames [t1, t2, n]
    effort: np.ndarray | None = None  # (n,) the joints' effort limits [N·m] (inf: none)

    @property
    def torques(self) -> np.ndarray:
        """τ = Jᵀf* (n,) [N·m], the joint torques of the GFO forces (``joint_torques``)."""
        return joint_torques(self)

    @property
    def torque_ratio(self) -> float:
        """``max_j |τ_j| / τ_max,j``: at most 1 when the GFO forces respect every effort limit."""
        if self.effort is None:
            return 0.0
        return float(np.max(np.abs(self.torques) / self.effort, initial=0.0))

    @property
    def torques_within_limits(self) -> bool:
        return self.torque_ratio <= 1.0 + TORQUE_TOLERANCE

    @property
    def contact_points(self) -> np.ndarray:
        return self.p_OC

    @property
    def forces_local(self) -> np.ndarray:
        return self.gfo.forces_local

    @property
    def forces_world(self) -> np.ndarray:
        return self.gfo.forces_world

    @property
    def lam(self) -> np.ndarray:
        return self.gfo.lam

    @property
    def mu(self) -> np.ndarray:
        return self.gfo.mu


def joint_torques(ev: Evaluation, forces_O=None) -> np.ndarray:
    """τ = Jᵀf (n,) [N·m]: the finger joint torques that press the contact forces
    ``forces_O`` (nc, 3, in O; default ev's GFO forces f*) onto the object at ev's grasp."""
    f_O = ev.forces_world if forces_O is None else np.asarray(forces_O, dtype=float)
    f_H = f_O @ rpy_matrix(*ev.p[-3:])  # rows: R_HO f
    return np.concatenate([J.T @ f for J, f in zip(ev.jacobians.J_contact, f_H, strict=True)])


def torque_map(J_contact, R_OH, R_OC) -> np.ndarray:
    """T (n, 3nc) with τ = T f for contact forces f in their frames C_i (the GFO's
    variables): block (finger i, contact i) = J_iᵀ R_HO R_OC,i."""
    n = sum(J.shape[1] for J in J_contact)
    T = np.zeros((n, 3 * len(J_contact)))
    start = 0
    for i, (J, R) in enumerate(zip(J_contact, R_OC, strict=True)):
        T[start : start + J.shape[1], 3 * i : 3 * i + 3] = J.T @ R_OH.T @ R
        start += J.shape[1]
    return T


class GraspProblem:
    """The numerical model of a scenario: one GFO program, the hand kinematics (``kinematics``,
    a HandKinematics of the scenario's hand and fingers to share, or a new one) and the last
    joint angles (IK warm start)."""

    def __init__(self, scenario, kinematics: HandKinematics | None = None):
        self.scenario = scenario
        self.object = scenario.object_model()
        self.surface = self.object.global_chart  # None for objects with local charts only
        self.local_charts = scenario.chart == "local"
        self.initial_charts = self.charts = scenario.initial_charts()
        self.weights = scenario.weights
        self.hand = scenario.hand_model()
        self.fingers = scenario.finger_names
        self.num_contacts = len(self.fingers)
        self.friction = np.full(self.num_contacts, scenario.object.friction)
        self.w_ext = external_wrench(scenario.object.mass, scenario.gravity)
        self.gfo = GfoSolver(self.num_contacts, self.friction)
        if kinematics is not None and (kinematics.hand.source != self.hand.source
                                       or [f.name for f in kinematics.fingers] != list(self.fingers)):
            raise ValueError("kinematics: of another hand or other fingers than the scenario's")
        self.kinematics = kinematics or HandKinematics(self.hand, self.fingers)
        self.torque_limits = bool(scenario.torque_limits)
        if self.torque_limits:
            from .gfo_torque import TorqueLimitedGfo

            self.torque_gfo = TorqueLimitedGfo(self.num_contacts, self.friction, self.kinematics.num_joints,
                                               self.gfo)
        q0 = scenario.initial_q or self.kinematics.ik_start
        self.q_guess = np.array(q0, dtype=float)
        self._checkers = {}

    def collision_checker(self, query_distance: float | None = None):
        """The SceneGraph model of this hand and object for clearances (``CollisionChecker``,
        pairs closer than ``query_distance`` [m] measured; default SGI's), built once per query
        distance: SGI runs and the figures share it (building it parses the models)."""
        from .collision import SGI_QUERY_DISTANCE, CollisionChecker

        query_distance = SGI_QUERY_DISTANCE if query_distance is None else query_distance
        checker = self._checkers.get(query_distance)
        if checker is None:
            checker = CollisionChecker(self.scenario.object, query_distance=query_distance, hand=self.hand,
                                       fingers=self.fingers, reach=self.kinematics.reach())
            self._checkers[query_distance] = checker
        return checker

    def reset_charts(self) -> None:
        """Back to the scenario's initial charts (a run's local charts move with it)."""
        self.charts = self.initial_charts

    def frames(self, p) -> tuple[np.ndarray, np.ndarray]:
        """Contact points (nc, 3) and frames (nc, 3, 3) in O at p, in the current charts."""
        uv, _, _ = split_parameters(p)
        return chart_frames(self.charts, uv)

    def grasp_matrix(self, p) -> np.ndarray:
        return grasp_matrix(*self.frames(p))

    def solve_gfo(self, p, warm: GfoResult | None = None, frames=None) -> tuple[GfoResult, np.ndarray]:
        G = grasp_matrix(*(self.frames(p) if frames is None else frames))
        result = self.gfo.solve(G, self.w_ext, warm)
        if not result.optimal:
            raise GfoInfeasibleError(f"GFO {result.status}: {result.reason}")
        return result, G

    def recenter(self, ev: Evaluation) -> Evaluation:
        """Local charts: centre new charts on ev's contacts (e1 along their t1) and return ev
        in them (contact coordinates 0). Global charts: ev itself. If ev cannot be evaluated
        in the new charts, or a contact's normal turns there by more than RECENTER_MAX_TURN (it
        sits on an edge: robosuite's cube, a fingertip past a face's border read the next face,
        and z rose from 2.90 to 3.69), the error is raised (ChartError for the turn) and the
        charts stay those before."""
        if not self.local_charts:
            return ev
        before = self.charts
        surface = self.object.surface
        hints = ev.R_OC[:, :, 0]
        if hasattr(surface, "local_charts"):  # (all contacts at once)
            self.charts = surface.local_charts(ev.p_OC, hints)
        else:
            self.charts = tuple(surface.local_chart(p, hint) for p, hint in zip(ev.p_OC, hints, strict=True))
        p = ev.p.copy()
        p[: 2 * self.num_contacts] = 0.0
        try:
            new = self.evaluate(p, ev.q, warm=ev.gfo)
            cos = np.einsum("fi,fi->f", ev.R_OC[:, :, 2], new.R_OC[:, :, 2])
            if not cos.min() >= np.cos(RECENTER_MAX_TURN):
                f = int(np.argmin(cos))
                turn = float(np.degrees(np.arccos(np.clip(cos[f], -1.0, 1.0))))
                raise ChartError(f"the {self.fingers[f]} contact's normal turns {turn:.3g}° in the chart "
                                 "re-centred on it: it sits on an edge")
            return new
        except BaseException:
            self.charts = before
            raise

    def solve_ik(self, p, q_guess=None, frames=None) -> tuple[np.ndarray, np.ndarray]:
        """q = T(p) and the contact directions d_H."""
        targets, directions = fingertip_targets(self.charts, np.asarray(p, float),
                                                self.kinematics.radius, frames)
        q = self.kinematics.solve_ik(targets, self.q_guess if q_guess is None else q_guess)
        return q, directions

    def evaluate(self, p, q_guess=None, warm: GfoResult | None = None) -> Evaluation:
        """z and its parts at p; ``q_guess`` starts the IK, ``warm`` (a nearby GFO
        optimum) lets the GFO try Newton before Clarabel."""
        p = np.asarray(p, dtype=float)
        frames = self.frames(p)
        if self.torque_limits:  # the joint torques need the joints: IK first
            q, directions = self.solve_ik(p, q_guess, frames)
            jac = self.kinematics.jacobians(q, directions)
            G = grasp_matrix(*frames)
            T = torque_map(jac.J_contact, rpy_matrix(*p[-3:]), frames[1])
            gfo = self.torque_gfo.solve(G, self.w_ext, T, self.kinematics.effort, warm)
            if not gfo.optimal:
                raise GfoInfeasibleError(f"GFO {gfo.status}: {gfo.reason}")
        else:
            gfo, G = self.solve_gfo(p, warm, frames)
            q, directions = self.solve_ik(p, q_guess, frames)
            jac = self.kinematics.jacobians(q, directions)
        self.q_guess = q
        M = manipulability(jac.J_contact)
        Q = self.kinematics.joint_limit_measure(q)
        w = self.weights
        inv_M = 1.0 / M if M > 0 else float("inf")
        z = w.w1 * gfo.F + w.w2 * inv_M + w.w3 * Q
        return Evaluation(p, q, z, gfo.F, M, inv_M, Q, gfo, G, directions, jac, self.charts, *frames,
                          self.kinematics.effort)


def evaluate(scenario, p=None, q_guess=None) -> Evaluation:
    """z(p) and its parts for ``scenario`` (default p: the scenario's initial grasp)."""
    p = scenario.initial_parameters if p is None else p
    problem = scenario.problem()
    problem.reset_charts()
    return problem.evaluate(p, q_guess)
