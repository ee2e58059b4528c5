"""Scenarios: the object, the initial grasp, the weights and the SGI settings, from YAML.

The loader is strict: an unknown key, a missing key, a wrong type or an out-of-range
value raises ``ScenarioError`` naming the file and the key.
"""

from __future__ import annotations

import math
import re
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path

import numpy as np

from .hands import HandError, load_hand
from .objects.spec import ObjectError, ObjectSpec, build_object, check_object
from .yaml_io import MAX_YAML_BYTES, YamlError, read_yaml

# The default hand's parameter count (5 contacts × 2 + the wrist's 6); a scenario's own is
# ``Scenario.num_parameters``.
NUM_PARAMETERS = 16
WRIST_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")


class ScenarioError(ValueError):
    """A scenario file that is not valid; the message names the file and the key."""


# A scenario is a few kB; anything larger is not one (and YAML would take its time).
MAX_SCENARIO_BYTES = MAX_YAML_BYTES
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def shown(value, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters: error messages never quote a whole input."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


# A contact point given in O may lie this far from the surface [m]; it is projected onto it.
CONTACT_POINT_TOLERANCE = 0.005
CHARTS = ("global", "local")


@dataclass
class Weights:
    """z = w1·F + w2/M + w3·Q (eq. 16)."""

    w1: float
    w2: float
    w3: float


@dataclass
class SgiSettings:
    """ε per parameter (contacts' (u, v) then wrist xyz [m], rpy [rad]), δ, iteration cap,
    joint-limit margin [rad] and collision margin [m] (the least signed distance allowed
    between links of different fingers, fingers and palm, and hand and object)."""

    epsilon_contact: list[float]
    epsilon_wrist: list[float]
    delta: float
    max_iterations: int
    joint_margin: float = 0.02
    collision_margin: float = 0.001
    chart: str = ""  # "global" (the paper's (u, v)) or "local" ((du, dv) [m]); default: see Scenario


@dataclass
class Scenario:
    """One grasping problem. Frames: O is the object frame (origin at the COM), H the
    hand frame; p = [u_1, v_1, …, u_5, v_5, x, y, z, roll, pitch, yaw] with the last six
    the pose X_OH (Drake RollPitchYaw).

    Contacts are given either as ``contacts`` (global (u, v) of an analytic shape) or as
    ``contact_points`` (points in O, any object, projected onto the surface). ``sgi.chart``
    chooses the contact coordinates: ``global`` (u, v), the default with ``contacts``, or
    ``local`` (du, dv) [m] in the tangent plane of each contact, re-centred every iteration,
    the default with ``contact_points`` and the only choice for a box, capsule or mesh."""

    name: str
    object: ObjectSpec
    wrist_xyz: list[float]
    wrist_rpy: list[float]
    weights: Weights
    sgi: SgiSettings
    contacts: dict[str, list[float]] = field(default_factory=dict)
    contact_points: dict[str, list[float]] = field(default_factory=dict)
    initial_q: list[float] = field(default_factory=list)
    gravity: list[float] = field(default_factory=lambda: [0.0, 0.0, -9.81])
    hand: str = ""  # a packaged hand's name or a hand YAML (relative to the scenario); default dlr_hit_ii
    fingers: list[str] = field(default_factory=list)  # the fingers in use (default: all the hand's)
    # true: the GFO keeps every joint torque Jᵀf within the hand's effort limits (#15)
    torque_limits: bool = False
    source: str = ""
    _base: str = field(default="", repr=False, compare=False)
    _problem: object = field(default=None, repr=False, compare=False)

    def hand_model(self):
        """The checked ``hands.Hand`` this scenario names (cached by file content)."""
        return load_hand(self.hand or None, self._base or None)

    @property
    def finger_names(self) -> tuple:
        """The fingers in use, in the hand's order: contact i belongs to finger i."""
        return tuple(f.name for f in self.hand_model().select(self.fingers))

    @property
    def num_parameters(self) -> int:
        """2 per contact + 6 for the wrist pose X_OH."""
        return 2 * len(self.finger_names) + 6

    @property
    def num_joints(self) -> int:
        """The independent joints of the fingers in use (the length of q)."""
        return sum(f.num_joints for f in self.hand_model().select(self.fingers))

    def object_model(self):
        """The ``GraspedObject`` built from the ``object:`` block (cached by content)."""
        return build_object(self.object)

    @property
    def chart(self) -> str:
        """``global`` or ``local``: the contact coordinates SGI moves."""
        return self.sgi.chart or ("global" if self.contacts else "local")

    @property
    def surface(self):
        """The object's global (u, v) chart (the analytic shapes that have one)."""
        chart = self.object_model().global_chart
        if chart is None:
            raise ValueError(f"a {self.object.shape} has no global (u, v) chart")
        return chart

    def initial_charts(self) -> tuple:
        """One chart per finger in use (``finger_names`` order) at the initial grasp: the global
        chart for every contact, or local charts centred on the initial contacts."""
        fingers = self.finger_names
        if self.chart == "global":
            return (self.surface,) * len(fingers)
        obj = self.object_model()
        if self.contact_points:
            return tuple(obj.surface.local_chart(np.array(self.contact_points[f], float)) for f in fingers)
        charts = []
        for f in fingers:  # local charts at given (u, v): centred there, e1 along the global t1
            p_OC, R_OC = obj.global_chart.frame(*self.contacts[f])
            charts.append(obj.surface.local_chart(p_OC, R_OC[:, 0]))
        return tuple(charts)

    @property
    def initial_parameters(self) -> np.ndarray:
        if self.chart == "global":
            uv = [self._global_coordinates(f) for f in self.finger_names]
        else:
            uv = np.zeros((len(self.finger_names), 2))
        return np.concatenate([np.ravel(uv), self.wrist_xyz, self.wrist_rpy]).astype(float)

    def _global_coordinates(self, finger: str) -> list[float]:
        if self.contacts:
            return self.contacts[finger]
        obj = self.object_model()
        x, _ = obj.surface.closest(np.array(self.contact_points[finger], float))
        return list(obj.global_chart.coordinates_of(x))

    @property
    def epsilon(self) -> np.ndarray:
        """ε (num_parameters,): the SGI step per parameter."""
        return np.concatenate([np.tile(self.sgi.epsilon_contact, len(self.finger_names)),
                               self.sgi.epsilon_wrist]).astype(float)

    def parameter_names(self) -> list[str]:
        u, v = self.surface.coordinate_names if self.chart == "global" else ("du", "dv")
        return [f"{f}.{c}" for f in self.finger_names for c in (u, v)] + list(WRIST_NAMES)

    def with_grasp(self, ev, object_spec: ObjectSpec | None = None, name: str | None = None) -> Scenario:
        """This scenario at the grasp of the Evaluation ``ev`` (its contact points in O, its
        wrist pose, its q as the IK's start), on ``object_spec`` (default: this object), in
        local charts: a grasp carried from one model of the object to another (a cloud's
        final grasp re-evaluated on the true object, say). Checked as a loaded scenario is."""
        from dataclasses import replace

        out = replace(self, name=name or self.name, object=object_spec or self.object, contacts={},
                      contact_points={f: [float(x) for x in p] for f, p in zip(self.finger_names, ev.p_OC,
                                                                                strict=True)},
                      wrist_xyz=[float(x) for x in ev.p[-6:-3]], wrist_rpy=[float(x) for x in ev.p[-3:]],
                      initial_q=[float(x) for x in ev.q],
                      sgi=replace(self.sgi, chart="", epsilon_contact=self.local_steps()), _problem=None)
        _validate(out)
        return out

    def local_steps(self) -> list[float]:
        """``sgi.epsilon_contact`` as steps in metres along the surface (local charts): as
        given when the scenario moves local charts, else the global steps' lengths on the
        surface at the initial contacts (‖∂p/∂u‖ ε_u, ‖∂p/∂v‖ ε_v, their mean over contacts)."""
        if self.chart == "local":
            return list(self.sgi.epsilon_contact)
        chart, (eu, ev), h = self.surface, self.sgi.epsilon_contact, 1e-7
        lengths = []
        for f in self.finger_names:
            u, v = self._global_coordinates(f)
            p = chart.frame(u, v)[0]
            lengths.append([np.linalg.norm(chart.frame(u + h, v)[0] - p) / h * eu,
                            np.linalg.norm(chart.frame(u, v + h)[0] - p) / h * ev])
        return [float(x) for x in np.mean(lengths, axis=0)]

    def problem(self, kinematics=None):
        """The cached numerical model (GFO program, kinematics) of this scenario; built the
        first time, on ``kinematics`` (a HandKinematics of its hand and fingers) when given."""
        if self._problem is None:
            from .evaluation import GraspProblem

            self._problem = GraspProblem(self, kinematics)
        return self._problem


# --- strict loading -------------------------------------------------------------------
def _check_type(value, kind, where: str):
    if isinstance(kind, tuple):  # a number or a list of numbers (an object's size)
        scalar, listed = kind
        if isinstance(value, list):
            return _check_type(value, listed, where)
        return _check_type(value, scalar, where)
    origin = getattr(kind, "__origin__", None)
    if origin is list:
        if not isinstance(value, list):
            raise ScenarioError(f"{where}: expected a list, got {type(value).__name__}")
        (item,) = kind.__args__
        return [_check_type(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise ScenarioError(f"{where}: expected a mapping, got {type(value).__name__}")
        _, item = kind.__args__
        return {str(k): _check_type(v, item, f"{where}.{k}") for k, v in value.items()}
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{where}: expected a number, got {shown(value)}")
        if not math.isfinite(value):
            raise ScenarioError(f"{where}: {value} is not finite")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where}: expected an integer, got {shown(value)}")
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{where}: expected true or false, got {shown(value)}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{where}: expected a string, got {shown(value)}")
        return value
    return _build(kind, value, where)


def _build(cls, data, where: str):
    if not isinstance(data, dict):
        raise ScenarioError(f"{where or 'scenario'}: expected a mapping, got {type(data).__name__}")
    hints = {f.name: f for f in fields(cls) if not f.name.startswith("_") and f.name != "source"}
    prefix = f"{where}." if where else ""
    unknown = sorted(set(data) - set(hints))
    if unknown:
        raise ScenarioError(f"{prefix}{shown(unknown[0], 40)[1:-1]}: unknown key "
                            f"(expected one of {', '.join(hints)})")
    values = {}
    types = {"list[float]": list[float], "list[str]": list[str],
             "dict[str, list[float]]": dict[str, list[float]],
             "float": float,
             "float | list[float]": (float, list[float]), "int": int, "str": str, "bool": bool,
             "ObjectSpec": ObjectSpec,
             "Weights": Weights, "SgiSettings": SgiSettings}
    for name, f in hints.items():
        if name not in data:
            if f.default is not MISSING or f.default_factory is not MISSING:
                continue
            raise ScenarioError(f"{prefix}{name}: missing")
        values[name] = _check_type(data[name], types[f.type], f"{prefix}{name}")
    built = cls(**values)
    if hasattr(built, "_given"):
        built._given = frozenset(values)
    return built


def _require(condition: bool, where: str, message: str) -> None:
    if not condition:
        raise ScenarioError(f"{where}: {message}")


def _validate(s: Scenario) -> None:
    _require(bool(_NAME.fullmatch(s.name)) and len(s.name) <= 100, "name",
             f"must be a plain name (letters, digits, '.', '_', '-'; no path separators), got "
             f"{shown(s.name)}: it names the results folder")
    try:
        check_object(s.object)
    except ObjectError as err:
        raise ScenarioError(str(err)) from None
    try:
        fingers = s.finger_names
    except HandError as err:
        raise ScenarioError(str(err)) from None
    _require(s.fingers == [] or len(s.fingers) >= 2, "fingers", "a grasp needs at least 2 fingers")
    _require(bool(s.contacts) != bool(s.contact_points), "contacts",
             "give exactly one of contacts ((u, v) per finger) and contact_points ([x, y, z] in O)")
    key = "contacts" if s.contacts else "contact_points"
    given = s.contacts or s.contact_points
    _require(set(given) == set(fingers), key,
             f"needs exactly the fingers {', '.join(fingers)}, got {', '.join(given)}")
    _require(s.sgi.chart in ("",) + CHARTS, "sgi.chart", f"must be global or local, got {shown(s.sgi.chart)}")
    try:
        obj = s.object_model()
    except ValueError as err:  # ObjectError, MeshError: they name the key or the file
        raise ScenarioError(str(err)) from None
    if s.chart == "global":
        _require(obj.global_chart is not None, "sgi.chart",
                 f"a {s.object.shape} has no global (u, v) chart: use sgi.chart: local")
    _require(bool(s.contact_points) or obj.global_chart is not None, "contacts",
             f"a {s.object.shape} has no (u, v) coordinates: give contact_points ([x, y, z] in O)")
    for finger in fingers:
        where = f"{key}.{finger}"
        if s.contacts:
            uv = s.contacts[finger]
            _require(len(uv) == 2, where, f"expected [u, v], got {len(uv)} numbers")
            problem = obj.global_chart.coordinate_error(*uv)
            _require(problem is None, where, str(problem))
        else:
            point = s.contact_points[finger]
            _require(len(point) == 3, where, f"expected [x, y, z] in O [m], got {len(point)} numbers")
            x, _ = obj.surface.closest(np.array(point, float))
            gap = float(np.linalg.norm(x - point))
            _require(gap <= CONTACT_POINT_TOLERANCE, where,
                     f"is {gap * 1e3:.3g} mm from the object's surface (at most "
                     f"{CONTACT_POINT_TOLERANCE * 1e3:g} mm: the point is projected onto it)")
            if s.chart == "global":
                problem = obj.global_chart.coordinate_error(*obj.global_chart.coordinates_of(x))
                _require(problem is None, where, str(problem))
    _require(len(s.wrist_xyz) == 3, "wrist_xyz", "expected 3 numbers [m]")
    _require(len(s.wrist_rpy) == 3, "wrist_rpy", "expected 3 numbers [rad]")
    _require(len(s.gravity) == 3 and any(s.gravity), "gravity", "expected 3 numbers, not all zero")
    _require(s.initial_q == [] or len(s.initial_q) == s.num_joints, "initial_q",
             f"expected {s.num_joints} joint angles (the fingers' independent joints) or none")
    for key in ("w1", "w2", "w3"):
        _require(getattr(s.weights, key) >= 0, f"weights.{key}", "must be >= 0")
    g = s.sgi
    _require(len(g.epsilon_contact) == 2 and all(e > 0 for e in g.epsilon_contact),
             "sgi.epsilon_contact", "expected 2 positive steps [u, v] (or [du, dv] in m, local charts)")
    _require(len(g.epsilon_wrist) == 6 and all(e >= 0 for e in g.epsilon_wrist),
             "sgi.epsilon_wrist", "expected 6 non-negative steps [x, y, z, roll, pitch, yaw]")
    _require(g.delta > 0, "sgi.delta", f"must be > 0, got {g.delta}")
    _require(g.max_iterations >= 1, "sgi.max_iterations", f"must be >= 1, got {g.max_iterations}")
    _require(g.joint_margin >= 0, "sgi.joint_margin", "must be >= 0")
    # A negative margin tolerates a documented overlap of primitives (see sphere.yaml).
    _require(g.collision_margin >= -0.005, "sgi.collision_margin", "must be >= -0.005 m")


def _read_yaml(path: Path):
    """yaml_io.read_yaml, its errors as ScenarioError."""
    try:
        return read_yaml(path)
    except YamlError as err:
        raise ScenarioError(str(err)) from None


def load_object_file(path: str | Path) -> tuple[ObjectSpec, dict, list[float]]:
    """The object of a YAML file holding an ``object:`` block, or of a scenario (its other
    keys are then ignored but for ``gravity``): (spec, the block as given, gravity in O).
    A mesh's ``file`` stays relative to this file (``spec.path`` resolves it)."""
    path = Path(path)
    data = _read_yaml(path)
    if not isinstance(data, dict) or "object" not in data:
        raise ScenarioError(f"{path}: object: missing (expected an object: block or a scenario)")
    try:
        spec = _build(ObjectSpec, data["object"], "object")
        spec._base = str(path.parent)
        check_object(spec)
        build_object(spec)  # a mesh is read and checked here
        gravity = _check_type(data.get("gravity", [0.0, 0.0, -9.81]), list[float], "gravity")
        _require(len(gravity) == 3 and any(gravity), "gravity", "expected 3 numbers, not all zero")
    except (ScenarioError, ValueError) as err:
        raise ScenarioError(f"{path}: {err}") from None
    return spec, dict(data["object"]), gravity


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file."""
    path = Path(path)
    data = _read_yaml(path)
    try:
        scenario = _build(Scenario, data, "")
        scenario._base = str(path.parent)  # a hand YAML is relative to the scenario
        scenario.object._base = str(path.parent)  # a mesh file is relative to the scenario
        _validate(scenario)
    except ScenarioError as err:
        raise ScenarioError(f"{path}: {err}") from None
    scenario.source = str(path)
    return scenario
