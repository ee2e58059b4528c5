"""Search feasible initial grasps for the paper's cylinder and sphere; print YAML.

Run: ``.venv/bin/python diagrams/find_initial_grasps.py {cylinder|sphere}`` (minutes).

The object is fixed in its frame O (gravity −z of O); the search poses it in the hand
frame H. First, each finger's joint space is sampled: every sample's fingertip-sphere
centre and pad normal imply where the object must be for a pad contact, and poses where
all five fingers agree are proposed. Then, for each proposal, Powell's method moves the
object pose and the five contacts (u, v) to zero a penalty: every fingertip reaches its
contact (IK) on its pad, each joint keeps ``JOINT_MARGIN`` from its limits and J1, J2
stay flexed by ``min_flexion`` (a straight finger is singular), links keep the clearance
from each other, the palm and the object (SceneGraph signed distances), and the GFO
holds. The first proposal that passes the final checks is printed as scenario YAML.
"""

from __future__ import annotations

import itertools
import sys

import numpy as np

from sgi_drake.collision import CollisionChecker
from sgi_drake.gfo import GfoSolver
from sgi_drake.grasp import external_wrench, grasp_matrix
from sgi_drake.kinematics import PAD_HALF_ANGLE, PAD_NORMAL, HandKinematics, manipulability
from sgi_drake.models import FINGERS
from sgi_drake.surfaces import Cylinder, Sphere

JOINT_MARGIN = 0.13  # rad, the search's target
ACCEPT_MARGIN = 0.10  # rad: what a found grasp must keep from every joint limit
MIN_CLEARANCE = 1e-3  # m: what a found grasp must keep between links, palm and object
SEARCH_PAD_ANGLE = np.radians(45.0)  # the pad cone while proposing poses (cylinder)
STARTS = [np.tile(g, 5) for g in ([0.0, 0.3, 0.3], [0.0, 0.8, 0.8], [0.0, 1.3, 0.5], [0.0, 0.5, 1.1])]

OBJECTS = {
    # min_flexion [rad]: J1 and J2 of each finger (a straight finger is singular);
    # min_load_share: fn_i / F of every contact at the GFO optimum.
    # clearance [m]: the search's target between links (the accepted grasp keeps half),
    # collision_weight: the penalty's weight on a clearance shortfall.
    # max_evaluations: Powell's budget per proposed pose.
    "cylinder": dict(surface=Cylinder(0.03, 0.15), min_flexion=0.2, min_load_share=0.0, clearance=0.004,
                     collision_weight=100.0, max_evaluations=2500, pad_angle=SEARCH_PAD_ANGLE,
                     bin_size=0.008),
    "sphere": dict(surface=Sphere(0.02), min_flexion=0.1, min_load_share=0.0, clearance=0.0022,
                   collision_weight=1e4, max_evaluations=800, pad_angle=np.radians(55.0),
                   bin_size=0.012, tilts=(20.0, 40.0), refine=True),
}


def pad_samples(kin):
    """Fingertip-sphere centres c and pad normals n (in H) over a joint grid, per finger:
    arrays (samples, 5, 3), all five fingers at the same local joint angles."""
    grids = [np.linspace(kin.lower[k] + JOINT_MARGIN, kin.upper[k] - JOINT_MARGIN, n)
             for k, n in zip(range(3), (5, 9, 8), strict=True)]
    centers, normals, qs = [], [], []
    for local in itertools.product(*grids):
        q = np.tile(local, 5)
        centers.append(kin.centers(q))
        normals.append([frame.CalcPose(kin.context, kin.hand_frame).rotation().matrix() @ PAD_NORMAL
                        for frame in kin.distal_frames])
        qs.append(local)
    return np.array(centers), np.array(normals), np.array(qs)


def _bin(bins, name, x, a, e1, e2, bin_size, finger, sample):
    coords = x if name == "sphere" else np.array([x @ e1, x @ e2])
    key = tuple(np.round(coords / bin_size).astype(int))
    bins.setdefault(key, {}).setdefault(finger, []).append((x @ a, sample))


def propose_poses(kin, name: str, count: int = 40):
    """Object poses (R_HO, p_HO) where all five fingers can touch on their pads.

    Each sampled finger configuration implies where the object's centre (sphere) or axis
    (cylinder, for a given axis direction) must be for a pad contact; poses whose bin
    holds all five fingers are proposed, the most populated first.
    """
    C, N, local_q = pad_samples(kin)
    bin_size = OBJECTS[name]["bin_size"]
    radius = OBJECTS[name]["surface"].radius + kin.radius
    proposals = []
    if name == "sphere":
        axes = [np.array([0.0, 1.0, 0.0])]
    else:
        axes = [np.array([np.sin(ph) * np.cos(th), np.sin(ph) * np.sin(th), np.cos(ph)])
                for th in np.linspace(0, np.pi, 12, endpoint=False) for ph in np.linspace(0.1, 1.5, 8)]
    for a in axes:
        a = a / np.linalg.norm(a)
        e1 = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 0, 1.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(a, e1)
        if name == "sphere":
            # Contact directions across the pad cone: the pad normal and rings around it.
            t1 = np.cross(N, a)
            t1 /= np.linalg.norm(t1, axis=2, keepdims=True)
            t2 = np.cross(N, t1)
            ds = [N] + [N + np.tan(tilt) * (np.cos(phi) * t1 + np.sin(phi) * t2)
                        for tilt in np.radians(OBJECTS[name]["tilts"])
                        for phi in np.linspace(0, 2 * np.pi, 8, endpoint=False)]
        else:
            ds = [N - np.einsum("sfi,i->sf", N, a)[..., None] * a]
        bins: dict = {}
        for d in ds:
            d = d / np.linalg.norm(d, axis=2, keepdims=True)
            ok = np.einsum("sfi,sfi->sf", d, N) >= np.cos(OBJECTS[name]["pad_angle"])
            P = C + radius * d
            for s_i, f in zip(*np.nonzero(ok), strict=True):
                _bin(bins, name, P[s_i, f], a, e1, e2, bin_size, f, s_i)
        for key, fingers in bins.items():
            if len(fingers) < 5:
                continue
            axial = [np.median([x for x, _ in v]) for v in fingers.values()]
            if name == "sphere":
                center = np.array(key) * bin_size
            else:
                if np.ptp(axial) > 0.12:
                    continue
                center = key[0] * bin_size * e1 + key[1] * bin_size * e2 + a * (max(axial) + min(axial)) / 2
            R_HO = np.column_stack([e1, e2, a])  # O z along a (for the sphere: gravity −a)
            starts = {f: [local_q[i] for _, i in v] for f, v in fingers.items()}
            proposals.append((sum(len(v) for v in fingers.values()), R_HO, center, starts))
    proposals.sort(key=lambda pr: -pr[0])
    return [(R, c, starts) for _, R, c, starts in proposals[:count]]


def nearest_coordinates(surface, c_O):
    """Surface coordinates of the point nearest to c_O (object frame)."""
    theta = float(np.arctan2(c_O[1], c_O[0]))
    if isinstance(surface, Cylinder):
        return theta, float(c_O[2])
    return theta, float(np.arccos(np.clip(c_O[2] / np.linalg.norm(c_O), -1, 1)))


def _rotation(rotvec) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rotvec).as_matrix()


def _in_hand(frames, R_HO, p_HO, radius: float):
    """Sphere-centre targets (5, 3) and contact directions d_H (5, 3) in H of contact
    ``frames`` (p_OC, R_OC) with the object at (R_HO, p_HO)."""
    targets = np.array([R_HO @ (p - radius * R[:, 2]) + p_HO for p, R in frames])
    return targets, np.array([R_HO @ R[:, 2] for _, R in frames])


def _grasp_matrix(frames) -> np.ndarray:
    return grasp_matrix(np.array([p for p, _ in frames]), np.array([R for _, R in frames]))


class Repair:
    """Penalty of a grasp (object pose offset and contacts) for a continuous search:
    zero when every finger reaches its pad contact with joint margin, the GFO holds the
    object and nothing collides."""

    def __init__(self, kin, checker, gfo, spec, R_HO, p_HO, q0):
        self.kin, self.checker, self.gfo, self.surface = kin, checker, gfo, spec["surface"]
        self.min_flexion, self.min_load_share = spec["min_flexion"], spec["min_load_share"]
        self.clearance, self.collision_weight = spec["clearance"], spec["collision_weight"]
        self.pad_angle = spec["pad_angle"]
        self.R_HO, self.p_HO, self.q = R_HO, p_HO, q0
        self.w_ext = external_wrench(0.2, [0, 0, -9.81])

    def grasp(self, x):
        R_HO = _rotation(x[10:13]) @ self.R_HO
        p_HO = self.p_HO + x[13:16]
        frames = [self.surface.frame(u, v) for u, v in x[:10].reshape(5, 2)]
        return R_HO, p_HO, frames

    def __call__(self, x) -> float:
        uv = x[:10].reshape(5, 2)
        if any(self.surface.coordinate_error(u, v) for u, v in uv):
            return 1e3
        R_HO, p_HO, frames = self.grasp(x)
        targets, d_H = _in_hand(frames, R_HO, p_HO, self.kin.radius)
        q, err = self.kin.newton_ik(targets, self.q, max_iterations=30)
        if not err.max() < 1e-9:
            return 1e2 + float(err.sum())
        margin = self.kin.limit_margin(q)
        pad = self.kin.pad_angles(q, d_H)
        # Keep clear of the straight-finger singularity: flex J1 and J2 of every finger.
        flex = q.reshape(5, 3)[:, 1:] - self.min_flexion
        cost = float(np.sum(np.maximum(0, JOINT_MARGIN - margin) ** 2)
                     + np.sum(np.maximum(0, pad - self.pad_angle) ** 2)
                     + np.sum(np.minimum(0, flex) ** 2))
        from pydrake.math import RigidTransform, RotationMatrix

        report = self.checker.check(q, RigidTransform(RotationMatrix(R_HO), p_HO))
        cost += self.collision_weight * max(0.0, self.clearance - report.min_distance) ** 2
        cost += self.collision_weight * report.tip_penetration**2
        result = self.gfo.solve(_grasp_matrix(frames), self.w_ext)
        if not result.optimal:
            cost += 1.0
        else:
            # Every finger should share the load: no contact at the apex.
            share = result.forces_local[:, 2] / result.F - self.min_load_share
            cost += float(np.sum(np.minimum(0, share) ** 2))
        if cost < 1e-3:
            self.q = q
        return cost


class ClearanceRefiner:
    """SNOPT on the hand and a free object: fingertip-sphere centres at distance R + r
    from the object's centre, pad gaze cones, joint margins, and a minimum distance
    between all other geometry pairs that is raised step by step (the touching distal
    links are filtered against the object). For the sphere, where Powell's penalty does
    not reach zero: it finds the largest clearance these constraints allow."""

    BOUNDS = (-0.004, -0.003, -0.002, -0.0015, -0.001, -0.0005, 0.0, 0.0005, 0.001)

    def __init__(self, name: str, margin: float, min_flexion: float, pad_angle: float):
        from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
        from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
        from pydrake.systems.framework import DiagramBuilder

        from sgi_drake.models import FINGERTIP_RADIUS, add_hand, add_object, make_parser

        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        parser = make_parser(plant)
        add_hand(plant, parser)
        add_object(plant, name, parser)
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("hand"))
        plant.Finalize()
        self.body = plant.GetBodyByName(name)
        distal = [g for f in FINGERS
                  for g in plant.GetCollisionGeometriesForBody(plant.GetBodyByName(f"{f}_distal"))]
        scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeBetween(
            GeometrySet(distal), GeometrySet(plant.GetCollisionGeometriesForBody(self.body))))
        self.diagram = builder.Build()
        self.plant = plant
        self.context = plant.GetMyContextFromRoot(self.diagram.CreateDefaultContext())
        self.distance = OBJECTS[name]["surface"].radius + FINGERTIP_RADIUS
        self.index = [[plant.GetJointByName(f"{f}_j{k}").position_start() for k in range(4)] for f in FINGERS]
        self.start = self.body.floating_positions_start()
        lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
        self.lower, self.upper = lo.copy(), hi.copy()
        for row in self.index:
            for k, i in enumerate(row):
                self.lower[i], self.upper[i] = lo[i] + margin, hi[i] - margin
                if k > 0:
                    self.lower[i] = max(self.lower[i], min_flexion)
        self.pad_angle = pad_angle

    def _solve(self, guess, bound):
        from pydrake.multibody.inverse_kinematics import InverseKinematics
        from pydrake.solvers import SnoptSolver

        ik = InverseKinematics(self.plant, self.context, with_joint_limits=False)
        lower, upper = self.lower.copy(), self.upper.copy()
        s = self.start
        lower[s : s + 4] = upper[s : s + 4] = guess[s : s + 4]  # object orientation held
        lower[s + 4 :], upper[s + 4 :] = guess[s + 4 :] - 0.03, guess[s + 4 :] + 0.03
        ik.prog().AddBoundingBoxConstraint(lower, upper, ik.q())
        frame = self.body.body_frame()
        for f in FINGERS:
            center = self.plant.GetFrameByName(f"{f}_fingertip_center")
            ik.AddPointToPointDistanceConstraint(center, np.zeros(3), frame, np.zeros(3),
                                                 self.distance, self.distance)
            ik.AddGazeTargetConstraint(self.plant.GetFrameByName(f"{f}_distal"),
                                       center.GetFixedPoseInBodyFrame().translation(), PAD_NORMAL,
                                       frame, np.zeros(3), self.pad_angle)
        if bound is not None:
            ik.AddMinimumDistanceLowerBoundConstraint(bound, 0.01)
        result = SnoptSolver().Solve(ik.prog(), np.clip(guess, lower, upper))
        return result.GetSolution(ik.q()) if result.is_success() else None

    def refine(self, q_hand, R_HO, p_HO):
        """(hand q (15,), R_HO, p_HO, clearance bound) with the largest bound reached."""
        from pydrake.math import RotationMatrix

        from sgi_drake.kinematics import COUPLING

        guess = np.zeros(self.plant.num_positions())
        for f, row in enumerate(self.index):
            guess[row] = COUPLING @ q_hand.reshape(5, 3)[f]
        guess[self.start : self.start + 4] = RotationMatrix(R_HO).ToQuaternion().wxyz()
        guess[self.start + 4 :] = p_HO
        best = self._solve(guess, None)
        if best is None:
            return None
        reached = None
        for bound in self.BOUNDS:
            solution = self._solve(best, bound)
            if solution is None:
                break
            best, reached = solution, bound
        if reached is None:
            return None
        self.plant.SetPositions(self.context, best)
        X_HO = self.body.EvalPoseInWorld(self.context)
        q = np.concatenate([best[row[:3]] for row in self.index])
        return q, X_HO.rotation().matrix(), X_HO.translation(), reached


def spec_min_flexion(name: str) -> float:
    return OBJECTS[name]["min_flexion"]


def search(name: str, weights=(1.0, 1.0, 1.0)):
    from pydrake.math import RigidTransform, RotationMatrix
    from scipy.optimize import minimize

    surface = OBJECTS[name]["surface"]
    kin = HandKinematics()
    checker = CollisionChecker(name)
    gfo = GfoSolver(5, 0.8)
    w_ext = external_wrench(0.2, [0, 0, -9.81])
    refiner = None
    for R_HO, p_HO, starts in propose_poses(kin, name):
        q0 = np.concatenate([starts[f][len(starts[f]) // 2] for f in range(5)])
        c_O = (kin.centers(q0) - p_HO) @ R_HO
        uv0 = np.array([nearest_coordinates(surface, c) for c in c_O])
        repair = Repair(kin, checker, gfo, OBJECTS[name], R_HO, p_HO, q0)
        x0 = np.concatenate([uv0.reshape(-1), np.zeros(6)])
        options = {"maxfev": OBJECTS[name]["max_evaluations"], "xtol": 1e-4, "ftol": 1e-10}
        result = minimize(repair, x0, method="Powell", options=options)
        print(f"pose {np.round(p_HO, 3)} axis {np.round(R_HO[:, 2], 3)}: penalty {result.fun:.3g} "
              f"after {result.nfev} evaluations", file=sys.stderr)
        R_HO, p_HO, frames = repair.grasp(result.x)
        uv = result.x[:10].reshape(5, 2)
        clearance = OBJECTS[name]["clearance"] / 2
        if result.fun > 1e-3:
            if not OBJECTS[name].get("refine"):
                continue
            targets, _ = _in_hand(frames, R_HO, p_HO, kin.radius)
            q_powell, _ = kin.newton_ik(targets, repair.q)
            refiner = refiner or ClearanceRefiner(name, ACCEPT_MARGIN + 0.01, spec_min_flexion(name),
                                                  OBJECTS[name]["pad_angle"])
            refined = refiner.refine(q_powell, R_HO, p_HO)
            if refined is None:
                print("   SNOPT found no grasp from here", file=sys.stderr)
                continue
            q_refined, R_HO, p_HO, clearance = refined
            print(f"   SNOPT: clearance bound {clearance * 1000:.2f} mm", file=sys.stderr)
            centers = kin.centers(q_refined)
            uv = np.array([nearest_coordinates(surface, R_HO.T @ (c - p_HO)) for c in centers])
            frames = [surface.frame(u, v) for u, v in uv]
            repair.q = q_refined
        targets, d_H = _in_hand(frames, R_HO, p_HO, kin.radius)
        q, err = kin.newton_ik(targets, repair.q)
        gfo_result = gfo.solve(_grasp_matrix(frames), w_ext)
        X_HO = RigidTransform(RotationMatrix(R_HO), p_HO)
        report = checker.check(q, X_HO)
        # The final checks, looser than the penalty's targets.
        if (err.max() > 1e-12 or kin.limit_margin(q).min() < ACCEPT_MARGIN
                or kin.pad_angles(q, d_H).max() > PAD_HALF_ANGLE or not gfo_result.optimal
                or report.collides(max(clearance - 1e-4, MIN_CLEARANCE))):
            print("   rejected by the final checks", file=sys.stderr)
            continue
        M = manipulability(kin.jacobians(q, d_H).J_contact)
        F = gfo_result.F
        return (F, (F, 1 / M, kin.joint_limit_measure(q)), uv, q, X_HO.inverse(), report.min_distance)
    return None


def main() -> None:
    name = sys.argv[1]
    best = search(name)
    if best is None:
        sys.exit(f"no feasible grasp found for {name}")
    z, parts, uv, q, X_OH, clearance = best
    from pydrake.math import RollPitchYaw

    rpy = RollPitchYaw(X_OH.rotation()).vector()
    print(f"# z parts at w = 1: F = {parts[0]:.6g} N, 1/M = {parts[1]:.6g}, Q = {parts[2]:.6g}; "
          f"clearance {clearance * 1000:.2f} mm")
    print("contacts:")
    for f, (u, v) in zip(FINGERS, uv, strict=True):
        print(f"  {f}: [{u:.10g}, {v:.10g}]")
    print(f"wrist_xyz: [{', '.join(f'{x:.10g}' for x in X_OH.translation())}]")
    print(f"wrist_rpy: [{', '.join(f'{x:.10g}' for x in rpy)}]")
    print(f"initial_q: [{', '.join(f'{x:.10g}' for x in q)}]")


if __name__ == "__main__":
    main()
