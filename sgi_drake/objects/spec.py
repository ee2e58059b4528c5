"""The scenario's ``object:`` block → the one object every part of sgi-drake uses.

From an ``ObjectSpec`` (plain data, as read from YAML) ``build_object`` makes a
``GraspedObject``: its surface (local queries, charts), mass properties, and the Drake
geometry that ``add_to(plant)`` registers for proximity and illustration, all from the same
numbers, so SceneGraph, Meshcat and the hold check see the very object the GFO and the IK
see. The object frame O has its origin at the centre of mass.

Kinds and their keys (lengths in m, mass in kg)::

  cylinder: radius, height (axis z)        sphere: radius
  ellipsoid: radii [a, b, c] (x, y, z)     capsule: radius, length (of the axis segment, z)
  box: size [x, y, z], edge_radius (≥ 0; rounded edges and corners)
  mesh: file (OBJ, STL, PLY, OFF, GLB or glTF, relative to the scenario); its size as
        units (m, cm, mm or in: the file's unit, default m) and scale (a factor on top,
        default 1), or as size (the largest extent after scaling, m) instead of both; com
        [x, y, z] (in the file's frame M, m) and inertia [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] (about
        the COM, kg·m²) optional. A mesh must measure MESH_EXTENTS (1 to 40 cm) across.
  point_cloud: file (PLY, PCD, XYZ/TXT or NPY points, normals optional), with the mesh's
        units, scale, size, com and inertia, and fit_radius (the charts' radius, m; default
        from the cloud's noise and density: ``point_cloud.PointCloudSurface``).

A cloud's charts are fitted to its points; its solid (collisions, Meshcat, the hold check,
and the mass properties, source "reconstructed", unless com and inertia are given) is the
surface ``point_cloud.reconstruct`` makes of it.

A mesh is read as ``mesh_file`` says (merged by position, cleaned, repaired). Its mass
properties come, in this order, from com and inertia when given (source "given"), from the
closed mesh at uniform density ("closed"; "repaired" when the repair closed it), or
from the union of its convex pieces ("convex_pieces", for a mesh that stays open).
``GraspedObject.mass_properties`` reports them and their source.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from . import analytic

SHAPES = ("cylinder", "sphere", "ellipsoid", "capsule", "box", "mesh", "point_cloud")
FILE_SHAPES = ("mesh", "point_cloud")  # the kinds read from a file
# Every size must lie in this range [m]: a hand of ~20 cm grasps objects of mm to dm.
MIN_SIZE, MAX_SIZE = 1e-3, 1.0
# A mesh's largest extent must lie in this range [m]: what a hand can hold.
MESH_EXTENTS = (0.01, 0.40)
MASS_SOURCES = ("analytic", "closed", "repaired", "convex_pieces", "given",
                "reconstructed")
MAX_FIT_RADIUS = 0.05  # [m]: a point cloud's fit_radius
# A fingertip may overlap the object it touches by this much (numerical contact) [m].
TIP_TOLERANCE = 1e-6
# A mesh collides as its convex pieces (CoACD), which stand off the fitted patch the
# fingertips touch by µm: that much overlap is still touching. A cloud's pieces stand off its
# fitted charts by more (point_cloud.pieces_standoff): its own tolerance.
MESH_TIP_TOLERANCE = 2e-5
# Keys each kind needs, and keys it takes beyond mass and friction.
_KEYS = {
    "cylinder": ({"radius", "height"}, set()),
    "sphere": ({"radius"}, set()),
    "ellipsoid": ({"radii"}, set()),
    "capsule": ({"radius", "length"}, set()),
    "box": ({"size"}, {"edge_radius"}),
    "mesh": ({"file"}, {"scale", "units", "size", "com", "inertia"}),
    "point_cloud": ({"file"}, {"scale", "units", "size", "com", "inertia", "fit_radius"}),
}


class ObjectError(ValueError):
    """An object block that is not valid: ``key`` names the field."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}")
        self.key = key


@dataclass
class ObjectSpec:
    """The grasped object as the scenario gives it (see the module notes for the keys)."""

    shape: str
    mass: float
    friction: float
    radius: float = 0.0
    height: float = 0.0
    length: float = 0.0
    radii: list[float] = field(default_factory=list)
    size: float | list[float] = field(default_factory=list)  # a box's edges; a mesh's extent
    edge_radius: float = 0.0
    file: str = ""
    scale: float = 1.0
    units: str = "m"
    com: list[float] = field(default_factory=list)
    inertia: list[float] = field(default_factory=list)
    fit_radius: float = 0.0  # a point cloud's chart radius [m] (0: from its noise and density)
    _base: str = field(default="", repr=False, compare=False)  # the folder ``file`` is relative to
    _given: frozenset = field(default=frozenset(), repr=False, compare=False)  # keys the YAML gave

    def given_keys(self) -> frozenset:
        """The keys the YAML gave, or (an ObjectSpec made in Python) those not at their default."""
        if self._given:
            return self._given
        defaults = ObjectSpec("", 0.0, 0.0)
        changed = {f.name for f in fields(self)
                   if not f.name.startswith("_") and getattr(self, f.name) != getattr(defaults, f.name)}
        return frozenset(changed | {"shape", "mass", "friction"})

    @property
    def path(self) -> Path:
        """The mesh or cloud file, resolved against the scenario's folder."""
        return Path(self._base or ".") / self.file

    @property
    def has_file(self) -> bool:
        """Whether the object is read from a file (a mesh or a point cloud)."""
        return self.shape in FILE_SHAPES

    def geometry_key(self) -> tuple:
        """What the built object depends on (the mesh or cloud file by content, not by name)."""
        digest = file_digest(self.path) if self.has_file else ""
        size = tuple(self.size) if isinstance(self.size, list) else self.size
        return (self.shape, self.mass, self.radius, self.height, self.length, tuple(self.radii),
                size, self.edge_radius, digest, self.scale, self.units, tuple(self.com),
                tuple(self.inertia), self.fit_radius)

    def mesh_scale(self) -> float:
        """File units → metres: the units' factor times the scale."""
        from .mesh_file import UNITS

        return UNITS[self.units] * self.scale


def file_digest(path: Path) -> str:
    """sha256 of a file's bytes ('' when it cannot be read: the loader reports that)."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return ""


def _size(key: str, value: float) -> None:
    if not MIN_SIZE <= value <= MAX_SIZE:
        raise ObjectError(key, f"must be between {MIN_SIZE:g} and {MAX_SIZE:g} m, got {value:g}")


def check_object(spec: ObjectSpec) -> None:
    """Refuse an object block that is not one of the kinds with its keys (ObjectError)."""
    if spec.shape not in SHAPES:
        raise ObjectError("object.shape", f"must be one of {', '.join(SHAPES)}, got {spec.shape!r}"[:200])
    for key in ("mass", "friction"):
        if not getattr(spec, key) > 0:
            raise ObjectError(f"object.{key}", f"must be > 0, got {getattr(spec, key)}")
    if not spec.mass <= 1e3:
        raise ObjectError("object.mass", f"must be at most 1000 kg, got {spec.mass:g}")
    needed, optional = _KEYS[spec.shape]
    given = set(spec.given_keys()) - {"shape", "mass", "friction"}
    for key in sorted(needed - given):
        raise ObjectError(f"object.{key}", f"missing (a {spec.shape} needs {', '.join(sorted(needed))})")
    for key in sorted(given - needed - optional):
        raise ObjectError(f"object.{key}", f"not a key of a {spec.shape} (it takes "
                          f"{', '.join(sorted(needed | optional))}, mass and friction)")
    if spec.shape in ("cylinder", "sphere", "capsule"):
        _size("object.radius", spec.radius)
    if spec.shape == "cylinder":
        _size("object.height", spec.height)
    if spec.shape == "capsule" and not 0 <= spec.length <= MAX_SIZE:
        raise ObjectError("object.length", f"must be between 0 and {MAX_SIZE:g} m, got {spec.length:g}")
    if spec.shape == "ellipsoid":
        if len(spec.radii) != 3:
            raise ObjectError("object.radii", f"expected 3 semi-axes [a, b, c], got {len(spec.radii)}")
        for k, r in enumerate(spec.radii):
            _size(f"object.radii[{k}]", r)
    if spec.shape == "box":
        if not isinstance(spec.size, list) or len(spec.size) != 3:
            raise ObjectError("object.size", "expected 3 edge lengths [x, y, z], got "
                              f"{len(spec.size) if isinstance(spec.size, list) else 'a number'}")
        for k, s in enumerate(spec.size):
            _size(f"object.size[{k}]", s)
        if not 0 <= spec.edge_radius < min(spec.size) / 2:
            raise ObjectError("object.edge_radius", f"must be >= 0 and below half the smallest edge "
                              f"({min(spec.size) / 2:g} m), got {spec.edge_radius:g}")
    if spec.shape == "point_cloud" and not 0 <= spec.fit_radius <= MAX_FIT_RADIUS:
        raise ObjectError("object.fit_radius", f"must be between 0 and {MAX_FIT_RADIUS:g} m (0: from "
                          f"the cloud's noise), got {spec.fit_radius:g}")
    if spec.has_file:
        from .mesh_file import UNITS

        if not spec.file:
            kinds = "a mesh file (OBJ, STL, PLY, OFF, GLB or glTF)" if spec.shape == "mesh" else \
                "a point cloud file (PLY, PCD, XYZ or NPY)"
            raise ObjectError("object.file", f"must name {kinds}")
        if spec.units not in UNITS:
            raise ObjectError("object.units", f"must be one of {', '.join(UNITS)} (the file's length unit), "
                              f"got {spec.units!r}"[:200])
        if "size" in spec.given_keys():
            if isinstance(spec.size, list):
                raise ObjectError("object.size",
                                  f"a {spec.shape}'s size is one number: its largest extent [m]")
            for key in ("scale", "units"):
                if key in spec.given_keys():
                    raise ObjectError(f"object.{key}", "give size or units/scale, not both (size sets the "
                                      "largest extent in metres)")
            lo, hi = MESH_EXTENTS
            if not lo <= spec.size <= hi:
                raise ObjectError("object.size", f"must be between {lo:g} and {hi:g} m (what the hand can "
                                  f"hold), got {spec.size:g}")
        if spec.com and len(spec.com) != 3:
            raise ObjectError("object.com", f"expected 3 numbers [m], got {len(spec.com)}")
        if spec.inertia and len(spec.inertia) != 6:
            raise ObjectError("object.inertia", "expected 6 numbers [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] (kg·m²), "
                              f"got {len(spec.inertia)}")
        if bool(spec.com) != bool(spec.inertia):
            raise ObjectError("object.inertia" if spec.com else "object.com",
                              "com and inertia are given together or not at all")
        if spec.inertia:
            _check_inertia(_inertia_matrix(spec.inertia))


def _inertia_matrix(values) -> np.ndarray:
    xx, yy, zz, xy, xz, yz = values
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]], dtype=float)


def _check_inertia(I: np.ndarray) -> None:
    eig = np.linalg.eigvalsh(I)
    if not (eig.min() > 0 and eig[0] + eig[1] >= eig[2] * (1 - 1e-9)):
        raise ObjectError("object.inertia", "is not the rotational inertia of a body (it needs positive "
                          f"principal moments obeying the triangle inequality), got principal moments "
                          f"{np.round(eig, 12).tolist()}")


@dataclass(frozen=True)
class GraspedObject:
    """The object in its frame O (origin at the COM): ``surface`` answers the local queries
    (``closest``, ``local_chart``); ``global_chart`` is the paper's (u, v) chart or None;
    ``inertia`` (3, 3) about the COM in O [kg·m²]; ``pieces`` and ``visual`` describe the
    Drake shapes ``add_to`` registers (plain data, so the object pickles)."""

    spec: ObjectSpec
    surface: object
    global_chart: object | None
    inertia: np.ndarray
    pieces: tuple  # collision shapes: (kind, arguments, R_OG, p_OG), e.g. ("sphere", (r,), I, 0)
    visual: tuple  # illustration shapes, the same form
    extent: float  # the farthest surface point from O [m]
    triangles: tuple = ()  # (vertices (V, 3), faces (F, 3)) in O, for drawing a mesh
    mass_source: str = "analytic"  # one of MASS_SOURCES
    p_MO: tuple = (0.0, 0.0, 0.0)  # a mesh's COM (O's origin) in its file frame M [m]
    reading: tuple = ()  # a mesh: (state, notes, bodies, triangles in the file) of mesh_file
    tip_tolerance: float = TIP_TOLERANCE  # how far a touching fingertip may overlap the pieces [m]

    @property
    def mass_properties(self) -> dict:
        """{mass [kg], com [m] (in the mesh file's frame M; 0 for analytic shapes, whose frame
        is O), inertia [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] about the COM in O's axes [kg·m²],
        source}: what summary.json, hold.json and the batch's rows report."""
        I = self.inertia
        return {"mass": float(self.mass), "com": [float(x) for x in self.p_MO],
                "inertia": [float(I[0, 0]), float(I[1, 1]), float(I[2, 2]), float(I[0, 1]), float(I[0, 2]),
                            float(I[1, 2])],
                "source": self.mass_source}

    @property
    def name(self) -> str:
        return self.spec.shape

    @property
    def mass(self) -> float:
        return self.spec.mass

    @property
    def friction(self) -> float:
        return self.spec.friction

    def drawing_mesh(self, max_faces: int = 4000) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (V, 3), faces (F, 3)) of the object's surface in O, for figures."""
        s = self.spec
        if s.shape == "cylinder":
            rho = np.array([0.0, s.radius, s.radius, 0.0])
            return _revolved(rho, np.array([-0.5, -0.5, 0.5, 0.5]) * s.height)
        if s.shape in ("sphere", "ellipsoid"):
            theta = np.linspace(0.0, np.pi, 25)
            vertices, faces = _revolved(np.sin(theta), -np.cos(theta))
            return vertices * (s.radii if s.shape == "ellipsoid" else s.radius), faces
        if s.shape == "capsule":
            t = np.linspace(0.0, np.pi / 2, 13)
            rho = s.radius * np.concatenate([np.sin(t), np.cos(t)])
            z = np.concatenate([-s.length / 2 - s.radius * np.cos(t), s.length / 2 + s.radius * np.sin(t)])
            return _revolved(rho, z)
        import trimesh

        if self.triangles:
            mesh = trimesh.Trimesh(*self.triangles, process=False)
        else:
            mesh = _rounded_box_mesh(s.size, s.edge_radius, subdivisions=2)
        if len(mesh.faces) > max_faces:  # plain subsampling: matplotlib draws 4000 faces in ~1 s
            mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[:: len(mesh.faces) // max_faces + 1])
        return np.asarray(mesh.vertices), np.asarray(mesh.faces)

    def add_to(self, plant, name: str | None = None):
        """Add the object as a free body (frame at the COM) to ``plant``; returns its model
        instance. Collision and visual geometry are registered when the plant has a
        SceneGraph."""
        from pydrake.geometry import Box, Capsule, Convex, Cylinder, Ellipsoid, Mesh, Sphere
        from pydrake.math import RigidTransform, RotationMatrix
        from pydrake.multibody.plant import CoulombFriction
        from pydrake.multibody.tree import SpatialInertia, UnitInertia

        name = name or self.name
        G = self.inertia / self.mass
        unit = UnitInertia(G[0, 0], G[1, 1], G[2, 2], G[0, 1], G[0, 2], G[1, 2])
        instance = plant.AddModelInstance(name)
        body = plant.AddRigidBody(name, instance, SpatialInertia(self.mass, np.zeros(3), unit))
        if not plant.geometry_source_is_registered():  # a plant without SceneGraph has no geometry
            return instance
        makers = {"box": Box, "capsule": Capsule, "cylinder": Cylinder, "ellipsoid": Ellipsoid,
                  "sphere": Sphere, "convex": lambda path: Convex(str(path)),
                  "mesh": lambda path: Mesh(str(path))}
        friction = CoulombFriction(self.friction, self.friction)
        for k, (kind, args, R_OG, p_OG) in enumerate(self.pieces):
            plant.RegisterCollisionGeometry(body, RigidTransform(RotationMatrix(R_OG), p_OG),
                                            makers[kind](*args), f"{name}_collision_{k}", friction)
        for k, (kind, args, R_OG, p_OG) in enumerate(self.visual):
            plant.RegisterVisualGeometry(body, RigidTransform(RotationMatrix(R_OG), p_OG),
                                         makers[kind](*args), f"{name}_visual_{k}", [0.2, 0.5, 0.9, 0.6])
        return instance


def _solid_inertia(spec: ObjectSpec) -> np.ndarray:
    """Closed-form rotational inertia about the COM of a uniform solid [kg·m²]."""
    m = spec.mass
    if spec.shape == "cylinder":
        r, h = spec.radius, spec.height
        side = m * (3 * r * r + h * h) / 12
        return np.diag([side, side, m * r * r / 2])
    if spec.shape == "sphere":
        return np.eye(3) * 0.4 * m * spec.radius**2
    if spec.shape == "ellipsoid":
        a, b, c = spec.radii
        return np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * m / 5
    if spec.shape == "capsule":
        # Drake's SolidCapsuleWithMass, as a closed form: a cylinder and two hemispheres.
        r, L = spec.radius, spec.length
        v_cyl, v_sph = math.pi * r * r * L, 4 / 3 * math.pi * r**3
        m_c, m_s = m * v_cyl / (v_cyl + v_sph), m * v_sph / (v_cyl + v_sph)
        axial = m_c * r * r / 2 + m_s * 0.4 * r * r
        side = (m_c * (3 * r * r + L * L) / 12
                + m_s * (0.4 * r * r + L * L / 4 + 3 * L * r / 8))
        return np.diag([side, side, axial])
    raise AssertionError(spec.shape)


# Drake's cylinder is along z of its frame: these turn it onto x and y.
_ONTO = {"z": np.eye(3), "x": np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]),
         "y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])}


def _piece(kind: str, args: tuple, p_OG=(0.0, 0.0, 0.0), axis: str = "z") -> tuple:
    """One Drake shape of the object: (kind, arguments, R_OG, p_OG)."""
    return (kind, tuple(args), _ONTO[axis], np.asarray(p_OG, dtype=float))


def _rounded_box_pieces(size, r) -> list:
    """A rounded box as the union of 3 boxes, 12 edge cylinders and 8 corner spheres: the
    exact solid, as shapes SceneGraph queries in closed form."""
    sx, sy, sz = size
    ax, ay, az = sx / 2 - r, sy / 2 - r, sz / 2 - r
    pieces = [_piece("box", (sx, sy - 2 * r, sz - 2 * r)), _piece("box", (sx - 2 * r, sy, sz - 2 * r)),
              _piece("box", (sx - 2 * r, sy - 2 * r, sz))]
    for i in (-1.0, 1.0):
        for j in (-1.0, 1.0):
            pieces += [_piece("sphere", (r,), (i * ax, j * ay, k * az)) for k in (-1.0, 1.0)]
            pieces += [_piece("cylinder", (r, 2 * az), (i * ax, j * ay, 0.0), "z"),
                       _piece("cylinder", (r, 2 * ay), (i * ax, 0.0, j * az), "y"),
                       _piece("cylinder", (r, 2 * ax), (0.0, i * ay, j * az), "x")]
    return pieces


def _revolved(rho: np.ndarray, z: np.ndarray, sections: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of the surface the profile (ρ_k, z_k) sweeps about z of O, a ring of
    ``sections`` vertices per profile point (figures only: the poles' rings are points)."""
    phi = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    vertices = np.stack([np.outer(rho, np.cos(phi)), np.outer(rho, np.sin(phi)),
                         np.repeat(z[:, None], sections, axis=1)], axis=-1).reshape(-1, 3)
    k, j = np.meshgrid(np.arange(len(rho) - 1), np.arange(sections), indexing="ij")
    a, b = k * sections + j, k * sections + (j + 1) % sections
    c, d = a + sections, b + sections
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    return vertices, faces


def _rounded_box_mesh(size, r: float, subdivisions: int):
    """The rounded box as the convex hull of eight corner spheres (a trimesh)."""
    import trimesh

    inner = np.array(size) / 2 - r
    if r == 0:
        return trimesh.creation.box(extents=size)
    ball = trimesh.creation.icosphere(subdivisions=subdivisions, radius=r).vertices
    corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * inner
    return trimesh.convex.convex_hull(np.vstack([ball + c for c in corners]))


def _box_inertia(spec: ObjectSpec) -> np.ndarray:
    """The rounded box's inertia, from a fine convex tessellation of it (its error is below
    1e-4 relative at 24 segments a quarter round)."""

    r = spec.edge_radius
    if r == 0:
        sx, sy, sz = spec.size
        return np.diag([sy * sy + sz * sz, sx * sx + sz * sz, sx * sx + sy * sy]) * spec.mass / 12
    hull = _rounded_box_mesh(spec.size, r, subdivisions=5)
    hull.density = spec.mass / hull.volume
    return np.array(hull.moment_inertia)


_BUILT: dict[tuple, GraspedObject] = {}


def build_object(spec: ObjectSpec) -> GraspedObject:
    """The ``GraspedObject`` of ``spec``, cached by content (a mesh is loaded, checked and
    decomposed once per process)."""
    check_object(spec)
    key = spec.geometry_key() + (str(spec.path) if spec.has_file else "",)
    if key not in _BUILT:
        _BUILT[key] = _build(spec)
    return _BUILT[key]


def _build(spec: ObjectSpec) -> GraspedObject:
    shape = spec.shape
    if shape == "mesh":
        return _build_mesh(spec)
    if shape == "point_cloud":
        return _build_point_cloud(spec)
    if shape == "cylinder":
        surface = analytic.Cylinder(spec.radius, spec.height)
        pieces = [_piece("cylinder", (spec.radius, spec.height))]
        extent = math.hypot(spec.radius, spec.height / 2)
    elif shape == "sphere":
        surface = analytic.Sphere(spec.radius)
        pieces = [_piece("sphere", (spec.radius,))]
        extent = spec.radius
    elif shape == "ellipsoid":
        surface = analytic.Ellipsoid(tuple(spec.radii))
        pieces = [_piece("ellipsoid", spec.radii)]
        extent = max(spec.radii)
    elif shape == "capsule":
        surface = analytic.Capsule(spec.radius, spec.length)
        pieces = [_piece("capsule", (spec.radius, spec.length))]
        extent = spec.radius + spec.length / 2
    else:
        surface = analytic.RoundedBox(tuple(spec.size), spec.edge_radius)
        pieces = (_rounded_box_pieces(spec.size, spec.edge_radius) if spec.edge_radius > 0
                  else [_piece("box", spec.size)])
        extent = float(np.linalg.norm(np.array(spec.size) / 2))
    inertia = _box_inertia(spec) if shape == "box" else _solid_inertia(spec)
    global_chart = surface if hasattr(surface, "frame") else None
    return GraspedObject(spec, surface, global_chart, inertia, tuple(pieces), tuple(pieces), extent)


def _length(x: float) -> str:
    return f"{x:.3g} m" if x >= 1 else f"{x * 100:.3g} cm"


def _refuse_size(path: Path, extents: np.ndarray, kind: str) -> None:
    """MeshError unless the largest of ``extents`` [m] is within MESH_EXTENTS (what a hand holds)."""
    from .mesh_file import MeshError

    lo, hi = MESH_EXTENTS
    if not lo <= extents.max() <= hi:
        raise MeshError(
            f"{path}: the {kind} is {_length(extents.max())} across after scaling (extents "
            f"{np.array2string(extents, precision=4)} m), outside the {lo * 100:g} to {hi * 100:g} cm a hand "
            f"can hold: set the file's units: (m, cm, mm, in), a scale:, or size: (its largest extent, m)")


def _shapes_of(solid_M, piece_paths: list[Path], p_MO: np.ndarray) -> tuple[tuple, tuple]:
    """(collision pieces, visual) of a file object: its convex pieces, and ``solid_M`` as one
    illustration mesh (written with normals beside the pieces, once), both shifted into O."""
    from .mesh import write_obj

    visual_path = piece_paths[0].parent / "visual_normals.obj"  # (visual.obj: before #24, no normals)
    if not visual_path.is_file():
        write_obj(solid_M, visual_path, normals=True)
    return (tuple(_piece("convex", (p,), -p_MO) for p in piece_paths),
            (_piece("mesh", (visual_path,), -p_MO),))


def cloud_spec(path: str | Path, mass: float, friction: float) -> ObjectSpec:
    """The object block ``{shape: point_cloud, file: path, mass, friction}`` of a cloud file."""
    path = Path(path)
    return ObjectSpec("point_cloud", mass, friction, file=path.name, _base=str(path.parent),
                      _given=frozenset({"shape", "mass", "friction", "file"}))


def _build_mesh(spec: ObjectSpec) -> GraspedObject:
    from . import mesh as meshes
    from .mesh_file import union_of_pieces

    path = spec.path
    size = spec.size if "size" in spec.given_keys() else None
    prepared = meshes.prepare_mesh(path, spec.mesh_scale(), size)
    mesh_M = prepared.mesh
    _refuse_size(path, np.asarray(mesh_M.extents), "mesh")
    piece_paths = meshes.convex_pieces(mesh_M, path)
    if spec.inertia:
        p_MO, inertia, source = np.array(spec.com, float), _inertia_matrix(spec.inertia), "given"
    elif prepared.closed:
        p_MO, inertia = meshes.mass_properties(mesh_M, spec.mass)
        source = "repaired" if prepared.state == "repaired" else "closed"
    else:
        p_MO, inertia = meshes.mass_properties(union_of_pieces(piece_paths), spec.mass)
        source = "convex_pieces"
    mesh_O = mesh_M.copy()
    mesh_O.apply_translation(-p_MO)
    surface = meshes.MeshSurface(mesh_O)
    pieces, visual = _shapes_of(mesh_M, piece_paths, p_MO)
    extent = float(np.linalg.norm(mesh_O.vertices, axis=1).max())
    reading = (prepared.state, prepared.notes, prepared.bodies, prepared.triangles_read)
    return GraspedObject(spec, surface, None, inertia, pieces, visual, extent,
                         (np.asarray(mesh_O.vertices), np.asarray(mesh_O.faces)), source,
                         tuple(float(x) for x in p_MO), reading, MESH_TIP_TOLERANCE)


def _build_point_cloud(spec: ObjectSpec) -> GraspedObject:
    import trimesh

    from . import mesh as meshes
    from .point_cloud import PointCloudSurface, pieces_standoff, prepare_cloud

    path = spec.path
    size = spec.size if "size" in spec.given_keys() else None
    cloud = prepare_cloud(path, spec.mesh_scale(), size,
                          check=lambda points_M: _refuse_size(path, np.ptp(points_M, axis=0), "cloud"))
    points_M = cloud["points"]
    solid_M = trimesh.Trimesh(cloud["vertices"], cloud["faces"], process=False)
    solid_M.metadata["file_path"] = str(path)
    piece_paths = meshes.convex_pieces(solid_M, path)
    if spec.inertia:
        p_MO, inertia, source = np.array(spec.com, float), _inertia_matrix(spec.inertia), "given"
    else:
        p_MO, inertia = meshes.mass_properties(solid_M, spec.mass)
        source = "reconstructed"
    surface = PointCloudSurface(points_M - p_MO, cloud["normals"], name=str(path),
                                fit_radius=spec.fit_radius or None)
    pieces, visual = _shapes_of(solid_M, piece_paths, p_MO)
    extent = float(np.linalg.norm(points_M - p_MO, axis=1).max())
    notes = tuple(cloud["notes"]) + (f"{len(points_M)} points, normals {cloud['normals_source']}; noise "
                                     f"{surface.noise * 1e3:.3g} mm, fit radius "
                                     f"{surface.radius * 1e3:.3g} mm",)
    standoff = pieces_standoff(surface, [trimesh.load(p, force="mesh", process=False).vertices - p_MO
                                         for p in piece_paths])
    notes += (f"the collision pieces stand up to {standoff * 1e3:.3g} mm outside the fitted surface",)
    reading = ("cloud", notes, 1, len(points_M))
    return GraspedObject(spec, surface, None, inertia, pieces, visual, extent,
                         (np.asarray(solid_M.vertices) - p_MO, np.asarray(solid_M.faces)), source,
                         tuple(float(x) for x in p_MO), reading, max(MESH_TIP_TOLERANCE, standoff))
