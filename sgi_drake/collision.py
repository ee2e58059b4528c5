"""Collision checks with real geometry: SceneGraph signed distances between the hand's
links and between hand and object, with the hand frame H as the world frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .hands.kinematics import finger_position_indices, resting_fingers, set_finger_positions
from .models import add_hand, add_object, make_parser
from .objects.spec import MESH_TIP_TOLERANCE, TIP_TOLERANCE, build_object  # noqa: F401  (their old home)

# A fingertip may overlap the object it touches by the object's ``tip_tolerance``
# (objects.spec: TIP_TOLERANCE, MESH_TIP_TOLERANCE, or a cloud's own) [m].
# SGI's clearance checks: signed-distance pairs farther apart than 1 cm do not matter to a
# millimetre margin [m] (``sgi.QUERY_DISTANCE``).
SGI_QUERY_DISTANCE = 0.01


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


class CollisionChecker:
    """Hand (palm welded at the world = H) and a free object posed at X_HO."""

    def __init__(self, obj, query_distance: float = 0.05, hand=None, fingers=None):
        """``obj``: the scenario's ``ObjectSpec`` or its ``GraspedObject``; ``hand`` a
        ``hands.Hand`` (default the DLR/HIT II) and ``fingers`` the names of those in use (the
        others stay at rest, and their tips count as links, not as touching fingertips)."""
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
        self._index = finger_position_indices(plant, self.fingers)
        self._rest = resting_fingers(plant, self.hand, self.fingers)

    def set_state(self, q: np.ndarray, X_HO) -> None:
        set_finger_positions(self.plant, self.plant_context, q, self.fingers, self._index, self._rest)
        self.plant.SetFreeBodyPose(self.plant_context, self.object_body, X_HO)

    def _weighed_pairs(self, q: np.ndarray, X_HO):
        """(query, [(finger or None, id_A, id_B, signed distance)]) at joints q with the object
        at X_HO: the pairs closer than the query distance that the checks weigh. ``finger``
        names a touching distal link against the object; pairs within one finger are left
        out (adjacent links overlap at the joints)."""
        self.set_state(q, X_HO)
        query = self.scene_graph.get_query_output_port().Eval(self.sg_context)
        obj = self.object_body.name()
        out = []
        for id_A, id_B, distance in self._distances(query):
            a, b = self._body_of[id_A], self._body_of[id_B]
            if obj in (a, b):
                link = b if a == obj else a
                tip = self._tip_of.get(link)
                out.append((tip, id_A, id_B, distance))
            elif self._finger_of.get(a, "palm") != self._finger_of.get(b, "palm"):
                out.append((None, id_A, id_B, distance))
        return query, out

    def check(self, q: np.ndarray, X_HO) -> CollisionReport:
        """Signed distances at joints q (n,) with the object at X_HO (RigidTransform)."""
        query, pairs = self._weighed_pairs(q, X_HO)
        inspector = query.inspector()
        best = (self.query_distance, ("", ""))
        tip_penetration = 0.0
        for tip, id_A, id_B, distance in pairs:
            if tip is not None:
                tip_penetration = max(tip_penetration, -distance)
            elif distance < best[0]:
                best = (distance, (inspector.GetName(id_A), inspector.GetName(id_B)))
        return CollisionReport(best[0], best[1], tip_penetration, self.tip_tolerance)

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

    def _distances(self, query):
        """(id_A, id_B, signed distance) of the pairs closer than the query distance.

        Drake's batch query throws for some deeply penetrating pairs (capsule–cylinder
        in libccd); then each pair is asked alone, and a pair that still throws counts
        as penetrating by the query distance (conservative)."""
        try:
            return [(p.id_A, p.id_B, p.distance)
                    for p in query.ComputeSignedDistancePairwiseClosestPoints(self.query_distance)]
        except RuntimeError:
            pass
        out = []
        for id_A, id_B in query.inspector().GetCollisionCandidates():
            try:
                distance = query.ComputeSignedDistancePairClosestPoints(id_A, id_B).distance
            except RuntimeError:
                distance = -self.query_distance
            if distance < self.query_distance:
                out.append((id_A, id_B, distance))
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
