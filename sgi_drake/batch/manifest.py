"""Batch manifests: which objects, hand, seeds, SGI mode and validation, from YAML.

Every entry is checked before any work: a missing file, an object that does not load, an
unknown hand or finger, a bad number → ``ManifestError`` naming the entry (exit 2). The
manifest becomes a list of ``Job`` objects, plain data (paths, numbers) that pickle to any worker.

Schema (paths relative to the manifest; keys marked * are required)::

    objects*: [entry, ...]      # a scenario or object YAML (its object: block is used), or
                                # {folder: DIR, scale: s, units: mm, size: m, mass: kg, friction: μ,
                                #  pattern: "*.obj"} (units, size and scale as in an object block):
                                # every mesh in DIR (OBJ/STL/PLY/OFF/GLB/glTF) as one object
    hand: dlr_hit_ii            # a packaged hand or a hand YAML (default the DLR/HIT II)
    fingers: [thumb, index, middle]   # the fingers in use (default all)
    grasps_per_object: 4        # initial grasps from `init` with seeds seed, seed+1, …
    seed: 0
    mode: corrected             # or paper
    validate: {hold: true, gravity_directions: 6}   # the hold check of the final grasp, in each
                                # of 6 gravity directions (0: the object's gravity only); init then
                                # asks for contacts the GFO can hold in all of them
    init: {attempts: 200, time_limit: 900, hold: true}   # `sgi-drake init`'s budget per grasp;
                                # hold: false leaves out init's own simulated hold check of each
                                # candidate (validate still checks the final grasp)
    sgi: {max_iterations: N}    # overrides of the scenario init writes
    job_timeout: 3600           # s; a job past it is recorded as failed
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

MODES = ("corrected", "paper")
MAX_JOBS = 1_000_000


class ManifestError(ValueError):
    """A manifest that is not valid; the message names the file and the entry."""


@dataclass(frozen=True)
class Job:
    """One grasp to make: plain data. ``object_block`` is the object's YAML block with a
    mesh ``file`` made absolute; ``gravity`` in O."""

    job_id: str
    object_id: str
    object_file: str
    object_sha256: str
    object_block: dict
    gravity: tuple
    seed: int
    hand: str
    fingers: tuple
    mode: str
    hold: bool
    gravity_directions: int
    attempts: int
    time_limit: float
    max_iterations: int | None
    job_timeout: float
    hand_sha256: str = ""  # the hand description's content when the batch was made
    init_hold: bool = True  # init's own hold check of each candidate (manifest init.hold)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Manifest:
    path: str
    jobs: list = field(default_factory=list)
    hand: str = ""
    fingers: tuple = ()


_KEYS = (
    "objects",
    "hand",
    "fingers",
    "grasps_per_object",
    "seed",
    "mode",
    "validate",
    "init",
    "sgi",
    "job_timeout",
)


def _need(condition: bool, key: str, message: str) -> None:
    if not condition:
        raise ManifestError(f"{key}: {message}")


def _int(data, key: str, default: int, low: int, high: int, prefix: str = "") -> int:
    value = data.get(key, default)
    key = prefix + key
    _need(
        isinstance(value, int) and not isinstance(value, bool) and low <= value <= high,
        key,
        f"expected an integer in [{low}, {high}], got {value!r:.40}",
    )
    return value


def _number(data, key: str, default: float, low: float, high: float, prefix: str = "") -> float:
    value = data.get(key, default)
    key = prefix + key
    _need(
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and math.isfinite(value)
        and low < value <= high,
        key,
        f"expected a number in ({low:g}, {high:g}], got {value!r:.40}",
    )
    return float(value)


def digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def load_manifest(path: str | Path) -> Manifest:
    """Read and check a manifest; every job it describes, in a fixed order."""
    from ..scenario import ScenarioError, _read_yaml

    path = Path(path)
    try:
        data = _read_yaml(path)
    except ScenarioError as err:
        raise ManifestError(str(err)) from None
    try:
        return _check(data, path)
    except ManifestError as err:
        raise ManifestError(f"{path}: {err}") from None


def _check(data, path: Path) -> Manifest:
    _need(isinstance(data, dict), "manifest", "expected a mapping")
    for key in data:
        _need(key in _KEYS, str(key), f"unknown key (expected one of {', '.join(_KEYS)})")
    _need("objects" in data, "objects", "missing")
    objects = data["objects"]
    _need(isinstance(objects, list) and objects, "objects", "expected a list of scenario or object files")
    count = _int(data, "grasps_per_object", 1, 1, 100_000)
    seed = _int(data, "seed", 0, 0, 2**31 - 1)
    mode = data.get("mode", "corrected")
    _need(mode in MODES, "mode", f"must be one of {', '.join(MODES)}, got {mode!r:.40}")
    validate = data.get("validate", {}) or {}
    _need(isinstance(validate, dict), "validate", "expected {hold: bool, gravity_directions: N}")
    for key in validate:
        _need(key in ("hold", "gravity_directions"), f"validate.{key}", "unknown key")
    hold = validate.get("hold", True)
    _need(isinstance(hold, bool), "validate.hold", "expected true or false")
    directions = _int(validate, "gravity_directions", 6, 0, 6, "validate.")
    init = data.get("init", {}) or {}
    _need(isinstance(init, dict), "init", "expected {attempts, time_limit, hold}")
    for key in init:
        _need(key in ("attempts", "time_limit", "hold"), f"init.{key}", "unknown key")
    init_hold = init.get("hold", True)
    _need(isinstance(init_hold, bool), "init.hold", "expected true or false")
    attempts = _int(init, "attempts", 200, 1, 100_000, "init.")
    time_limit = _number(init, "time_limit", 900.0, 0.0, 36000.0, "init.")
    sgi = data.get("sgi", {}) or {}
    _need(isinstance(sgi, dict), "sgi", "expected {max_iterations}")
    for key in sgi:
        _need(key == "max_iterations", f"sgi.{key}", "unknown key (max_iterations)")
    max_iterations = _int(sgi, "max_iterations", 400, 1, 100_000, "sgi.") if "max_iterations" in sgi else None
    job_timeout = _number(data, "job_timeout", 3600.0, 0.0, 86400.0)

    from ..hands import HandError, load_hand

    hand_ref = data.get("hand", "") or ""
    _need(isinstance(hand_ref, str), "hand", "expected a hand's name or a hand YAML path")
    fingers = data.get("fingers", []) or []
    _need(
        isinstance(fingers, list) and all(isinstance(f, str) for f in fingers),
        "fingers",
        "expected a list of finger names",
    )
    try:
        hand = load_hand(hand_ref or None, path.parent)
        hand.select(fingers)
    except HandError as err:
        raise ManifestError(str(err)) from None
    _need(not fingers or len(fingers) >= 2, "fingers", "a grasp needs at least 2 fingers")
    hand_source = (
        hand_ref
        if hand_ref and "/" not in hand_ref and not hand_ref.endswith(".yaml")
        else (hand.source if hand_ref else "")
    )

    entries = []
    for i, entry in enumerate(objects):
        entries += _object_entries(entry, f"objects[{i}]", path.parent)
    ids = {}
    jobs = []
    for object_id, file, block, gravity in entries:
        n = ids.get(object_id, 0)
        ids[object_id] = n + 1
        unique = object_id if n == 0 else f"{object_id}-{n + 1}"
        for k in range(count):
            jobs.append(
                Job(
                    f"{unique}-seed{seed + k}",
                    unique,
                    str(file),
                    digest(file),
                    block,
                    tuple(gravity),
                    seed + k,
                    hand_source,
                    tuple(fingers),
                    mode,
                    hold,
                    directions,
                    attempts,
                    time_limit,
                    max_iterations,
                    job_timeout,
                    digest(Path(hand.source)),
                    init_hold,
                )
            )
    _need(len(jobs) <= MAX_JOBS, "objects", f"{len(jobs)} jobs: at most {MAX_JOBS}")
    return Manifest(str(path), jobs, hand_source, tuple(fingers))


def _object_entries(entry, where: str, base: Path) -> list:
    """[(object id, file, object block, gravity)] of one manifest entry."""
    from ..scenario import ScenarioError, load_object_file

    if isinstance(entry, str):
        file = (base / entry).resolve()
        _need(file.is_file(), where, f"no such file {entry!r}")
        try:
            spec, block, gravity = load_object_file(file)
        except ScenarioError as err:
            raise ManifestError(f"{where}: {err}") from None
        if spec.has_file:
            block = {**block, "file": str(spec.path.resolve())}
        return [(file.stem, file, block, gravity)]
    _need(
        isinstance(entry, dict) and "folder" in entry,
        where,
        "expected a scenario or object file, or {folder, scale, mass, friction}",
    )
    for key in entry:
        _need(key in ("folder", "scale", "units", "size", "mass", "friction", "pattern"), f"{where}.{key}",
              "unknown key")
    folder = (base / str(entry["folder"])).resolve()
    _need(folder.is_dir(), f"{where}.folder", f"no such folder {entry['folder']!r}")
    from ..objects.mesh_file import MESH_EXTENSIONS

    pattern = entry.get("pattern", "*")
    meshes = sorted(p for p in folder.glob(pattern) if p.suffix.lower() in MESH_EXTENSIONS)
    _need(bool(meshes), f"{where}.folder", f"no mesh files ({', '.join(MESH_EXTENSIONS)}) in {folder}")
    for key in ("mass", "friction"):
        _need(key in entry, f"{where}.{key}", "missing (one rule for every mesh of the folder)")
    out = []
    from ..objects.spec import ObjectError, ObjectSpec, build_object, check_object
    from ..scenario import _build

    for mesh in meshes:
        block = {
            "shape": "mesh",
            "file": str(mesh),
            **{k: entry[k] for k in ("scale", "units", "size") if k in entry},
            "mass": entry["mass"],
            "friction": entry["friction"],
        }
        try:
            spec = _build(ObjectSpec, block, "object")
            check_object(spec)
            build_object(spec)
        except (ScenarioError, ObjectError, ValueError) as err:
            raise ManifestError(f"{where}: {mesh.name}: {err}") from None
        out.append((mesh.stem, mesh, block, [0.0, 0.0, -9.81]))
    return out
