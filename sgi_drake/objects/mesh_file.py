"""An object's mesh file as users have them → one clean surface in metres, closed if it can be.

``read_mesh`` reads OBJ, STL (ASCII or binary), PLY, OFF, GLB or glTF (a scene's meshes
joined, their transforms applied) and ignores what is not shape: textures, colours,
normals. Then, in this order:

1. vertices are merged by position (within ``MERGE_TOLERANCE`` × the largest extent), so a
   textured OBJ's UV seams and an STL's triangle soup become one connected surface;
2. faces that collapsed to an edge or a point are dropped, and so are duplicate faces (a
   face and its reverse cancel; a repeated face is kept once);
3. several disconnected bodies are joined when their bounding boxes touch (closed ones by a
   boolean union, manifold3d, so overlaps are not counted twice), and refused otherwise;
4. a closed surface (every edge met as often in one direction as in the other, which is
   what the divergence theorem needs) is wound outward;
5. an open one is repaired, when ``repair``: each hole's boundary loop is closed with a fan
   of triangles (a loop of three with one triangle, longer ones around their centroid), if
   every rim is nearly flat (RMS distance from its plane ≤ ``HOLE_FLATNESS`` × its size: a
   cut, a missing cap or bottom); otherwise the whole surface is replaced by a watertight
   remesh, the 1/2 level set of its generalized winding number (libigl), which closes any
   opening along a minimal-looking membrane. Only if that fails too does it stay open;
6. a closed surface with edges of more than two faces (parts meeting along a membrane) loses
   the faces inside its solid, so that it is a 2-manifold (``_drop_internal_faces``).

``PreparedMesh.state`` says how it came out: ``"closed"`` as read, ``"merged"`` (closed once
merged by position), ``"repaired"`` (closed by the hole filling) or ``"open"``.
``prepare_mesh`` caches the result on disk by the file's sha256 and the scale, so a mesh is
prepared once. ``mass_properties`` integrates a uniform density over a closed surface.

All lengths are metres; coordinates are in the file's frame M, scaled.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .cache import cache_roots, create_unique, usable_dir

MAX_TRIANGLES = 200_000
MIN_SCALE = 1e-5
MAX_SCALE = 1e3
MESH_EXTENSIONS = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")
# File units → metres, for an object's ``units:``.
UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "in": 0.0254}
# Vertices closer than this × the largest extent are one vertex.
MERGE_TOLERANCE = 1e-6
# Bodies whose bounding boxes come within this × the largest extent touch.
TOUCH_TOLERANCE = 1e-3
# A hole is filled only if its rim lies this close (RMS, relative to its size) to a plane.
HOLE_FLATNESS = 0.1
# The watertight remesh of a mesh whose holes cannot be filled: grid cells across its extent.
REMESH_CELLS = 64
# A file much larger than this per allowed triangle is refused before it is parsed.
_MAX_BYTES_PER_TRIANGLE = 400
STATES = ("closed", "merged", "repaired", "open")
_PREPARED_FORMAT = 2  # 2: internal faces dropped
# A face of a closed mesh with winding number above this on both of its sides is inside the
# solid (a membrane where two parts meet), not on its surface.
INTERNAL_WINDING = 0.5


class MeshError(ValueError):
    """A mesh file or mesh that cannot be used; the message names the file and the problem."""


@dataclass(frozen=True)
class PreparedMesh:
    """A mesh file read and cleaned: ``mesh`` in the file's frame M [m]; ``state`` one of
    ``STATES``; ``notes`` says in words what reading did; ``bodies`` the number of bodies
    found (joined into ``mesh``); ``triangles_read`` as the file held them."""

    mesh: trimesh.Trimesh
    state: str
    notes: tuple[str, ...]
    bodies: int
    triangles_read: int

    @property
    def closed(self) -> bool:
        return self.state != "open"


def _name(mesh: trimesh.Trimesh) -> str:
    return str(mesh.metadata.get("file_path") or mesh.metadata.get("name") or "the mesh")


# ----------------------------------------------------------------------------- topology
def _edge_nets(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(keys (E, 2) with lo < hi, net (E,), count (E,)) over the undirected edges of
    ``faces``: net counts the faces using lo → hi minus those using hi → lo."""
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    lo, hi = directed.min(axis=1), directed.max(axis=1)
    sign = np.where(directed[:, 0] < directed[:, 1], 1, -1)
    keys, _, inverse, count = _unique_rows(np.stack([lo, hi], axis=1))
    net = np.bincount(inverse, weights=sign, minlength=len(keys)).astype(np.int64)
    return keys, net, count


def _unique_rows(rows: np.ndarray):
    """(keys, first, inverse, count): np.unique(rows, axis=0, return_index=True,
    return_inverse=True, return_counts=True) for rows of small non-negative integers, as one
    integer a row (an order of magnitude faster)."""
    base = int(rows.max()) + 1 if len(rows) else 1
    if base ** rows.shape[1] >= 2**62:
        keys, first, inverse, count = np.unique(rows, axis=0, return_index=True, return_inverse=True,
                                                return_counts=True)
        return keys, first, inverse.ravel(), count
    code = np.zeros(len(rows), dtype=np.int64)
    for column in rows.T:
        code = code * base + column
    _, first, inverse, count = np.unique(code, return_index=True, return_inverse=True, return_counts=True)
    return rows[first], first, inverse.ravel(), count


def is_closed(mesh: trimesh.Trimesh) -> bool:
    """Whether every edge of ``mesh`` is used as often in one direction as in the other: a
    closed, consistently wound surface (manifold or not), so that its volume integrals hold."""
    faces = np.asarray(mesh.faces, dtype=np.int64)
    return len(faces) > 0 and not np.any(_edge_nets(faces)[1])


def _unmatched_edges(faces: np.ndarray) -> np.ndarray:
    """(k, 2) directed edges whose reverse no face uses (repeated as often as unmatched)."""
    keys, net, _ = _edge_nets(faces)
    rows = np.flatnonzero(net)
    edges = np.where((net[rows] > 0)[:, None], keys[rows], keys[rows][:, ::-1])
    return np.repeat(edges, np.abs(net[rows]), axis=0)


def _merge_by_position(vertices: np.ndarray, faces: np.ndarray, tolerance: float):
    """(vertices, faces) with vertices closer than ``tolerance`` joined (transitively)."""
    pairs = cKDTree(vertices).query_pairs(tolerance, output_type="ndarray")
    n = len(vertices)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    _, first = np.unique(label, return_index=True)
    return vertices[first], label[faces]


def _drop_bad_faces(faces: np.ndarray) -> tuple[np.ndarray, int, int]:
    """(faces, collapsed, duplicates): faces with a repeated vertex dropped; of faces on the
    same three vertices, those of opposite winding cancel and a repeated one is kept once."""
    ok = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    collapsed = int(np.count_nonzero(~ok))
    faces = faces[ok]
    # Rotate each face to start at its smallest index; its winding is then whether b < c.
    roll = np.argmin(faces, axis=1)
    rows = np.arange(len(faces))[:, None]
    canon = faces[rows, (roll[:, None] + np.arange(3)) % 3]
    sign = np.where(canon[:, 1] < canon[:, 2], 1, -1)
    keys, first, inverse, _ = _unique_rows(np.sort(canon, axis=1))  # first: each triple's first face
    net = np.bincount(inverse, weights=sign, minlength=len(keys))
    keep = first[net != 0]
    kept = canon[keep]
    kept = np.where((np.sign(net[net != 0]) != sign[keep])[:, None], kept[:, ::-1], kept)
    out = kept[np.argsort(keep)]
    return out, collapsed, len(faces) - len(out)


def _bodies(n_vertices: int, faces: np.ndarray) -> np.ndarray:
    """The body (connected component through shared vertices) of each face."""
    edges = faces[:, [0, 1, 1, 2]].reshape(-1, 2)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_vertices, n_vertices))
    _, label = connected_components(graph, directed=False)
    return label[faces[:, 0]]


def _touching_groups(boxes: np.ndarray, tolerance: float) -> np.ndarray:
    """The group of each body, bodies joined where their boxes (n, 2, 3) come within ``tolerance``."""
    lo, hi = boxes[:, 0] - tolerance, boxes[:, 1] + tolerance
    overlap = np.all((lo[:, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[:, None, :]), axis=2)
    return connected_components(coo_matrix(overlap), directed=False)[1]


def _fill_holes(vertices: np.ndarray, faces: np.ndarray):
    """(vertices, faces, holes) with each boundary loop closed by a triangle fan, or None
    when the boundary does not form loops (a non-manifold rim)."""
    unmatched = _unmatched_edges(faces)
    following: dict[int, list[int]] = {}
    for a, b in unmatched.tolist():  # the fill uses b → a
        following.setdefault(b, []).append(a)
    new_vertices, new_faces, holes = [], [], 0
    while following:
        start = next(iter(following))
        loop, v = [start], start
        while True:
            nexts = following.get(v)
            if not nexts:
                return None
            w = nexts.pop()
            if not nexts:
                del following[v]
            if w == start:
                break
            loop.append(w)
            v = w
            if len(loop) > len(unmatched):
                return None
        if len(loop) < 3:
            return None
        rim = vertices[loop] - vertices[loop].mean(axis=0)
        if np.linalg.svd(rim, compute_uv=False)[-1] / np.sqrt(len(loop)) > HOLE_FLATNESS * np.abs(rim).max():
            return None  # a fan over a rim this far from flat would invent the missing surface
        holes += 1
        if len(loop) == 3:
            new_faces.append(loop)
            continue
        centre = len(vertices) + len(new_vertices)
        new_vertices.append(vertices[loop].mean(axis=0))
        new_faces += [[loop[k], loop[(k + 1) % len(loop)], centre] for k in range(len(loop))]
    vertices = np.vstack([vertices, *new_vertices]) if new_vertices else vertices
    return vertices, np.vstack([faces, np.array(new_faces, dtype=np.int64).reshape(-1, 3)]), holes


def _drop_internal_faces(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, int]:
    """A closed mesh without the faces inside its solid, and how many: where two parts meet
    along a membrane (robosuite's bottle: a cap on its neck, the hole filling's fan against the
    file's own disk), edges carry more than two faces, and CoACD's manifold remesh of such a
    mesh inflated its pieces by 9.8 % of its volume. A face is inside when the generalized
    winding number (libigl) just off it is above ``INTERNAL_WINDING`` on both sides. The mesh
    comes back unchanged unless every edge has two faces and it stays closed without them."""
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if (_edge_nets(faces)[2] <= 2).all():
        return mesh, 0
    try:
        import igl
    except ImportError:
        return mesh, 0
    vertices = np.asarray(mesh.vertices, float)
    centres, normals = mesh.triangles_center, mesh.face_normals
    offset = 1e-5 * float(mesh.extents.max())
    V, F = np.ascontiguousarray(vertices), np.ascontiguousarray(faces)
    sides = [igl.fast_winding_number(V, F, np.ascontiguousarray(centres + s * offset * normals))
             for s in (1.0, -1.0)]
    inside = np.minimum(*sides) > INTERNAL_WINDING
    if not inside.any():
        return mesh, 0
    kept = _submesh(vertices, faces[~inside])
    if not is_closed(kept) or (_edge_nets(np.asarray(kept.faces, np.int64))[2] != 2).any():
        return mesh, 0
    return kept, int(inside.sum())


def _winding_remesh(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh | None:
    """A watertight surface for an open one: where the generalized winding number
    (Jacobson et al. 2013; libigl's fast approximation) is 1/2, by marching cubes on a grid
    of ``REMESH_CELLS`` cells across the largest extent; its largest closed piece, or None."""
    try:
        import igl
    except ImportError:
        return None
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    h = float((hi - lo).max()) / REMESH_CELLS
    lo, hi = lo - 2 * h, hi + 2 * h
    n = (np.ceil((hi - lo) / h) + 1).astype(int)
    z, y, x = np.meshgrid(*(lo[i] + h * np.arange(n[i]) for i in (2, 1, 0)), indexing="ij")
    grid = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)  # x fastest, as marching_cubes wants
    winding = igl.fast_winding_number(np.ascontiguousarray(vertices, float), np.ascontiguousarray(faces),
                                      grid)
    V, F, _ = igl.marching_cubes(winding, grid, int(n[0]), int(n[1]), int(n[2]), 0.5)
    if len(F) < 4:
        return None
    body = _bodies(len(V), np.asarray(F, np.int64))
    largest = np.bincount(body).argmax()
    mesh = _submesh(np.asarray(V, float), np.asarray(F, np.int64)[body == largest])
    if not is_closed(mesh):
        return None
    if _signed_volume(mesh) < 0:
        mesh.invert()
    return mesh


def _union(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh | None:
    """The boolean union of closed meshes (manifold3d, in double precision), or None."""
    try:
        import manifold3d
    except ImportError:
        return None
    solids = [manifold3d.Manifold(manifold3d.Mesh64(vert_properties=np.asarray(m.vertices, float),
                                                    tri_verts=np.asarray(m.faces, np.uint32)))
              for m in meshes]
    if any(s.status() != manifold3d.Error.NoError for s in solids):
        return None
    out = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add).to_mesh64()
    union = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts), process=False)
    return union if len(union.faces) and is_closed(union) else None


# ----------------------------------------------------------------------------- reading
def _check_scale(path: Path, scale) -> float:
    try:
        scale = float(scale)
    except (TypeError, ValueError):
        raise MeshError(f"{path}: the scale {scale!r} is not a number") from None
    if not (math.isfinite(scale) and MIN_SCALE <= scale <= MAX_SCALE):
        raise MeshError(f"{path}: the scale {scale!r} is not a finite number in "
                        f"[{MIN_SCALE:g}, {MAX_SCALE:g}]")
    return scale


def _parse(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of every triangle mesh in the file, a scene's transforms applied."""
    try:
        size = path.stat().st_size
        with path.open("rb"):
            pass
    except OSError as err:
        raise MeshError(f"{path}: cannot read the file ({err.strerror or err})") from None
    if size > MAX_TRIANGLES * _MAX_BYTES_PER_TRIANGLE:
        raise MeshError(f"{path}: the file is {size / 1e6:.3g} MB, too large for a mesh of at most "
                        f"{MAX_TRIANGLES} triangles (the limit); simplify the mesh")
    try:
        loaded = trimesh.load(path, process=False)
        if isinstance(loaded, trimesh.Scene):
            # Count the instanced triangles before joining them: a small file whose scene graph
            # repeats one mesh a million times would otherwise fill the memory.
            count = 0
            for node in loaded.graph.nodes_geometry:
                geometry = loaded.geometry.get(loaded.graph[node][1])
                if isinstance(geometry, trimesh.Trimesh):
                    count += len(geometry.faces)
            if count > MAX_TRIANGLES:
                raise MeshError(f"{path}: the scene places {count} triangles, more than the limit of "
                                f"{MAX_TRIANGLES}; simplify the mesh")
            loaded = loaded.to_mesh() if count else None
    except MeshError:
        raise
    except Exception as err:  # trimesh raises anything from its parsers: report, no traceback
        raise MeshError(f"{path}: cannot parse the file as a mesh ({type(err).__name__}: {err})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError(f"{path}: the file holds no triangles (empty, or not a mesh)")
    vertices = np.asarray(loaded.vertices, dtype=float)
    faces = np.asarray(loaded.faces, dtype=np.int64)
    if len(faces) > MAX_TRIANGLES:
        raise MeshError(f"{path}: the mesh has {len(faces)} triangles, more than the limit of "
                        f"{MAX_TRIANGLES}; simplify the mesh")
    if not np.all(np.isfinite(vertices)):
        raise MeshError(f"{path}: the mesh has non-finite vertex coordinates")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError(f"{path}: a face refers to a vertex the file does not have")
    return vertices, faces


def read_mesh(path: str | os.PathLike, scale: float = 1.0, size: float | None = None,
              repair: bool = True) -> PreparedMesh:
    """The mesh in ``path`` read and cleaned as the module notes say, its coordinates
    multiplied by ``scale`` (file units → metres) or, if ``size`` [m] is given, scaled so
    that its largest extent is ``size``. Raises ``MeshError`` naming the file for a file
    that is missing, unreadable, not a mesh, empty, over ``MAX_TRIANGLES`` triangles, with
    non-finite coordinates, degenerate (flat), or of bodies that do not touch."""
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"{path}: no such mesh file" + (" (it is a directory)" if path.is_dir() else ""))
    if path.suffix.lower() not in MESH_EXTENSIONS:
        raise MeshError(f"{path}: unsupported mesh format {path.suffix!r} (expected one of "
                        f"{', '.join(MESH_EXTENSIONS)})")
    scale = _check_scale(path, scale)
    vertices, faces = _parse(path)
    triangles_read = len(faces)
    extent = float(np.ptp(vertices, axis=0).max())
    if not extent > 0:
        raise MeshError(f"{path}: the mesh is degenerate (all its vertices at one point)")
    notes = []
    n_read = len(vertices)
    if path.suffix.lower() == ".stl":  # an STL lists each triangle's corners: equal ones are one vertex
        _, exact = np.unique(vertices, axis=0, return_inverse=True)
        as_read = exact.ravel()[faces]
    else:
        as_read = faces
    closed_as_read = is_closed(trimesh.Trimesh(vertices, as_read, process=False))
    vertices, faces = _merge_by_position(vertices, faces, MERGE_TOLERANCE * extent)
    faces, collapsed, duplicates = _drop_bad_faces(faces)
    vertices, faces = _compact(vertices, faces)
    if len(vertices) < n_read:
        notes.append(f"merged {n_read} vertices by position into {len(vertices)}")
    if collapsed or duplicates:
        notes.append(f"dropped {collapsed} collapsed and {duplicates} duplicate faces")
    factor = scale if size is None else float(size) / extent
    vertices = vertices * factor
    extents = np.ptp(vertices, axis=0) if len(vertices) else np.zeros(3)
    if len(faces) < 4 or not np.all(extents > 1e-9 * max(float(extents.max()), 1e-300)):
        raise MeshError(f"{path}: the mesh is degenerate ({len(faces)} triangles, extents "
                        f"{np.array2string(extents, precision=3)} m): it encloses no volume")

    body = _bodies(len(vertices), faces)
    n_bodies = int(body.max()) + 1
    if n_bodies > 1:
        _check_touching(path, vertices, faces, body, n_bodies)
        parts = [_submesh(vertices, faces[body == k]) for k in range(n_bodies)]
        union = _union(parts) if all(is_closed(p) for p in parts) else None
        if union is not None:
            vertices, faces = np.asarray(union.vertices), np.asarray(union.faces, dtype=np.int64)
            notes.append(f"joined {n_bodies} touching bodies by their boolean union")
        else:
            notes.append(f"kept {n_bodies} touching bodies together as they are (no boolean union: "
                         f"not all of them are closed 2-manifolds)")
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    state = "closed" if closed_as_read else "merged"
    if not is_closed(mesh):
        mesh.fix_normals()  # a closed surface with some faces wound the other way
    if not is_closed(mesh):
        state = "open"
        if repair:
            boundary = len(_unmatched_edges(np.asarray(mesh.faces)))
            filled = _fill_holes(np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int64))
            if filled is not None:
                candidate = trimesh.Trimesh(filled[0], filled[1], process=False)
                if is_closed(candidate):
                    mesh, state = candidate, "repaired"
                    notes.append(f"filled {filled[2]} holes ({boundary} boundary edges) with triangle fans")
            if state == "open":
                remeshed = _winding_remesh(np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int64))
                if remeshed is not None:
                    mesh, state = remeshed, "repaired"
                    notes.append(f"{boundary} boundary edges on rims too far from flat to fill: replaced by "
                                 f"a watertight remesh (the generalized winding number's 1/2 level set on a "
                                 f"grid of {REMESH_CELLS} cells across, libigl; {len(mesh.faces)} triangles)")
                else:
                    notes.append(f"open: {boundary} boundary edges that the repair could not close")
    if state != "open":
        mesh, inside = _drop_internal_faces(mesh)
        if inside:
            notes.append(f"dropped {inside} faces inside the solid (where its parts meet; winding number)")
        volume = _signed_volume(mesh)
        if volume < 0:
            mesh.invert()  # wound inside out: outward normals
        if not abs(volume) > 1e-9 * float(np.prod(mesh.extents)):
            raise MeshError(f"{path}: the closed mesh encloses no volume ({volume:.3g} m³)")
    mesh.metadata["file_path"] = str(path)
    return PreparedMesh(mesh, state, tuple(notes), n_bodies, triangles_read)


def _compact(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) without the vertices no face uses."""
    used = np.unique(faces)
    remap = np.full(len(vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return vertices[used], remap[faces]


def _submesh(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    return trimesh.Trimesh(*_compact(vertices, faces), process=False)


def _check_touching(path: Path, vertices, faces, body, n_bodies) -> None:
    """MeshError, naming the counts, unless the bodies' boxes touch one another."""
    if n_bodies > 2000:
        raise MeshError(f"{path}: the mesh falls apart into {n_bodies} separate bodies even with its "
                        f"vertices merged by position: it is not one object")
    corners = vertices[faces].reshape(-1, 3)
    which = np.repeat(body, 3)
    boxes = np.stack([np.full((n_bodies, 3), np.inf), np.full((n_bodies, 3), -np.inf)], axis=1)
    np.minimum.at(boxes[:, 0], which, corners)
    np.maximum.at(boxes[:, 1], which, corners)
    extent = float(np.ptp(vertices, axis=0).max())
    group = _touching_groups(boxes, TOUCH_TOLERANCE * extent)
    n_groups = int(group.max()) + 1
    if n_groups > 1:
        faces_per_group = np.bincount(group[body], minlength=n_groups)
        raise MeshError(f"{path}: the mesh holds {n_bodies} bodies in {n_groups} groups that do not touch "
                        f"one another (faces per group: {', '.join(map(str, faces_per_group[:8]))}"
                        f"{', …' if n_groups > 8 else ''}): an object file should hold one object; keep "
                        f"one group or join them")


def _signed_volume(mesh: trimesh.Trimesh) -> float:
    return float(trimesh.triangles.mass_properties(np.asarray(mesh.triangles), skip_inertia=True).volume)


def load_mesh(path: str | os.PathLike, scale: float = 1.0, require_closed: bool = True) -> trimesh.Trimesh:
    """The cleaned mesh of ``read_mesh(path, scale)``, in the file's frame M [m]. With
    ``require_closed`` an open mesh is repaired, and one the repair cannot close is refused
    (its volume is then undefined); without, it comes back as read (merged, not repaired)."""
    prepared = read_mesh(path, scale, repair=require_closed)
    if require_closed and not prepared.closed:
        raise MeshError(f"{path}: the mesh is not closed (watertight) and the hole filling could not "
                        f"close it, so its volume, centre of mass and inertia are undefined: repair the "
                        f"mesh or give the object's com and inertia explicitly")
    return prepared.mesh


# ----------------------------------------------------------------------------- the cache
def _prepared_key(path: Path, scale: float, size: float | None) -> str:
    digest = hashlib.sha256()
    digest.update(json.dumps({"format": _PREPARED_FORMAT, "trimesh": trimesh.__version__,
                              "scale": repr(float(scale)),
                              "size": None if size is None else repr(float(size)),
                              "merge": MERGE_TOLERANCE, "touch": TOUCH_TOLERANCE}).encode())
    try:
        digest.update(path.read_bytes())
    except OSError:
        pass  # read_mesh names the problem
    return digest.hexdigest()[:32]


def prepare_mesh(path: str | os.PathLike, scale: float = 1.0, size: float | None = None,
                 cache_dir: str | os.PathLike | None = None) -> PreparedMesh:
    """``read_mesh(path, scale, size)``, cached on disk by the file's sha256, the scale and
    the reading's settings (``mesh_<key>.npz`` in the cache folders of ``cache.cache_roots``)."""
    path = Path(path)
    if not path.is_file():
        return read_mesh(path, scale, size)  # its message
    key = _prepared_key(path, scale, size)
    roots = cache_roots(path, cache_dir)
    for root in roots:
        hit = _load_prepared(root / f"mesh_{key}.npz", path)
        if hit is not None:
            return hit
    prepared = read_mesh(path, scale, size)
    root = next((r for r in roots if usable_dir(r)), None)
    if root is not None:
        tmp = create_unique(root, f".mesh_{key}.")
        try:
            with open(tmp, "wb") as out:
                np.savez(out, vertices=np.asarray(prepared.mesh.vertices),
                         faces=np.asarray(prepared.mesh.faces),
                         meta=np.array(json.dumps({"state": prepared.state, "notes": list(prepared.notes),
                                                   "bodies": prepared.bodies,
                                                   "triangles_read": prepared.triangles_read})))
            os.replace(tmp, root / f"mesh_{key}.npz")
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    return prepared


def _load_prepared(file: Path, source: Path) -> PreparedMesh | None:
    try:
        with np.load(file, allow_pickle=False) as data:
            vertices, faces = np.array(data["vertices"], float), np.array(data["faces"], np.int64)
            meta = json.loads(str(data["meta"]))
        mesh = trimesh.Trimesh(vertices, faces, process=False)
        mesh.metadata["file_path"] = str(source)
        return PreparedMesh(mesh, meta["state"], tuple(meta["notes"]), int(meta["bodies"]),
                            int(meta["triangles_read"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None


# ----------------------------------------------------------------------------- mass properties
def mass_properties(mesh: trimesh.Trimesh, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """(p_MCm (3,) [m], I_Cm (3, 3) [kg m²]): the centre of mass in the mesh frame M and the
    rotational inertia about it (axes of M) of the closed ``mesh`` filled with a uniform
    density ``mass`` [kg] / volume. A mesh wound inside out (negative volume) is integrated
    with its winding reversed; an open or empty one is refused."""
    try:
        mass = float(mass)
    except (TypeError, ValueError):
        raise MeshError(f"{_name(mesh)}: the mass {mass!r} is not a number") from None
    if not (math.isfinite(mass) and mass > 0):
        raise MeshError(f"{_name(mesh)}: the mass {mass!r} kg is not a positive finite number")
    if not is_closed(mesh):
        raise MeshError(f"{_name(mesh)}: the mesh is not closed with a consistent winding, so its mass "
                        f"properties are undefined: give them explicitly")
    triangles = np.asarray(mesh.triangles, dtype=float)
    volume = trimesh.triangles.mass_properties(triangles, skip_inertia=True).volume
    if not abs(volume) > 1e-9 * float(np.prod(mesh.extents)):
        raise MeshError(f"{_name(mesh)}: the mesh encloses no volume ({volume:.3g} m³)")
    if volume < 0:
        triangles = triangles[:, ::-1]
    props = trimesh.triangles.mass_properties(triangles, density=mass / abs(volume))
    return np.array(props.center_mass, dtype=float), np.array(props.inertia, dtype=float)


def union_of_pieces(piece_files: list[Path]) -> trimesh.Trimesh:
    """The union of convex pieces (OBJ files) as one closed mesh (manifold3d), for the mass
    properties of a mesh that stays open; MeshError if it cannot be formed."""
    pieces = [trimesh.load(p, force="mesh", process=False) for p in piece_files]
    union = _union(pieces) if len(pieces) > 1 else pieces[0]
    if union is None or not is_closed(union):
        raise MeshError(f"{piece_files[0].parent}: the convex pieces do not form a closed solid")
    return union
