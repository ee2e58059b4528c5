"""A grasp to start from: search a feasible pad grasp of any object, with every finger in use.

The object is known only through local surface queries (``surface.closest``) and its
SceneGraph geometry (the collision check). For a seed, the search draws a finger posture
and an object orientation in the hand, then bounded least squares (scipy, 'trf') moves the
object pose X_HO and the fingers' joints so that every fingertip sphere touches the surface
(signed distance of its centre = r), the contact lies on the pad (within SEARCH_PAD_ANGLE
of the pad normal), the links keep SEARCH_CLEARANCE from each other, the palm and the
object, and every joint stays JOINT_MARGIN inside its limits (bounds). A candidate is then
checked by the real pipeline: the scenario's IK puts each fingertip exactly on its contact,
the GFO must hold the object, joints ≥ ACCEPT_MARGIN from their limits, the pads within
PAD_HALF_ANGLE, every link ≥ MIN_CLEARANCE clear, the GFO feasible also with the hold
check's friction margin (μ/1.25), and (last, as it costs seconds) the simulated hold check
holds the grasp. Up to ``attempts`` draws are tried.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass

import numpy as np

JOINT_MARGIN = 0.13  # rad: the search's bounds
ACCEPT_MARGIN = 0.10  # rad: what a found grasp keeps from every joint limit
MIN_FLEXION = 0.15  # rad: flexion joints stay flexed (a straight finger is singular)
SEARCH_CLEARANCE = 0.002  # m: the search's target between links, palm and object
MIN_CLEARANCE = 0.001  # m: what a found grasp keeps
SEARCH_PAD_ANGLE = np.radians(40.0)
# Least squares without the collision check first; from a residual above this (½‖r‖², r in
# mm and rad) the draw is given up rather than polished with the collision check.
STAGE_ONE_GIVE_UP = 5.0
# The SGI settings written into a found scenario (local charts: steps in metres).
SGI_SETTINGS = {"epsilon_contact": [0.0004, 0.0004], "epsilon_wrist": [0.0004, 0.0004, 0.0004, 0.004, 0.004,
                                                                         0.004],
                "delta": 1.0e-4, "max_iterations": 400, "joint_margin": 0.02, "collision_margin": 0.001,
                "chart": "local"}


class NoGraspFound(RuntimeError):
    """The search found no grasp passing the checks (the message says what failed most)."""


@dataclass
class InitialGrasp:
    """A found grasp: contact points (nc, 3) in O, X_OH as (p_OH, rpy), joints q (n,),
    the z parts at unit weights, the clearance [m], the seed and the attempt it took."""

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


def _rotation(rotvec) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rotvec).as_matrix()


class _Search:
    """The search's models (hand kinematics, collision checker) for one object, and one draw."""

    def __init__(self, obj, hand=None, fingers=None):
        from .collision import CollisionChecker
        from .hands.kinematics import HandKinematics

        self.obj = obj
        self.kin = HandKinematics(hand, fingers)
        kin = self.kin
        self.checker = CollisionChecker(obj, query_distance=0.02, hand=kin.hand, fingers=fingers)
        lower = kin.lower + JOINT_MARGIN
        upper = kin.upper - JOINT_MARGIN
        # Flexion joints (those whose range starts at 0, straight) stay flexed, but a finger's
        # first joint (its abduction or opposition).
        flexed = np.concatenate([[False] + [bool(lo == 0.0) for lo in f.lower[1:]] for f in kin.fingers])
        self.q_lower = np.where(flexed, np.maximum(lower, MIN_FLEXION), lower)
        self.q_upper = upper
        # Finite-difference step of the least squares: a mesh's fitted patches change a little,
        # not smoothly, where the vertices near a point change, so its differences need 1e-4.
        self.diff_step = 1e-4 if getattr(obj, "triangles", ()) else 1e-6
        # Collision residuals: one slot per pair that has come too close (least squares
        # needs a fixed length: at most max_pairs slots).
        self.pair_keys: dict = {}
        self.max_pairs = 64
        # Points of the palm (H: the description's search hints, or a 4 × 4 grid 5 mm inside its
        # outline) and the clearance they and the finger joints (links as thick as the hints
        # say, or as the fingertip + 1 mm) keep while the collision check is off.
        hand = kin.hand
        self.palm_points = (hand.search_palm_points if hand.search_palm_points is not None
                            else _palm_grid(kin.palm_outline()))
        self.proxy_clearance = np.concatenate(
            [np.full(len(self.palm_points), SEARCH_CLEARANCE)]
            + [np.full(len(f.links) - 1, (hand.search_link_radius or f.radius + 0.001) + SEARCH_CLEARANCE)
               for f in kin.fingers])

    def signed_distances(self, centers_O) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance [m] of each point to the surface (> 0 outside) and the closest points."""
        out, points = np.empty(len(centers_O)), np.empty((len(centers_O), 3))
        for i, c in enumerate(centers_O):
            x, n_in = self.obj.surface.closest(c)
            out[i], points[i] = -(c - x) @ n_in, x
        return out, points

    def pad_normals(self, q) -> np.ndarray:
        """(nc, 3) each finger's pad normal in H at q."""
        kin = self.kin
        kin.set(q)
        return np.array([frame.CalcPose(kin.context, kin.hand_frame).rotation().matrix() @ f.pad_normal
                         for frame, f in zip(kin.distal_frames, kin.fingers, strict=True)])

    def residuals(self, x, R0, collisions: bool = True) -> np.ndarray:
        """Fingertip-sphere gaps to the surface (×1000, m → mm), pad-angle excesses [rad], and
        either the proxy points' clearance shortfalls (×1000) or, with ``collisions``, one
        SceneGraph clearance shortfall per geometry pair (×100; a distal link and the object:
        its penetration)."""
        from pydrake.math import RigidTransform, RotationMatrix

        R_HO = _rotation(x[:3]) @ R0
        p_HO, q = x[3:6], x[6:]
        kin = self.kin
        centers_O = (kin.centers(q) - p_HO) @ R_HO
        d, points_O = self.signed_distances(centers_O)
        directions_H = (points_O - centers_O) @ R_HO.T
        directions_H /= np.linalg.norm(directions_H, axis=1, keepdims=True)
        cos = np.einsum("fi,fi->f", directions_H, self.pad_normals(q))
        pad = np.maximum(0.0, np.arccos(np.clip(cos, -1, 1)) - SEARCH_PAD_ANGLE)
        out = [1000 * (d - kin.radius), pad]
        if not collisions:  # a cheap stand-in: palm points and finger joints stay out of the object
            proxies_H = np.vstack([self.palm_points] + [c[1:-1] for c in kin.finger_chains(q)])
            sd = self.obj.surface.rough_distances((proxies_H - p_HO) @ R_HO)
            out.append(1000 * np.maximum(0.0, self.proxy_clearance - sd))
        if collisions:  # one residual per geometry pair (a fixed order), so each is smooth
            pairs = self.checker.pair_distances(q, RigidTransform(RotationMatrix(R_HO), p_HO))
            shortfall = np.zeros(len(self.pair_keys))
            for key, distance in pairs.items():
                target = 0.0 if key[0] == "tip" else SEARCH_CLEARANCE
                if distance < target:
                    if key not in self.pair_keys:
                        self.pair_keys[key] = len(self.pair_keys)
                        shortfall = np.append(shortfall, 0.0)
                    shortfall[self.pair_keys[key]] = 100 * (target - distance)
            out.append(shortfall[: self.max_pairs])
            out.append(np.zeros(self.max_pairs - min(len(shortfall), self.max_pairs)))
        return np.concatenate(out)

    def attempt(self, rng):
        """One draw: a posture and an orientation; least squares without, then with, the
        collision terms. Returns (scipy result, R0)."""
        from scipy.optimize import least_squares
        from scipy.spatial.transform import Rotation

        kin = self.kin
        n = kin.num_joints
        q0 = self.q_lower + rng.uniform(0.2, 0.6, size=n) * (self.q_upper - self.q_lower)
        R0 = Rotation.random(random_state=rng).as_matrix()
        normals = self.pad_normals(q0)
        pads = kin.centers(q0) + kin.radius[:, None] * normals
        # The object's centre starts where the pads point to, about half its size in.
        p_HO = pads.mean(axis=0) + normals.mean(axis=0) * 0.5 * self.obj.extent
        x = np.concatenate([np.zeros(3), p_HO, q0])
        bounds = (np.concatenate([-np.full(3, 2 * np.pi), p_HO - 0.3, self.q_lower]),
                  np.concatenate([np.full(3, 2 * np.pi), p_HO + 0.3, self.q_upper]))
        scale = np.concatenate([[1.0] * 3, [0.02] * 3, [0.3] * n])
        result = None
        for collisions, evaluations in ((False, 300), (True, 300)):
            result = least_squares(self.residuals, x, args=(R0, collisions), bounds=bounds, method="trf",
                                   diff_step=self.diff_step, x_scale=scale, max_nfev=evaluations)
            x = result.x
            if result.cost > STAGE_ONE_GIVE_UP:  # the fingers cannot get around the object from here
                break
        return result, R0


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


def _on_an_edge(charts, fingers) -> str | None:
    """Why a contact sits on an edge of the surface (a cylinder's rim, say), where its chart
    cannot move it on, or None: SGI moves every contact in its chart."""
    from .objects.charts import ChartError

    for finger, chart in zip(fingers, charts, strict=True):
        for du, dv in ((EDGE_PROBE, 0.0), (-EDGE_PROBE, 0.0), (0.0, EDGE_PROBE), (0.0, -EDGE_PROBE)):
            try:
                chart.frame(du, dv)
            except ChartError:
                return f"the {finger} contact sits on an edge of the surface (its chart cannot move it on)"
    return None


def verify(scenario, hold: bool = True, checker=None) -> tuple[str | None, dict]:
    """Check a scenario's initial grasp as ``init`` promises: (why it fails or None, numbers).
    With ``hold`` the last check is the simulated hold check of the grasp; ``checker`` is a
    ``CollisionChecker`` of the scenario's object to reuse (default: a new one)."""
    from .evaluation import GfoInfeasibleError
    from .hands.kinematics import IkError
    from .sgi import object_pose_in_hand

    problem = scenario.problem()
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
    edge = _on_an_edge(problem.charts, problem.fingers)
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

        held = hold_check(scenario, ev, grasp="initial")
        numbers["hold"] = held
        if not held.held:
            return "the hold check does not hold it (simulated, 2 s and the 60 s creep projection)", numbers
    return None, numbers


def find_initial_grasp(spec, obj_spec_data: dict, seed: int = 0, gravity=(0.0, 0.0, -9.81),
                       attempts: int = 40, time_limit: float = 120.0, name: str = "grasp",
                       progress=None, hand: str | None = None, fingers=None,
                       models: dict | None = None) -> tuple[InitialGrasp, dict]:
    """Search a grasp of the object ``spec`` (ObjectSpec; ``obj_spec_data`` its YAML block)
    for ``seed`` with ``hand`` (a packaged hand's name or a hand YAML path; default the
    DLR/HIT II) and ``fingers`` (names; default all); returns the grasp and the complete
    scenario (as a dict) that ``run`` accepts. Raises NoGraspFound when no draw passes the
    checks within the budget. ``models``, a dict kept by the caller, holds the search's plants
    and collision checkers between calls for the same hand, fingers and object (a batch
    worker builds them once)."""
    from .collision import CollisionChecker
    from .hands import load_hand
    from .objects.spec import build_object
    from .scenario import Scenario, SgiSettings, Weights

    t0 = time.perf_counter()
    obj = build_object(spec)
    hand_model = load_hand(hand)
    models = {} if models is None else models
    key = (hand_model.source, tuple(fingers or ()), id(obj))  # build_object caches obj by content
    if key not in models:
        models[key] = (_Search(obj, hand_model, fingers), obj)  # (obj kept: its id stays unique)
    search = models[key][0]
    search.pair_keys = {}  # a reused search starts as a new one: the same draws as `init`
    names = [f.name for f in search.kin.fingers]
    nc = len(names)
    hand_ref = None if hand is None else (hand if hand_model.source.endswith(f"{hand}.hand.yaml")
                                          else hand_model.source)
    verifier = models.get((*key, "verifier"))  # verify()'s collision checker, made on first use
    rng = np.random.default_rng(seed)
    reasons = []
    for k in range(attempts):
        if time.perf_counter() - t0 > time_limit:
            reasons.append(f"the time limit of {time_limit:g} s was reached")
            break
        result, R0 = search.attempt(rng)
        x = result.x
        R_HO = _rotation(x[:3]) @ R0
        p_HO, q = x[3:6], x[6:]
        centers_O = (search.kin.centers(q) - p_HO) @ R_HO
        _, points = search.signed_distances(centers_O)
        if progress:
            progress(k, float(result.cost))
        gap = float(np.abs(result.fun[:nc]).max()) / 1000  # m
        if gap > 1e-4 or result.fun[nc : 2 * nc].max() > 0.05:
            reasons.append(f"attempt {k}: the fingertips did not all reach the surface on their pads "
                           f"(largest gap {gap * 1e3:.3g} mm)")
            continue
        R_OH, p_OH = R_HO.T, -R_HO.T @ p_HO
        from pydrake.math import RollPitchYaw, RotationMatrix

        rpy = RollPitchYaw(RotationMatrix(R_OH)).vector()
        scenario = Scenario(name=name, object=spec, wrist_xyz=list(p_OH), wrist_rpy=list(rpy),
                            weights=Weights(1.0, 1.0, 1.0), sgi=SgiSettings(**SGI_SETTINGS),
                            contact_points={f: list(p) for f, p in zip(names, points, strict=True)},
                            initial_q=list(q), gravity=list(gravity), hand=hand_model.source,
                            fingers=list(fingers or []))
        if verifier is None:  # built once
            verifier = models[(*key, "verifier")] = CollisionChecker(obj, hand=hand_model, fingers=fingers)
        why, numbers = verify(scenario, checker=verifier)
        if why:
            reasons.append(f"attempt {k}: {why}")
            continue
        ev = numbers["evaluation"]
        grasp = InitialGrasp(ev.p_OC, p_OH, rpy, ev.q, ev.F, ev.inv_manipulability, ev.joint_limit_measure,
                             numbers["clearance"], seed, k, time.perf_counter() - t0)
        weights = (1 / ev.F, 1 / ev.inv_manipulability, 1 / ev.joint_limit_measure)
        weights = tuple(float(f"{w:.6g}") for w in weights)
        return grasp, _scenario_data(obj_spec_data, grasp, weights, gravity, name, names, hand_ref,
                                     bool(fingers))
    counts: dict[str, int] = {}
    for reason in reasons:  # counted by kind: the reason without its numbers
        kind = re.sub(r"-?\d[\d.e+-]*", "…", reason.split(": ", 1)[-1].split(" (")[0])
        counts[kind] = counts.get(kind, 0) + 1
    tally = "; ".join(f"{n}× {kind}" for kind, n in sorted(counts.items(), key=lambda kv: -kv[1]))
    raise NoGraspFound(f"no feasible grasp in {len(reasons)} attempts (seed {seed}): {tally}")
