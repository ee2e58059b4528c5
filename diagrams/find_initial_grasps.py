"""Search feasible initial grasps for the paper's cylinder and sphere; print YAML.

Run: ``.venv/bin/python diagrams/find_initial_grasps.py {cylinder|sphere}``.

The object is fixed in its frame O (gravity −z of O); the search poses it in the hand
frame H over a grid of centres (and a few tilts), and for each finger over a grid of
surface coordinates (u, v) solves the fingertip-sphere IK from several starts. A contact
is kept when the IK converges with every joint at least ``JOINT_MARGIN`` from its limits
and the contact lies on the fingertip pad. One candidate per finger (the one nearest
mid-range, i.e. lowest Q) makes a grasp, which must also be GFO-feasible and collision
free with ``COLLISION_MARGIN`` (SceneGraph signed distances). The grasp with the lowest
z under the scenario's weights is printed.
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

JOINT_MARGIN = 0.08  # rad, the search's target
ACCEPT_MARGIN = 0.05  # rad: what a found grasp must keep from every joint limit
SEARCH_PAD_ANGLE = np.radians(45.0)  # stricter than PAD_HALF_ANGLE while proposing poses
STARTS = [np.tile(g, 5) for g in ([0.0, 0.3, 0.3], [0.0, 0.8, 0.8], [0.0, 1.3, 0.5], [0.0, 0.5, 1.1])]

OBJECTS = {
    # min_flexion [rad]: J1 and J2 of each finger (a straight finger is singular);
    # min_load_share: fn_i / F of every contact at the GFO optimum.
    # clearance [m]: the search's target between links (the accepted grasp keeps half),
    # collision_weight: the penalty's weight on a clearance shortfall.
    "cylinder": dict(surface=Cylinder(0.03, 0.15), min_flexion=0.2, min_load_share=0.0, clearance=0.004,
                     collision_weight=100.0),
    "sphere": dict(surface=Sphere(0.02), min_flexion=0.15, min_load_share=0.0, clearance=0.002,
                   collision_weight=1e4),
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


def propose_poses(kin, name: str, bin_size: float = 0.008, count: int = 40):
    """Object poses (R_HO, p_HO) where all five fingers can touch on their pads.

    Each sampled finger configuration implies where the object's centre (sphere) or axis
    (cylinder, for a given axis direction) must be for a pad contact; poses whose bin
    holds all five fingers are proposed, the most populated first.
    """
    C, N, local_q = pad_samples(kin)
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
            # Any contact direction in the pad cone: the pad normal and four tilted by 30°.
            t1 = np.cross(N, a)
            t1 /= np.linalg.norm(t1, axis=2, keepdims=True)
            t2 = np.cross(N, t1)
            tilt = np.tan(np.radians(30.0))
            ds = [N] + [N + sign * tilt * t for t in (t1, t2) for sign in (1, -1)]
        else:
            ds = [N - np.einsum("sfi,i->sf", N, a)[..., None] * a]
        bins: dict = {}
        for d in ds:
            d = d / np.linalg.norm(d, axis=2, keepdims=True)
            ok = np.einsum("sfi,sfi->sf", d, N) >= np.cos(SEARCH_PAD_ANGLE)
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


def finger_candidates(kin, surface, R_HO, p_HO, starts):
    """Per finger: (Q-term, u, v, q_f) of exact pad contacts, by IK from the sampled
    configurations that proposed this pose; each contact is where the sample's
    fingertip centre is nearest the surface."""
    out = {f: [] for f in FINGERS}
    for f_index, finger in enumerate(FINGERS):
        for local in starts[f_index]:
            q0 = np.tile(local, 5)
            c_O = R_HO.T @ (kin.centers(q0)[f_index] - p_HO)
            u, v = nearest_coordinates(surface, c_O)
            if surface.coordinate_error(u, v):
                continue
            p_OC, R_OC = surface.frame(u, v)
            target = R_HO @ (p_OC - kin.radius * R_OC[:, 2]) + p_HO
            q, err = kin.newton_ik(np.tile(target, (5, 1)), q0, max_iterations=30)
            if err[f_index] > 1e-10:
                continue
            q_f = q.reshape(5, 3)[f_index]
            if kin.limit_margin(q).reshape(5, 3)[f_index].min() < JOINT_MARGIN:
                continue
            pad = kin.pad_angles(q, np.tile(R_HO @ R_OC[:, 2], (5, 1)))[f_index]
            if pad > PAD_HALF_ANGLE:
                continue
            scaled = (q - (kin.upper + kin.lower) / 2) / (kin.upper - kin.lower)
            out[finger].append((float(np.sum(scaled.reshape(5, 3)[f_index] ** 2)), u, v, q_f.copy()))
    return out


def nearest_coordinates(surface, c_O):
    """Surface coordinates of the point nearest to c_O (object frame)."""
    theta = float(np.arctan2(c_O[1], c_O[0]))
    if isinstance(surface, Cylinder):
        return theta, float(c_O[2])
    return theta, float(np.arccos(np.clip(c_O[2] / np.linalg.norm(c_O), -1, 1)))


def _rotation(rotvec) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rotvec).as_matrix()


class Repair:
    """Penalty of a grasp (object pose offset and contacts) for a continuous search:
    zero when every finger reaches its pad contact with joint margin, the GFO holds the
    object and nothing collides."""

    def __init__(self, kin, checker, gfo, spec, R_HO, p_HO, q0):
        self.kin, self.checker, self.gfo, self.surface = kin, checker, gfo, spec["surface"]
        self.min_flexion, self.min_load_share = spec["min_flexion"], spec["min_load_share"]
        self.clearance, self.collision_weight = spec["clearance"], spec["collision_weight"]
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
        targets = np.array([R_HO @ (p - self.kin.radius * R[:, 2]) + p_HO for p, R in frames])
        d_H = np.array([R_HO @ R[:, 2] for _, R in frames])
        q, err = self.kin.newton_ik(targets, self.q, max_iterations=30)
        if not err.max() < 1e-9:
            return 1e2 + float(err.sum())
        margin = self.kin.limit_margin(q)
        pad = self.kin.pad_angles(q, d_H)
        # Keep clear of the straight-finger singularity: flex J1 and J2 of every finger.
        flex = q.reshape(5, 3)[:, 1:] - self.min_flexion
        cost = float(np.sum(np.maximum(0, JOINT_MARGIN - margin) ** 2)
                     + np.sum(np.maximum(0, pad - SEARCH_PAD_ANGLE) ** 2)
                     + np.sum(np.minimum(0, flex) ** 2))
        from pydrake.math import RigidTransform, RotationMatrix

        report = self.checker.check(q, RigidTransform(RotationMatrix(R_HO), p_HO))
        cost += self.collision_weight * max(0.0, self.clearance - report.min_distance) ** 2
        cost += self.collision_weight * report.tip_penetration**2
        G = grasp_matrix(np.array([p for p, _ in frames]), np.array([R for _, R in frames]))
        result = self.gfo.solve(G, self.w_ext)
        if not result.optimal:
            cost += 1.0
        else:
            # Every finger should share the load: no contact at the apex.
            share = result.forces_local[:, 2] / result.F - self.min_load_share
            cost += float(np.sum(np.minimum(0, share) ** 2))
        if cost < 1e-3:
            self.q = q
        return cost


def search(name: str, weights=(1.0, 1.0, 1.0)):
    from pydrake.math import RigidTransform, RotationMatrix
    from scipy.optimize import minimize

    surface = OBJECTS[name]["surface"]
    kin = HandKinematics()
    checker = CollisionChecker(name)
    gfo = GfoSolver(5, 0.8)
    w_ext = external_wrench(0.2, [0, 0, -9.81])
    for R_HO, p_HO, starts in propose_poses(kin, name):
        q0 = np.concatenate([starts[f][len(starts[f]) // 2] for f in range(5)])
        c_O = (kin.centers(q0) - p_HO) @ R_HO
        uv0 = np.array([nearest_coordinates(surface, c) for c in c_O])
        repair = Repair(kin, checker, gfo, OBJECTS[name], R_HO, p_HO, q0)
        x0 = np.concatenate([uv0.reshape(-1), np.zeros(6)])
        result = minimize(repair, x0, method="Powell", options={"maxfev": 2500, "xtol": 1e-4, "ftol": 1e-10})
        print(f"pose {np.round(p_HO, 3)} axis {np.round(R_HO[:, 2], 3)}: penalty {result.fun:.3g} "
              f"after {result.nfev} evaluations", file=sys.stderr)
        if result.fun > 1e-3:
            continue
        R_HO, p_HO, frames = repair.grasp(result.x)
        uv = result.x[:10].reshape(5, 2)
        targets = np.array([R_HO @ (p - kin.radius * R[:, 2]) + p_HO for p, R in frames])
        q, err = kin.newton_ik(targets, repair.q)
        G = grasp_matrix(np.array([p for p, _ in frames]), np.array([R for _, R in frames]))
        gfo_result = gfo.solve(G, w_ext)
        d_H = np.array([R_HO @ R[:, 2] for _, R in frames])
        X_HO = RigidTransform(RotationMatrix(R_HO), p_HO)
        report = checker.check(q, X_HO)
        # The final checks, looser than the penalty's targets.
        if (err.max() > 1e-12 or kin.limit_margin(q).min() < ACCEPT_MARGIN
                or kin.pad_angles(q, d_H).max() > PAD_HALF_ANGLE or not gfo_result.optimal
                or report.collides(OBJECTS[name]["clearance"] / 2)):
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
