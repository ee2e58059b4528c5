"""Drake systems: SGI as a LeafSystem commanding the wrist and fingers of a simulated hand.

``SgiController`` runs one SGI iteration per periodic update and holds the iterate in
its context; ``add_sgi_hand`` adds the hand (on an actuated 6-DoF wrist), the fixed object
and the controller to a caller's ``DiagramBuilder`` and wires joint PD control (Drake's
implicit PD on the actuators) with the GFO joint torques Jᵀf as feedforward. Frames: the
world W is the object frame O; the wrist joints are [x, y, z, yaw, pitch, roll] of X_WH.
"""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .hands.kinematics import actuation, finger_position_indices, resting_fingers, set_finger_positions
from .models import add_hand, add_object, make_parser

WRIST_JOINTS = ("wrist_x", "wrist_y", "wrist_z", "wrist_yaw", "wrist_pitch", "wrist_roll")


@dataclass(frozen=True)
class SgiStatus:
    """The controller's status output: iteration, z, and the termination reason ("" while
    the run goes on)."""

    iteration: int = 0
    z: float = float("nan")
    termination: str = ""


def wrist_positions(p: np.ndarray) -> np.ndarray:
    """Wrist joint positions [x, y, z, yaw, pitch, roll] from p's X_OH part."""
    x, y, z, roll, pitch, yaw = np.asarray(p, float)[-6:]
    return np.array([x, y, z, yaw, pitch, roll])


@functools.cache
def make_sgi_controller_class():
    """The ``SgiController`` LeafSystem class (also ``sgi_drake.systems.SgiController``),
    defined on first use so that importing sgi_drake does not import pydrake."""
    from pydrake.common.value import Value
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.systems.framework import BasicVector, LeafSystem

    from .evaluation import evaluate, joint_torques
    from .objects.cache import user_cache
    from .sgi import Sgi

    class SgiController(LeafSystem):
        """One SGI iteration per ``period`` seconds (corrected mode by default).

        Output ports: ``wrist_pose`` (RigidTransform X_WH), ``wrist_positions`` (6),
        ``finger_positions`` (n: the fingers' independent joint angles [rad]; 15 for the
        DLR/HIT II), ``finger_torques`` (n, the GFO feedforward Jᵀf [N·m]), ``contact_forces``
        (3·nc, f* per finger in W [N]) and ``status`` (SgiStatus). Input port ``hand_state``
        (the plant's hand state) is declared for feedback but not read: SGI plans on its own
        model of the grasp.

        With ``point_cloud_input``, input port ``point_cloud`` (a PointCloud in W = O with
        normals) is read once, by an initialisation event: SGI then plans on that cloud
        (written to ``cloud_folder`` as a PLY, an object of kind point_cloud) from the
        scenario's grasp; until then, and if it cannot start there (``planning_error`` says
        why; ``status`` ends with "cloud"), the outputs hold the scenario's grasp. The engine
        built from the cloud lives in the system, so each simulation's initialisation
        rebuilds it from its own cloud (one simulation of the Diagram at a time).
        """

        def __init__(self, scenario, mode: str = "corrected", period: float = 0.05,
                     max_iterations: int | None = None, hand_state_size: int = 40,
                     point_cloud_input: bool = False, cloud_folder=None):
            super().__init__()
            self._mode, self._max_iterations = mode, max_iterations
            self._period = period
            self._scenario = scenario
            self.cloud_scenario, self.cloud_file, self.planning_error, self.cloud_points = None, None, None, 0
            if point_cloud_input:
                # SGI plans on what the cameras see: the engine is built at initialisation,
                # from the cloud; until then the hand holds the scenario's initial grasp.
                from pydrake.perception import PointCloud

                self._sgi = None
                self._start = evaluate(scenario)
                self._cloud_folder = Path(cloud_folder or user_cache() / "clouds")
                self._cloud_port = self.DeclareAbstractInputPort("point_cloud", Value(PointCloud()))
                self.DeclareInitializationUnrestrictedUpdateEvent(self._plan_on_cloud)
                initial = None
            else:
                # The engine is stateless between updates: the run's state lives in the context.
                self._sgi = Sgi(scenario, mode, max_iterations)
                self._sgi.start()
                self._start = self._sgi.iterate().initial
                self._cloud_port = None
                initial = self._sgi.iterate()
            n = len(self._start.q)
            nc = len(self._start.p_OC)
            self._iterate_index = self.DeclareAbstractState(Value[object](initial))
            self._hand_state_port = self.DeclareVectorInputPort("hand_state", hand_state_size)
            self.DeclarePeriodicUnrestrictedUpdateEvent(period, period, self._update)
            state = {self.abstract_state_ticket(self._iterate_index)}
            self._wrist_pose_port = self.DeclareAbstractOutputPort(
                "wrist_pose", lambda: Value(RigidTransform()), self._calc_wrist_pose,
                prerequisites_of_calc=state)
            self._wrist_positions_port = self.DeclareVectorOutputPort(
                "wrist_positions", BasicVector(6), self._calc_wrist_positions, prerequisites_of_calc=state)
            self._finger_positions_port = self.DeclareVectorOutputPort(
                "finger_positions", BasicVector(n), self._calc_finger_positions,
                prerequisites_of_calc=state)
            self._finger_torques_port = self.DeclareVectorOutputPort(
                "finger_torques", BasicVector(n), self._calc_finger_torques, prerequisites_of_calc=state)
            self._contact_forces_port = self.DeclareVectorOutputPort(
                "contact_forces", BasicVector(3 * nc), self._calc_contact_forces, prerequisites_of_calc=state)
            self._status_port = self.DeclareAbstractOutputPort(
                "status", lambda: Value(SgiStatus()), self._calc_status, prerequisites_of_calc=state)
            self._RollPitchYaw, self._RigidTransform = RollPitchYaw, RigidTransform

        def _plan_on_cloud(self, context, state):
            """Read the cameras' cloud, write it (``cloud_folder``/cloud_<sha256>.ply), and
            start SGI on it from the scenario's grasp; ``planning_error`` says why not."""
            from .cameras import cloud_arrays
            from .objects.point_cloud import write_cloud
            from .objects.spec import cloud_spec

            points, normals = cloud_arrays(self._cloud_port.Eval(context))
            self.cloud_points = len(points)
            try:
                if len(points) == 0:
                    raise ValueError("the cameras saw none of the object")
                data = np.hstack([points, normals]).astype("<f4")
                self._cloud_folder.mkdir(parents=True, exist_ok=True)
                name = f"cloud_{hashlib.sha256(data.tobytes()).hexdigest()[:16]}.ply"
                if not (self._cloud_folder / name).is_file():
                    write_cloud(self._cloud_folder / name, points, normals)
                self.cloud_file = self._cloud_folder / name
                true = self._scenario.object
                spec = cloud_spec(self.cloud_file, true.mass, true.friction)
                self.cloud_scenario = self._scenario.with_grasp(self._start, spec)
                self._sgi = Sgi(self.cloud_scenario, self._mode, self._max_iterations)
                self._sgi.start()
            except (ValueError, RuntimeError) as err:  # ScenarioError, PointCloudError, GFO/IK failures
                self.planning_error = f"{type(err).__name__}: {err}"
                return
            state.get_mutable_abstract_state(self._iterate_index).set_value(self._sgi.iterate())

        def _update(self, context, state):
            """One SGI iteration from the context's iterate, into the new state."""
            iterate = context.get_abstract_state(self._iterate_index).get_value()
            if iterate is not None and iterate.termination is None:
                self._sgi.restore(iterate)
                self._sgi.step()
                iterate = self._sgi.iterate()
            state.get_mutable_abstract_state(self._iterate_index).set_value(iterate)

        def iterate(self, context):
            """The SGI iterate (``sgi.SgiIterate``) held in ``context``."""
            return context.get_abstract_state(self._iterate_index).get_value()

        def _current(self, context):
            """The grasp commanded now: SGI's current one, or (before SGI has a cloud) the start."""
            it = self.iterate(context)
            return self._start if it is None else it.current

        def _calc_wrist_pose(self, context, output):
            p = self._current(context).p
            output.set_value(self._RigidTransform(self._RollPitchYaw(p[-3:]), p[-6:-3]))

        def _calc_wrist_positions(self, context, output):
            output.SetFromVector(wrist_positions(self._current(context).p))

        def _calc_finger_positions(self, context, output):
            output.SetFromVector(self._current(context).q)

        def _calc_finger_torques(self, context, output):
            output.SetFromVector(joint_torques(self._current(context)))

        def _calc_contact_forces(self, context, output):
            output.SetFromVector(self._current(context).forces_world.reshape(-1))

        def _calc_status(self, context, output):
            it = self.iterate(context)
            if it is None:
                output.set_value(SgiStatus(0, self._start.z, "cloud" if self.planning_error else ""))
                return
            output.set_value(SgiStatus(len(it.records) - 1, it.current.z, it.termination or ""))

        # Ports, for callers.
        def get_wrist_pose_output_port(self):
            return self._wrist_pose_port

        def get_wrist_positions_output_port(self):
            return self._wrist_positions_port

        def get_finger_positions_output_port(self):
            return self._finger_positions_port

        def get_finger_torques_output_port(self):
            return self._finger_torques_port

        def get_contact_forces_output_port(self):
            return self._contact_forces_port

        def get_status_output_port(self):
            return self._status_port

        def get_hand_state_input_port(self):
            return self._hand_state_port

        def get_point_cloud_input_port(self):
            """The ``point_cloud`` input (a PointCloud in W = O, with normals), or None."""
            return self._cloud_port

        @property
        def start(self):
            """The Evaluation of the grasp the hand starts in (on the scenario's object)."""
            return self._start

        @property
        def scenario(self):
            return self._sgi.scenario if self._sgi is not None else self._scenario

        @property
        def problem(self):
            """The numerical model (GFO program, kinematics) the controller plans with (on a
            point cloud: None until it has read one)."""
            return self._sgi.problem if self._sgi is not None else None

    return SgiController


def __getattr__(name: str):
    if name == "SgiController":  # pydrake is imported here, not with the module
        return make_sgi_controller_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass
class SgiHand:
    """What ``add_sgi_hand`` added: the plant, scene graph, model instances and controller."""

    plant: object
    scene_graph: object
    hand: object
    wrist: object
    object: object
    controller: object
    cameras: object = None  # the ObjectCloud system (cameras.py) feeding the controller, if any


def _add_wrist(plant, hand_instance, palm_frame: str):
    """A 6-DoF actuated wrist from the world to the hand frame: x, y, z, yaw, pitch, roll."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint, SpatialInertia

    wrist = plant.AddModelInstance("wrist")
    parent = plant.world_frame()
    axes = [np.eye(3)[0], np.eye(3)[1], np.eye(3)[2], np.eye(3)[2], np.eye(3)[1], np.eye(3)[0]]
    for k, (name, axis) in enumerate(zip(WRIST_JOINTS, axes, strict=True)):
        # Light links between the joints, all in the wrist's model instance so that its
        # actuators (and desired-state port) are the wrist's own.
        child = plant.AddRigidBody(f"{name}_link", wrist, SpatialInertia.SolidSphereWithMass(0.05, 0.01))
        joint_type = PrismaticJoint if k < 3 else RevoluteJoint
        joint = plant.AddJoint(joint_type(name, parent, child.body_frame(), axis))
        plant.AddJointActuator(name, joint)
        parent = child.body_frame()
    plant.WeldFrames(parent, plant.GetFrameByName(palm_frame, hand_instance), RigidTransform())
    return wrist


def add_sgi_hand(builder, scenario, mode: str = "corrected", period: float = 0.05,
                 max_iterations: int | None = None, time_step: float = 1e-3, cameras=None,
                 point_cloud_input: bool = False, cloud_folder=None) -> SgiHand:
    """Add hand (actuated wrist), object and SGI controller to ``builder``, all wired.

    The plant is discrete (SAP, needed by the J3 = J2 coupler) with implicit PD on every
    actuator; the controller's finger and wrist positions are the PD set points and its
    Jᵀf torques the feedforward. Returns the pieces for further wiring.

    With ``cameras`` (a ``cameras.CameraSettings``) the controller plans on what those
    simulated depth cameras see of the object (the hand hidden from them: the view before
    the hand reached it), read once at initialisation; with ``point_cloud_input`` alone its
    ``point_cloud`` input port is left for the caller to connect (a PointCloud in W = O with
    normals: a camera of the user's, a recorded cloud). The cloud is written to
    ``cloud_folder`` (default: the user cache's ``clouds/``).
    """
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.multibody.tree import PdControllerGains
    from pydrake.systems.primitives import AffineSystem, ConstantVectorSource, MatrixGain, Multiplexer

    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation="sap"), builder)
    parser = make_parser(plant)
    parser.SetAutoRenaming(True)
    hand_model = scenario.hand_model()
    hand = add_hand(plant, parser, hand=hand_model)
    obj = add_object(plant, scenario.object, parser)
    plant.WeldFrames(plant.world_frame(), plant.GetBodyByName(scenario.object.shape, obj).body_frame())
    wrist = _add_wrist(plant, hand, hand_model.palm_frame)
    for index in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(index)
        name = actuator.joint().name()
        if name.startswith("wrist_"):
            gains = (PdControllerGains(p=2e5, d=2e3) if name in WRIST_JOINTS[:3]
                     else PdControllerGains(p=2e4, d=2e2))
        else:
            gains = PdControllerGains(p=100.0, d=1.0)
        actuator.set_controller_gains(gains)
    plant.Finalize()

    controller = builder.AddSystem(make_sgi_controller_class()(
        scenario, mode, period, max_iterations, plant.get_state_output_port(hand).size(),
        point_cloud_input=point_cloud_input or cameras is not None, cloud_folder=cloud_folder))
    controller.set_name("sgi")
    builder.Connect(plant.get_state_output_port(hand), controller.get_hand_state_input_port())
    object_cloud = None
    if cameras is not None:
        from dataclasses import replace

        from .cameras import add_cameras, facing_azimuth, hide_from_cameras

        if cameras.azimuth is None:  # the ring starts facing the grasp's contacts
            cameras = replace(cameras, azimuth=facing_azimuth(controller.start.R_OC[:, :, 2]))
        hide_from_cameras(plant, scene_graph, [hand, wrist])
        body = plant.GetBodyByName(scenario.object.shape, obj)
        object_cloud = add_cameras(builder, plant, scene_graph, body, cameras,
                                   radius=1.5 * scenario.object_model().extent)
        builder.Connect(object_cloud.get_point_cloud_output_port(), controller.get_point_cloud_input_port())
    # Desired states [q_act; 0] of the hand's actuators from the independent joints q (the
    # hand description's couplings; unused fingers at rest) and the Jᵀf torques onto them.
    act = actuation(plant, hand, hand_model, hand_model.select(scenario.fingers))
    n_act, n = act.positions.shape
    hand_desired = builder.AddSystem(AffineSystem(
        A=np.zeros((0, 0)), B=np.zeros((0, n)), f0=np.zeros(0), C=np.zeros((2 * n_act, 0)),
        D=np.vstack([act.positions, np.zeros((n_act, n))]),
        y0=np.concatenate([act.offsets, np.zeros(n_act)])))
    hand_desired.set_name("finger_set_points")
    builder.Connect(controller.get_finger_positions_output_port(), hand_desired.get_input_port())
    builder.Connect(hand_desired.get_output_port(), plant.get_desired_state_input_port(hand))
    to_actuators = builder.AddSystem(MatrixGain(act.torques))
    to_actuators.set_name("finger_torques_to_actuators")
    wrist_desired = builder.AddSystem(Multiplexer([6, 6]))
    zeros6 = builder.AddSystem(ConstantVectorSource(np.zeros(6)))
    builder.Connect(controller.get_wrist_positions_output_port(), wrist_desired.get_input_port(0))
    builder.Connect(zeros6.get_output_port(), wrist_desired.get_input_port(1))
    builder.Connect(wrist_desired.get_output_port(), plant.get_desired_state_input_port(wrist))
    builder.Connect(controller.get_finger_torques_output_port(), to_actuators.get_input_port())
    builder.Connect(to_actuators.get_output_port(), plant.get_actuation_input_port(hand))
    builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(6))).get_output_port(),
                    plant.get_actuation_input_port(wrist))
    return SgiHand(plant, scene_graph, hand, wrist, obj, controller, object_cloud)


def set_initial_state(sgi_hand: SgiHand, context) -> None:
    """Start the simulated hand at the controller's initial grasp."""
    plant = sgi_hand.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    ev = sgi_hand.controller.start
    for name, value in zip(WRIST_JOINTS, wrist_positions(ev.p), strict=True):
        joint = plant.GetJointByName(name)
        if name in WRIST_JOINTS[:3]:
            joint.set_translation(plant_context, value)
        else:
            joint.set_angle(plant_context, value)
    kin = sgi_hand.controller.scenario.problem().kinematics
    set_finger_positions(plant, plant_context, ev.q, kin.fingers,
                         finger_position_indices(plant, kin.fingers, sgi_hand.hand),
                         resting_fingers(plant, kin.hand, kin.fingers, sgi_hand.hand))


def sgi_monitor(sgi_hand: SgiHand):
    """A simulator monitor that stops the simulation when SGI terminates."""
    from pydrake.systems.framework import EventStatus

    controller = sgi_hand.controller

    def monitor(root_context):
        status = controller.get_status_output_port().Eval(controller.GetMyContextFromRoot(root_context))
        if status.termination:
            return EventStatus.ReachedTermination(controller, f"SGI ended: {status.termination}")
        return EventStatus.Succeeded()

    return monitor


def tracking_errors(sgi_hand: SgiHand, context) -> tuple[np.ndarray, float]:
    """(fingertip-centre errors (nc,) [m], wrist position error [m]) of the simulated hand
    against the controller's current command, in W."""
    from .evaluation import fingertip_targets, rpy_matrix

    plant = sgi_hand.plant
    plant_context = plant.GetMyContextFromRoot(context)
    controller = sgi_hand.controller
    current = controller.iterate(controller.GetMyContextFromRoot(context)).current
    p = current.p
    R_WH = rpy_matrix(*p[-3:])
    kin = controller.problem.kinematics
    t_H, _ = fingertip_targets(current.charts, p, kin.radius, (current.p_OC, current.R_OC))
    targets_W = t_H @ R_WH.T + p[-6:-3]
    actual = np.array([plant.GetFrameByName(f.tip_frame, sgi_hand.hand)
                       .CalcPoseInWorld(plant_context).translation() for f in kin.fingers])
    X_WH = plant.GetFrameByName(kin.hand.palm_frame, sgi_hand.hand).CalcPoseInWorld(plant_context)
    return np.linalg.norm(actual - targets_W, axis=1), float(np.linalg.norm(X_WH.translation() - p[-6:-3]))


@dataclass
class SimulationReport:
    """What ``simulate`` measured: simulated and wall time [s], the SGI termination, and
    per SGI update (just before the next) the worst fingertip and wrist tracking errors."""

    sim_time: float
    wall_time: float
    iterations: int
    termination: str
    fingertip_errors: list
    wrist_errors: list
    html_bytes: int = 0
    cloud: dict | None = None  # with cameras: what they saw and how the final grasp does (cloud_summary)


class CloudPlanningError(RuntimeError):
    """SGI could not start on the cameras' cloud (too few points seen, a contact not on it)."""


def on_true_object(scenario, final) -> tuple:
    """(``scenario`` at the grasp of the Evaluation ``final``, made on another model of its
    object: a cloud; that grasp's Evaluation on the scenario's own object; the final contacts'
    largest distance [m] from that object's surface)."""
    from .evaluation import evaluate

    true = scenario.with_grasp(final)
    surface = true.object_model().surface
    distance = max(float(np.linalg.norm(surface.closest(p)[0] - p)) for p in final.p_OC)
    return true, evaluate(true), distance


def cloud_summary(scenario, controller, final) -> dict:
    """What a camera-driven run saw and did: {points, file, z_cloud (SGI's final z on the
    cloud), z_true (that grasp re-evaluated on ``scenario``'s true object), contact_distance
    (the final contacts' largest distance from the true surface [m])}."""
    _, ev_true, distance = on_true_object(scenario, final)
    return {"points": controller.cloud_points, "file": str(controller.cloud_file), "z_cloud": float(final.z),
            "z_true": float(ev_true.z), "contact_distance": distance}


def build_sgi_diagram(scenario, mode="corrected", period=0.05, max_iterations=None, meshcat=None,
                      cameras=None, cloud_folder=None):
    """The default Diagram: hand on its wrist, object, SGI controller and, with ``meshcat``,
    a MeshcatVisualizer; with ``cameras`` (``cameras.CameraSettings``) SGI plans on what
    they see (``add_sgi_hand``). Returns (diagram, sgi_hand, visualizer or None)."""
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    sgi_hand = add_sgi_hand(builder, scenario, mode, period, max_iterations, cameras=cameras,
                            cloud_folder=cloud_folder)
    visualizer = add_visualizer(builder, sgi_hand.scene_graph, meshcat)
    diagram = builder.Build()
    diagram.set_name("sgi_hand")
    return diagram, sgi_hand, visualizer


def add_visualizer(builder, scene_graph, meshcat):
    """A MeshcatVisualizer of ``scene_graph`` in ``builder``, or None without ``meshcat``."""
    if meshcat is None:
        return None
    from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

    return MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, MeshcatVisualizerParams())


def start_recording(meshcat, visualizer) -> None:
    """Point the camera at the grasp (W = O) and start recording ``visualizer``."""
    # From the palmar side, a little above [m].
    meshcat.SetCameraPose(np.array([0.32, -0.32, 0.22]), np.zeros(3))
    meshcat.SetProperty("/Axes", "visible", False)  # the 1 m world triad hides the grasp
    visualizer.StartRecording()


def save_recording(meshcat, visualizer, html_path=None) -> int:
    """Publish the (stopped) recording; with ``html_path`` also save it as one
    self-contained HTML file, atomically. Returns the file's size in bytes (0: none)."""
    visualizer.PublishRecording()
    if html_path is None:
        return 0
    from .report import atomic_write

    html = meshcat.StaticHtml()
    atomic_write(html_path, html)
    return len(html.encode())


def simulate(scenario, mode="corrected", period=0.05, max_iterations=None, time_cap=60.0,
             meshcat=None, html_path=None, settle=None, cameras=None, cloud_folder=None) -> SimulationReport:
    """Simulate SGI commanding the hand until SGI ends (monitor) or ``time_cap`` [s].

    With ``meshcat`` the run is recorded; with ``html_path`` the recording is saved as a
    self-contained HTML file (written to a temporary file, then renamed). With ``cameras``
    SGI plans on the cloud they see (``CloudPlanningError`` if it cannot start there), the
    recording shows that cloud, and the report's ``cloud`` says how the final grasp does on
    the true object.
    """
    import time

    from pydrake.systems.analysis import Simulator

    diagram, sgi_hand, visualizer = build_sgi_diagram(scenario, mode, period, max_iterations, meshcat,
                                                      cameras, cloud_folder)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    set_initial_state(sgi_hand, context)
    simulator.set_monitor(sgi_monitor(sgi_hand))
    controller = sgi_hand.controller
    if cameras is not None:
        simulator.Initialize()  # the cameras render, and SGI starts on their cloud
        if controller.planning_error:
            raise CloudPlanningError(f"{controller.cloud_points} points seen by {cameras.count} camera"
                                     f"{'s' if cameras.count > 1 else ''}: {controller.planning_error}")
        if meshcat is not None:
            from pydrake.geometry import Rgba

            cloud = sgi_hand.cameras.get_point_cloud_output_port().Eval(
                sgi_hand.cameras.GetMyContextFromRoot(context))
            meshcat.SetObject("sgi/cloud", cloud, 0.0015, Rgba(0.1, 0.7, 0.2, 1.0))
    if visualizer is not None:
        start_recording(meshcat, visualizer)
    fingertip_errors, wrist_errors = [], []
    wall = time.perf_counter()
    t = 0.0
    k = 1
    status = None
    while t < time_cap:
        t_next = min(k * period - 1e-4, time_cap)
        status = simulator.AdvanceTo(t_next)
        t = context.get_time()
        if status.reason() == status.reason().kReachedTerminationCondition:
            break
        tips, wrist_error = tracking_errors(sgi_hand, context)
        fingertip_errors.append(float(tips.max()))
        wrist_errors.append(wrist_error)
        status = simulator.AdvanceTo(min(k * period + 1e-4, time_cap))
        t = context.get_time()
        if status.reason() == status.reason().kReachedTerminationCondition:
            break
        k += 1
    wall = time.perf_counter() - wall
    it = controller.iterate(controller.GetMyContextFromRoot(context))
    html_bytes = 0
    if visualizer is not None:
        visualizer.StopRecording()
        _draw_sgi_overlay(meshcat, controller.problem, it)
        html_bytes = save_recording(meshcat, visualizer, html_path)
    cloud = cloud_summary(scenario, controller, it.current) if cameras is not None else None
    return SimulationReport(t, wall, len(it.records) - 1, it.termination or "time_cap",
                            fingertip_errors, wrist_errors, html_bytes, cloud)


def _draw_sgi_overlay(meshcat, problem, it) -> None:
    """Contact paths (red), GFO forces (orange arrows as lines) and the initial (green) and
    final (blue) finger chains, in W = O."""
    from pydrake.geometry import Rgba

    from .evaluation import rpy_matrix

    paths = np.array([r.contact_points for r in it.records])
    for f, finger in enumerate(problem.fingers):
        meshcat.SetLine(f"sgi/paths/{finger}", paths[:, f].T.copy(), 4.0, Rgba(1, 0, 0, 1))
    final = it.current
    for f, finger in enumerate(problem.fingers):
        tip = final.p_OC[f]
        tail = tip - 0.02 * final.forces_world[f]  # 2 cm per newton, pointing into the object
        meshcat.SetLine(f"sgi/forces/{finger}", np.column_stack([tail, tip]), 6.0, Rgba(1, 0.5, 0, 1))
    kin = problem.kinematics
    hands = (("initial", it.initial, Rgba(0, 0.7, 0, 1)), ("final", final, Rgba(0, 0.3, 1, 1)))
    for name, ev, color in hands:
        R_OH = rpy_matrix(*ev.p[-3:])
        for finger, chain in zip(problem.fingers, kin.finger_chains(ev.q), strict=True):
            pts = chain @ R_OH.T + ev.p[-6:-3]
            meshcat.SetLine(f"sgi/{name}/{finger}", pts.T.copy(), 3.0, color)
