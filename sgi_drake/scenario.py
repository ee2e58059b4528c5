"""Scenarios: the object, the initial grasp, the weights and the SGI settings, from YAML.

The loader is strict: an unknown key, a missing key, a wrong type or an out-of-range
value raises ``ScenarioError`` naming the file and the key.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path

import numpy as np

from .models import FINGERS
from .surfaces import Cylinder, Sphere

NUM_PARAMETERS = 2 * len(FINGERS) + 6
WRIST_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")


class ScenarioError(ValueError):
    """A scenario file that is not valid; the message names the file and the key."""


# A scenario is a few kB; anything larger is not one (and YAML would take its time).
MAX_SCENARIO_BYTES = 1_000_000
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def shown(value, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters: error messages never quote a whole input."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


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
            raise ScenarioError(f"{where}: expected a number, got {shown(value)}")
        if not math.isfinite(value):
            raise ScenarioError(f"{where}: {value} is not finite")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where}: expected an integer, got {shown(value)}")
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
    _require(bool(_NAME.fullmatch(s.name)) and len(s.name) <= 100, "name",
             f"must be a plain name (letters, digits, '.', '_', '-'; no path separators), got "
             f"{shown(s.name)}: it names the results folder")
    o = s.object
    _require(o.shape in ("cylinder", "sphere"), "object.shape",
             f"must be cylinder or sphere, got {shown(o.shape)}")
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


@functools.cache
def _yaml_loader():
    import yaml

    class NoAliasLoader(yaml.SafeLoader):
        """SafeLoader without aliases: ``*name`` can expand a few bytes into gigabytes."""

        def compose_node(self, parent, index):
            if self.check_event(yaml.AliasEvent):
                mark = self.peek_event().start_mark
                raise ScenarioError(f"line {mark.line + 1}: YAML aliases (*name) are not allowed "
                                    "in a scenario")
            return super().compose_node(parent, index)

    return NoAliasLoader


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file."""
    import yaml

    path = Path(path)
    try:
        if path.is_dir():
            raise ScenarioError(f"{path}: is a directory, not a scenario file")
        with open(path, "rb") as stream:
            raw = stream.read(MAX_SCENARIO_BYTES + 1)
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read: {err.strerror}") from None
    if len(raw) > MAX_SCENARIO_BYTES:
        raise ScenarioError(f"{path}: larger than {MAX_SCENARIO_BYTES // 1000} kB: not a scenario file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ScenarioError(f"{path}: not UTF-8 text (byte 0x{raw[err.start]:02x} at offset "
                            f"{err.start})") from None
    try:
        data = yaml.load(text, Loader=_yaml_loader())  # noqa: S506 (a SafeLoader)
    except ScenarioError as err:
        raise ScenarioError(f"{path}: {err}") from None
    except yaml.YAMLError as err:
        message = " ".join(str(err).split())
        raise ScenarioError(f"{path}: malformed YAML: {message[:200]}") from None
    except RecursionError:
        raise ScenarioError(f"{path}: malformed YAML: nested too deeply") from None
    try:
        scenario = _build(Scenario, data, "")
        _validate(scenario)
    except ScenarioError as err:
        raise ScenarioError(f"{path}: {err}") from None
    scenario.source = str(path)
    return scenario
