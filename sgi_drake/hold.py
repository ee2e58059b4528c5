"""Does a grasp hold? A physical check in Drake's discrete contact simulation.

The object is a free body under gravity; the world W is the grasp's object frame O, so
the object's pose in W is its drift. The palm is welded at the grasp's wrist pose X_WH.
Each finger is position-controlled (Drake's implicit PD on its actuators) toward its
touching configuration q_touch — the IK solution where the fingertip sphere just touches
the surface, so a position error adds no squeeze — and gets the feedforward τ = Jᵀf_cmd
plus compensation of its own weight: the squeeze is the GFO's.

Phases, each rest to rest:

1. close (0.15 s): the fingers move on a quintic from 2 mm off the surface (along each
   contact normal) to q_touch. A fixture (a 20 Hz critically damped spring–damper to the
   grasp pose plus the object's weight, at its COM) keeps the object in place.
2. load (0.15 s): τ = s(t)·Jᵀf_cmd and the fixture's wrench (1 − s(t))·…, s a quintic 0 → 1:
   the object is handed over to the fingers without impact.
3. hold (``duration``): the contacts alone carry the object. Everything is measured here.

Commanded forces: f_cmd is the GFO optimum at the grasp's contacts for the scenario's mass
with friction μ/``friction_margin`` (default 1.25). The optimum at μ itself puts every
loaded contact on its friction cone's boundary: zero margin. Simulated, such a grasp slips
at once and drops (all four scenario grasps do, docs/hold.md); with the safety factor it holds.

Contact model: point contact (the GFO's hard-finger model: a point force in the friction
cone), Drake's SAP solver (the J3 = J2 coupler constraint needs SAP), time step 0.25 ms. The
fingertips are spheres (the distal capsule's end cap, r = 10.5 mm) here: sphere–cylinder
and sphere–sphere penetration is closed-form, while capsule–cylinder goes through GJK/EPA
whose normals were measured up to 5° off (a cone-boundary force then slips). Stiffness
1e5 N/m per geometry (5e4 N/m per pair: 2 N indents 40 µm, 2 % of the 2 mm bound); SAP's
relaxation time 2 ms (dissipation 100 N·s/m per pair, about 1.6× critical for a 20 g
fingertip, so a contact settles without ringing). Friction μ on every geometry, so the
pair's combined μ is μ. SAP
regularises friction, so a loaded contact creeps at a speed that grows with the time step:
the box-linked hand's final cylinder grasp crept at 0.052 / 0.029 / 0.018 mm/s at 1 / 0.5 /
0.25 ms, and over 60 s it dropped at 1 and 0.5 ms (the creep accelerates) and held at
0.25 ms (1.25 mm); the rounded-link hand's final grasp leaves the bounds at 1 ms (2.03 mm at
60 s) and holds at 0.25 ms (0.72 mm).
Hence the default step, and a verdict that includes the measured creep: ``held`` asks that
the drift and rotation stay within the bounds for the whole hold and, at the rates of its
second half, until HORIZON_S (60 s).
The hand's contacts with itself are filtered: they are SGI's clearance check, not this one.

Why soft PD and a fixture (measured on the cylinder): with the PD at 100 N·m/rad the
initial grasp's settled contact forces were 0.62 N off f_cmd (position errors of ~0.1 mm
squeeze); at 5 N·m/rad they are 0.05 N off. With the fixture's weight support but not its
spring, the fingers' first touch pushes the free object: the hand-over moved it 0.52 mm
(initial grasp, then held) and 9.4 mm (final grasp, then dropped).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .models import add_hand, add_object, make_parser
from .objects.spec import build_object

TIME_STEP = 2.5e-4  # s: SAP's friction creep grows with the step (module notes)
STIFFNESS = 1e5  # N/m, per geometry
RELAXATION_TIME = 2e-3  # s
CLOSE_TIME = 0.15  # s
LOAD_TIME = 0.15  # s
OPEN_DISTANCE = 2e-3  # m: the fingertips start this far off the surface
FIXTURE_HZ = 20.0
FINGER_GAINS = (5.0, 0.05)  # PD per joint: N·m/rad, N·m·s/rad (soft: the squeeze is Jᵀf)
FRICTION_MARGIN = 1.25
SAMPLE_PERIOD = 0.01  # s
SETTLED_FRACTION = 0.25  # forces and effort: mean over the hold's last quarter
HOLD_TRANSLATION_M = 2e-3
HOLD_ROTATION_DEG = 2.0
DROPPED_M = 0.05  # the simulation stops once the object is this far away
FORCE_TOLERANCE_N = 0.1  # |f_sim − f_cmd| per component, settled
MAX_DURATION = 600.0  # s: ~4 min of wall time; longer only measures SAP's creep
HORIZON_S = 60.0  # s: ``held`` also asks that the measured creep keeps the object in bounds this long
MAX_FRICTION = 10.0
MAX_MASS = 1000.0  # kg
MAX_FRICTION_MARGIN = 100.0
TIME_STEP_RANGE = (1e-5, 5e-3)  # s
GRAVITY_DIRECTIONS = ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))
GRASPS = ("initial", "final")
# s: the batch's validation hold, the CLI's default; shorter holds give other verdicts
# (benchmarks/hold.md: SAP's creep of these grasps often sets in after the first second).
VALIDATION_DURATION = 2.0


class HoldInputError(ValueError):
    """An argument of the hold check is out of range; ``field`` names it."""

    def __init__(self, field: str, reason: str):
        self.field, self.reason = field, reason
        super().__init__(f"{field}: {reason}")


def check_arguments(grasp: str = "final", duration: float = 2.0, friction=None, mass=None,
                    friction_margin: float = FRICTION_MARGIN, time_step: float = TIME_STEP,
                    gravity_directions: int | None = None) -> None:
    """Raise HoldInputError unless the hold check's arguments are in range (friction and
    mass may be None: the scenario's; gravity_directions None: not the 6-direction test)."""
    if grasp not in GRASPS:
        raise HoldInputError("grasp", f"expected one of {', '.join(GRASPS)}, got {str(grasp)[:40]!r}")
    for name, value, top in (("duration", duration, MAX_DURATION), ("friction", friction, MAX_FRICTION),
                             ("mass", mass, MAX_MASS), ("friction_margin", friction_margin,
                                                        MAX_FRICTION_MARGIN),
                             ("time_step", time_step, TIME_STEP_RANGE[1])):
        if value is None:
            continue
        if isinstance(value, bool) or not (isinstance(value, int | float) and math.isfinite(value)
                                           and value > 0):
            shown = f"{value:g}" if isinstance(value, int | float) else repr(value)[:40]
            raise HoldInputError(name, f"must be a finite number > 0, got {shown}")
        if value > top:
            unit = {"duration": " s", "mass": " kg", "time_step": " s"}.get(name, "")
            raise HoldInputError(name, f"at most {top:g}{unit}, got {value:g}")
    if time_step < TIME_STEP_RANGE[0]:
        raise HoldInputError("time_step", f"at least {TIME_STEP_RANGE[0]:g} s, got {time_step:g}")
    if gravity_directions is not None and gravity_directions not in range(1, len(GRAVITY_DIRECTIONS) + 1):
        raise HoldInputError("gravity_directions",
                             f"expected 1 to {len(GRAVITY_DIRECTIONS)}, got {gravity_directions!r}")


@dataclass
class HoldReport:
    """What the check measured (SI units; forces on the object, per fingertip, in W = O).

    ``translation_drift_m`` / ``rotation_drift_deg``: the largest distance and rotation of
    the object from its grasp pose during the hold; ``in_bounds`` = both within 2 mm and 2°
    for the whole hold; ``creep_rate_m_per_s`` / ``creep_rate_deg_per_s`` their rates over
    the hold's second half; ``projected_drift_m`` / ``projected_rotation_deg`` where that
    creep takes them at ``horizon_s`` (60 s); ``held`` = in bounds and still in bounds at the
    horizon, a verdict that does not depend on how long the hold was simulated.
    ``joint_effort``: Σ τ² of the hand's actuators [N²·m²] (Jᵀf, PD and weight
    compensation), mean over the settled window; ``feedforward_effort``: Σ (Jᵀf_cmd)².
    ``contact_forces``: simulated, mean over the settled window; ``gfo_forces``: f_cmd.
    ``max_slip_m``: the largest motion of a fingertip centre relative to the object (O).
    ``held_for_s``: hold time within the bounds; ``dropped_at_s``: when the object was
    5 cm away and the simulation stopped (None: it never was).
    """

    grasp: str
    held: bool
    translation_drift_m: float
    rotation_drift_deg: float
    joint_effort: float
    feedforward_effort: float
    contact_forces: list
    gfo_forces: list
    force_error_n: float
    forces_agree: bool
    max_slip_m: float
    handoff_drift_m: float
    other_contact_force_n: float
    held_for_s: float
    dropped_at_s: float | None
    duration_s: float
    friction: float
    design_friction: float
    friction_margin: float
    mass: float
    design_mass: float
    time_step_s: float
    wall_time_s: float
    in_bounds: bool = True
    creep_rate_m_per_s: float = 0.0
    creep_rate_deg_per_s: float = 0.0
    projected_drift_m: float = 0.0
    projected_rotation_deg: float = 0.0
    horizon_s: float = 0.0
    gravity: list = field(default_factory=list)
    history: list = field(default_factory=list, repr=False)  # (t [s], drift [m], rotation [deg]), 10 ms apart
    tip_radius_m: float = 0.0  # the fingertip spheres' (largest) radius, for contact_model
    commanded_torque_ratio: float = 0.0  # max_j |(Jᵀ f_cmd)_j| / τ_max,j (> 1: beyond the actuators)
    mass_properties: dict = field(default_factory=dict)  # GraspedObject.mass_properties of the design
    stopped_at_s: float | None = None  # stop_when_decided: the hold time it stopped at, out of bounds

    def to_json(self) -> dict:
        out = {k: v for k, v in self.__dict__.items() if k not in ("history", "tip_radius_m")}
        out["history"] = {"t_s": [h[0] for h in self.history], "drift_m": [h[1] for h in self.history],
                          "rotation_deg": [h[2] for h in self.history]}
        out["contact_model"] = (f"point contact, SAP, h = {self.time_step_s:g} s, stiffness "
                                f"{STIFFNESS:g} N/m per geometry, relaxation time {RELAXATION_TIME:g} s, "
                                "fingertip spheres "
                                f"r = {self.tip_radius_m:g} m")
        return out


def _quintic(s: float) -> tuple[float, float]:
    """(value, d/ds) of the rest-to-rest quintic 10s³ − 15s⁴ + 6s⁵, s clamped to [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s), 30 * s * s * (1 - s) ** 2


def load_fraction(t: float) -> float:
    """s(t): the share of the load carried by the fingers' feedforward (0 → 1 over the load
    phase)."""
    return _quintic((t - CLOSE_TIME) / LOAD_TIME)[0]


def _ramp(start: float, length: float, a, b):
    """a → b (arrays of one shape) on the rest-to-rest quintic over [start, start + length], as
    a matrix PiecewisePolynomial (a vector becomes a column): a before, b after (a
    PiecewisePolynomial holds its end values beyond its breaks)."""
    from pydrake.polynomial import Polynomial
    from pydrake.trajectories import PiecewisePolynomial

    a = np.asarray(a, float).reshape(np.shape(a)[0], -1)
    b = np.asarray(b, float).reshape(a.shape)

    def matrix(coefficients) -> np.ndarray:  # coefficients (k, *a.shape) of 1, τ, τ², …
        out = np.empty(a.shape, dtype=object)
        for index in np.ndindex(a.shape):
            out[index] = Polynomial(np.array([c[index] for c in coefficients]))
        return out

    zero = np.zeros_like(a)
    step = b - a
    quintic = [a, zero, zero, 10 * step / length**3, -15 * step / length**4, 6 * step / length**5]
    segments, breaks = [matrix([a]), matrix(quintic), matrix([b])], [0.0, start, start + length,
                                                                     start + length + 1.0]
    if start <= 0.0:
        segments, breaks = segments[1:], breaks[1:]
    return PiecewisePolynomial(segments, breaks)


def _fixture_gains(mass: float, inertia: float) -> np.ndarray:
    """K (6, 13): the fixture's wrench at the object's origin, [torque; force] in W, is
    −K·x − m·g for the object's state x = [quaternion wxyz, p_WO, ω_WO, v_WO], a 20 Hz
    critically damped spring–damper to the grasp pose. The rotation's spring acts on
    2·(x, y, z) of the quaternion: the rotation vector up to third order in the angle."""
    omega = 2 * math.pi * FIXTURE_HZ
    K = np.zeros((6, 13))
    K[0:3, 1:4] = 2 * inertia * omega**2 * np.eye(3)
    K[0:3, 7:10] = 2 * inertia * omega * np.eye(3)
    K[3:6, 4:7] = mass * omega**2 * np.eye(3)
    K[3:6, 10:13] = 2 * mass * omega * np.eye(3)
    return K


def _set_contact_properties(plant, scene_graph, hand, friction: float, fingers) -> None:
    """One set of contact parameters on every geometry; the tip links of ``fingers`` (those in
    use) give way to their fingertip spheres (see the module notes)."""
    from pydrake.geometry import ProximityProperties, Role, RoleAssign, Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import BodyIndex

    def properties(old=None) -> ProximityProperties:
        props = ProximityProperties(old) if old is not None else ProximityProperties()
        for name, value in (("point_contact_stiffness", STIFFNESS), ("relaxation_time", RELAXATION_TIME),
                            ("coulomb_friction", CoulombFriction(friction, friction))):
            if props.HasProperty("material", name):
                props.UpdateProperty("material", name, value)
            else:
                props.AddProperty("material", name, value)
        return props

    inspector = scene_graph.model_inspector()
    source = plant.get_source_id()
    distal = {plant.GetBodyByName(f.tip_link, hand).index() for f in fingers}
    for b in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(b))
        for geometry in plant.GetCollisionGeometriesForBody(body):
            if body.index() in distal:
                scene_graph.RemoveRole(source, geometry, Role.kProximity)
            else:
                props = properties(inspector.GetProximityProperties(geometry))
                scene_graph.AssignRole(source, geometry, props, RoleAssign.kReplace)
    for f in fingers:
        body = plant.GetBodyByName(f.tip_link, hand)
        X_BC = plant.GetFrameByName(f.tip_frame, hand).GetFixedPoseInBodyFrame()
        plant.RegisterCollisionGeometry(body, RigidTransform(X_BC.translation()), Sphere(f.radius),
                                        f"{f.name}_fingertip", properties())


def _object_forces(plant, plant_context, hand, body, fingers) -> tuple[np.ndarray, np.ndarray]:
    """(nc, 3) forces of the fingertips in use on the object and (3,) the sum of the hand's
    other contact forces on it, in W [N]."""
    results = plant.get_contact_results_output_port().Eval(plant_context)
    distal = {plant.GetBodyByName(f.tip_link, hand).index(): i for i, f in enumerate(fingers)}
    tips, other = np.zeros((len(fingers), 3)), np.zeros(3)
    for k in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(k)
        a, b = info.bodyA_index(), info.bodyB_index()
        if body.index() not in (a, b):
            continue
        on_object = info.contact_force() if b == body.index() else -info.contact_force()
        finger = distal.get(a if b == body.index() else b)
        if finger is None:
            other += on_object
        else:
            tips[finger] += on_object
    return tips, other


def grasp_evaluation(scenario, grasp: str):
    """The Evaluation of ``grasp``: "initial" (the scenario's) or "final" (where corrected
    SGI ends: its last valid grasp)."""
    check_arguments(grasp)
    if grasp == "initial":
        from .evaluation import evaluate

        return evaluate(scenario)
    from .sgi import run_sgi

    return run_sgi(scenario, "corrected").final


def commanded_forces(scenario, evaluation, friction_margin: float = FRICTION_MARGIN, gravity=None):
    """The GFO optimum at the grasp's contacts with friction μ/``friction_margin`` for
    ``gravity`` (in O; default the scenario's), a GfoResult (within the effort limits when the
    scenario has ``torque_limits``); raises GfoInfeasibleError when no forces hold the object
    with that margin."""
    from .evaluation import GfoInfeasibleError, rpy_matrix, torque_map
    from .gfo import GfoSolver
    from .grasp import external_wrench

    mu = scenario.object.friction / friction_margin
    gravity = scenario.gravity if gravity is None else gravity
    w_ext = external_wrench(scenario.object.mass, gravity)
    nc = evaluation.G.shape[1] // 3
    if scenario.torque_limits:
        from .gfo_torque import TorqueLimitedGfo

        T = torque_map(evaluation.jacobians.J_contact, rpy_matrix(*evaluation.p[-3:]), evaluation.R_OC)
        result = TorqueLimitedGfo(nc, mu, T.shape[0]).solve(evaluation.G, w_ext, T, evaluation.effort)
    else:
        result = GfoSolver(nc, mu).solve(evaluation.G, w_ext)
    if not result.optimal:
        raise GfoInfeasibleError(f"no grasp forces hold the object at these contacts with friction "
                                 f"μ/{friction_margin:g} = {mu:.4g}: {result.status} ({result.reason})")
    return result


@dataclass
class HoldRig:
    """The hold check's Diagram, built once per grasp and re-aimed per gravity direction
    (``aim``), and the pieces ``hold_check`` reads.

    The schedule of the module notes is made of Drake primitives, no Python in the loop:
    ``desired`` (a TrajectorySource of the fingers' desired actuator positions and their
    rates), ``torques`` (a TrajectorySource of the actuators' feedforward s(t)·Jᵀf_cmd plus
    weight compensation) and the fixture, the object's generalized force (1 − s(t))·(−K·x
    − m·g): a TrajectoryAffineSystem of the object's state plus the TrajectorySource
    ``weight``."""

    diagram: object
    plant: object
    hand: object
    body: object
    visualizer: object
    q_open: np.ndarray
    p_WT_touch: np.ndarray  # (nc, 3) fingertip centres at q_touch, in W = O
    fingers: tuple  # the ``Finger``s in use
    indices: list  # their position indices in the plant
    rest: tuple  # (unused fingers, their position indices in the plant)
    evaluation: object
    mass: float  # the simulated object's [kg]
    friction: float  # the simulated object's
    actuation: object  # hands.kinematics.Actuation
    torques: object  # TrajectorySource
    weight: object  # TrajectorySource
    velocity_start: int  # the object's first generalized velocity in the plant's v
    tau_grasp: np.ndarray = field(default_factory=lambda: np.zeros(0))  # Jᵀf_cmd (n,) [N·m], as aimed
    gravity: np.ndarray = field(default_factory=lambda: np.zeros(3))  # in W = O [m/s²], as aimed

    def aim(self, gravity_W, forces_W) -> None:
        """Gravity ``gravity_W`` (3, in W = O [m/s²]) and the commanded forces ``forces_W``
        (nc, 3, on the object in W [N]) for the next simulation."""
        from .evaluation import joint_torques

        plant = self.plant
        self.gravity = np.asarray(gravity_W, float)
        plant.mutable_gravity_field().set_gravity_vector(self.gravity)
        context = plant.CreateDefaultContext()
        set_positions(self, context, self.evaluation.q)
        # Independent-joint torques holding the fingers' weight: Cᵀ τ_plant (J2 drives J3).
        weights = plant.CalcGravityGeneralizedForces(context)
        tau_gravity = -self.actuation.gravity_torques(self.fingers, weights)
        self.tau_grasp = joint_torques(self.evaluation, forces_W)
        T = self.actuation.torques
        self.torques.UpdateTrajectory(_ramp(CLOSE_TIME, LOAD_TIME, T @ tau_gravity,
                                            T @ (tau_gravity + self.tau_grasp)))
        w = np.zeros(plant.num_velocities())
        w[self.velocity_start + 3 : self.velocity_start + 6] = -self.mass * self.gravity
        self.weight.UpdateTrajectory(_ramp(CLOSE_TIME, LOAD_TIME, w, np.zeros_like(w)))


def set_positions(rig: HoldRig, plant_context, q) -> None:
    """The fingers in use at independent joint angles ``q``, the others at rest."""
    from .hands.kinematics import set_finger_positions

    set_finger_positions(rig.plant, plant_context, q, rig.fingers, rig.indices, rig.rest)


def _open_configuration(kin, t_H, d_H, q_touch) -> np.ndarray:
    """Finger joints with each fingertip OPEN_DISTANCE back along its contact normal (less
    where the finger cannot reach that far back inside its joint limits; at worst its
    q_touch). A start beyond a limit would be snapped back by SAP's limit constraint, a kick
    that grows as the time step shrinks (0.5 mm of hand-over motion at 0.25 ms, measured)."""
    from .hands.kinematics import IkError

    q_open = np.array(q_touch, float)
    chosen = np.zeros(len(kin.slices), dtype=bool)
    for distance in (OPEN_DISTANCE, OPEN_DISTANCE / 2, OPEN_DISTANCE / 4):
        try:
            q = kin.solve_ik(t_H - distance * d_H, q_touch)
        except IkError:
            continue
        for f, s in enumerate(kin.slices):
            if not chosen[f] and np.all((q[s] >= kin.lower[s]) & (q[s] <= kin.upper[s])):
                q_open[s] = q[s]
                chosen[f] = True
        if chosen.all():
            break
    return q_open


def build_hold_diagram(scenario, evaluation, forces_W, friction: float, mass: float,
                       meshcat=None, time_step: float = TIME_STEP, gravity=None) -> HoldRig:
    """The hold check's Diagram for the grasp ``evaluation`` commanding ``forces_W`` (nc, 3),
    with the simulated object's ``friction`` and ``mass`` (see the module notes), the plant's
    step ``time_step`` [s] and ``gravity`` (3, in W = O; default the scenario's); re-aim it
    with ``HoldRig.aim``."""
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.multibody.tree import PdControllerGains
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Adder, TrajectoryAffineSystem, TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from .evaluation import fingertip_targets, rpy_matrix
    from .hands.kinematics import actuation, finger_position_indices, resting_fingers
    from .systems import add_visualizer

    ev = evaluation
    spec = scenario.object
    builder = DiagramBuilder()
    # (Output ports computed from the state when asked, at the samples, not stored at every
    # step: the same motion, ~10 % less time a step.)
    config = MultibodyPlantConfig(time_step=time_step, contact_model="point",
                                  discrete_contact_approximation="sap", use_sampled_output_ports=False)
    plant, scene_graph = AddMultibodyPlant(config, builder)
    parser = make_parser(plant)
    kin = scenario.problem().kinematics
    hand = add_hand(plant, parser, hand=kin.hand)
    obj = add_object(plant, spec, parser)
    body = plant.GetBodyByName(spec.shape, obj)
    R_WH = rpy_matrix(*ev.p[-3:])
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(kin.hand.palm_frame, hand),
                     RigidTransform(RotationMatrix(R_WH), ev.p[-6:-3]))
    _set_contact_properties(plant, scene_graph, hand, friction, kin.fingers)
    # (GetJointActuatorIndices(instance) is empty before Finalize: set them all.)
    for index in plant.GetJointActuatorIndices():
        plant.get_joint_actuator(index).set_controller_gains(PdControllerGains(p=FINGER_GAINS[0],
                                                                               d=FINGER_GAINS[1]))
    plant.Finalize()
    hand_geometries = GeometrySet([g for b in plant.GetBodyIndices(hand)
                                   for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))])
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(hand_geometries))
    act = actuation(plant, hand, kin.hand, kin.fingers)

    t_H, d_H = fingertip_targets(ev.charts, ev.p, kin.radius, (ev.p_OC, ev.R_OC))
    q_open = _open_configuration(kin, t_H, d_H, ev.q)
    x_open, x_touch = (act.positions @ q + act.offsets for q in (q_open, ev.q))
    desired = builder.AddSystem(TrajectorySource(_ramp(0.0, CLOSE_TIME, x_open, x_touch),
                                                 output_derivative_order=1))
    desired.set_name("finger_desired_state")
    n_act, nv = act.offsets.size, plant.num_velocities()
    torques = builder.AddSystem(TrajectorySource(PiecewisePolynomial(np.zeros((n_act, 1)))))
    torques.set_name("finger_torques")
    weight = builder.AddSystem(TrajectorySource(PiecewisePolynomial(np.zeros((nv, 1)))))
    weight.set_name("fixture_weight")
    v0 = body.floating_velocities_start_in_v()
    inertia = body.default_rotational_inertia().CalcPrincipalMomentsOfInertia().max() * mass / spec.mass
    K = np.zeros((nv, 13))
    K[v0 : v0 + 6] = -_fixture_gains(mass, inertia)
    fixture = builder.AddSystem(TrajectoryAffineSystem(
        PiecewisePolynomial(np.zeros((0, 0))), PiecewisePolynomial(np.zeros((0, 13))),
        PiecewisePolynomial(np.zeros((0, 1))), PiecewisePolynomial(np.zeros((nv, 0))),
        _ramp(CLOSE_TIME, LOAD_TIME, K, np.zeros_like(K)), PiecewisePolynomial(np.zeros((nv, 1)))))
    fixture.set_name("fixture_spring")
    support = builder.AddSystem(Adder(2, nv))
    support.set_name("object_support")
    builder.Connect(desired.get_output_port(), plant.get_desired_state_input_port(hand))
    builder.Connect(torques.get_output_port(), plant.get_actuation_input_port(hand))
    builder.Connect(plant.get_state_output_port(obj), fixture.get_input_port())
    builder.Connect(fixture.get_output_port(), support.get_input_port(0))
    builder.Connect(weight.get_output_port(), support.get_input_port(1))
    builder.Connect(support.get_output_port(), plant.get_applied_generalized_force_input_port())
    visualizer = add_visualizer(builder, scene_graph, meshcat)
    diagram = builder.Build()
    diagram.set_name("hold_check")
    rig = HoldRig(diagram, plant, hand, body, visualizer, q_open, t_H @ R_WH.T + ev.p[-6:-3], kin.fingers,
                  finger_position_indices(plant, kin.fingers, hand),
                  resting_fingers(plant, kin.hand, kin.fingers, hand), ev, mass, friction, act, torques,
                  weight, v0)
    rig.aim(scenario.gravity if gravity is None else gravity, forces_W)
    return rig


def _simulated(spec, friction, mass) -> tuple[float, float]:
    """The simulated object's friction and mass [kg]: those given, else the scenario's."""
    return (spec.friction if friction is None else float(friction),
            spec.mass if mass is None else float(mass))


def hold_check(scenario, evaluation=None, grasp: str = "final", duration: float = 2.0,
               friction: float | None = None, mass: float | None = None,
               friction_margin: float = FRICTION_MARGIN, meshcat=None, html_path=None,
               time_step: float = TIME_STEP, gravity=None, rig: HoldRig | None = None,
               stop_when_decided: bool = False) -> HoldReport:
    """Simulate the hand holding ``scenario``'s object in ``evaluation`` (default: the
    ``grasp``'s) for ``duration`` s after the hand-over; see the module notes.

    ``friction`` and ``mass`` change the simulated object only (default: the scenario's):
    the commanded forces stay those for the scenario's μ/``friction_margin`` and mass, so a
    lower μ or a heavier object is a grasp weaker than planned. With ``meshcat`` the run is
    recorded, with ``html_path`` saved as one self-contained HTML file (atomically).
    ``time_step`` is the plant's step [s]; ``gravity`` (3, in O) replaces the scenario's, the
    commanded forces re-planned for it (the 6-direction test, ``hold_check_directions``).
    ``rig``: a HoldRig of this grasp, friction, mass and step to re-aim instead of building
    one. ``stop_when_decided``: stop once the object leaves the bounds (the verdict, not
    held, is then known; the report's drifts and forces are those until then).
    """
    check_arguments(grasp, duration, friction, mass, friction_margin, time_step)
    ev = grasp_evaluation(scenario, grasp) if evaluation is None else evaluation
    friction, mass = _simulated(scenario.object, friction, mass)
    gravity = np.asarray(scenario.gravity if gravity is None else gravity, float)
    f_cmd = commanded_forces(scenario, ev, friction_margin, gravity).forces_world

    wall = time.perf_counter()
    if rig is None:
        rig = build_hold_diagram(scenario, ev, f_cmd, friction, mass, meshcat, time_step, gravity)
    else:
        if rig.evaluation is not ev or (rig.friction, rig.mass, rig.plant.time_step()) != (friction, mass,
                                                                                          time_step):
            raise HoldInputError("rig", "built for another grasp, friction, mass or time step")
        if meshcat is not None:
            raise HoldInputError("meshcat", "a rig is recorded only when built with it")
        rig.aim(gravity, f_cmd)
    return _run(rig, scenario, grasp, f_cmd, duration, friction, friction_margin, wall, meshcat, html_path,
                stop_when_decided)


def _run(rig: HoldRig, scenario, grasp: str, f_cmd, duration: float, friction: float, friction_margin: float,
         wall: float, meshcat=None, html_path=None, stop_when_decided: bool = False) -> HoldReport:
    """Simulate ``rig`` as aimed (see hold_check); ``wall``: the perf_counter the check started at."""
    from pydrake.math import RigidTransform
    from pydrake.systems.analysis import Simulator

    from .systems import save_recording, start_recording

    ev, spec, mass, gravity = rig.evaluation, scenario.object, rig.mass, rig.gravity
    plant, body = rig.plant, rig.body
    simulator = Simulator(rig.diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    set_positions(rig, plant_context, rig.q_open)
    plant.SetFreeBodyPose(plant_context, body, RigidTransform())
    if mass != spec.mass:
        body.SetMass(plant_context, mass)  # (unit inertia kept: the inertia scales with it)
    if rig.visualizer is not None:
        start_recording(meshcat, rig.visualizer)
    simulator.Initialize()

    def object_pose():
        """X_WO and its offset from the grasp pose: (X_WO, distance [m], angle [deg])."""
        X_WO = plant.EvalBodyPoseInWorld(plant_context, body)
        angle = math.degrees(X_WO.rotation().ToAngleAxis().angle())
        return X_WO, float(np.linalg.norm(X_WO.translation())), angle

    t_hold = CLOSE_TIME + LOAD_TIME
    handoff = 0.0
    for k in range(1, int(round(t_hold / SAMPLE_PERIOD)) + 1):
        simulator.AdvanceTo(k * SAMPLE_PERIOD)
        handoff = max(handoff, object_pose()[1])
    centers = [plant.GetFrameByName(f.tip_frame, rig.hand) for f in rig.fingers]
    samples = max(1, int(round(duration / SAMPLE_PERIOD)))
    settled_from = int(math.floor((1 - SETTLED_FRACTION) * samples))
    history, forces, others, efforts, slip, left_at, dropped_at = [], [], [], [], 0.0, None, None
    stopped_at = None
    for k in range(samples + 1):
        if k:
            simulator.AdvanceTo(t_hold + k * duration / samples)
        t = k * duration / samples
        X_WO, drift, angle = object_pose()
        history.append((t, drift, angle))
        X_OW = X_WO.inverse()
        p_OT = np.array([X_OW.multiply(c.CalcPoseInWorld(plant_context).translation()) for c in centers])
        slip = max(slip, float(np.linalg.norm(p_OT - rig.p_WT_touch, axis=1).max()))
        if left_at is None and (drift > HOLD_TRANSLATION_M or angle > HOLD_ROTATION_DEG):
            left_at = t
        tips, other = _object_forces(plant, plant_context, rig.hand, body, rig.fingers)
        tau = plant.get_net_actuation_output_port(rig.hand).Eval(plant_context)
        last = (tips, float(np.linalg.norm(other)), float(np.sum(tau**2)))
        if k >= settled_from:
            forces.append(last[0])
            others.append(last[1])
            efforts.append(last[2])
        if drift > DROPPED_M:
            dropped_at = t
            break  # dropped: the rest would only measure a fall
        if stop_when_decided and left_at is not None:
            stopped_at = t
            break
    if not forces:  # stopped before the settled window: report the last sample
        forces, others, efforts = [last[0]], [last[1]], [last[2]]
    wall = time.perf_counter() - wall
    if rig.visualizer is not None:
        rig.visualizer.StopRecording()
        save_recording(meshcat, rig.visualizer, html_path)
    contact = np.mean(forces, axis=0)
    force_error = float(np.abs(contact - f_cmd).max())
    v = verdict(history, dropped_at is not None)
    drift_max, angle_max, creep, creep_angle = v.drift_m, v.rotation_deg, v.creep_m_per_s, v.creep_deg_per_s
    in_bounds, projected, held = v.in_bounds, (v.projected_drift_m, v.projected_rotation_deg), v.held
    return HoldReport(
        grasp=grasp, held=held, translation_drift_m=drift_max, rotation_drift_deg=angle_max,
        joint_effort=float(np.mean(efforts)),
        feedforward_effort=float(np.sum(rig.tau_grasp**2)),
        contact_forces=contact.tolist(), gfo_forces=np.asarray(f_cmd).tolist(),
        force_error_n=force_error, forces_agree=bool(held and force_error <= FORCE_TOLERANCE_N),
        max_slip_m=slip, handoff_drift_m=handoff, other_contact_force_n=max(others),
        held_for_s=duration if left_at is None else left_at, dropped_at_s=dropped_at,
        duration_s=float(duration), friction=friction,
        design_friction=spec.friction / friction_margin, friction_margin=float(friction_margin),
        mass=mass, design_mass=spec.mass, time_step_s=float(rig.plant.time_step()), wall_time_s=wall,
        in_bounds=in_bounds, creep_rate_m_per_s=creep, creep_rate_deg_per_s=creep_angle,
        projected_drift_m=projected[0], projected_rotation_deg=projected[1], horizon_s=HORIZON_S,
        gravity=np.asarray(gravity, float).tolist(), history=history,
        tip_radius_m=float(np.max([f.radius for f in rig.fingers])),
        commanded_torque_ratio=(float(np.max(np.abs(rig.tau_grasp) / ev.effort, initial=0.0))
                                if ev.effort is not None else 0.0),
        mass_properties=build_object(spec).mass_properties, stopped_at_s=stopped_at)


@dataclass
class Verdict:
    """The verdict of a hold's history: ``held`` = ``in_bounds`` (≤ 2 mm and ≤ 2° for the
    whole hold), not dropped, and the creep measured over the hold's second half keeps it in
    bounds until HORIZON_S (``projected_*``). Drifts [m], rotations [deg], rates per s."""

    held: bool
    in_bounds: bool
    drift_m: float
    rotation_deg: float
    creep_m_per_s: float
    creep_deg_per_s: float
    projected_drift_m: float
    projected_rotation_deg: float


def verdict(history, dropped: bool = False) -> Verdict:
    """The Verdict of ``history`` [(t [s], drift [m], rotation [deg]), …] from the hold's start;
    ``dropped``: the object was 5 cm away at its end. A prefix of a history is the history of a
    shorter hold (the same samples): the verdict a shorter check would give."""
    drift, angle = max(h[1] for h in history), max(h[2] for h in history)
    creep, creep_angle = creep_rates(history)
    in_bounds = bool(drift <= HOLD_TRANSLATION_M and angle <= HOLD_ROTATION_DEG)
    ahead = max(0.0, HORIZON_S - history[-1][0])  # where the creep it ends with takes it at HORIZON_S
    projected = (history[-1][1] + max(creep, 0.0) * ahead, history[-1][2] + max(creep_angle, 0.0) * ahead)
    held = bool(in_bounds and not dropped and projected[0] <= HOLD_TRANSLATION_M
                and projected[1] <= HOLD_ROTATION_DEG)
    return Verdict(held, in_bounds, drift, angle, creep, creep_angle, *projected)


def creep_rates(history) -> tuple[float, float]:
    """The drift's and rotation's rates [m/s, deg/s] over the hold's second half: a least
    squares line through the samples (the creep SAP's regularised friction leaves)."""
    h = np.asarray(history, float)
    late = h[h[:, 0] >= h[-1, 0] / 2]
    if len(late) < 3 or late[-1, 0] <= late[0, 0]:
        return 0.0, 0.0
    slope = np.polyfit(late[:, 0], late[:, 1:], 1)[0]
    return float(slope[0]), float(slope[1])


@dataclass
class InfeasibleDirection:
    """A gravity direction no grasp forces at the contacts resist with friction μ/margin: not
    held, nothing simulated. ``gravity`` in O [m/s²]; ``reason`` says why (the GFO's status)."""

    grasp: str
    gravity: list
    reason: str
    held: bool = False

    def to_json(self) -> dict:
        return {"grasp": self.grasp, "gravity": self.gravity, "held": False, "feasible": False,
                "reason": self.reason}


def hold_check_directions(scenario, evaluation=None, grasp: str = "final", directions: int = 6,
                          gravities=None, *, duration: float = 2.0, friction: float | None = None,
                          mass: float | None = None, friction_margin: float = FRICTION_MARGIN,
                          time_step: float = TIME_STEP, stop_when_decided: bool = False,
                          ) -> list[HoldReport | InfeasibleDirection]:
    """The field's gravity test (DexGraspNet): gravity of the scenario's magnitude along
    +x, −x, +y, −y, +z, −z of O in turn (``directions`` of them; or the list ``gravities``, in
    O [m/s²]), each with its own re-planned commanded forces, one Diagram for all: a
    HoldReport per direction, or an InfeasibleDirection where no forces can hold it. The
    keyword arguments are hold_check's."""
    from .evaluation import GfoInfeasibleError

    check_arguments(grasp, duration, friction, mass, friction_margin, time_step, directions)
    ev = grasp_evaluation(scenario, grasp) if evaluation is None else evaluation
    if gravities is None:
        g = float(np.linalg.norm(scenario.gravity))
        gravities = [g * np.asarray(d, float) for d in GRAVITY_DIRECTIONS[:directions]]
    friction, mass = _simulated(scenario.object, friction, mass)
    reports, rig = [], None
    for gravity in gravities:
        gravity = np.asarray(gravity, float)
        try:
            f_cmd = commanded_forces(scenario, ev, friction_margin, gravity).forces_world
        except GfoInfeasibleError as err:
            reports.append(InfeasibleDirection(grasp, gravity.tolist(), str(err)))
            continue
        wall = time.perf_counter()
        if rig is None:
            rig = build_hold_diagram(scenario, ev, f_cmd, friction, mass, time_step=time_step,
                                     gravity=gravity)
        else:
            rig.aim(gravity, f_cmd)
        reports.append(_run(rig, scenario, grasp, f_cmd, duration, friction, friction_margin, wall,
                            stop_when_decided=stop_when_decided))
    return reports
