"""Hand descriptions: what SGI needs to know of a hand beyond its model file, from YAML.

A description names the model (SDF, URDF or MJCF, relative to the YAML), the palm frame H
and, per finger, its joints from the palm out, the fingertip frame and link, the fingertip
sphere, the pad cone and the joint couplings q_j = ratio·q_k + offset. It is checked
against the model once, when loaded (every joint and frame must exist, the tip link must
move with every joint of its finger, couplings must not form a cycle, a point contact needs
at least 3 independent joints), and becomes a ``Hand``: plain data (names, numbers), so it
pickles to worker processes. Packaged hands are the ``*.hand.yaml`` files of the models
folder, by their ``name`` (``dlr_hit_ii``).

Schema (keys marked * are required)::

    name*: str                  # the hand's name (a packaged hand is found by it)
    model*: path                # relative to the YAML file (or to the provider's folder)
    provider: str               # a model made by the package from an installed extra
                                # ("shadow": hands/shadow.py converts gymnasium-robotics' hand)
    frames: {name: {body: str, xyz: [x, y, z]}}      # extra frames fixed in a body (a model
                                # format whose sites Drake drops), added before Finalize
    palm_frame*: str            # the hand frame H (the scenario's wrist pose is X_OH)
    fingertip: {radius, pad_normal, pad_half_angle_deg}   # defaults for every finger
    fingers*:                   # in this order; a scenario may use a subset
      <finger>:
        joints*: [str, ...]     # 1-DoF joints, palm → tip
        tip_frame*: str         # the fingertip sphere's centre
        tip_link*: str          # the body that touches the object
        couplings: {joint: {joint: source, ratio: r, offset: c}}
        radius, pad_normal, pad_half_angle_deg       # override the fingertip defaults
        effort_limits: [N·m per independent joint]  # default: the joints' actuators
        ik_start: [rad per independent joint]       # IK's first guess (default mid-range)
        rest: [rad per independent joint]           # an unused finger's posture (default: the
                                                    # value nearest 0 inside the limits)
    palm_outline: [[x, y, z], ...]                  # in H, for figures (optional)
    search: {palm_points: [[x, y, z], ...], link_radius: m}   # hints for `init`'s first stage:
                                # palm points (H) kept clear of the object and the finger
                                # links' radius (default: a grid inside palm_outline, and each
                                # finger's fingertip radius + 1 mm)
    reach: {hand: m, finger: m}   # bounds for SGI's motion bound: no point of the hand farther
                                # than hand from the palm frame's origin, none of a finger
                                # farther than finger from its joints' axes (default: from
                                # the kinematic chains, HandKinematics.reach)
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MIN_FINGER_JOINTS = 3  # a point contact has 3 translational constraints
HAND_SUFFIX = ".hand.yaml"
DEFAULT_HAND = "dlr_hit_ii"


class HandError(ValueError):
    """A hand description that is not valid; the message names the file and the key."""


@dataclass(frozen=True, eq=False)
class Finger:
    """One finger: ``joints`` (m plant joints, palm → tip), its n independent joints
    ``independent`` (q order), q_plant = ``coupling`` (m, n) @ q + ``offset`` (m,), the
    fingertip sphere (``radius`` [m] about ``tip_frame``) on ``tip_link``, the pad cone
    (``pad_normal``, unit, in tip_link's frame; ``pad_half_angle`` [rad]) and, per independent
    joint, ``lower``/``upper`` [rad], ``effort`` [N·m] (inf: none), ``ik_start`` and ``rest``."""

    name: str
    joints: tuple
    independent: tuple
    coupling: np.ndarray
    offset: np.ndarray
    tip_frame: str
    tip_link: str
    radius: float
    pad_normal: np.ndarray
    pad_half_angle: float
    lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray
    ik_start: np.ndarray
    rest: np.ndarray
    links: tuple  # the bodies the finger's joints move (their child bodies), palm → tip

    @property
    def num_joints(self) -> int:
        return len(self.independent)


@dataclass(frozen=True, eq=False)
class Hand:
    """A checked hand description (plain data). ``model`` is an absolute path."""

    name: str
    model: str
    palm_frame: str
    fingers: tuple
    palm_outline: np.ndarray | None
    source: str
    frames: tuple = ()  # (name, body, xyz): frames the description adds to the model
    search_palm_points: np.ndarray | None = None  # init's palm proxies in H (None: from palm_outline)
    search_link_radius: float | None = None  # init's finger-link proxy radius [m] (None: tip radius + 1 mm)
    # (hand, finger) [m]: no point of the hand farther than ``hand`` from the palm frame's
    # origin, none of a finger farther than ``finger`` from its joints' axes (SGI's motion
    # bound); None: from the kinematic chains (HandKinematics.reach).
    reach: tuple | None = None

    @property
    def finger_names(self) -> tuple:
        return tuple(f.name for f in self.fingers)

    def finger(self, name: str) -> Finger:
        for f in self.fingers:
            if f.name == name:
                return f
        raise HandError(f"{self.source}: fingers: no finger {name!r} (the hand has "
                        f"{', '.join(self.finger_names)})")

    def select(self, names=None) -> tuple:
        """The fingers named (in the hand's order), or all of them."""
        if not names:
            return self.fingers
        unknown = [n for n in names if n not in self.finger_names]
        if unknown:
            raise HandError(f"fingers: {unknown[0]!r} is not a finger of {self.name} (it has "
                            f"{', '.join(self.finger_names)})")
        if len(set(names)) != len(names):
            raise HandError(f"fingers: {list(names)} names a finger twice")
        return tuple(f for f in self.fingers if f.name in names)


def packaged_hands() -> dict[str, Path]:
    """{name: description file} of the hands shipped in the models folder."""
    from ..resources import models_dir

    out = {}
    for path in sorted(models_dir().rglob(f"*{HAND_SUFFIX}")):
        out[path.name[: -len(HAND_SUFFIX)]] = path
    return out


def hand_path(ref: str, base: str | Path | None = None) -> Path:
    """The description file of ``ref``: a packaged hand's name, or a YAML path (relative to
    ``base``, the folder of the file naming it)."""
    if ref.endswith((".yaml", ".yml")) or "/" in ref:
        path = Path(ref)
        if not path.is_absolute() and base is not None:
            path = Path(base) / path
        if not path.is_file():
            raise HandError(f"hand: {ref!r}: no such hand description file ({path})")
        return path.resolve()
    hands = packaged_hands()
    if ref not in hands:
        raise HandError(f"hand: unknown hand {ref!r} (packaged: {', '.join(hands)}; or give a "
                        f"path to a hand YAML)")
    return hands[ref].resolve()


def load_hand(ref: str | None = None, base: str | Path | None = None) -> Hand:
    """The checked ``Hand`` of ``ref`` (default: the DLR/HIT Hand II); cached per file content."""
    path = hand_path(ref or DEFAULT_HAND, base)
    return _load(str(path), path.read_bytes())


@functools.lru_cache(maxsize=16)
def _load(path: str, content: bytes) -> Hand:
    from ..yaml_io import YamlError, read_yaml

    try:
        data = read_yaml(Path(path))
    except YamlError as err:
        raise HandError(str(err)) from None
    try:
        return _check(data, Path(path))
    except HandError as err:
        raise HandError(f"{path}: {err}") from None


def _need(condition: bool, key: str, message: str) -> None:
    if not condition:
        raise HandError(f"{key}: {message}")


def _numbers(value, key: str, count: int | None = None) -> np.ndarray:
    ok = isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                         and math.isfinite(v) for v in value)
    _need(ok, key, f"expected a list of numbers, got {value!r:.60}")
    _need(count is None or len(value) == count, key, f"expected {count} numbers, got {len(value)}")
    return np.array(value, dtype=float)


def _number(value, key: str) -> float:
    _need(isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value),
          key, f"expected a number, got {value!r:.60}")
    return float(value)


def _string(value, key: str) -> str:
    _need(isinstance(value, str) and value != "", key, f"expected a name, got {value!r:.60}")
    return value


_TOP = ("name", "model", "provider", "frames", "palm_frame", "fingertip", "fingers", "palm_outline", "search",
        "reach")
PROVIDERS = {"shadow": "sgi_drake.hands.shadow"}
_TIP = ("radius", "pad_normal", "pad_half_angle_deg")
_FINGER = ("joints", "tip_frame", "tip_link", "couplings", "effort_limits", "ik_start", "rest") + _TIP


def _keys(data, allowed, required, where: str) -> None:
    _need(isinstance(data, dict), where or "hand", f"expected a mapping, got {type(data).__name__}")
    prefix = f"{where}." if where else ""
    for key in data:
        _need(key in allowed, f"{prefix}{key}", f"unknown key (expected one of {', '.join(allowed)})")
    for key in required:
        _need(key in data, f"{prefix}{key}", "missing")


def _check(data, path: Path) -> Hand:
    _keys(data, _TOP, ("name", "model", "palm_frame", "fingers"), "")
    name = _string(data["name"], "name")
    if "provider" in data:
        provider = _string(data["provider"], "provider")
        _need(provider in PROVIDERS, "provider",
              f"unknown provider {provider!r} (known: {', '.join(PROVIDERS)})")
        import importlib

        folder = importlib.import_module(PROVIDERS[provider]).model_file().parent
        model = folder / _string(data["model"], "model")
    else:
        model = path.parent / _string(data["model"], "model")
    _need(model.is_file(), "model", f"no such model file {model}")
    frames = data.get("frames", {}) or {}
    _need(isinstance(frames, dict), "frames", "expected {name: {body, xyz}}")
    extra = []
    for frame, spec in frames.items():
        _keys(spec, ("body", "xyz"), ("body", "xyz"), f"frames.{frame}")
        extra.append((str(frame), _string(spec["body"], f"frames.{frame}.body"),
                      tuple(_numbers(spec["xyz"], f"frames.{frame}.xyz", 3))))
    _need(model.suffix.lower() in (".sdf", ".urdf", ".xml"), "model",
          f"{model.name}: expected an SDF (.sdf), URDF (.urdf) or MJCF (.xml) file")
    defaults = data.get("fingertip", {})
    _keys(defaults, _TIP, (), "fingertip")
    fingers = data["fingers"]
    _need(isinstance(fingers, dict) and fingers, "fingers", "expected a mapping of fingers")
    outline = data.get("palm_outline")
    if outline is not None:
        _need(isinstance(outline, list), "palm_outline", "expected a list of [x, y, z]")
        outline = np.array([_numbers(p, f"palm_outline[{i}]", 3) for i, p in enumerate(outline)])
        outline = np.vstack([outline, outline[:1]])  # closed
    search = data.get("search", {}) or {}
    _keys(search, ("palm_points", "link_radius"), (), "search")
    palm_points = None
    if "palm_points" in search:
        _need(isinstance(search["palm_points"], list), "search.palm_points", "expected a list of [x, y, z]")
        palm_points = np.array([_numbers(p, f"search.palm_points[{i}]", 3)
                                for i, p in enumerate(search["palm_points"])]).reshape(-1, 3)
    link_radius = _number(search["link_radius"], "search.link_radius") if "link_radius" in search else None
    reach = data.get("reach")
    if reach is not None:
        _keys(reach, ("hand", "finger"), ("hand", "finger"), "reach")
        reach = tuple(_number(reach[k], f"reach.{k}") for k in ("hand", "finger"))
        _need(all(r > 0 for r in reach), "reach", "expected lengths > 0 [m]")
    plant = _model_plant(str(model), tuple(extra))
    _need(plant.HasFrameNamed(_string(data["palm_frame"], "palm_frame")), "palm_frame",
          f"no frame {data['palm_frame']!r} in {model.name}")
    built = tuple(_finger(plant, str(f), spec, defaults, f"fingers.{f}") for f, spec in fingers.items())
    owner = {}
    for finger in built:
        for joint in finger.joints:
            _need(joint not in owner, f"fingers.{finger.name}.joints",
                  f"joint {joint!r} is also a joint of {owner.get(joint)}")
            owner[joint] = finger.name
    return Hand(name, str(model.resolve()), data["palm_frame"], built, outline, str(path), tuple(extra),
                palm_points, link_radius, reach)


@functools.lru_cache(maxsize=8)
def _model_plant(model: str, frames: tuple = ()):
    """The model alone in a MultibodyPlant (finalized), to check names and read limits."""
    from pydrake.multibody.plant import MultibodyPlant

    from ..resources import make_parser

    plant = MultibodyPlant(time_step=0.0)
    try:
        (instance,) = make_parser(plant).AddModels(model)
    except RuntimeError as err:
        raise HandError(f"model: Drake cannot parse {Path(model).name}: {str(err)[:300]}") from None
    for name, body, _ in frames:
        _need(plant.HasBodyNamed(body, instance), f"frames.{name}.body", f"no body {body!r} in the model")
        _need(not plant.HasFrameNamed(name, instance), f"frames.{name}", "the model has a frame of this name")
    add_frames(plant, instance, frames)
    plant.Finalize()
    return plant


def add_frames(plant, instance, frames) -> None:
    """Add the description's extra frames ((name, body, xyz), …) to ``instance``."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import FixedOffsetFrame

    for name, body, xyz in frames:
        plant.AddFrame(FixedOffsetFrame(name, plant.GetBodyByName(body, instance).body_frame(),
                                        RigidTransform(np.array(xyz))))


def _finger(plant, name: str, spec, defaults, where: str) -> Finger:
    _keys(spec, _FINGER, ("joints", "tip_frame", "tip_link"), where)
    joints = spec["joints"]
    _need(isinstance(joints, list) and joints, f"{where}.joints", "expected a list of joint names")
    found = []
    for i, joint in enumerate(joints):
        key = f"{where}.joints[{i}]"
        _need(plant.HasJointNamed(_string(joint, key)), key, f"no joint {joint!r} in the model")
        j = plant.GetJointByName(joint)
        _need(j.type_name() == "revolute", key,
              f"{joint} is a {j.type_name()} joint: a finger's joints must be revolute")
        found.append(j)
    _need(len(set(joints)) == len(joints), f"{where}.joints", "names a joint twice")
    tip_frame = _string(spec["tip_frame"], f"{where}.tip_frame")
    _need(plant.HasFrameNamed(tip_frame), f"{where}.tip_frame", f"no frame {tip_frame!r} in the model")
    tip_link = _string(spec["tip_link"], f"{where}.tip_link")
    _need(plant.HasBodyNamed(tip_link), f"{where}.tip_link", f"no link {tip_link!r} in the model")
    tip_body = plant.GetBodyByName(tip_link)
    _need(plant.GetFrameByName(tip_frame).body().index() == tip_body.index(), f"{where}.tip_frame",
          f"{tip_frame} is not attached to the tip link {tip_link}")
    for i, j in enumerate(found):
        moved = plant.GetBodiesKinematicallyAffectedBy([j.index()])
        _need(tip_body.index() in moved, f"{where}.joints[{i}]", f"{j.name()} does not move {tip_link}")

    # Couplings q_j = r·q_k + c, resolved to independent joints (chains allowed, no cycles).
    couplings = spec.get("couplings", {}) or {}
    _need(isinstance(couplings, dict), f"{where}.couplings", "expected {joint: {joint, ratio, offset}}")
    rule = {}
    for joint, c in couplings.items():
        key = f"{where}.couplings.{joint}"
        _need(joint in joints, key, f"{joint!r} is not one of the finger's joints")
        _keys(c, ("joint", "ratio", "offset"), ("joint",), key)
        _need(c["joint"] in joints, f"{key}.joint", f"{c['joint']!r} is not one of the finger's joints")
        rule[joint] = (c["joint"], _number(c.get("ratio", 1.0), f"{key}.ratio"),
                       _number(c.get("offset", 0.0), f"{key}.offset"))
    independent = tuple(j for j in joints if j not in rule)

    def resolve(joint, seen=()):
        """(index among the independent joints, ratio, offset) of joint."""
        if joint not in rule:
            return independent.index(joint), 1.0, 0.0
        _need(joint not in seen, f"{where}.couplings",
              f"coupling cycle {' → '.join((*seen, joint))}")
        source, r, c = rule[joint]
        k, r2, c2 = resolve(source, (*seen, joint))
        return k, r * r2, r * c2 + c

    coupling = np.zeros((len(joints), len(independent)))
    offset = np.zeros(len(joints))
    for row, joint in enumerate(joints):
        k, r, c = resolve(joint)
        coupling[row, k], offset[row] = r, c
    n = len(independent)
    _need(n >= MIN_FINGER_JOINTS, f"{where}.joints",
          f"a point contact needs at least {MIN_FINGER_JOINTS} independent joints; {name} has {n}")

    by_name = {j.name(): j for j in found}
    lower = np.array([by_name[j].position_lower_limits()[0] for j in independent])
    upper = np.array([by_name[j].position_upper_limits()[0] for j in independent])
    _need(bool(np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))), f"{where}.joints",
          "every independent joint needs finite position limits (Q, eq. 5, is scaled by them)")
    if "effort_limits" in spec:
        effort = _numbers(spec["effort_limits"], f"{where}.effort_limits", n)
        _need(bool(np.all(effort > 0)), f"{where}.effort_limits", "must be > 0")
    else:
        effort = np.array([_actuator_effort(plant, by_name[j]) for j in independent])

    def tip(key, default):
        return spec.get(key, defaults.get(key, default))

    radius = _number(tip("radius", 0.0), f"{where}.radius")
    _need(radius >= 0, f"{where}.radius", "must be >= 0 [m]")
    pad = _numbers(tip("pad_normal", [0.0, 0.0, 1.0]), f"{where}.pad_normal", 3)
    _need(bool(np.linalg.norm(pad) > 0), f"{where}.pad_normal", "must not be zero")
    half = _number(tip("pad_half_angle_deg", 90.0), f"{where}.pad_half_angle_deg")
    _need(0 < half <= 180, f"{where}.pad_half_angle_deg", "must be in (0, 180]")

    def posture(key, default):
        if key not in spec:
            return default
        values = _numbers(spec[key], f"{where}.{key}", n)
        _need(bool(np.all((values >= lower) & (values <= upper))), f"{where}.{key}",
              "must lie inside the joint limits")
        return values

    ik_start = posture("ik_start", (lower + upper) / 2)
    rest = posture("rest", np.clip(0.0, lower, upper))
    links = tuple(j.child_body().name() for j in found)
    return Finger(name, tuple(joints), independent, coupling, offset, tip_frame, tip_link, radius,
                  pad / np.linalg.norm(pad), math.radians(half), lower, upper, effort, ik_start, rest,
                  links)


def _actuator_effort(plant, joint) -> float:
    for index in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(index)
        if actuator.joint().index() == joint.index():
            return float(actuator.effort_limit())
    return math.inf
