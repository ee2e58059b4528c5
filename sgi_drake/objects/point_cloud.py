"""Point-cloud objects: what a depth camera gives, as SGI's local surface knowledge.

A cloud file (PLY, PCD, XYZ/TXT or NPY; normals optional) is read into points in its frame
M [m]. Normals missing from the file are estimated (principal axes of the 64 nearest points)
and oriented consistently by propagating along a minimum spanning tree of the neighbour
graph (Hoppe et al. 1992), the tree's root pointing away from the centroid.

``PointCloudSurface`` gives the contact charts: around a contact it fits the same cubic
height field as ``MeshSurface`` (``mesh._quadric_fit``: weighted least squares on the
points' heights and, weakly, their normals' slopes, Gaussian weights of width radius / 2)
to the points within the fit radius, and keeps its quadric (``charts.HeightFieldChart``).
Noise averages out over the radius: with n points in it, the point's error is ~σ/√n and the
curvature's ~σ/(r²√n) (``fit_radius`` trades that against the shape's detail).

What needs a solid (collisions, the hold check's object, mass properties when ``com`` and
``inertia`` are not given) uses ``reconstruct``: the zero set of the points' signed distance
(``implicit_distance``: the mean of the signed distances to the nearest points' tangent
planes, each weighted by how near the query lies to the point's normal line) on a grid, by
scikit-image's marching cubes. Where a
camera saw no surface (the far side of a partial view), the implicit function keeps the sign
of the nearest seen points, so the solid runs on behind the seen surface to the edge of the
cloud's bounding box (grown by 10 %): the unseen side is assumed to be there, the cautious
choice for collisions (a finger is never planned through unseen space), not a physical one;
give ``com`` and ``inertia`` for such a cloud.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..jit import kernel
from .cache import cache_roots, create_unique, usable_dir
from .charts import FittedCharts, HeightFieldChart
from .height_fields import _dot, _height
from .mesh import _basis, _distances, _project, _quadric_fit
from .mesh_file import MeshError

CLOUD_EXTENSIONS = (".ply", ".pcd", ".xyz", ".txt", ".npy")
MIN_POINTS = 200  # fewer do not describe an object the hand can hold
MAX_POINTS = 5_000_000
NORMAL_NEIGHBOURS = 64
# The fit's minimum support: fewer points within the radius is a clear error, not a wild fit.
MIN_FIT_POINTS = 12
SPARSE = 0.25  # a chart's points, at least this fraction of what the cloud's density gives
FLATNESS = 2e-3  # a cloud thinner than this fraction of its extent is one plane


class PointCloudError(MeshError):
    """A cloud file or cloud that cannot be used; the message names the file and the problem."""


# ----------------------------------------------------------------------------- reading
def _read_pcd(path: Path) -> tuple[np.ndarray, list[str]]:
    """(rows, field names) of a PCD file (DATA ascii or binary; binary_compressed refused)."""
    raw = path.read_bytes()
    header: dict[str, list[str]] = {}
    offset = 0
    while True:
        end = raw.find(b"\n", offset)
        if end < 0:
            raise PointCloudError(f"{path}: the PCD header has no DATA line")
        line = raw[offset:end].decode("ascii", "replace").strip()
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        header[key.upper()] = values
        if key.upper() == "DATA":
            break
    names = header.get("FIELDS", [])
    sizes = [int(s) for s in header.get("SIZE", [])]
    types = header.get("TYPE", [])
    counts = [int(c) for c in header.get("COUNT", ["1"] * len(names))]
    if not names or not (len(names) == len(sizes) == len(types) == len(counts)):
        raise PointCloudError(f"{path}: the PCD header's FIELDS, SIZE, TYPE and COUNT do not match")
    n = int(header.get("POINTS", ["0"])[0])
    mode = header["DATA"][0].lower() if header["DATA"] else ""
    columns = [
        f"{name}{k}" if c > 1 else name for name, c in zip(names, counts, strict=True) for k in range(c)
    ]
    if mode == "ascii":
        text = raw[offset:].decode("ascii", "replace")
        rows = (
            np.loadtxt(text.splitlines(), dtype=float, ndmin=2)
            if text.strip()
            else np.zeros((0, len(columns)))
        )
    elif mode == "binary":
        kinds = {"F": "f", "I": "i", "U": "u"}
        dtype = np.dtype(
            [
                (col, f"<{kinds[t]}{s}")
                for name, s, t, c in zip(names, sizes, types, counts, strict=True)
                for col in ([f"{name}{k}" for k in range(c)] if c > 1 else [name])
            ]
        )
        if len(raw) - offset < n * dtype.itemsize:
            raise PointCloudError(f"{path}: the PCD file ends before its {n} points")
        data = np.frombuffer(raw, dtype=dtype, count=n, offset=offset)
        rows = (
            np.column_stack([data[col].astype(float) for col in columns])
            if n
            else np.zeros((0, len(columns)))
        )
    else:
        raise PointCloudError(f"{path}: PCD DATA {mode or '(none)'} is not read (save it as ascii or binary)")
    return rows, columns


def _read_rows(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """(points (n, 3), normals (n, 3) or None) as the file holds them (file units)."""
    suffix = path.suffix.lower()
    if suffix == ".npy":
        rows = np.load(path, allow_pickle=False)
        if rows.ndim != 2 or rows.shape[1] not in (3, 6):
            raise PointCloudError(
                f"{path}: expected an array of shape (n, 3) or (n, 6) (x y z [nx ny nz]), got {rows.shape}"
            )
        rows = rows.astype(float)
        return rows[:, :3], (rows[:, 3:] if rows.shape[1] == 6 else None)
    if suffix in (".xyz", ".txt"):
        text = path.read_text(encoding="utf-8", errors="replace").replace(",", " ")
        lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
        rows = np.loadtxt(lines, dtype=float, ndmin=2) if lines else np.zeros((0, 3))
        if rows.shape[1] not in (3, 6):
            raise PointCloudError(
                f"{path}: expected 3 or 6 numbers a line (x y z [nx ny nz]), got {rows.shape[1]}"
            )
        return rows[:, :3], (rows[:, 3:] if rows.shape[1] == 6 else None)
    if suffix == ".pcd":
        rows, columns = _read_pcd(path)
        index = {c: k for k, c in enumerate(columns)}
        if not {"x", "y", "z"} <= set(index):
            raise PointCloudError(f"{path}: the PCD file has no x, y, z fields (it has {', '.join(columns)})")
        points = rows[:, [index["x"], index["y"], index["z"]]]
        normal = ["normal_x", "normal_y", "normal_z"]
        return points, (rows[:, [index[c] for c in normal]] if set(normal) <= set(index) else None)
    if suffix == ".ply":
        import trimesh

        loaded = trimesh.load(path, process=False)
        if isinstance(loaded, trimesh.Scene):
            loaded = trimesh.util.concatenate(list(loaded.geometry.values())) if loaded.geometry else None
        if loaded is None or not hasattr(loaded, "vertices"):
            raise PointCloudError(f"{path}: the PLY file holds no points")
        points = np.asarray(loaded.vertices, dtype=float)
        raw = loaded.metadata.get("_ply_raw", {}).get("vertex", {}).get("data")
        normals = None
        if raw is not None and raw.dtype.names and {"nx", "ny", "nz"} <= set(raw.dtype.names):
            normals = np.column_stack([raw[c].astype(float) for c in ("nx", "ny", "nz")]).reshape(-1, 3)
        return points, normals
    raise PointCloudError(
        f"{path}: a point cloud must be one of {', '.join(CLOUD_EXTENSIONS)}, got {suffix or 'no extension'}"
    )


def read_cloud(
    path: str | os.PathLike, scale: float = 1.0, size: float | None = None
) -> tuple[np.ndarray, np.ndarray | None, tuple[str, ...]]:
    """(points (n, 3) [m, frame M], outward unit normals (n, 3) or None, notes): a cloud file
    read, scaled (``scale`` file units → m, or ``size`` the largest extent [m]) and checked.
    Rows whose x, y and z are all NaN (an organised cloud's invalid pixels) are dropped;
    any other non-finite number, a cloud of fewer than ``MIN_POINTS`` distinct points, or
    one that lies on a plane is refused (``PointCloudError``, naming the file)."""
    path = Path(path)
    if not path.is_file():
        raise PointCloudError(f"{path}: no such file")
    try:
        points, normals = _read_rows(path)
    except PointCloudError:
        raise
    except (OSError, ValueError, KeyError, IndexError, TypeError) as err:
        raise PointCloudError(
            f"{path}: not a readable point cloud ({type(err).__name__}: {str(err)[:200]})"
        ) from None
    if len(points) > MAX_POINTS:
        raise PointCloudError(f"{path}: {len(points)} points, more than the {MAX_POINTS} read: downsample it")
    notes = []
    invalid = np.all(np.isnan(points), axis=1)
    if invalid.any():
        notes.append(f"dropped {int(invalid.sum())} rows of NaN (invalid pixels)")
        points = points[~invalid]
        normals = None if normals is None else normals[~invalid]
    bad = ~np.all(np.isfinite(points), axis=1)
    if normals is not None:
        bad |= ~np.all(np.isfinite(normals), axis=1)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise PointCloudError(
            f"{path}: point {row} (of those read) has a non-finite coordinate or normal "
            f"({np.array2string(points[row], precision=4)}); {int(bad.sum())} such points"
        )
    points, first = np.unique(points, axis=0, return_index=True)
    normals = None if normals is None else normals[first]
    if len(points) < MIN_POINTS:
        raise PointCloudError(f"{path}: {len(points)} distinct points; a cloud needs at least {MIN_POINTS}")
    if normals is not None:
        length = np.linalg.norm(normals, axis=1)
        if not np.all(length > 1e-9):
            raise PointCloudError(f"{path}: point {int(np.argmin(length))} has a zero normal")
        normals = normals / length[:, None]
    extent = float(np.ptp(points, axis=0).max())
    if size is not None:
        scale = float(size) / extent
    points = points * float(scale)
    centred = points - points.mean(axis=0)
    thickness = np.linalg.svd(centred, compute_uv=False)[-1] / math.sqrt(len(points))
    if thickness <= FLATNESS * extent * scale:
        raise PointCloudError(
            f"{path}: the points lie on one plane (RMS {thickness * 1e3:.3g} mm off it over "
            f"{extent * scale * 100:.3g} cm): a cloud must show a solid's curved or "
            "folded surface"
        )
    return points, normals, tuple(notes)


# ----------------------------------------------------------------------------- normals
def point_spacing(points: np.ndarray, tree: cKDTree) -> float:
    """The median distance [m] from a point to its nearest neighbour (over ~2000 of them)."""
    return float(np.median(tree.query(points[:: max(1, len(points) // 2000)], k=2)[0][:, 1]))


def estimate_normals(
    points: np.ndarray, tree: cKDTree | None = None, k: int = NORMAL_NEIGHBOURS
) -> np.ndarray:
    """Outward unit normals (n, 3): the least principal axis of each point's k nearest
    points, oriented consistently along a minimum spanning tree of the k-neighbour graph
    (edge cost 1 − ``|n_i·n_j|``), its root (the point farthest from the centroid) outward."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree

    points = np.asarray(points, dtype=float)
    tree = tree if tree is not None else cKDTree(points)
    _, idx = tree.query(points, k=min(k, len(points)))
    near = points[idx] - points[idx].mean(axis=1, keepdims=True)
    _, vectors = np.linalg.eigh(np.einsum("nki,nkj->nij", near, near))
    normals = vectors[:, :, 0]
    rows = np.repeat(np.arange(len(points)), idx.shape[1] - 1)
    cols = idx[:, 1:].ravel()
    cost = 1.0 + 1e-6 - np.abs(np.einsum("ij,ij->i", normals[rows], normals[cols]))
    graph = coo_matrix((cost, (rows, cols)), shape=(len(points),) * 2).tocsr()
    graph = graph.maximum(graph.T)
    tree_graph = minimum_spanning_tree(graph)
    tree_graph = tree_graph + tree_graph.T
    _, labels = connected_components(tree_graph, directed=False)
    centroid = points.mean(axis=0)
    for label in np.unique(labels):
        members = np.flatnonzero(labels == label)
        root = members[np.argmax(np.linalg.norm(points[members] - centroid, axis=1))]
        if normals[root] @ (points[root] - centroid) < 0:
            normals[root] = -normals[root]
        order, parent = breadth_first_order(tree_graph, root, directed=False)
        for node in order[1:]:
            if normals[node] @ normals[parent[node]] < 0:
                normals[node] = -normals[node]
    # Noise can flip a few along the tree: each takes its neighbours' majority (twice).
    for _ in range(2):
        votes = np.sign(np.einsum("nj,nkj->nk", normals, normals[idx[:, 1:]])).sum(axis=1)
        normals[votes < 0] *= -1.0
    return normals


def noise_level(
    points: np.ndarray, tree: cKDTree | None = None, k: int = NORMAL_NEIGHBOURS, samples: int = 1000
) -> float:
    """The cloud's noise [m]: the median RMS distance of a point's k nearest points from
    their least-squares plane, over ``samples`` points (an upper bound: it holds the
    surface's own curvature over the patch too)."""
    points = np.asarray(points, dtype=float)
    tree = tree if tree is not None else cKDTree(points)
    sample = points[:: max(1, len(points) // samples)]
    _, idx = tree.query(sample, k=min(k, len(points)))
    near = points[idx] - points[idx].mean(axis=1, keepdims=True)
    smallest = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", near, near))[:, 0]
    return float(np.median(np.sqrt(np.maximum(smallest, 0.0) / idx.shape[1])))


# ----------------------------------------------------------------------------- local charts
@kernel
def _cloud_chart(p, hint, has_hint, idx, P, N, k_min, r_min, r_fixed, cos_feature, slope_weight, n_fits):
    """The fit behind PointCloudSurface.fit: (origin, basis, coeffs, radius, rms, used); used
    < 0 when too few points lie within the radius (the caller refuses it)."""
    count = idx.size
    # Start at the Gaussian-weighted mean of the nearest points, with their mean normal.
    origin = np.zeros(3)
    n = np.zeros(3)
    d0 = 0.0
    for m in range(3):
        d0 += (P[idx[min(k_min, count) - 1], m] - p[m]) ** 2
    width = max(np.sqrt(d0), 1e-12)
    total = 0.0
    for j in range(min(k_min, count)):
        i = idx[j]
        d = 0.0
        for m in range(3):
            d += (P[i, m] - p[m]) ** 2
        w = np.exp(-2.0 * d / (width * width))
        total += w
        for m in range(3):
            origin[m] += w * P[i, m]
            n[m] -= w * N[i, m]
    origin /= total
    n = n / np.sqrt(_dot(n, n))
    fallback = np.zeros((4, 3))
    B = np.eye(3)
    coeffs = np.zeros(6)
    rms = 0.0
    used = 0
    radius = r_fixed
    for it in range(n_fits):
        d_o = _distances(P, idx, count, origin)
        order = np.argsort(d_o)
        if r_fixed <= 0:
            radius = max(r_min, d_o[order[min(k_min, count) - 1]])
        n_sel = 0
        while n_sel < count and d_o[order[n_sel]] <= radius:
            n_sel += 1
        sel = idx[order[:n_sel]]
        B = _basis(n, hint, has_hint)
        coeffs, rms, used, rejected, ok = _quadric_fit(
            origin, B, sel, P, N, radius, cos_feature, fallback, slope_weight
        )
        if not ok or used < MIN_FIT_POINTS:
            return origin, B, coeffs, radius, rms, -max(used, 1)
        q = B.T @ (p - origin)
        u, v = _project(coeffs, q, radius)
        h, hu, hv = _height(coeffs, u, v)
        if it < n_fits - 1:  # re-centre on the patch point nearest p, with its normal
            origin = origin + u * B[:, 0] + v * B[:, 1] + h * B[:, 2]
            n = -hu * B[:, 0] - hv * B[:, 1] + B[:, 2]
            n = n / np.sqrt(_dot(n, n))
    origin = origin + coeffs[0] * B[:, 2]  # the origin on the patch: h(0, 0) = 0
    coeffs[0] = 0.0
    return origin, B, coeffs, radius, rms, used


# The fit radius for a noisy cloud: a quadric fitted over radius r to n = πr²ρ points of
# noise σ has a curvature error of ~CURVATURE_NOISE · σ / (r³ √(πρ)) [1/m] (measured on
# spheres: 10.6); the radius is chosen to bring that to CURVATURE_TOLERANCE.
CURVATURE_NOISE = 10.6
CURVATURE_TOLERANCE = 2.0  # [1/m]: 4 % of a 2 cm sphere's curvature
MAX_FIT_RADIUS = 0.015  # [m], and at most a quarter of the cloud's largest extent


class PointCloudSurface(FittedCharts):
    """Local charts of a point cloud given in the object frame O [m], with outward unit
    normals: ``fit(p_O)`` fits a quadric height field (``HeightFieldChart``) to the points
    within the fit radius of the surface point nearest p_O. The radius is ``fit_radius``
    [m] if given; else, for a noisy cloud, the radius that brings the curvature's error to
    ``CURVATURE_TOLERANCE`` given the cloud's noise (``noise``: the median residual of fits
    at 200 of its points) and density (at most
    ``MAX_FIT_RADIUS``), and for a clean one max(``r_min``, the ``k_min``-th nearest point's
    distance). The fit is re-centred on the patch point nearest p_O, with the patch's normal
    there as e3, three times, so that ``frame(0, 0)`` is the contact point and its inward
    normal. Points whose normal turns more than ``feature_angle`` from the patch's (across a
    crease, or the far side of a thin part) are left out. Fewer than ``MIN_FIT_POINTS``
    points in the radius is a ``PointCloudError`` (the cloud is too sparse there), not a
    fit of a few points."""

    def __init__(
        self,
        points_O: np.ndarray,
        normals_O: np.ndarray,
        *,
        k_min: int = 60,
        k_max: int = 400,
        r_min: float = 3e-3,
        fit_radius: float | None = None,
        normal_weight: float = 0.01,
        feature_angle: float = math.radians(50.0),
        name: str = "the cloud",
    ):
        self.points = np.ascontiguousarray(points_O, dtype=float)
        self.normals = np.ascontiguousarray(normals_O, dtype=float)  # outward
        self.vertices = self.points  # what MeshSurface's users read
        self.tree = cKDTree(self.points)
        self.k_min = int(min(k_min, len(self.points)))
        self.k_max = int(min(max(k_max, k_min), len(self.points)))
        self.r_min = float(r_min)
        self.slope_weight = float(normal_weight)
        self.cos_feature = float(math.cos(feature_angle))
        self.fits = 3
        self.name = name
        sample = self.points[:: max(1, len(self.points) // 1000)]
        distance, _ = self.tree.query(sample, k=self.k_min)
        self.spacing = float(np.median(distance[:, 1]))  # median nearest-neighbour distance [m]
        self.density = float(np.median(self.k_min / (np.pi * distance[:, -1] ** 2)))  # points / m²
        self.fit_radius = 0.0  # the noise is measured by fits at the k_min-point radius
        self.noise = self._fit_noise(sample[:: max(1, len(sample) // 200)])
        k_radius = max(self.r_min, float(np.median(distance[:, -1])))
        if fit_radius is None:
            extent = float(np.ptp(self.points, axis=0).max())
            r = (
                CURVATURE_NOISE * self.noise / (CURVATURE_TOLERANCE * math.sqrt(math.pi * self.density))
            ) ** (1 / 3)
            r = min(r, MAX_FIT_RADIUS, 0.25 * extent)
            fit_radius = r if r > k_radius else None
        self.fit_radius = 0.0 if fit_radius is None else float(fit_radius)
        # The charts' radius [m]: fit_radius, or (0) the k_min-point radius, its median over the cloud.
        self.radius = self.fit_radius or k_radius

    def _fit_noise(self, points: np.ndarray) -> float:
        """The cloud's noise [m]: the median RMS height residual of the charts fitted at
        ``points`` with the k_min-point radius (the quadric takes up the curvature)."""
        residuals = []
        for p in points:
            try:
                residuals.append(self.fit(p)[1])
            except PointCloudError:
                continue
        return float(np.median(residuals)) if residuals else 0.0

    def fit(self, p_O: np.ndarray, e1_hint: np.ndarray | None = None) -> tuple[HeightFieldChart, float]:
        """(chart, rms): the local chart around the surface point nearest ``p_O`` [m, frame
        O] and the fit's weighted RMS height residual [m] at the points (≈ the noise)."""
        p, hint, has_hint = self._query(p_O, e1_hint)
        if self.fit_radius > 0:  # the points around the cloud point nearest p (p may be off the surface)
            _, nearest = self.tree.query(p)
            foot = self.points[nearest]
            idx = np.array(self.tree.query_ball_point(foot, 1.25 * self.fit_radius), dtype=np.int64)
            idx = idx[np.argsort(np.linalg.norm(self.points[idx] - p, axis=1))]
        else:
            idx = np.atleast_1d(self.tree.query(p, k=self.k_max)[1]).astype(np.int64)
        origin, basis, coeffs, radius, rms, used = _cloud_chart(
            p,
            hint,
            has_hint,
            idx,
            self.points,
            self.normals,
            self.k_min,
            self.r_min,
            self.fit_radius,
            self.cos_feature,
            self.slope_weight,
            self.fits,
        )
        expected = self.density * math.pi * radius * radius
        if used < max(MIN_FIT_POINTS, SPARSE * expected):
            raise PointCloudError(
                f"{self.name}: only {abs(used)} points within {radius * 1e3:.3g} mm of the contact "
                f"near {np.array2string(p, precision=4)} m, where the cloud's density gives "
                f"~{expected:.0f} (a chart needs {MIN_FIT_POINTS} and {SPARSE:.0%} of that): the cloud "
                "is too sparse there or does not cover the surface"
            )
        return HeightFieldChart(origin, basis, coeffs, float(radius)), float(rms)


# ----------------------------------------------------------------------------- the solid
RECONSTRUCTION_CELLS = 64  # grid cells along the largest extent
_RECONSTRUCTION_FORMAT = 4


def implicit_distance(
    points: np.ndarray,
    normals: np.ndarray,
    queries: np.ndarray,
    width: float,
    tree: cKDTree | None = None,
    k: int = 8,
) -> np.ndarray:
    """The points' signed distance (> 0 outside) at ``queries`` [m]: the mean of the signed
    distances to the k nearest points' tangent planes, each weighted by how near the query
    lies to that point's normal line (a Gaussian of width ``width`` [m] in the tangential
    offset, relative to the smallest one): near an edge the face the query is over decides,
    not the other face's planes extended past the edge."""
    tree = tree if tree is not None else cKDTree(points)
    _, idx = tree.query(queries, k=k, workers=-1)
    offset = queries[:, None, :] - points[idx]
    planes = np.einsum("qkj,qkj->qk", offset, normals[idx])
    tangential = np.einsum("qkj,qkj->qk", offset, offset) - planes**2
    w = np.exp(-(tangential - tangential.min(axis=1, keepdims=True)) / (width * width))
    return np.einsum("qk,qk->q", w, planes) / w.sum(axis=1)


def reconstruct(
    points: np.ndarray,
    normals: np.ndarray,
    cells: int = RECONSTRUCTION_CELLS,
    width: float | None = None,
    k: int = 32,
):
    """A closed triangle mesh (trimesh) of the solid the cloud bounds, in the cloud's frame
    [m]: the zero set of ``implicit_distance`` (its k nearest points, Gaussian width
    ``width``, default twice the median point spacing) on a grid of ``cells`` cells along the
    largest extent (the bounding box grown by 10 %, its border outside), by marching cubes;
    the largest closed piece is kept. Grid points farther than three widths from the cloud
    take the nearest point's tangent-plane distance (only their sign matters there)."""
    import trimesh
    from skimage.measure import marching_cubes

    points = np.asarray(points, dtype=float)
    tree = cKDTree(points)
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = 0.1 * (hi - lo).max()
    lo, hi = lo - pad, hi + pad
    step = float((hi - lo).max() / cells)
    shape = np.ceil((hi - lo) / step).astype(int) + 1
    axes = [lo[j] + step * np.arange(shape[j]) for j in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if width is None:
        width = 2.0 * point_spacing(points, tree)
    width = max(width, step)
    # Denoised: each point moved onto the plane of its neighbours' weighted centroid.
    _, idx = tree.query(points, k=min(k, len(points)), workers=-1)
    d2 = np.sum((points[idx] - points[:, None, :]) ** 2, axis=-1)
    w = np.exp(-d2 / (width * width))
    centroid = np.einsum("nk,nkj->nj", w, points[idx]) / w.sum(axis=1, keepdims=True)
    points = points - np.einsum("nj,nj->n", points - centroid, normals)[:, None] * normals
    tree = cKDTree(points)
    distance, nearest = tree.query(grid, workers=-1)
    values = np.einsum("ij,ij->i", grid - points[nearest], normals[nearest])
    near = distance < 3.0 * width
    values[near] = implicit_distance(points, normals, grid[near], width, tree=tree, k=min(k, len(points)))
    values = values.reshape(shape)
    values[[0, -1], :, :] = values[:, [0, -1], :] = values[:, :, [0, -1]] = step  # the border is outside
    vertices, faces, _, _ = marching_cubes(values, level=0.0, spacing=(step,) * 3)
    mesh = trimesh.Trimesh(vertices + lo, faces[:, ::-1], process=True)
    pieces = mesh.split(only_watertight=True)
    if not len(pieces):
        raise PointCloudError("the cloud's reconstruction has no closed surface")
    solid = max(pieces, key=lambda m: abs(m.volume))
    if solid.volume < 0:
        solid.invert()
    return solid


def pieces_standoff(surface: PointCloudSurface, pieces_O: list[np.ndarray], samples: int = 400) -> float:
    """How far [m] the convex collision pieces (their vertices in O) stand outside the
    cloud's fitted surface: the largest depth inside the pieces of the chart points fitted at
    ``samples`` cloud points spread over the cloud (0 where a point is outside every piece)."""
    from scipy.spatial import ConvexHull

    planes = [ConvexHull(v).equations for v in pieces_O]  # n·x + b ≤ 0 inside
    depths = []
    for p in surface.points[:: max(1, len(surface.points) // samples)]:
        try:
            x, _ = surface.closest(p)
        except PointCloudError:
            continue
        depths.append(max(0.0, max(float(-(P[:, :3] @ x + P[:, 3]).max()) for P in planes)))
    return float(max(depths, default=0.0))


def prepare_cloud(
    path: str | os.PathLike,
    scale: float = 1.0,
    size: float | None = None,
    cache_dir: str | os.PathLike | None = None,
    check=None,
) -> dict:
    """``read_cloud`` with normals (given or estimated) and its reconstruction, cached on disk
    by the file's sha256, the scale and the settings (``cloud_<key>.npz`` in the cache
    folders of ``cache.cache_roots``): {points, normals, normals_source ("file" or
    "estimated"), vertices, faces (the reconstruction, frame M), notes}. ``check(points)``,
    if given, is called on the points read, before any work on them (it raises to refuse)."""

    path = Path(path)
    if not path.is_file():
        raise PointCloudError(f"{path}: no such file")
    digest = hashlib.sha256()
    digest.update(
        json.dumps(
            {
                "format": _RECONSTRUCTION_FORMAT,
                "scale": repr(float(scale)),
                "size": None if size is None else repr(float(size)),
                "cells": RECONSTRUCTION_CELLS,
                "k": NORMAL_NEIGHBOURS,
            }
        ).encode()
    )
    digest.update(path.read_bytes())
    key = digest.hexdigest()[:32]
    roots = cache_roots(path, cache_dir)
    for root in roots:
        try:
            with np.load(root / f"cloud_{key}.npz", allow_pickle=False) as data:
                out = {k: np.array(data[k]) for k in ("points", "normals", "vertices", "faces")}
                meta = json.loads(str(data["meta"]))
            return {**out, **meta, "notes": tuple(meta["notes"])}
        except (OSError, ValueError, KeyError, TypeError):
            continue
    points, normals, notes = read_cloud(path, scale, size)
    if check is not None:
        check(points)
    tree = cKDTree(points)
    source = "file"
    if normals is None:
        normals, source = estimate_normals(points, tree), "estimated"
    # The distance's width: twice the point spacing, or three times the noise (a smooth solid
    # whose convex pieces stay few and close to the points).
    width = max(2.0 * point_spacing(points, tree), 3.0 * noise_level(points, tree))
    solid = reconstruct(points, normals, width=width)
    out = {
        "points": points,
        "normals": normals,
        "vertices": np.asarray(solid.vertices),
        "faces": np.asarray(solid.faces, dtype=np.int64),
    }
    meta = {"normals_source": source, "notes": list(notes)}
    root = next((r for r in roots if usable_dir(r)), None)
    if root is not None:
        tmp = create_unique(root, f".cloud_{key}.")
        try:
            with open(tmp, "wb") as f:
                np.savez(f, **out, meta=np.array(json.dumps(meta)))
            os.replace(tmp, root / f"cloud_{key}.npz")
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    return {**out, **meta, "notes": tuple(notes)}


# ----------------------------------------------------------------------------- making clouds
def sample_cloud(obj, count: int, sigma: float = 0.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(points (count, 3), outward unit normals) in O [m]: ``count`` points drawn uniformly
    by area on the surface of a ``GraspedObject`` (its drawing mesh's triangles, each point
    then moved onto the exact surface by ``obj.surface.closest``), plus isotropic Gaussian
    noise of ``sigma`` [m] per coordinate; the normals are the exact surface's, noise-free."""
    import trimesh

    rng = np.random.default_rng(seed)
    vertices, faces = obj.drawing_mesh(max_faces=10**9)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    area = mesh.area_faces / mesh.area_faces.sum()
    face = rng.choice(len(faces), size=count, p=area)
    a, b = rng.random((2, count))
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    T = mesh.triangles[face]
    points = T[:, 0] + a[:, None] * (T[:, 1] - T[:, 0]) + b[:, None] * (T[:, 2] - T[:, 0])
    normals = np.empty_like(points)
    if obj.spec.shape != "mesh":  # a tessellation of an analytic shape: onto the shape
        for k, p in enumerate(points):
            points[k], inward = obj.surface.closest(p)
            normals[k] = -inward
    else:
        normals[:] = mesh.face_normals[face]
    return points + rng.normal(scale=sigma, size=points.shape) if sigma > 0 else points, normals


def write_cloud(path: str | os.PathLike, points: np.ndarray, normals: np.ndarray | None = None) -> Path:
    """Write a cloud (points [m], optional normals) as a binary PLY (float32), an NPY
    ((n, 3) or (n, 6) float64), or an ASCII XYZ or PCD file, by ``path``'s suffix,
    atomically (a temporary file beside it, then renamed over it)."""
    path = Path(path)
    points = np.asarray(points, dtype=float)
    rows = points if normals is None else np.hstack([points, np.asarray(normals, dtype=float)])
    suffix = path.suffix.lower()
    tmp = create_unique(path.parent, f".{path.name}.")
    try:
        with open(tmp, "wb") as out:
            if suffix == ".npy":
                np.save(out, rows)
            elif suffix == ".xyz":
                np.savetxt(out, rows, fmt="%.9g")
            elif suffix == ".pcd":
                fields = "x y z" + ("" if normals is None else " normal_x normal_y normal_z")
                k = rows.shape[1]
                out.write(
                    (
                        f"# .PCD v0.7\nVERSION 0.7\nFIELDS {fields}\nSIZE {' '.join(['4'] * k)}\n"
                        f"TYPE {' '.join(['F'] * k)}\nCOUNT {' '.join(['1'] * k)}\nWIDTH {len(rows)}\n"
                        f"HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(rows)}\nDATA ascii\n"
                    ).encode()
                )
                np.savetxt(out, rows, fmt="%.9g")
            elif suffix == ".ply":
                names = ["x", "y", "z"] + ([] if normals is None else ["nx", "ny", "nz"])
                header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(rows)}"]
                header += [f"property float {n}" for n in names] + ["end_header"]
                out.write(("\n".join(header) + "\n").encode())
                out.write(rows.astype("<f4").tobytes())
            else:
                raise PointCloudError(f"{path}: write a cloud as .ply, .npy, .xyz or .pcd")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
