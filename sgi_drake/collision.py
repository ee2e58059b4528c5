"""Collision checks with real geometry: SceneGraph signed distances between the hand's
links and between hand and object, with the hand frame H as the world frame.

Capsule–capsule distances are computed here, in closed form, not taken from SceneGraph: for
that pair Drake 1.51 goes through FCL's GJK, whose answers along SGI runs of the DLR/HIT II
were up to 16 mm too large (a pair of proximal links 2.87 mm apart reported at 18.9 mm, and
so left out of a query with a 1 cm limit; 27 % of the pairs within 2 cm off by more than
1 µm). The distance of two capsules is that of their segments minus both radii, exact, with
the segments' closest points as in Ericson, Real-Time Collision Detection, §5.1.9.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .hands.kinematics import finger_position_indices, resting_fingers, set_finger_positions
from .jit import kernel
from .models import add_hand, add_object, make_parser
from .objects.spec import MESH_TIP_TOLERANCE, TIP_TOLERANCE, build_object  # noqa: F401  (their old home)

# A fingertip may overlap the object it touches by the object's ``tip_tolerance``
# (objects.spec: TIP_TOLERANCE, MESH_TIP_TOLERANCE, or a cloud's own) [m].
# SGI's clearance checks: signed-distance pairs farther apart than 1 cm do not matter to a
# millimetre margin [m] (``sgi.QUERY_DISTANCE``).
SGI_QUERY_DISTANCE = 0.01
# check_near's first (full) query measures the pairs within this many query distances; every
# other pair starts bounded by it: a farther reach costs SceneGraph little (the bottle: 0.65
# against 0.59 ms at 2 against 1 cm), and vouches for more of the steps that follow.
NEAR_LIST_FACTOR = 2.5


@dataclass
class CollisionReport:
    """``min_distance`` [m] over the checked pairs (hand–hand between different fingers
    or finger–palm, and hand–object except each touching fingertip), the closest
    ``pair`` (geometry names), and ``tip_penetration`` [m], the deepest overlap of a
    distal link with the object (≈ 0 for a fingertip touching on its sphere)."""

    min_distance: float
    pair: tuple[str, str]
    tip_penetration: float
    tip_tolerance: float = TIP_TOLERANCE  # the overlap a touching fingertip may have [m]

    @property
    def clearance(self) -> float:
        """``min_distance``, or minus the tip penetration where a fingertip sinks in."""
        return self.min_distance if self.tip_penetration <= self.tip_tolerance else -self.tip_penetration

    def collides(self, margin: float) -> bool:
        return self.min_distance < margin or self.tip_penetration > self.tip_tolerance


@kernel
def _capsule_distances(poses, rows, p_BC, z_B, halves, radii, pairs):
    """Signed distances (n,) [m] of capsule pairs (n, 2) (indices), and the parameters (n, 2) of
    the closest points on the two segments (from −half to +half: 0 to 1). Capsule k is the
    segment c_k ± halves[k]·a_k thickened by radii[k], its centre c_k = R p_BC[k] + p and unit
    axis a_k = R z_B[k] from its body's pose [R p] = poses[rows[k]] (3 × 4). The segments'
    closest points minimise a convex quadratic over [0, 1]²: the unclamped minimiser clamped on
    one segment, the other's parameter from it, clamped and the first recomputed (parallel
    segments: any point of the first, s = 0). Scalar arithmetic: no temporary arrays."""
    n = pairs.shape[0]
    out = np.empty(n)
    params = np.empty((n, 2))  # the closest points' parameters s, t along each segment
    c = np.empty((2, 3))  # the two segments' first ends …
    d = np.empty((2, 3))  # … and their end − first end
    for k in range(n):
        i, j = pairs[k, 0], pairs[k, 1]
        for m in range(2):
            g = pairs[k, m]
            X = poses[rows[g]]
            length = 2.0 * halves[g]
            for r in range(3):
                center = X[r, 0] * p_BC[g, 0] + X[r, 1] * p_BC[g, 1] + X[r, 2] * p_BC[g, 2] + X[r, 3]
                d[m, r] = length * (X[r, 0] * z_B[g, 0] + X[r, 1] * z_B[g, 1] + X[r, 2] * z_B[g, 2])
                c[m, r] = center - 0.5 * d[m, r]
        d1x, d1y, d1z = d[0, 0], d[0, 1], d[0, 2]
        d2x, d2y, d2z = d[1, 0], d[1, 1], d[1, 2]
        rx, ry, rz = c[0, 0] - c[1, 0], c[0, 1] - c[1, 1], c[0, 2] - c[1, 2]
        a = d1x * d1x + d1y * d1y + d1z * d1z
        e = d2x * d2x + d2y * d2y + d2z * d2z
        f = d2x * rx + d2y * ry + d2z * rz
        if a <= 1e-300 and e <= 1e-300:
            s = t = 0.0
        elif a <= 1e-300:
            s, t = 0.0, min(max(f / e, 0.0), 1.0)
        else:
            cc = d1x * rx + d1y * ry + d1z * rz
            if e <= 1e-300:
                s, t = min(max(-cc / a, 0.0), 1.0), 0.0
            else:
                b = d1x * d2x + d1y * d2y + d1z * d2z
                denom = a * e - b * b
                s = min(max((b * f - cc * e) / denom, 0.0), 1.0) if denom > 1e-14 * a * e else 0.0
                t = (b * s + f) / e
                if t < 0.0:
                    s, t = min(max(-cc / a, 0.0), 1.0), 0.0
                elif t > 1.0:
                    s, t = min(max((b - cc) / a, 0.0), 1.0), 1.0
        gx = rx + s * d1x - t * d2x
        gy = ry + s * d1y - t * d2y
        gz = rz + s * d1z - t * d2z
        out[k] = np.sqrt(gx * gx + gy * gy + gz * gz) - radii[i] - radii[j]
        params[k, 0], params[k, 1] = s, t
    return out, params


# check_near's movers beside the used fingers (0, 1, …): the palm and the object.
PALM, OBJECT = -2, -1


@kernel
def _object_motion(X0, X, lever):
    """How far [m] a point of the object within ``lever`` of H's origin went from X0 to X
    (X_HO, 3 × 4): ‖t‖ + θ·lever for its motion p ↦ R p + t in H (R = R_X R_X0ᵀ), θ from
    ‖R − I‖_F = 2√2 sin(θ/2), accurate for small θ (unlike the trace)."""
    frobenius = 0.0
    shift = 0.0
    for i in range(3):
        t_i = X[i, 3]
        for j in range(3):
            r_ij = X[i, 0] * X0[j, 0] + X[i, 1] * X0[j, 1] + X[i, 2] * X0[j, 2]
            t_i -= r_ij * X0[j, 3]
            frobenius += (r_ij - (1.0 if i == j else 0.0)) ** 2
        shift += t_i * t_i
    angle = 2.0 * np.arcsin(min(1.0, np.sqrt(frobenius) / (2.0 * np.sqrt(2.0))))
    return np.sqrt(shift) + angle * lever


@kernel
def _geometry_motions(poses0, poses, rows, radii, levers, fixed, on_object, dq, moved_object):
    """How far [m] any point of each geometry went between two configurations: the lesser of
    two bounds. Its body's rigid motion, from its poses X_HB0 to X_HB (``poses0``, ``poses``
    (nb, 3, 4), the geometry's body at ``rows``): p ↦ R R0ᵀ (p − p0) + p moves a point r from
    the body's origin at most ‖p − p0‖ + 2 sin(θ/2)·r, θ the angle of R R0ᵀ (2 sin(θ/2) =
    ‖R R0ᵀ − I‖_F / √2, the matrix's largest singular value), r ≤ ``radii`` (inf: unknown
    shape). And its joint bound: Σ_k lever_k·|Δq_k| (a finger's ``levers`` row, |``dq``|), or
    ``moved_object`` for the object's; 0 for the palm's and the resting fingers' (``fixed``).
    (The rigid bound grows by 1e-12 of itself and 1e-15 m: rounding never makes it too small.)"""
    ng = rows.size
    out = np.empty(ng)
    for g in range(ng):
        if fixed[g]:
            out[g] = 0.0
            continue
        if on_object[g]:
            joint = moved_object
        else:
            joint = 0.0
            for k in range(dq.size):
                joint += levers[g, k] * abs(dq[k])
        A, B = poses0[rows[g]], poses[rows[g]]
        frobenius = 0.0
        shift = 0.0
        for i in range(3):
            shift += (B[i, 3] - A[i, 3]) ** 2
            for j in range(3):
                r_ij = B[i, 0] * A[j, 0] + B[i, 1] * A[j, 1] + B[i, 2] * A[j, 2]
                frobenius += (r_ij - (1.0 if i == j else 0.0)) ** 2
        rigid = (np.sqrt(shift) + np.sqrt(frobenius / 2.0) * radii[g]) * (1.0 + 1e-12) + 1e-15
        out[g] = min(joint, rigid)
    return out


@kernel
def _near_bounds(poses_last, poses_full, poses, dq_last, dq_full, moved_last, moved_full, rows, radii, levers,
                 fixed, on_object, slots, distances, distances_full):
    """check_near's lower bounds of every pair's distance now (n,) [m]: the greater of its
    bound at the last call and at the full query, each less its two geometries' motions
    since (``_geometry_motions``)."""
    last = _geometry_motions(poses_last, poses, rows, radii, levers, fixed, on_object, dq_last, moved_last)
    full = _geometry_motions(poses_full, poses, rows, radii, levers, fixed, on_object, dq_full, moved_full)
    n = slots.shape[0]
    out = np.empty(n)
    for k in range(n):
        a, b = slots[k, 0], slots[k, 1]
        out[k] = max(distances[k] - (last[a] + last[b]), distances_full[k] - (full[a] + full[b]))
    return out


@dataclass
class _NearPairs:
    """check_near's state: the joints q, object pose X_HO (3×4) and the bodies' poses
    (``_Movers.poses``) it last saw; every weighed pair (finger or None, id_A, id_B, _:
    ``_EveryPair``), their two geometries' rows in ``_Movers`` (n, 2), lower bounds of their
    distances at (q, X_HO) (n,) [m]; the full query's configuration (``q_full``, ``X_full``,
    ``poses_full``) and the bounds there (``distances_full``: the distances it measured, within
    NEAR_LIST_FACTOR query distances, and that distance for the others); each pair's index
    among the capsule pairs (−1: not one), and whether it is a touching fingertip's (n,)."""

    q: np.ndarray
    X_HO: object
    poses: np.ndarray
    pairs: list
    slots: np.ndarray
    distances: np.ndarray
    q_full: np.ndarray
    X_full: object
    poses_full: np.ndarray
    distances_full: np.ndarray
    capsule: np.ndarray
    tips: np.ndarray


@dataclass
class _EveryPair:
    """check_near's list of every weighed pair (``CollisionChecker._every_pair``): (finger or
    None, id_A, id_B) in ``check``'s order, the same with a distance slot (``_NearPairs.pairs``),
    their geometries' rows in ``_Movers`` (n, 2), capsule-pair indices (−1: none) and whether
    each is a touching fingertip's (n,)."""

    pairs: list
    entries: list
    slots: np.ndarray
    capsule: np.ndarray
    tips: np.ndarray


@dataclass
class _Movers:
    """check_near's table of every geometry's motion bounds (``_geometry_motions``): its row
    ``slot`` {geometry: k}, its body's row among ``bodies`` (plant body indices), its farthest
    point from its body's origin ``radii`` [m] (inf: unknown), its joint levers (ng, n) and
    whether it is fixed in H (the palm, a resting finger) or the object's."""

    slot: dict
    bodies: list
    rows: np.ndarray
    radii: np.ndarray
    levers: np.ndarray
    fixed: np.ndarray
    on_object: np.ndarray
    plant: object
    plant_context: object

    def poses(self) -> np.ndarray:
        """The bodies' poses X_HB (nb, 3, 4) at the plant context's state."""
        X_WB = self.plant.get_body_poses_output_port().Eval(self.plant_context)
        return np.array([X_WB[b].GetAsMatrix34() for b in self.bodies])


class CollisionChecker:
    """Hand (palm welded at the world = H) and a free object posed at X_HO."""

    def __init__(self, obj, query_distance: float = 0.05, hand=None, fingers=None,
                 reach: tuple[float, float] | None = None):
        """``obj``: the scenario's ``ObjectSpec`` or its ``GraspedObject``; ``hand`` a
        ``hands.Hand`` (default the DLR/HIT II) and ``fingers`` the names of those in use (the
        others stay at rest, and their tips count as links, not as touching fingertips).
        ``reach`` = (hand, finger) [m], ``HandKinematics.reach``: what ``check_near`` bounds
        the motion of the hand's points with (without it, ``check_near`` is ``check``)."""
        from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
        from pydrake.systems.framework import DiagramBuilder

        from .hands import load_hand

        self.hand = hand if hand is not None else load_hand()
        self.fingers = self.hand.select(fingers)
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
        parser = make_parser(plant)
        add_hand(plant, parser, hand=self.hand)
        self.object_instance = add_object(plant, obj, parser)
        object_name = obj.shape if hasattr(obj, "shape") else obj.name
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(self.hand.palm_frame))
        plant.Finalize()
        self.plant, self.scene_graph = plant, scene_graph
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = plant.GetMyContextFromRoot(self.context)
        self.sg_context = scene_graph.GetMyContextFromRoot(self.context)
        self.object_body = plant.GetBodyByName(object_name)
        built = obj if hasattr(obj, "surface") else build_object(obj)
        self.tip_tolerance = built.tip_tolerance
        inspector = scene_graph.model_inspector()
        self._body_of = {}
        for geometry in inspector.GetAllGeometryIds():
            body = plant.GetBodyFromFrameId(inspector.GetFrameId(geometry))
            self._body_of[geometry] = body.name()
        self._finger_of = _fingers_of_bodies(plant, self.hand)
        self._tip_of = {f.tip_link: f.name for f in self.fingers}
        self.query_distance = query_distance
        self._list_distance = NEAR_LIST_FACTOR * query_distance
        self._index = finger_position_indices(plant, self.fingers)
        self._rest = resting_fingers(plant, self.hand, self.fingers)
        self.reach = reach
        self._finger_starts = np.cumsum([0] + [f.num_joints for f in self.fingers[:-1]]).astype(np.int64)
        self._capsules = _Capsules.of(inspector, self._weighed, plant, self.plant_context)
        # SceneGraph need not measure the hand's capsule pairs (this class does, exactly).
        from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

        hand_capsules = [g for g in self._capsules.ids if self._body_of[g] != self.object_body.name()]
        scene_graph.collision_filter_manager(self.sg_context).Apply(
            CollisionFilterDeclaration().ExcludeWithin(GeometrySet(hand_capsules)))
        # The moving part of every geometry for check_near: the object, the palm (with the
        # fingers at rest, fixed in H), or a used finger, by its index in ``fingers``.
        used = {f.name: i for i, f in enumerate(self.fingers)}
        self._mover = {g: (OBJECT if b == self.object_body.name() else used.get(self._finger_of.get(b), PALM))
                       for g, b in self._body_of.items()}
        self._lever = self._geometry_levers() if reach is not None else {}
        self._movers = self._movers_table() if reach is not None else None
        if self._movers is not None:  # the capsules' bodies among the movers'
            rows = [self._movers.bodies.index(int(b)) for b in self._capsules.body_list]
            self._capsule_bodies = np.array(rows, dtype=np.int64)
        self._near = None  # check_near's state (_NearPairs)
        self._pairs_table = None  # check_near's list of every weighed pair (_EveryPair)
        self.full_queries = self.pair_queries = 0  # check_near's counts of each kind of query
        self.fallbacks = 0  # pairs FCL could not measure (``_pair_distance``)

    def _geometry_levers(self) -> dict:
        """{geometry of a used finger: levers (n,)}, check_near's bound of how far its points
        move: at most Σ_k lever_k·|Δq_k| over the independent joints q. A plant joint j
        upstream of the geometry's link moves its points at most r_j·|Δθ_j|, r_j the distance
        from the joint's origin (on its axis) to the farthest point: the joint origins' spacing
        up the chain to the link's own joint plus that point's distance from it, the same in
        every configuration; θ = C q + c gives lever_k = Σ_j |C_jk|·r_j. Never above the
        finger's reach (``reach``); shapes without a known extent keep it."""
        plant, ctx = self.plant, self.plant_context
        inspector = self.scene_graph.model_inspector()
        joint_of_child = {plant.get_joint(j).child_body().name(): plant.get_joint(j)
                          for j in plant.GetJointIndices()}
        finger_reach = self.reach[1]
        n = sum(f.num_joints for f in self.fingers)
        out = {}
        for g, body_name in self._body_of.items():
            f = self._mover[g]
            if f < 0:
                continue  # the palm (and resting fingers) or the object
            finger = self.fingers[f]
            own = slice(self._finger_starts[f], self._finger_starts[f] + finger.num_joints)
            lever = np.zeros(n)
            lever[own] = finger_reach
            out[g] = lever
            # The finger joint whose child carries the geometry (a welded body: walk up).
            walk = body_name
            while walk in joint_of_child and joint_of_child[walk].name() not in finger.joints:
                walk = joint_of_child[walk].parent_body().name()
            if walk not in joint_of_child:
                continue
            last = finger.joints.index(joint_of_child[walk].name())
            extent = _shape_extent(inspector.GetShape(g))
            if extent is None:
                continue
            points, pad = extent
            X_WG = plant.GetBodyByName(body_name).EvalPoseInWorld(ctx).multiply(inspector.GetPoseInFrame(g))
            origins = np.array([plant.GetJointByName(j).frame_on_child().CalcPoseInWorld(ctx).translation()
                                for j in finger.joints[: last + 1]])
            farthest = np.linalg.norm(points @ X_WG.rotation().matrix().T + X_WG.translation() - origins[-1],
                                      axis=1).max() + pad
            spacing = np.linalg.norm(np.diff(origins, axis=0), axis=1)  # (last,)
            r = np.zeros(len(finger.joints))
            r[: last + 1] = farthest + np.concatenate([np.cumsum(spacing[::-1])[::-1], [0.0]])
            lever[own] = np.minimum(np.abs(finger.coupling).T @ r, finger_reach)
        return out

    def _movers_table(self) -> _Movers:
        """check_near's ``_Movers``: every geometry's body, extent and levers."""
        inspector = self.scene_graph.model_inspector()
        plant = self.plant
        slot, bodies, rows, radii, levers, fixed, on_object = {}, [], [], [], [], [], []
        n = sum(f.num_joints for f in self.fingers)
        for g, body_name in self._body_of.items():
            if inspector.GetProximityProperties(g) is None:
                continue  # (no pair has it)
            body = int(plant.GetBodyByName(body_name).index())
            if body not in bodies:
                bodies.append(body)
            slot[g] = len(rows)
            rows.append(bodies.index(body))
            extent = _shape_extent(inspector.GetShape(g))
            if extent is None:
                radii.append(np.inf)
            else:
                points, pad = extent
                X_BG = inspector.GetPoseInFrame(g)
                p_BP = points @ X_BG.rotation().matrix().T + X_BG.translation()
                radii.append(float(np.linalg.norm(p_BP, axis=1).max()) + pad)
            levers.append(self._lever.get(g, np.zeros(n)))
            fixed.append(self._mover[g] == PALM)
            on_object.append(self._mover[g] == OBJECT)
        return _Movers(slot, bodies, np.array(rows, dtype=np.int64), np.array(radii),
                       np.array(levers).reshape(-1, n), np.array(fixed), np.array(on_object), plant,
                       self.plant_context)

    def _weighed(self, id_A, id_B) -> bool:
        """Whether the checks weigh the pair: hand–object, or links of different fingers (or a
        finger's and the palm's)."""
        a, b = self._body_of[id_A], self._body_of[id_B]
        obj = self.object_body.name()
        return obj in (a, b) or self._finger_of.get(a, "palm") != self._finger_of.get(b, "palm")

    def set_state(self, q: np.ndarray, X_HO) -> None:
        set_finger_positions(self.plant, self.plant_context, q, self.fingers, self._index, self._rest)
        self.plant.SetFreeBodyPose(self.plant_context, self.object_body, X_HO)

    def _weighed_pairs(self, q: np.ndarray, X_HO, within: float | None = None):
        """(query, [(finger or None, id_A, id_B, signed distance)]) at joints q with the object
        at X_HO: the pairs closer than ``within`` (default the query distance) that the checks
        weigh. ``finger`` names a touching distal link against the object; pairs within one
        finger are left out (adjacent links overlap at the joints)."""
        self.set_state(q, X_HO)
        query = self.scene_graph.get_query_output_port().Eval(self.sg_context)
        obj = self.object_body.name()
        out = []
        for id_A, id_B, distance in self._distances(query, within):
            if not self._weighed(id_A, id_B):
                continue
            a, b = self._body_of[id_A], self._body_of[id_B]
            tip = self._tip_of.get(b if a == obj else a) if obj in (a, b) else None
            out.append((tip, id_A, id_B, distance))
        return query, out

    def check(self, q: np.ndarray, X_HO) -> CollisionReport:
        """Signed distances at joints q (n,) with the object at X_HO (RigidTransform)."""
        return self._report(*self._weighed_pairs(q, X_HO))

    def check_near(self, q: np.ndarray, X_HO) -> CollisionReport:
        """``check(q, X_HO)``, the same report, from a few pair queries instead of all pairs.

        It keeps lower bounds of every weighed pair's distance at the configuration it last
        saw and at its first call's full query (which measures the pairs within
        NEAR_LIST_FACTOR query distances; the others are at least that far). Between
        two configurations no point of a geometry moved more than the lesser of two bounds
        (``_geometry_motions``): its body's rigid motion, ‖Δp_HB‖ + 2 sin(θ/2)·r with θ the
        body's turn and r the geometry's farthest point from the body's origin; and its joint
        bound, Σ_k lever_k·|Δq_k| for a finger's (``_geometry_levers``) or, for the object's
        points within reach of the hand (‖p_HP‖ ≤ reach_hand + query distance),
        ‖t‖ + θ·(reach_hand + query distance), (θ, t) the object's motion in H. So a pair's
        distance fell by at most its two geometries' motions: its bound is the greater of those
        from the last call and from the full query. Pairs are queried in the order of their
        bounds until the next bound is above the least distance found: that least distance, its
        pair and the fingertips' penetration are a full query's (pairs in ``check``'s order,
        so that ties go the same way). The queried pairs' bounds become their distances."""
        if self.reach is None:
            return self.check(q, X_HO)
        q = np.asarray(q, float)
        if self._near is not None:
            return self._check_from(self._near, q, X_HO)
        self.full_queries += 1
        # (The report weighs only the pairs within the query distance; the farther ones in
        # the list let later calls vouch for more motion.)
        query, pairs = self._weighed_pairs(q, X_HO, self._list_distance)
        table = self._every_pair(query)
        measured = {(a, b): d for _, a, b, d in pairs} | {(b, a): d for _, a, b, d in pairs}
        # The pairs farther than the list distance: at least that far.
        distances = np.array([measured.get((a, b), self._list_distance) for _, a, b in table.pairs])
        X = X_HO.GetAsMatrix34()
        poses = self._movers.poses()
        self._near = _NearPairs(q.copy(), X, poses, table.entries, table.slots, distances, q.copy(), X, poses,
                                distances.copy(), table.capsule, table.tips)
        return self._report(query, pairs)

    def _every_pair(self, query) -> _EveryPair:
        """check_near's list of every weighed pair, in the order ``check`` reports them
        (SceneGraph's pairs by their ids, then the capsule pairs), built once."""
        if self._pairs_table is None:
            capsules = self._capsules
            obj = self.object_body.name()
            scene = sorted(((a, b) if a.get_value() < b.get_value() else (b, a)
                            for a, b in query.inspector().GetCollisionCandidates()
                            if self._weighed(a, b) and (a, b) not in capsules.index),
                           key=lambda pair: (pair[0].get_value(), pair[1].get_value()))
            pairs = scene + list(capsules.pairs)
            entries = []
            for a, b in pairs:
                A, B = self._body_of[a], self._body_of[b]
                tip = self._tip_of.get(B if A == obj else A) if obj in (A, B) else None
                entries.append((tip, a, b, np.nan))
            slot = self._movers.slot
            self._pairs_table = _EveryPair(
                [(tip, a, b) for tip, a, b, _ in entries], entries,
                np.array([(slot[a], slot[b]) for a, b in pairs], dtype=np.int64).reshape(-1, 2),
                np.array([capsules.index.get(pair, -1) for pair in pairs], dtype=np.int64),
                np.array([tip is not None for tip, *_ in entries], dtype=bool))
        return self._pairs_table

    def _motions(self, q0: np.ndarray, X0: np.ndarray, poses0: np.ndarray, q: np.ndarray, X: np.ndarray,
                 poses: np.ndarray) -> np.ndarray:
        """How far [m] any point of each geometry (``_Movers`` rows) went from (q0, X_HO = X0,
        body poses ``poses0``) to (q, X, ``poses``): ``_geometry_motions``, the object's joint
        bound with the hand's reach plus the query distance as its lever."""
        moved_object = _object_motion(X0, X, self.reach[0] + self.query_distance)
        m = self._movers
        return _geometry_motions(poses0, poses, m.rows, m.radii, m.levers, m.fixed, m.on_object, q - q0,
                                 moved_object)

    def _check_from(self, near: _NearPairs, q: np.ndarray, X_HO) -> CollisionReport:
        """check_near from its state ``near``."""
        X = X_HO.GetAsMatrix34()
        self.set_state(q, X_HO)
        poses = self._movers.poses()
        lever = self.reach[0] + self.query_distance
        m = self._movers
        bounds = _near_bounds(near.poses, near.poses_full, poses, q - near.q, q - near.q_full,
                              _object_motion(near.X_HO, X, lever), _object_motion(near.X_full, X, lever),
                              m.rows, m.radii, m.levers, m.fixed, m.on_object, near.slots, near.distances,
                              near.distances_full)
        query = self.scene_graph.get_query_output_port().Eval(self.sg_context)
        # The capsule pairs that could matter, in one batch (closed form).
        exact = (near.capsule >= 0) & (bounds < self.query_distance)
        if exact.any():
            bounds[exact] = self._capsules.distances(query, near.capsule[exact], poses[self._capsule_bodies])
            self.pair_queries += int(exact.sum())
        tips = near.tips & ~exact & (bounds < 0.0)  # a touching fingertip's overlap, where it can be > 0
        for k in np.flatnonzero(tips):
            bounds[k] = self._pair(query, near.pairs[k])[3]
        exact |= tips
        weighed = exact & ~near.tips
        least = min(self.query_distance, bounds[weighed].min(initial=np.inf))
        for k in np.argsort(bounds).tolist():
            if bounds[k] >= least:
                break
            if not exact[k] and not near.tips[k]:
                bounds[k] = self._pair(query, near.pairs[k])[3]
                exact[k] = weighed[k] = True
                least = min(least, bounds[k])
        near.q, near.X_HO, near.poses, near.distances = q.copy(), X, poses, bounds
        return self._least(query, near.pairs, bounds, weighed, exact & near.tips)

    def _least(self, query, pairs: list, distances: np.ndarray, weighed: np.ndarray, tips: np.ndarray):
        """``_report`` of the ``pairs`` at ``distances`` that ``weighed`` and ``tips`` (masks)
        select, the touching fingertips' in ``tips`` (check_near's, on arrays)."""
        tip_penetration = max(0.0, -float(distances[tips].min(initial=np.inf)))
        candidates = np.flatnonzero(weighed & (distances < self.query_distance))
        if not candidates.size:
            return CollisionReport(self.query_distance, ("", ""), tip_penetration, self.tip_tolerance)
        k = candidates[np.argmin(distances[candidates])]  # (the first of equals, as _report)
        inspector = query.inspector()
        names = (inspector.GetName(pairs[k][1]), inspector.GetName(pairs[k][2]))
        return CollisionReport(float(distances[k]), names, tip_penetration, self.tip_tolerance)

    def _pair(self, query, pair):
        """(finger, id_A, id_B, signed distance) of one pair SceneGraph measures, now
        (check_near's; it measures the capsule pairs it needs in one batch before)."""
        tip, id_A, id_B, _ = pair
        self.pair_queries += 1
        return tip, id_A, id_B, self._pair_distance(query, id_A, id_B)

    def _pair_distance(self, query, id_A, id_B) -> float:
        """SceneGraph's signed distance [m] of one pair. Where FCL throws (libccd gives up on
        some touching capsule–cylinder configurations: "Error with configuration"),
        ``swept_distance`` from point queries along the capsule; where that does not apply
        either, minus the query distance (conservative: the pair counts as penetrating)."""
        try:
            return query.ComputeSignedDistancePairClosestPoints(id_A, id_B).distance
        except RuntimeError:
            self.fallbacks += 1
            distance = swept_distance(query, id_A, id_B)
            return -self.query_distance if distance is None else distance

    def _report(self, query, pairs) -> CollisionReport:
        best, names = self.query_distance, None
        tip_penetration = 0.0
        for tip, id_A, id_B, distance in pairs:
            if tip is not None:
                tip_penetration = max(tip_penetration, -distance)
            elif distance < best:
                best, names = distance, (id_A, id_B)
        if names is None:
            return CollisionReport(best, ("", ""), tip_penetration, self.tip_tolerance)
        inspector = query.inspector()  # (names of the least pair only: GetName is a pybind call)
        return CollisionReport(best, tuple(inspector.GetName(g) for g in names), tip_penetration,
                               self.tip_tolerance)

    def capsule_witnesses(self, query, within: float = np.inf) -> list:
        """The capsule pairs the checks weigh at ``query`` (this checker's) closer than
        ``within`` [m], measured here: [(id_A, id_B, signed distance, p_WCa, p_WCb, n̂_BA_W)]
        (``_Capsules.witnesses``), for callers that read SceneGraph's pairs, which leave the
        hand's capsule pairs out."""
        return self._capsules.witnesses(query, within)

    def pair_distances(self, q: np.ndarray, X_HO) -> dict:
        """{(id_A, id_B): signed distance [m]} of the pairs ``check`` weighs, closer than the
        query distance; a touching distal link and the object are keyed ("tip", finger) with
        their least distance (for searches that need one residual per pair)."""
        out = {}
        for tip, id_A, id_B, distance in self._weighed_pairs(q, X_HO)[1]:
            key = (id_A, id_B) if tip is None else ("tip", tip)
            out[key] = min(out.get(key, np.inf), distance)
        return out

    def hand_surfaces(self, q: np.ndarray, resolution: int = 6) -> list[np.ndarray]:
        """The hand's collision geometry at joints q as surface grids (each (3, n, m) in H):
        what the figures draw, the same shapes the clearance is measured on."""
        set_finger_positions(self.plant, self.plant_context, q, self.fingers, self._index, self._rest)
        inspector = self.scene_graph.model_inspector()
        obj = self.object_body.name()
        out = []
        for geometry, body_name in self._body_of.items():
            if body_name == obj:
                continue
            body = self.plant.GetBodyFromFrameId(inspector.GetFrameId(geometry))
            X_HG = body.EvalPoseInWorld(self.plant_context).multiply(inspector.GetPoseInFrame(geometry))
            shape = inspector.GetShape(geometry)
            points = _shape_grid(shape, resolution)
            if points is None:
                continue
            flat = points.reshape(3, -1)
            out.append((X_HG.rotation().matrix() @ flat + X_HG.translation()[:, None]).reshape(points.shape))
        return out

    def _distances(self, query, within: float | None = None):
        """(id_A, id_B, signed distance) of the pairs closer than ``within`` (default the query
        distance), the capsule pairs' in closed form (module notes).

        Drake's batch query throws for some touching or penetrating pairs (capsule–cylinder
        in libccd); then each pair is asked alone (``_pair_distance``)."""
        capsules = self._capsules
        within = self.query_distance if within is None else within
        try:
            out = [(p.id_A, p.id_B, p.distance)
                   for p in query.ComputeSignedDistancePairwiseClosestPoints(within)
                   if (p.id_A, p.id_B) not in capsules.index]
        except RuntimeError:
            out = []
            for id_A, id_B in query.inspector().GetCollisionCandidates():
                if (id_A, id_B) in capsules.index:
                    continue
                distance = self._pair_distance(query, id_A, id_B)
                if distance < within:
                    out.append((id_A, id_B, distance))
        distances = capsules.distances(query)
        out += [(*pair, d) for pair, d in zip(capsules.pairs, distances, strict=True) if d < within]
        return out


@dataclass
class _Capsules:
    """The capsule pairs the checks weigh: ``pairs`` [(id_A, id_B)] (Drake's candidate order),
    ``index`` {pair, either order: k}, the capsules' ids and shapes' half lengths and radii, and each pair's
    two capsule indices (n, 2)."""

    ids: list
    halves: np.ndarray
    radii: np.ndarray
    pairs: list
    index: dict
    members: np.ndarray
    # The capsules' bodies (plant indices), each capsule's row among them and its centre and
    # axis in its body's frame B; the plant and context whose body poses pose them.
    body_list: list
    rows: np.ndarray
    p_BC: np.ndarray
    z_B: np.ndarray
    plant: object
    plant_context: object

    @classmethod
    def of(cls, inspector, weighed, plant, plant_context) -> _Capsules:
        from pydrake.geometry import Capsule

        ids = [g for g in inspector.GetAllGeometryIds() if isinstance(inspector.GetShape(g), Capsule)
               and inspector.GetProximityProperties(g) is not None]
        slot = {g: k for k, g in enumerate(ids)}
        pairs = [(a, b) for a, b in inspector.GetCollisionCandidates()
                 if a in slot and b in slot and weighed(a, b)]
        index = {pair: k for k, pair in enumerate(pairs)} | {pair[::-1]: k for k, pair in enumerate(pairs)}
        X_BG = [inspector.GetPoseInFrame(g).GetAsMatrix34() for g in ids]  # (geometry frame = body frame)
        bodies = [int(plant.GetBodyFromFrameId(inspector.GetFrameId(g)).index()) for g in ids]
        body_list = sorted(set(bodies))
        return cls(ids, np.array([inspector.GetShape(g).length() / 2 for g in ids]),
                   np.array([inspector.GetShape(g).radius() for g in ids]), pairs, index,
                   np.array([(slot[a], slot[b]) for a, b in pairs], dtype=np.int64).reshape(-1, 2),
                   body_list, np.array([body_list.index(b) for b in bodies], dtype=np.int64),
                   np.array([X[:, 3] for X in X_BG]).reshape(-1, 3),
                   np.array([X[:, 2] for X in X_BG]).reshape(-1, 3), plant, plant_context)

    def _body_poses(self) -> np.ndarray:
        """The poses X_WB (3 × 4) of the capsules' bodies (``body_list``), from the plant: one
        port evaluation and a pose per body, not a SceneGraph call per capsule."""
        X_WB = self.plant.get_body_poses_output_port().Eval(self.plant_context)
        return np.array([X_WB[b].GetAsMatrix34() for b in self.body_list])

    def distances(self, query, pairs: np.ndarray | None = None,
                  poses: np.ndarray | None = None) -> np.ndarray:
        """The signed distances [m] of every pair (or of the pairs with indices ``pairs``) at
        ``query`` (this checker's: its plant context holds the same state), from the bodies'
        ``poses`` (``body_list``'s, 3 × 4) when the caller has them."""
        members = self.members if pairs is None else self.members[pairs]
        if not len(members):
            return np.zeros(0)
        poses = self._body_poses() if poses is None else poses
        return _capsule_distances(poses, self.rows, self.p_BC, self.z_B, self.halves, self.radii, members)[0]

    def _closest(self, query, members: np.ndarray):
        """(distances, parameters (n, 2), every capsule's centre and unit axis (k, 3)) of the pairs
        ``members`` (n, 2) at ``query`` (as ``distances``)."""
        poses = self._body_poses()
        distances, params = _capsule_distances(poses, self.rows, self.p_BC, self.z_B, self.halves, self.radii,
                                               members)
        R_WB = poses[self.rows, :, :3]
        centers = np.einsum("kij,kj->ki", R_WB, self.p_BC) + poses[self.rows, :, 3]
        return distances, params, centers, np.einsum("kij,kj->ki", R_WB, self.z_B)

    def witnesses(self, query, within: float = np.inf) -> list:
        """[(id_A, id_B, signed distance, p_WCa, p_WCb, n̂_BA_W)] of every pair closer than
        ``within`` [m], as SceneGraph's SignedDistancePair gives them (world frame): the
        witness points on A's and B's surfaces and the unit direction from B to A along which
        the distance grows fastest (zero where the segments meet: no direction is defined)."""
        if not len(self.members):
            return []
        distances, params, centers, axes = self._closest(query, self.members)
        out = []
        for k in np.flatnonzero(distances < within):
            id_A, id_B = self.pairs[k]
            ends = [centers[g] + (2.0 * u - 1.0) * self.halves[g] * axes[g]
                    for g, u in zip(self.members[k], params[k], strict=True)]
            gap = ends[0] - ends[1]
            norm = float(np.linalg.norm(gap))
            n_BA = gap / norm if norm > 1e-12 else np.zeros(3)
            r_A, r_B = self.radii[self.members[k]]
            out.append((id_A, id_B, float(distances[k]), ends[0] - r_A * n_BA, ends[1] + r_B * n_BA, n_BA))
        return out


def _fingers_of_bodies(plant, hand) -> dict:
    """{body name: finger name} for every body a finger's joints move, and for the bodies
    welded to those (walked up the tree to the nearest finger link); others are the palm."""
    links = {link: f.name for f in hand.fingers for link in f.links}
    parent = {}
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        parent[joint.child_body().name()] = joint.parent_body().name()
    out = {}
    for name in parent:
        walk, seen = name, set()
        while walk not in links and walk in parent and walk not in seen:
            seen.add(walk)
            walk = parent[walk]
        if walk in links:
            out[name] = links[walk]
    return out


def swept_distance(query, id_A, id_B) -> float | None:
    """The signed distance [m] of a capsule (or sphere) and a convex geometry at ``query``
    without FCL, or None when neither of the pair is a capsule or sphere or the other is not
    convex (a box, capsule, cylinder, ellipsoid, sphere or Convex).

    A capsule is its segment S swept by its radius r, so its signed distance to a convex set B
    is min over S of φ_B − r, φ_B being B's signed distance function (SceneGraph's
    ComputeSignedDistanceToPoint). That holds when they overlap too: φ_B is 1-Lipschitz, so
    S's deepest point has to move at least its depth, and moving S that far along the
    outward normal there puts S on B's supporting plane. φ_B is convex along S, so the
    minimiser is found by bisection on the sign of its slope (a subgradient where φ_B has a
    crease)."""
    from pydrake.geometry import Box, Capsule, Convex, Cylinder, Ellipsoid, Sphere

    inspector = query.inspector()
    for swept, other in ((id_A, id_B), (id_B, id_A)):
        shape = inspector.GetShape(swept)
        if isinstance(shape, (Capsule, Sphere)) and isinstance(
                inspector.GetShape(other), (Box, Capsule, Convex, Cylinder, Ellipsoid, Sphere)):
            break
    else:
        return None
    X_WS = query.GetPoseInWorld(swept).GetAsMatrix34()
    half = shape.length() / 2 if isinstance(shape, Capsule) else 0.0
    p_WS0 = X_WS[:, 3] - half * X_WS[:, 2]
    d_W = 2.0 * half * X_WS[:, 2]  # S = p_WS0 + t·d_W, t ∈ [0, 1]

    def phi(t: float) -> tuple[float, float]:
        """(φ_B, dφ_B/dt) at S(t)."""
        try:
            found = query.ComputeSignedDistanceToPoint(p_WS0 + t * d_W, np.inf)
        except RuntimeError:
            return np.nan, np.nan
        for r in found:
            if r.id_G == other:
                return r.distance, float(np.ravel(r.grad_W) @ d_W)
        return np.nan, np.nan

    lo, hi = 0.0, 1.0
    value, slope = phi(0.0)
    if half > 0.0 and slope < 0.0:
        value, slope = phi(1.0)
        if slope > 0.0:
            while hi - lo > 1e-12:
                t = 0.5 * (lo + hi)
                value, slope = phi(t)
                if not slope == slope or slope == 0.0:
                    break
                lo, hi = (t, hi) if slope < 0.0 else (lo, t)
    if not np.isfinite(value):
        return None
    return value - shape.radius()


def _shape_extent(shape):
    """(points (k, 3), pad [m]) in the shape's frame whose every point lies within pad of one
    of them (a box's corners, a capsule's or cylinder's axis ends, a sphere's or ellipsoid's
    centre, a convex piece's or mesh's hull vertices), or None for other shapes."""
    from pydrake.geometry import Box, Capsule, Convex, Cylinder, Ellipsoid, Mesh, Sphere

    if isinstance(shape, Box):
        half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
        return np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T * half, 0.0
    if isinstance(shape, (Capsule, Cylinder)):
        return np.array([[0, 0, -1.0], [0, 0, 1.0]]) * shape.length() / 2, shape.radius()
    if isinstance(shape, Sphere):
        return np.zeros((1, 3)), shape.radius()
    if isinstance(shape, Ellipsoid):
        return np.zeros((1, 3)), max(shape.a(), shape.b(), shape.c())
    if isinstance(shape, (Convex, Mesh)):
        try:
            hull = shape.GetConvexHull()  # (in the shape's frame, scaled)
        except RuntimeError:  # (a file Drake cannot hull: the bounds that need no extent hold)
            return None
        return np.array([hull.vertex(i) for i in range(hull.num_vertices())]).reshape(-1, 3), 0.0
    return None


def _shape_grid(shape, n: int):
    """A (3, n, m) surface grid of a box, capsule (along z) or sphere in its own frame."""
    from pydrake.geometry import Box, Capsule, Sphere

    u = np.linspace(0, 2 * np.pi, 2 * n + 1)
    if isinstance(shape, Sphere):
        v = np.linspace(0, np.pi, n + 1)
        r = shape.radius()
        return r * np.array([np.outer(np.sin(v), np.cos(u)), np.outer(np.sin(v), np.sin(u)),
                             np.outer(np.cos(v), np.ones_like(u))])
    if isinstance(shape, Capsule):
        r, half = shape.radius(), shape.length() / 2
        v = np.linspace(0, np.pi, n + 1)  # pole to pole; the equator stretched by the length
        z = r * np.cos(v) + np.where(v < np.pi / 2, half, -half)
        return np.array([r * np.outer(np.sin(v), np.cos(u)), r * np.outer(np.sin(v), np.sin(u)),
                         np.outer(z, np.ones_like(u))])
    if isinstance(shape, Box):
        a, b, c = shape.width() / 2, shape.depth() / 2, shape.height() / 2
        corners = np.array([[-a, -b], [a, -b], [a, b], [-a, b], [-a, -b]]).T
        grid = np.stack([np.vstack([corners, np.full(5, z)]) for z in (-c, c)], axis=1)
        return grid  # (3, 2, 5): the side faces
    return None
