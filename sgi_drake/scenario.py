"""Scenarios: the object, the initial grasp, the weights and the SGI settings, from YAML.

The loader is strict: an unknown key, a missing key, a wrong type or an out-of-range
value raises ``ScenarioError`` naming the file and the key.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path

import numpy as np

from .models import FINGERS
from .surfaces import Cylinder, Sphere

NUM_PARAMETERS = 2 * len(FINGERS) + 6
WRIST_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")


class ScenarioError(ValueError):
    """A scenario file that is not valid; the message names the file and the key."""


@dataclass
class ObjectSpec:
    """The grasped object: ``shape`` cylinder or sphere, sizes [m], mass [kg], μ."""

    shape: str
    radius: float
    mass: float
    friction: float
    height: float = 0.0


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


@dataclass
class Scenario:
    """One grasping problem. Frames: O is the object frame (origin at the COM), H the
    hand frame; p = [u_1, v_1, …, u_5, v_5, x, y, z, roll, pitch, yaw] with the last six
    the pose X_OH (Drake RollPitchYaw)."""

    name: str
    object: ObjectSpec
    contacts: dict[str, list[float]]
    wrist_xyz: list[float]
    wrist_rpy: list[float]
    weights: Weights
    sgi: SgiSettings
    initial_q: list[float] = field(default_factory=list)
    gravity: list[float] = field(default_factory=lambda: [0.0, 0.0, -9.81])
    source: str = ""
    _problem: object = field(default=None, repr=False, compare=False)

    @property
    def surface(self):
        if self.object.shape == "cylinder":
            return Cylinder(self.object.radius, self.object.height)
        return Sphere(self.object.radius)

    @property
    def initial_parameters(self) -> np.ndarray:
        uv = [self.contacts[f] for f in FINGERS]
        return np.concatenate([np.ravel(uv), self.wrist_xyz, self.wrist_rpy]).astype(float)

    @property
    def epsilon(self) -> np.ndarray:
        """ε (16,): the SGI step per parameter."""
        return np.concatenate([np.tile(self.sgi.epsilon_contact, len(FINGERS)),
                               self.sgi.epsilon_wrist]).astype(float)

    def parameter_names(self) -> list[str]:
        u, v = self.surface.coordinate_names
        return [f"{f}.{c}" for f in FINGERS for c in (u, v)] + list(WRIST_NAMES)

    def problem(self):
        """The cached numerical model (GFO program, kinematics) of this scenario."""
        if self._problem is None:
            from .evaluation import GraspProblem

            self._problem = GraspProblem(self)
        return self._problem


# --- strict loading -------------------------------------------------------------------
def _check_type(value, kind, where: str):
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
            raise ScenarioError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ScenarioError(f"{where}: {value} is not finite")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where}: expected an integer, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{where}: expected a string, got {value!r}")
        return value
    return _build(kind, value, where)


def _build(cls, data, where: str):
    if not isinstance(data, dict):
        raise ScenarioError(f"{where or 'scenario'}: expected a mapping, got {type(data).__name__}")
    hints = {f.name: f for f in fields(cls) if not f.name.startswith("_") and f.name != "source"}
    prefix = f"{where}." if where else ""
    unknown = sorted(set(data) - set(hints))
    if unknown:
        raise ScenarioError(f"{prefix}{unknown[0]}: unknown key (expected one of {', '.join(hints)})")
    values = {}
    types = {"list[float]": list[float], "dict[str, list[float]]": dict[str, list[float]],
             "float": float, "int": int, "str": str, "ObjectSpec": ObjectSpec,
             "Weights": Weights, "SgiSettings": SgiSettings}
    for name, f in hints.items():
        if name not in data:
            if f.default is not MISSING or f.default_factory is not MISSING:
                continue
            raise ScenarioError(f"{prefix}{name}: missing")
        values[name] = _check_type(data[name], types[f.type], f"{prefix}{name}")
    return cls(**values)


def _require(condition: bool, where: str, message: str) -> None:
    if not condition:
        raise ScenarioError(f"{where}: {message}")


def _validate(s: Scenario) -> None:
    o = s.object
    _require(o.shape in ("cylinder", "sphere"), "object.shape",
             f"must be cylinder or sphere, got {o.shape!r}")
    _require(o.radius > 0, "object.radius", f"must be > 0, got {o.radius}")
    _require(o.mass > 0, "object.mass", f"must be > 0, got {o.mass}")
    _require(o.friction > 0, "object.friction", f"must be > 0, got {o.friction}")
    if o.shape == "cylinder":
        _require(o.height > 0, "object.height", f"must be > 0 for a cylinder, got {o.height}")
    _require(set(s.contacts) == set(FINGERS), "contacts",
             f"needs exactly the fingers {', '.join(FINGERS)}, got {', '.join(s.contacts)}")
    for finger in FINGERS:
        uv = s.contacts[finger]
        _require(len(uv) == 2, f"contacts.{finger}", f"expected [u, v], got {len(uv)} numbers")
        problem = s.surface.coordinate_error(*uv)
        _require(problem is None, f"contacts.{finger}", str(problem))
    _require(len(s.wrist_xyz) == 3, "wrist_xyz", "expected 3 numbers [m]")
    _require(len(s.wrist_rpy) == 3, "wrist_rpy", "expected 3 numbers [rad]")
    _require(len(s.gravity) == 3 and any(s.gravity), "gravity", "expected 3 numbers, not all zero")
    _require(s.initial_q == [] or len(s.initial_q) == 15, "initial_q", "expected 15 joint angles or none")
    for key in ("w1", "w2", "w3"):
        _require(getattr(s.weights, key) >= 0, f"weights.{key}", "must be >= 0")
    g = s.sgi
    _require(len(g.epsilon_contact) == 2 and all(e > 0 for e in g.epsilon_contact),
             "sgi.epsilon_contact", "expected 2 positive steps [u, v]")
    _require(len(g.epsilon_wrist) == 6 and all(e >= 0 for e in g.epsilon_wrist),
             "sgi.epsilon_wrist", "expected 6 non-negative steps [x, y, z, roll, pitch, yaw]")
    _require(g.delta > 0, "sgi.delta", f"must be > 0, got {g.delta}")
    _require(g.max_iterations >= 1, "sgi.max_iterations", f"must be >= 1, got {g.max_iterations}")
    _require(g.joint_margin >= 0, "sgi.joint_margin", "must be >= 0")
    # A negative margin tolerates a documented overlap of primitives (see sphere.yaml).
    _require(g.collision_margin >= -0.005, "sgi.collision_margin", "must be >= -0.005 m")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file."""
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read: {err.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ScenarioError(f"{path}: malformed YAML: {err}".replace("\n", " ")) from None
    try:
        scenario = _build(Scenario, data, "")
        _validate(scenario)
    except ScenarioError as err:
        raise ScenarioError(f"{path}: {err}") from None
    scenario.source = str(path)
    return scenario
