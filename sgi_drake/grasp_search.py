"""A grasp to start from: a contact-first search of a feasible pad grasp of any object, with
the fingers in use (issue #21).

The object is known only through its surface queries (``surface.closest`` and the vectorised
``surface.rough_distances``) and its SceneGraph geometry. A draw (an *attempt*) is one round of
at most ``SAMPLES_PER_ROUND`` hand placements, each cheap next to the hold check:

1. **Aim.** A posture drawn in the lower half of the search's joint bounds (``POSTURE``: pads
   that face forward rather than into the palm); every finger's pad is aimed, by a few damped
   Newton steps, at one centre where a sphere of a radius drawn from the object's own surface
   (``_surface_pool``) would touch every pad. The object goes there at a uniform orientation,
   or (``ALIGNED_FRACTION`` of the draws) with its longest axis along the direction the pads'
   normals and the way out of the hand leave free, and backs out of the hand (away from the
   palm) until no fingertip, palm point or finger link overlaps it.
2. **Fit** (``grasp_fit.ContactFit``): a sequence of QPs moves the joints and the object pose
   until every fingertip touches the surface with its pad facing it, the contacts sliding on
   it: the gaps closed and the spacings kept (fingertips apart, palm points and finger links
   off the object, the hand's parts apart in SceneGraph, the pads' cones) as constraints, the
   pads' alignment and opposition as the objective, on exact Jacobians.
3. **Cheap rejection**, in order of cost: a fingertip that does not reach the surface; a
   contact on an edge or a crease (the surface's normal ``CREASE_ANGLE`` off the fingertip's
   direction); a fingertip that does not reach its contact by exact IK; a joint nearer than
   ``ACCEPT_MARGIN`` to its limit; a contact farther
   than its pad's half-angle less ``PAD_ANGLE_MARGIN`` off the pad normal; the palm or a finger's
   link on the object (proxy points); two fingertips closer than ``MIN_CLEARANCE``; the GFO with
   the hold check's friction margin (μ/1.25, ~50 µs) infeasible or needing more than
   ``MAX_FORCE_RATIO`` times the object's weight. A round stops placing after
   ``ENOUGH_SURVIVORS`` placements pass.
4. **Full checks** of the survivors, best first (lowest F at μ/1.25): ``verify`` — the
   scenario's exact IK onto the contacts, the GFO at μ and at μ/1.25, joints ≥
   ``ACCEPT_MARGIN`` inside their limits, pads within their half-angles, every link ≥
   ``MIN_CLEARANCE`` clear in SceneGraph, no contact on an edge, torques within the limits,
   and last (it costs seconds) the simulated hold check. The first survivor that passes is
   the round's grasp; at most ``MAX_VERIFIED`` survivors are checked in a round.

Round ``r`` of seed ``s`` draws from ``numpy.random.default_rng([s, r])`` alone, so a round's
outcome does not depend on the others: rounds may run on several processes
(``workers``) and the grasps are taken in round order, the same whatever the number of
workers. Distinct grasps (``count``): a round's grasp is kept only if, against every grasp
kept before it, at least one finger's contact is ``DISTINCT_CONTACT`` or farther from that
finger's contact there.
"""

from __future__ import annotations

import re
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from .grasp_fit import link_proxies
from .objects.charts import CREASE_ANGLE, FEATURE_EDGE_ANGLE

JOINT_MARGIN = 0.13  # rad: the search's joint bounds (what a found grasp keeps is ACCEPT_MARGIN)
ACCEPT_MARGIN = 0.10  # rad: what a found grasp keeps from every joint limit
MIN_FLEXION = 0.15  # rad: flexion joints stay flexed (a straight finger is singular)
MIN_CLEARANCE = 0.001  # m: what a found grasp keeps
SEARCH_CLEARANCE = MIN_CLEARANCE + 0.0005  # m: what the fit keeps between the hand's parts and the object
PAD_ANGLE_MARGIN = np.radians(3.0)  # a candidate's contacts lie this far inside their pad cones
FIT_CONE_MARGIN = np.radians(2.0)  # … and the fit aims this much farther inside
SAMPLES_PER_ROUND = 48  # hand placements closed per round
MAX_VERIFIED = 6  # survivors given the full checks per round
# A candidate's GFO at μ/1.25 may need at most this many times the object's weight in Σ fn²'s
# root: grasps that need far more hold only on paper (the simulated hold check drops or creeps
# them). 1× (#21's first search) refused most side grasps of the paper's cylinder, whose
# committed grasp needs 1.8× at μ; 2.5× admits them, and the hold check still has the last word.
MAX_FORCE_RATIO = 2.5
ENOUGH_SURVIVORS = 3  # a round stops placing once this many passed the cheap checks
AIM_ITERATIONS = 6  # Newton steps aiming the pads at one centre
AIM_DAMPING = 1e-4  # m²: the aim's damping (joint steps in units of their range)
POSTURE = (0.0, 0.5)  # a draw's joints, as fractions of the search's bounds
ALIGNED_FRACTION = 0.5  # draws that put the object's longest axis across the pads
# CREASE_ANGLE (charts): a contact's surface normal this far off the fingertip's direction is an
# edge. FEATURE_EDGE_ANGLE (charts): the surface turning this much within EDGE_PROBE of a contact
# is a feature edge there; a coarse mesh's facets meet at less (robosuite's can: 15° around its
# side), where SGI's re-centring stops a run instead.
FIT_GAP_TOLERANCE = 1e-4  # m: the largest fingertip gap a fit may leave (IK closes it exactly)
HAND_QUERY = 0.01  # m: hand parts farther apart than this are not weighed by the fit
SURFACE_POOL = 128  # surface points whose distances from the COM are the aimed spheres' radii
PLACEMENT_JITTER = 0.005  # m: the object's centre off the fingertips' centroid, at most, per axis
DISTINCT_CONTACT = 0.01  # m: two grasps differ when some finger's contacts are this far apart
# The SGI settings written into a found scenario (local charts: steps in metres).
SGI_SETTINGS = {"epsilon_contact": [0.0004, 0.0004], "epsilon_wrist": [0.0004, 0.0004, 0.0004, 0.004, 0.004,
                                                                         0.004],
                "delta": 1.0e-4, "max_iterations": 400, "joint_margin": 0.02, "collision_margin": 0.001,
                "chart": "local"}


class NoGraspFound(RuntimeError):
    """The search found no grasp passing the checks (the message counts the reasons)."""


@dataclass
class InitialGrasp:
    """A found grasp: contact points (nc, 3) in O (the scenario's: its charts' centres are the
    surface points nearest them), X_OH as (p_OH, rpy), joints q (n,),
    the z parts at unit weights, the clearance [m], the seed, the attempt (round) it took and
    the search's wall time until then [s]."""

    contact_points: np.ndarray
    p_OH: np.ndarray
    rpy: np.ndarray
    q: np.ndarray
    F: float
    inv_manipulability: float
    joint_limit_measure: float
    clearance: float
    seed: int
    attempt: int
    wall_time_s: float


@dataclass
class RoundResult:
    """One round: its grasp (or None), the rejections counted by kind, and its sample counts."""

    attempt: int
    grasp: InitialGrasp | None
    reasons: Counter = field(default_factory=Counter)
    samples: int = 0
    survivors: int = 0
    verified: int = 0
    seconds: float = 0.0


@dataclass
class _Candidate:
    index: int
    F: float
    points_O: np.ndarray
    q: np.ndarray
    R_HO: np.ndarray
    p_HO: np.ndarray


def _palm_grid(outline) -> np.ndarray:
    """A 4 × 4 grid of points 5 mm inside the palm outline's bounding rectangle (in its
    plane: the outline's two widest directions), or none without an outline."""
    if outline is None or len(outline) < 3:
        return np.zeros((0, 3))
    lo, hi = outline.min(axis=0), outline.max(axis=0)
    span = hi - lo
    flat = int(np.argmin(span))
    a, b = [k for k in range(3) if k != flat]
    u, v = np.meshgrid(np.linspace(lo[a] + 0.005, hi[a] - 0.005, 4),
                       np.linspace(lo[b] + 0.005, hi[b] - 0.005, 4))
    points = np.empty((u.size, 3))
    points[:, flat], points[:, a], points[:, b] = (lo[flat] + hi[flat]) / 2, u.ravel(), v.ravel()
    return points


# Errors of a surface query or of the full checks that reject a draw (a mesh's patch that
# cannot be fitted, a chart that cannot reach, an IK that fails), never crash the search.
def _draw_errors() -> tuple:
    from .evaluation import GfoInfeasibleError
    from .hands.kinematics import IkError

    return (ValueError, ArithmeticError, IkError, GfoInfeasibleError)




def _rotation_between(a, b) -> np.ndarray:
    """The smallest rotation taking unit vector a to unit vector b."""
    from scipy.spatial.transform import Rotation

    return Rotation.align_vectors([b], [a])[0].as_matrix()


def _direction_name(d) -> str:
    """"+x", "−z", … of a unit axis (3,)."""
    axis = int(np.argmax(np.abs(d)))
    return ("+" if d[axis] > 0 else "−") + "xyz"[axis]


def _rotation(rotvec) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rotvec).as_matrix()


class GraspSearch:
    """The search's models for one object, hand and fingers (built once), and its rounds.

    ``spec``: the object's ``ObjectSpec``; ``hand``: a ``Hand``; ``fingers``: names (default
    all); ``gravity`` (3,) in O [m/s²]; ``hold``: whether the full checks end with the
    simulated hold check; ``gravity_directions`` N > 0: the cheap checks also ask the GFO to
    hold the object against gravity of the same magnitude along the first N of the hold
    check's directions (+x, −x, +y, −y, +z, −z of O), as the validation will."""

    def __init__(self, spec, hand, fingers=None, gravity=(0.0, 0.0, -9.81), hold: bool = True,
                 gravity_directions: int = 0):
        from .collision import CollisionChecker
        from .gfo import GfoSolver
        from .grasp import external_wrench
        from .grasp_fit import ContactFit
        from .hands.kinematics import HandKinematics
        from .hold import FRICTION_MARGIN, GRAVITY_DIRECTIONS
        from .objects.spec import build_object

        self.spec, self.hand, self.hold = spec, hand, hold
        self.fingers = list(fingers or [])
        self.gravity = np.asarray(gravity, dtype=float)
        self.obj = obj = build_object(spec)
        self.kin = kin = HandKinematics(hand, fingers)
        self.names = [f.name for f in kin.fingers]
        self.checker = CollisionChecker(obj, hand=hand, fingers=fingers)
        self.w_ext = external_wrench(spec.mass, self.gravity)
        self.weight = spec.mass * float(np.linalg.norm(self.gravity))
        g = float(np.linalg.norm(self.gravity))
        self.other_loads = [(d, external_wrench(spec.mass, g * np.asarray(d, float)))
                            for d in GRAVITY_DIRECTIONS[:gravity_directions]]
        self.gfo = GfoSolver(len(self.names), spec.friction / FRICTION_MARGIN)
        self.q_lower = kin.lower + JOINT_MARGIN
        self.q_upper = kin.upper - JOINT_MARGIN
        # Flexion joints (those whose range starts at 0, straight) stay flexed, but a finger's
        # first joint (its abduction or opposition).
        flexed = np.concatenate([[False] + [bool(lo == 0.0) for lo in f.lower[1:]] for f in kin.fingers])
        self.q_lower = np.where(flexed, np.maximum(self.q_lower, MIN_FLEXION), self.q_lower)
        self.span = self.q_upper - self.q_lower
        # The palm's proxy points (the description's hints, or a grid inside its outline) and
        # the clearance the finger links (as thick as the hints say, or the fingertip + 1 mm) keep.
        self.palm_points = (hand.search_palm_points if hand.search_palm_points is not None
                            else _palm_grid(kin.palm_outline()))
        # Link proxies: the origins of the links the flexion moves, the midpoints between them,
        # and the distal link's (as thick as the fingertip there, as the hint says elsewhere).
        radii = []
        for f in kin.fingers:
            link = hand.search_link_radius or f.radius + 0.001
            origins = len(f.links) - 1  # past the first: link_proxies gives 2·origins points
            radii += [link] * (2 * origins - 2) + [f.radius, f.radius]
        self.link_clearance = np.array(radii)
        # Each fingertip centre and pad normal in its distal link's frame D (fixed).
        kin.set((self.q_lower + self.q_upper) / 2)
        self.p_DC = np.array([c.CalcPose(kin.context, d).translation()
                              for c, d in zip(kin.center_frames, kin.distal_frames, strict=True)])
        self.n_D = np.array([f.pad_normal for f in kin.fingers])
        self.pool_radii, self.long_axis = self._surface_pool()
        self.tip_pairs = np.triu_indices(len(self.names), 1)
        self.tips_needed = kin.radius[self.tip_pairs[0]] + kin.radius[self.tip_pairs[1]] + SEARCH_CLEARANCE
        parts = ["palm", *(f.name for f in hand.fingers)]
        self.hand_groups = {tuple(sorted((a, b))): k for k, (a, b) in
                            enumerate((a, b) for i, a in enumerate(parts) for b in parts[i + 1:])}
        self.fitter = ContactFit(kin, obj.surface, self.q_lower, self.q_upper, self.palm_points,
                                 self.link_clearance, self.tip_pairs, self.tips_needed,
                                 SEARCH_CLEARANCE,
                                 kin.pad_half_angles - PAD_ANGLE_MARGIN - FIT_CONE_MARGIN,
                                 self._hand_clearances, len(self.hand_groups))

    # --- what the search knows of the hand and the object, once --------------------------
    def _surface_pool(self) -> tuple[np.ndarray, np.ndarray]:
        """The distances [m] from the COM of SURFACE_POOL surface points (the closest points to a
        Fibonacci sphere of directions twice the object's extent out): the sizes of the
        spheres the pads are aimed at; and the object's longest direction (unit, O), the
        principal axis of those points' spread."""
        k = np.arange(SURFACE_POOL) + 0.5
        polar, azimuth = np.arccos(1 - 2 * k / SURFACE_POOL), np.pi * (1 + 5 ** 0.5) * k
        directions = np.column_stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar),
                                      np.cos(polar)])
        points = []
        for d in directions:
            try:
                points.append(self.obj.surface.closest(2 * self.obj.extent * d)[0])
            except _draw_errors():
                continue
        if len(points) < 3:
            return np.array([self.obj.extent]), np.array([0.0, 0.0, 1.0])
        points = np.array(points)
        spread = np.cov((points - points.mean(axis=0)).T)
        return np.linalg.norm(points, axis=1), np.linalg.eigh(spread)[1][:, -1]

    def _hand_clearances(self, q) -> tuple[np.ndarray, np.ndarray]:
        """The least SceneGraph signed distance [m] between each two parts of the hand (the
        palm, each finger; HAND_GROUPS order) and its gradient (rows, n) in the independent
        joints: ∂φ/∂q = n̂_BA · (J_Ca − J_Cb) at the witness points. Parts farther apart than
        the query distance read that distance, gradient 0."""
        from pydrake.math import RigidTransform
        from pydrake.multibody.tree import JacobianWrtVariable

        ch, n = self.checker, self.kin.num_joints
        ch.set_state(q, RigidTransform([1e3, 0.0, 0.0]))  # the object out of the way
        query = ch.scene_graph.get_query_output_port().Eval(ch.sg_context)
        inspector = query.inspector()
        plant, ctx, W = ch.plant, ch.plant_context, ch.plant.world_frame()
        distance = np.full(len(self.hand_groups), HAND_QUERY)
        gradient = np.zeros((len(self.hand_groups), n))
        # SceneGraph's pairs (witness points in the geometries' frames), then the capsule pairs,
        # which the checker measures itself (exactly; witness points in W).
        pairs = [(p.id_A, p.id_B, p.distance, inspector.GetPoseInFrame(p.id_A).multiply(p.p_ACa),
                  inspector.GetPoseInFrame(p.id_B).multiply(p.p_BCb), p.nhat_BA_W, False)
                 for p in query.ComputeSignedDistancePairwiseClosestPoints(HAND_QUERY)]
        pairs += [(*w, True) for w in ch.capsule_witnesses(query, HAND_QUERY)]
        for id_A, id_B, d, p_A, p_B, n_BA, in_world in pairs:
            a, b = ch._body_of[id_A], ch._body_of[id_B]
            key = tuple(sorted((ch._finger_of.get(a, "palm"), ch._finger_of.get(b, "palm"))))
            row = self.hand_groups.get(key)
            if row is None or d >= distance[row]:
                continue
            distance[row] = d
            J = []
            for geometry, p_C in ((id_A, p_A), (id_B, p_B)):
                body = plant.GetBodyFromFrameId(inspector.GetFrameId(geometry))
                p_BC = body.EvalPoseInWorld(ctx).inverse().multiply(p_C) if in_world else p_C
                J.append(plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kQDot,
                                                                 body.body_frame(), p_BC, W, W))
            dphi = n_BA @ (J[0] - J[1])
            gradient[row] = np.concatenate([dphi[idx] @ C for idx, C in zip(ch._index, self.kin.couplings,
                                                                             strict=True)])
        return distance, gradient

    def pad_normals(self, q) -> np.ndarray:
        """(nc, 3) each finger's pad normal in H at q."""
        kin = self.kin
        kin.set(q)
        return np.array([frame.CalcPose(kin.context, kin.hand_frame).rotation().matrix() @ f.pad_normal
                         for frame, f in zip(kin.distal_frames, kin.fingers, strict=True)])

    # --- one placement --------------------------------------------------------------------
    def _virtual_points(self, q, offsets) -> tuple[np.ndarray, list]:
        """(nc, 3) the points fixed in each distal link at ``offsets`` (nc, 3) [m, its frame],
        in H, and their Jacobians (3, n_f) with respect to each finger's independent joints."""
        from pydrake.multibody.tree import JacobianWrtVariable

        kin = self.kin
        kin.set(q)
        plant, ctx, H = kin.plant, kin.context, kin.hand_frame
        points, J = np.empty((len(self.names), 3)), []
        for f, frame in enumerate(kin.distal_frames):
            points[f] = plant.CalcPointsPositions(ctx, frame, offsets[f], H)[:, 0]
            J_all = plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kQDot, frame, offsets[f],
                                                            H, H)
            J.append(J_all[:, kin.plant_index[f]] @ kin.couplings[f])
        return points, J

    def _aim(self, q, radius: float, jitter: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pads aimed at one centre, as nearly as the hand allows: joints q (in the
        search's bounds) that bring each finger's aim point — (r + ``radius``) from its
        fingertip centre along its pad normal, where a sphere of ``radius`` touching the pad's
        centre would have its centre — to the aim points' mean (moved by ``jitter``), by
        AIM_ITERATIONS least-squares Newton steps per finger. Returns (q, the centre in H)."""
        offsets = self.p_DC + (self.kin.radius + radius)[:, None] * self.n_D
        for _ in range(AIM_ITERATIONS):
            points, J = self._virtual_points(q, offsets)
            residual = points - (points.mean(axis=0) + jitter)
            q = q.copy()
            for f, s in enumerate(self.kin.slices):  # damped, in joint coordinates scaled by range
                Js = J[f] * self.span[s]
                step = self.span[s] * np.linalg.solve(Js.T @ Js + AIM_DAMPING * np.eye(len(Js.T)),
                                                      Js.T @ residual[f])
                q[s] -= step * min(1.0, 0.3 / max(np.abs(step).max(), 1e-300))
            q = np.clip(q, self.q_lower, self.q_upper)
        points, _ = self._virtual_points(q, offsets)
        return q, points.mean(axis=0) + jitter

    def _screen(self, index, rng) -> tuple[_Candidate | None, str | None]:
        """One placement aimed, put on the surface and checked cheaply: a candidate, or None
        and why not."""
        from scipy.spatial.transform import Rotation

        from .grasp import frames_from_normals, grasp_matrix

        kin, surface = self.kin, self.obj.surface
        q0 = self.q_lower + rng.uniform(*POSTURE, kin.num_joints) * self.span
        radius = float(rng.choice(self.pool_radii))
        R_HO = Rotation.random(random_state=rng).as_matrix()
        q, p_HO = self._aim(q0, radius, rng.uniform(-PLACEMENT_JITTER, PLACEMENT_JITTER, 3))
        # The way out of the hand: from the palm's proxies through the aimed centre.
        if len(self.palm_points):
            direction = p_HO - self.palm_points.mean(axis=0)
        else:
            direction = self.pad_normals(q).mean(axis=0)
        direction /= np.linalg.norm(direction)
        if rng.random() < ALIGNED_FRACTION:
            # The object's long axis along the direction the pads' normals and the way out leave most free.
            pads = self.pad_normals(q)
            a_H = np.linalg.eigh(pads.T @ pads + len(pads) * np.outer(direction, direction))[1][:, 0]
            spin = _rotation(self.long_axis * rng.uniform(0, 2 * np.pi))
            R_HO = _rotation_between(self.long_axis, a_H) @ spin
        # Back the object out of the hand until no fingertip, palm point or finger link overlaps it.
        centres = kin.centers(q)
        links = np.vstack([link_proxies(c) for c in kin.finger_chains(q)])
        hand_points = np.vstack([centres, self.palm_points, links])
        needed = np.concatenate([kin.radius, np.full(len(self.palm_points), SEARCH_CLEARANCE),
                                 self.link_clearance])
        for t in np.linspace(0.0, 2 * self.obj.extent, 41):
            if (surface.rough_distances((hand_points - p_HO - t * direction) @ R_HO) >= needed).all():
                p_HO = p_HO + t * direction
                break
        # The hand fits the surface (joints and the object's pose, the contacts sliding), and
        # the fingertips go onto the contacts by the scenario's exact IK.
        fit = self.fitter.fit(q, R_HO, p_HO)
        q, R_HO, p_HO, points, normals = fit.q, fit.R_HO, fit.p_HO, fit.points_O, fit.surface_normals_O
        if np.abs(fit.gaps).max() > FIT_GAP_TOLERANCE:
            return None, "the fingertips do not all reach the surface"
        if (np.einsum("fi,fi->f", fit.normals_O, normals) < np.cos(CREASE_ANGLE)).any():
            return None, "a contact sits on an edge or a crease"
        to_O = lambda points_H: (points_H - p_HO) @ R_HO  # noqa: E731
        targets_H = (points - kin.radius[:, None] * normals) @ R_HO.T + p_HO
        q, err = kin.newton_ik(targets_H, q)
        if not err.max() <= 1e-9:
            return None, "a fingertip cannot reach its contact"
        if kin.limit_margin(q).min() < ACCEPT_MARGIN:
            return None, "a joint is too near its limit"
        centers_H = kin.centers(q)
        directions_H = normals @ R_HO.T
        cos = np.einsum("fi,fi->f", directions_H, self.pad_normals(q))
        if (np.arccos(np.clip(cos, -1, 1)) > kin.pad_half_angles - PAD_ANGLE_MARGIN).any():
            return None, "a contact is off its pad"
        if len(self.palm_points) and surface.rough_distances(to_O(self.palm_points)).min() < MIN_CLEARANCE:
            return None, "the palm touches the object"
        links = np.vstack([link_proxies(c) for c in kin.finger_chains(q)])
        if (surface.rough_distances(to_O(links)) < self.link_clearance).any():
            return None, "a finger's link touches the object"
        apart = np.linalg.norm(centers_H[:, None] - centers_H[None], axis=2)
        needed = kin.radius[:, None] + kin.radius[None] + MIN_CLEARANCE
        if (apart + np.eye(len(apart)) * 1e9 < needed).any():
            return None, "two fingertips touch each other"
        F, why = self.loads_held(grasp_matrix(points, frames_from_normals(normals)))
        if why is not None:
            return None, why
        return _Candidate(index, F, points, q, R_HO, p_HO), None

    def loads_held(self, G) -> tuple[float, str | None]:
        """The GFO at the contacts of grasp matrix ``G`` (6, 3nc) with friction μ/1.25: F [N]
        against the planned gravity, and None, or why the contacts fail it or one of the other
        gravity directions asked (infeasible, or more than MAX_FORCE_RATIO× the weight)."""
        result = self.gfo.solve(G, self.w_ext)
        if not result.optimal:
            return np.nan, "the contacts cannot hold the object with friction μ/1.25 (GFO)"
        if result.F > MAX_FORCE_RATIO * self.weight:
            return result.F, (f"the contacts need more than {MAX_FORCE_RATIO:g}× the object's weight "
                              "(GFO, μ/1.25)")
        for d, w_ext in self.other_loads:  # ~50 µs each: a direction the validation will test
            other = self.gfo.solve(G, w_ext)
            if not other.optimal or other.F > MAX_FORCE_RATIO * self.weight:
                return result.F, ("the contacts cannot hold the object against gravity along "
                                  f"{_direction_name(d)} (GFO, μ/1.25, ≤ {MAX_FORCE_RATIO:g}× its weight)")
        return float(result.F), None

    # --- one round ------------------------------------------------------------------------
    def run_round(self, seed: int, attempt: int, name: str = "grasp", t0: float | None = None) -> RoundResult:
        """Round ``attempt`` of ``seed``: SAMPLES_PER_ROUND placements screened, the survivors
        given the full checks best first (``verify``)."""
        t_start = time.perf_counter()
        rng = np.random.default_rng([seed, attempt])
        out = RoundResult(attempt, None)
        errors = _draw_errors()
        survivors = []
        for i in range(SAMPLES_PER_ROUND):
            try:
                candidate, why = self._screen(i, rng)
            except errors as err:
                candidate, why = None, f"a surface query failed ({type(err).__name__})"
            out.samples += 1
            if candidate is None:
                out.reasons[why] += 1
            else:
                survivors.append(candidate)
                if len(survivors) >= ENOUGH_SURVIVORS:
                    break
        out.survivors = len(survivors)
        survivors.sort(key=lambda c: (c.F, c.index))
        for candidate in survivors[:MAX_VERIFIED]:
            scenario = self._scenario(candidate, name)
            out.verified += 1
            try:
                why, numbers = verify(scenario, hold=self.hold, checker=self.checker, kinematics=self.kin)
            except errors as err:
                why, numbers = f"a full check failed ({type(err).__name__}: {err})", {}
            if why:
                out.reasons[_kind(why)] += 1
                continue
            ev = numbers["evaluation"]
            X_OH = scenario.wrist_xyz, scenario.wrist_rpy
            # The contacts as the verified scenario gives them (its charts are built there), so
            # that the scenario written is the one verified.
            out.grasp = InitialGrasp(candidate.points_O, np.array(X_OH[0]), np.array(X_OH[1]), ev.q, ev.F,
                                     ev.inv_manipulability, ev.joint_limit_measure, numbers["clearance"],
                                     seed, attempt, time.perf_counter() - (t0 or t_start))
            break
        out.seconds = time.perf_counter() - t_start
        return out

    def _scenario(self, c: _Candidate, name: str):
        from pydrake.math import RollPitchYaw, RotationMatrix

        from .scenario import Scenario, SgiSettings, Weights

        R_OH, p_OH = c.R_HO.T, -c.R_HO.T @ c.p_HO
        rpy = RollPitchYaw(RotationMatrix(R_OH)).vector()
        return Scenario(name=name, object=self.spec, wrist_xyz=list(p_OH), wrist_rpy=list(rpy),
                        weights=Weights(1.0, 1.0, 1.0), sgi=SgiSettings(**SGI_SETTINGS),
                        contact_points={f: list(p) for f, p in zip(self.names, c.points_O, strict=True)},
                        initial_q=list(c.q), gravity=list(self.gravity), hand=self.hand.source,
                        fingers=self.fingers)


def _kind(reason: str) -> str:
    """A rejection reason without its numbers (what the tally counts)."""
    return re.sub(r"-?\d[\d.e+-]*", "…", reason.split(" (")[0])


def _scenario_data(obj_spec_data: dict, grasp: InitialGrasp, weights, gravity, name: str,
                   fingers, hand: str | None = None, subset: bool = False) -> dict:
    extra = {"hand": hand} if hand else {}
    if subset:
        extra["fingers"] = list(fingers)
    return {
        "name": name,
        **extra,
        "object": obj_spec_data,
        "contact_points": {f: [float(v) for v in p]
                           for f, p in zip(fingers, grasp.contact_points, strict=True)},
        "wrist_xyz": [float(v) for v in grasp.p_OH],
        "wrist_rpy": [float(v) for v in grasp.rpy],
        "initial_q": [float(v) for v in grasp.q],
        "weights": {"w1": weights[0], "w2": weights[1], "w3": weights[2]},
        "gravity": [float(g) for g in gravity],
        "sgi": dict(SGI_SETTINGS),
    }


EDGE_PROBE = 1e-4  # m: a contact's chart must reach this far in every direction


def _on_an_edge(charts, fingers, surface) -> str | None:
    """Why a contact sits on an edge of the surface (a cylinder's rim, a mesh's crease), or
    None. SGI moves every contact in its chart and re-centres the chart on it, so each chart
    must reach ``EDGE_PROBE`` in every direction; rebuilt at its own centre
    (``surface.local_chart``, as SGI's re-centring rebuilds it) it must keep its normal within
    ``CREASE_ANGLE`` (on a mesh's edge the facet a chart takes can flip: robosuite's bottle, a
    contact on the rim of its bottom's recess read the wall's normal, and the ceiling's 1e-18 m
    away); and rebuilt at the probes, within ``FEATURE_EDGE_ANGLE`` (a facet's plane reaches past
    the facet's border, where the surface turns: robosuite's cube, a contact on a face's border)."""
    from .objects.charts import ChartError

    probes = ((0.0, 0.0), (EDGE_PROBE, 0.0), (-EDGE_PROBE, 0.0), (0.0, EDGE_PROBE), (0.0, -EDGE_PROBE))
    for finger, chart in zip(fingers, charts, strict=True):
        for k, (du, dv) in enumerate(probes):
            try:
                p_OC, R_OC = chart.frame(du, dv)
                n_rebuilt = surface.local_chart(p_OC).frame(0.0, 0.0)[1][:, 2]
            except ChartError:
                return f"the {finger} contact sits on an edge of the surface (its chart cannot move it on)"
            if not n_rebuilt @ R_OC[:, 2] >= np.cos(CREASE_ANGLE if k == 0 else FEATURE_EDGE_ANGLE):
                turn = float(np.degrees(np.arccos(np.clip(n_rebuilt @ R_OC[:, 2], -1.0, 1.0))))
                return (f"the {finger} contact sits on an edge of the surface (the surface's normal turns "
                        f"{turn:.3g}° within {EDGE_PROBE * 1e3:g} mm of it)")
    return None


def verify(scenario, hold: bool = True, checker=None, kinematics=None) -> tuple[str | None, dict]:
    """Check a scenario's initial grasp as ``init`` promises: (why it fails or None, numbers).
    With ``hold`` the last check is the simulated hold check of the grasp; ``checker`` is a
    ``CollisionChecker`` of the scenario's object and ``kinematics`` a HandKinematics of its
    hand and fingers to reuse (default: new ones)."""
    from .evaluation import GfoInfeasibleError
    from .hands.kinematics import IkError
    from .sgi import object_pose_in_hand

    problem = scenario.problem(kinematics)
    try:
        ev = problem.evaluate(scenario.initial_parameters, np.array(scenario.initial_q))
    except GfoInfeasibleError as err:
        return f"the GFO does not hold the object ({err})", {}
    except IkError as err:
        return f"a fingertip cannot reach its contact ({err})", {}
    from .gfo import GfoSolver
    from .hold import FRICTION_MARGIN

    held = GfoSolver(problem.num_contacts, problem.friction / FRICTION_MARGIN).solve(ev.G, problem.w_ext)
    if not held.optimal:
        return (f"the GFO needs more friction than μ/{FRICTION_MARGIN:g}, the hold check's margin",
                {"F": ev.F})
    kin = problem.kinematics
    margin = float(kin.limit_margin(ev.q).min())
    pad_excess = kin.pad_angles(ev.q, ev.directions) - kin.pad_half_angles
    pad = float((pad_excess + kin.pad_half_angles)[np.argmax(pad_excess)])
    from .collision import CollisionChecker

    checker = checker or CollisionChecker(scenario.object, hand=problem.hand, fingers=problem.fingers)
    report = checker.check(ev.q, object_pose_in_hand(ev.p))
    numbers = {"F": ev.F, "inv_manipulability": ev.inv_manipulability, "Q": ev.joint_limit_measure,
               "joint_margin": margin, "pad_angle": pad, "clearance": report.min_distance,
               "tip_penetration": report.tip_penetration, "evaluation": ev}
    edge = _on_an_edge(problem.charts, problem.fingers, problem.object.surface)
    if edge:
        return edge, numbers
    if not ev.torques_within_limits:
        return (f"the GFO forces need {ev.torque_ratio:.3g}× a joint's effort limit (τ = Jᵀf beyond the "
                "actuators)", numbers)
    if margin < ACCEPT_MARGIN:
        return f"a joint is {margin:.3g} rad from its limit (need {ACCEPT_MARGIN})", numbers
    if pad_excess.max() > 0:
        return f"a contact is {np.degrees(pad):.3g}° off its pad's normal", numbers
    if report.min_distance < MIN_CLEARANCE:
        return (f"the clearance is {report.min_distance * 1e3:.3g} mm (need {MIN_CLEARANCE * 1e3:g} mm)",
                numbers)
    if report.collides(MIN_CLEARANCE):
        return f"a distal link sinks {report.tip_penetration * 1e3:.3g} mm into the object", numbers
    if hold:
        from .hold import hold_check

        held = hold_check(scenario, ev, grasp="initial", stop_when_decided=True)
        numbers["hold"] = held
        if not held.held:
            return "the hold check does not hold it (simulated, 2 s and the 60 s creep projection)", numbers
    return None, numbers


# --- the driver: rounds in order, on this process or on a pool --------------------------------
_WORKER: dict = {}  # a pool worker's GraspSearch (built once by _worker_start)


def _worker_start(*setup) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver stops the pool itself
    _WORKER["search"] = GraspSearch(*setup)


def _worker_round(seed: int, attempt: int, name: str) -> RoundResult:
    return _WORKER["search"].run_round(seed, attempt, name)


def _distinct(grasp: InitialGrasp, kept: list[InitialGrasp]) -> bool:
    return all(np.linalg.norm(grasp.contact_points - other.contact_points, axis=1).max() >= DISTINCT_CONTACT
               for other in kept)


def _rounds(search: GraspSearch | None, setup: tuple, seed: int, attempts: int, name: str, workers: int):
    """Yield RoundResults in attempt order; rounds run ahead on ``workers`` processes."""
    if workers <= 1:
        for k in range(attempts):
            yield search.run_round(seed, k, name)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_start, initargs=setup)
    try:
        pending = {}
        submitted = 0
        for k in range(attempts):
            while submitted < attempts and submitted < k + 2 * workers:
                pending[submitted] = pool.submit(_worker_round, seed, submitted, name)
                submitted += 1
            yield pending.pop(k).result()
    finally:  # rounds still running are not needed: stop their workers now
        processes = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()


def find_initial_grasps(spec, obj_spec_data: dict, seed: int = 0, gravity=(0.0, 0.0, -9.81), count: int = 1,
                        attempts: int = 40, time_limit: float = 120.0, name: str = "grasp", progress=None,
                        hand: str | None = None, fingers=None, models: dict | None = None, workers: int = 1,
                        hold: bool = True, gravity_directions: int = 0
                        ) -> tuple[list[tuple[InitialGrasp, dict]], str]:
    """Up to ``count`` distinct grasps of the object ``spec`` (ObjectSpec; ``obj_spec_data`` its
    YAML block) for ``seed`` with ``hand`` (a packaged hand's name or a hand YAML path; default
    the DLR/HIT II) and ``fingers`` (names; default all), each with the complete scenario (a
    dict) that ``run`` accepts, in round order; and the tally of the rejections. At most
    ``attempts`` rounds and about ``time_limit`` s. ``progress(line)`` hears one line per round.
    ``workers`` > 1 runs rounds on that many spawned processes (the same grasps). ``models``, a
    dict kept by the caller, holds the search's models between calls (a batch worker builds
    them once). ``hold=False`` leaves out the simulated hold check (not for ``init``);
    ``gravity_directions`` N > 0 asks that the contacts can hold the object against gravity
    along each of the hold check's first N directions too (GraspSearch)."""
    from .hands import load_hand

    t0 = time.perf_counter()
    hand_model = load_hand(hand)
    setup = (spec, hand_model, list(fingers or []) or None, tuple(float(g) for g in gravity), hold,
             int(gravity_directions))
    models = {} if models is None else models
    key = (hand_model.source, tuple(fingers or ()), spec.geometry_key(), setup[3], hold, spec.mass,
           spec.friction, setup[5])
    search = models.get(key)
    if search is None and workers <= 1:
        search = models[key] = GraspSearch(*setup)
    names = [f.name for f in hand_model.select(fingers)]
    hand_ref = None if hand is None else (hand if hand_model.source.endswith(f"{hand}.hand.yaml")
                                          else hand_model.source)
    found: list[tuple[InitialGrasp, dict]] = []
    kept: list[InitialGrasp] = []
    reasons: Counter = Counter()
    rounds = 0
    for result in _rounds(search, setup, seed, attempts, name, workers):
        rounds += 1
        reasons.update(result.reasons)
        grasp = result.grasp
        if grasp is not None and not _distinct(grasp, kept):
            reasons["the grasp repeats one found before (every contact within 1 cm)"] += 1
            grasp = None
        if grasp is not None:
            grasp.wall_time_s = time.perf_counter() - t0
            kept.append(grasp)
            weights = (1 / grasp.F, 1 / grasp.inv_manipulability, 1 / grasp.joint_limit_measure)
            weights = tuple(float(f"{w:.6g}") for w in weights)
            grasp_name = name if count == 1 else f"{name}_{len(found):03d}"
            found.append((grasp, _scenario_data(obj_spec_data, grasp, weights, gravity, grasp_name, names,
                                                hand_ref, bool(fingers))))
        if progress:
            if grasp is not None:
                line = (f"attempt {result.attempt}: grasp {len(found)} of {count} (F = {grasp.F:.4g} N, "
                        f"clearance {grasp.clearance * 1e3:.2f} mm; {result.samples} placements, "
                        f"{result.survivors} passed the cheap checks)")
            else:
                top = result.reasons.most_common(1)
                line = (f"attempt {result.attempt}: no grasp ({result.samples} placements, "
                        f"{result.survivors} passed the cheap checks"
                        + (f"; most: {top[0][0]}" if top else "") + ")")
            progress(line)
        if len(found) >= count:
            break
        if time.perf_counter() - t0 > time_limit:
            if rounds < attempts:
                reasons[f"the time limit of {time_limit:g} s was reached"] += 1
            break
    tally = "; ".join(f"{n}× {kind}" for kind, n in sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0])))
    tally = f"{rounds} attempts (seed {seed}): {tally}"
    if len(found) < count:
        tally += f". What to try: {_advice(reasons, names, hand_model, spec)}"
    return found, tally


def _advice(reasons: Counter, names: list, hand_model, spec) -> str:
    """What a user may change when the search came up short, from its commonest reason."""
    from .objects.spec import build_object

    top = reasons.most_common(1)[0][0] if reasons else ""
    tips = []
    if "cannot hold the object" in top and len(names) < len(hand_model.fingers):
        tips.append(f"all {len(hand_model.fingers)} of the hand's fingers (leave out --fingers): on flat "
                    f"faces {len(names)} pads rarely hold (robosuite's bread: none with thumb, index and "
                    "middle in 4 rounds, a grasp in 3 of 4 with five)")
    elif "edge or a crease" in top:
        tips.append("more --attempts: flat faces with sharp edges leave few contacts inside a face")
    elif "do not all reach" in top:
        extent = build_object(spec).extent
        tips.append(f"check the object's size (its surface reaches {extent * 100:.3g} cm from its centre of "
                    "mass) against the hand's reach, or its units/scale/size")
    tips.append("another --seed or more --attempts")
    return "; ".join(tips)


def find_initial_grasp(spec, obj_spec_data: dict, seed: int = 0, gravity=(0.0, 0.0, -9.81),
                       attempts: int = 40, time_limit: float = 120.0, name: str = "grasp",
                       progress=None, hand: str | None = None, fingers=None,
                       models: dict | None = None, workers: int = 1,
                       hold: bool = True, gravity_directions: int = 0) -> tuple[InitialGrasp, dict]:
    """The first grasp ``find_initial_grasps`` finds (see there) and its scenario (a dict).
    Raises NoGraspFound, counting the reasons, when no round finds one within the budget."""
    found, tally = find_initial_grasps(spec, obj_spec_data, seed, gravity, 1, attempts, time_limit, name,
                                       progress, hand, fingers, models, workers, hold, gravity_directions)
    if not found:
        raise NoGraspFound(f"no feasible grasp in {tally}")
    return found[0]
