"""Read and validate grasps given as JSON (the ``sgi-drake gfo`` input format).

A grasp, all in one frame, SI units::

    {"mass": 0.2, "gravity": [0, 0, -9.81], "com": [0, 0, 0], "friction": 0.8,
     "contacts": [{"position": [x, y, z], "normal": [nx, ny, nz]}, ...]}

``normal`` is the inward surface normal (the direction the finger pushes).
"""

from __future__ import annotations

import json
import math

import numpy as np

from .grasp import Grasp

GRASP_FIELDS = ("mass", "gravity", "com", "friction", "contacts")
CONTACT_FIELDS = ("position", "normal")


class GraspInputError(ValueError):
    """A grasp that is not valid input; the message names the field and the problem.

    ``line`` is the line within the grasp's text where a JSON syntax error is (1 else).
    """

    def __init__(self, message: str, line: int = 1):
        super().__init__(message)
        self.line = line


def parse_json(text: str):
    """``json.loads`` that never raises anything but ``GraspInputError``: integers too long
    for a double become inf (refused by the field checks), deep nesting is refused."""
    try:
        return json.loads(text, parse_int=_parse_int)
    except json.JSONDecodeError as err:
        raise GraspInputError(f"malformed JSON: {err.msg} (column {err.colno})", err.lineno) from None
    except RecursionError:
        raise GraspInputError("malformed JSON: nested too deeply") from None
    except ValueError as err:  # a float literal out of range, etc.
        raise GraspInputError(f"malformed JSON: {_quote(err)}") from None


def _parse_int(text: str):
    # Python refuses ints of more than 4300 digits and float() overflows beyond ~309.
    return int(text) if len(text) <= 300 else float(text)


def _quote(value, limit: int = 60) -> str:
    text = str(value)
    return text if len(text) <= limit else text[:limit] + "…"


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise GraspInputError(f"field '{where}': expected a number, got {type(value).__name__}")
    if isinstance(value, int):
        value = float(value)  # ≤ 300 digits: always finite
    if not math.isfinite(value):
        raise GraspInputError(f"field '{where}': {value} is not a finite number "
                              "(or too large for a double)")
    return value


_NUMBER_TYPES = (int, float)
_CONTACT_KEYS = frozenset(CONTACT_FIELDS)
# Coordinates beyond this would overflow a double in G's torques or in a normal's norm.
COORDINATE_LIMIT = 1e150


def _vector3(value, where: str) -> list:
    """A list of 3 finite numbers (checked here) within ±COORDINATE_LIMIT."""
    if (type(value) is list and len(value) == 3 and type(value[0]) in _NUMBER_TYPES
            and type(value[1]) in _NUMBER_TYPES and type(value[2]) in _NUMBER_TYPES):
        if all(-COORDINATE_LIMIT <= v <= COORDINATE_LIMIT for v in value):  # False for nan
            return value
    if not isinstance(value, list) or len(value) != 3:
        raise GraspInputError(f"field '{where}': expected a list of 3 numbers")
    numbers = [_number(v, f"{where}[{k}]") for k, v in enumerate(value)]
    big = max(abs(v) for v in numbers)
    raise GraspInputError(f"field '{where}': |{_quote(f'{big:g}')}| is out of range (at most "
                          f"{COORDINATE_LIMIT:g}; products would overflow a double)")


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
    if not any(gravity):
        raise GraspInputError("field 'gravity': is zero, so no force is needed and λ is undefined")
    com = _vector3(obj["com"], "com")
    contacts = obj["contacts"]
    if not isinstance(contacts, list):
        raise GraspInputError("field 'contacts': expected a list of contacts")
    if len(contacts) < 2:
        raise GraspInputError(f"field 'contacts': need at least 2 contacts, got {len(contacts)}")
    positions, normals = [], []
    for i, contact in enumerate(contacts):
        if not (type(contact) is dict and contact.keys() == _CONTACT_KEYS):
            _fields(contact, CONTACT_FIELDS, f"contacts[{i}]")
        positions.append(_vector3(contact["position"], f"contacts[{i}].position"))
        normals.append(_vector3(contact["normal"], f"contacts[{i}].normal"))
    normals = np.array(normals, dtype=float)
    zero = ~np.any(normals * normals, axis=1)  # (|n| ≤ 1e150, so no square overflows)
    if zero.any():
        raise GraspInputError(f"field 'contacts[{int(np.flatnonzero(zero)[0])}].normal': is the zero vector")
    load = mass * math.sqrt(gravity[0] ** 2 + gravity[1] ** 2 + gravity[2] ** 2)
    if not math.isfinite(load) or load > 1e150:
        raise GraspInputError(f"field 'mass': the load mass × |gravity| = {load:.3g} N overflows")
    if load < 1e-150:
        raise GraspInputError(f"field 'mass': the load mass × |gravity| = {load:.3g} N underflows")
    return Grasp.from_normals(
        np.array(positions, dtype=float), normals, mass=mass, gravity=gravity,  # (normalised there)
        friction=friction, p_OCm=com,
    )
