"""Read and validate grasps given as JSON (the ``sgi-drake gfo`` input format).

A grasp, all in one frame, SI units::

    {"mass": 0.2, "gravity": [0, 0, -9.81], "com": [0, 0, 0], "friction": 0.8,
     "contacts": [{"position": [x, y, z], "normal": [nx, ny, nz]}, ...]}

``normal`` is the inward surface normal (the direction the finger pushes).
"""

from __future__ import annotations

import math

import numpy as np

from .grasp import Grasp

GRASP_FIELDS = ("mass", "gravity", "com", "friction", "contacts")
CONTACT_FIELDS = ("position", "normal")


class GraspInputError(ValueError):
    """A grasp that is not valid input; the message names the field and the problem."""


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise GraspInputError(f"field '{where}': expected a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise GraspInputError(f"field '{where}': {value} is not a finite number")
    return float(value)


def _vector3(value, where: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != 3:
        raise GraspInputError(f"field '{where}': expected a list of 3 numbers")
    return np.array([_number(v, f"{where}[{k}]") for k, v in enumerate(value)])


def _fields(obj, allowed: tuple[str, ...], where: str) -> None:
    if not isinstance(obj, dict):
        raise GraspInputError(f"{where or 'grasp'}: expected a JSON object, got {type(obj).__name__}")
    prefix = f"{where}." if where else ""
    missing = [k for k in allowed if k not in obj]
    if missing:
        raise GraspInputError(f"field '{prefix}{missing[0]}': missing")
    extra = sorted(set(obj) - set(allowed))
    if extra:
        raise GraspInputError(f"field '{prefix}{extra[0]}': unknown field (expected {', '.join(allowed)})")


def grasp_from_json(obj) -> Grasp:
    """A validated ``Grasp`` from a parsed JSON object; raises ``GraspInputError``."""
    _fields(obj, GRASP_FIELDS, "")
    mass = _number(obj["mass"], "mass")
    if mass <= 0:
        raise GraspInputError(f"field 'mass': must be > 0, got {mass}")
    friction = _number(obj["friction"], "friction")
    if friction <= 0:
        raise GraspInputError(f"field 'friction': must be > 0, got {friction}")
    gravity = _vector3(obj["gravity"], "gravity")
    if not np.any(gravity):
        raise GraspInputError("field 'gravity': is zero, so no force is needed and λ is undefined")
    com = _vector3(obj["com"], "com")
    contacts = obj["contacts"]
    if not isinstance(contacts, list):
        raise GraspInputError("field 'contacts': expected a list of contacts")
    if len(contacts) < 2:
        raise GraspInputError(f"field 'contacts': need at least 2 contacts, got {len(contacts)}")
    positions, normals = [], []
    for i, contact in enumerate(contacts):
        where = f"contacts[{i}]"
        _fields(contact, CONTACT_FIELDS, where)
        positions.append(_vector3(contact["position"], f"{where}.position"))
        normal = _vector3(contact["normal"], f"{where}.normal")
        norm = np.linalg.norm(normal)
        if norm < 1e-12:
            raise GraspInputError(f"field '{where}.normal': is the zero vector")
        normals.append(normal / norm)
    return Grasp.from_normals(
        np.array(positions), np.array(normals), mass=mass, gravity=gravity, friction=friction,
        p_OCm=com,
    )
