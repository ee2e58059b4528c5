"""A mesh's exact closest point and signed distance (``MeshSurface.closest_facet``,
``signed_distances``, the exact part of ``rough_distances``) against brute force over every
triangle with trimesh's own triangle routine and trimesh's ray-cast containment; and the
charts of coarse meshes (robosuite's milk carton: slivers, 16 cm-long triangles, a faceted
top) against that exact closest point: before, a query 3 cm off the carton could be answered
8.8 m away, and a sliver's zero normal gave NaN."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from sgi_drake.objects.mesh import MAX_EXCESS, ROUGH_EXACT_BELOW, MeshSurface
from sgi_drake.objects.spec import build_object
from sgi_drake.scenario import load_object_file

ROOT = Path(__file__).resolve().parents[1]
ROBOSUITE = ROOT / "tests" / "data" / "robosuite"
OBJECTS = {"milk": ROBOSUITE / "milk.yaml", "bread": ROBOSUITE / "bread.yaml",
           "bottle": ROOT / "diagrams" / "objects" / "bottle.yaml"}


def _surface(name: str) -> MeshSurface:
    spec, _, _ = load_object_file(OBJECTS[name])
    return build_object(spec).surface


def _around(mesh: trimesh.Trimesh, count: int, margin: float, seed: int = 0) -> np.ndarray:
    lo, hi = mesh.bounds
    return np.random.default_rng(seed).uniform(lo - margin, hi + margin, (count, 3))


def _brute_force(mesh: trimesh.Trimesh, p: np.ndarray) -> float:
    """The distance from p to the nearest of all the mesh's triangles (trimesh's routine)."""
    x = trimesh.triangles.closest_point(mesh.triangles, np.repeat(p[None], len(mesh.faces), axis=0))
    return float(np.linalg.norm(x - p, axis=1).min())


@pytest.mark.parametrize("name, count", [("milk", 200), ("bread", 200), ("bottle", 60)])
def test_signed_distances_are_exact(name, count):
    """Brute force agrees to rounding (milk and bread are searched whole; the bottle's 18 240
    triangles through the KD-tree of pieces), and the sign is trimesh's containment."""
    surface = _surface(name)
    mesh = surface.mesh
    P = _around(mesh, count, 0.02)
    d = surface.signed_distances(P)
    exact = np.array([_brute_force(mesh, p) for p in P])
    assert np.abs(np.abs(d) - exact).max() < 1e-12
    clear = exact > 1e-6
    assert np.array_equal(d[clear] < 0, mesh.contains(P[clear]))
    for p, distance in zip(P[:20], d[:20], strict=True):
        face, x, along = surface.closest_facet(p)
        assert face >= 0 and abs(along - abs(distance)) < 1e-12
        assert abs(np.linalg.norm(x - p) - along) < 1e-12


def test_rough_distances_are_exact_near_a_coarse_mesh():
    """Near the surface the search's rough distances are the exact ones; a coarse box's
    tangent planes at its corners (vertex normals averaged over three faces) are off by
    millimetres, which kept finger links "touching" a milk carton they cleared."""
    surface = _surface("milk")
    P = _around(surface.mesh, 300, 0.03, seed=1)
    exact = surface.signed_distances(P)
    rough = surface.rough_distances(P)
    near = rough < ROUGH_EXACT_BELOW
    assert near.sum() > 100
    assert np.abs(rough[near] - exact[near]).max() < 1e-15
    tangent_planes = super(MeshSurface, surface).rough_distances(P)
    assert np.abs(tangent_planes[near] - exact[near]).max() > 1e-3  # what the exact part mends


def test_a_coarse_meshs_charts_answer_near_its_closest_point():
    """On the milk carton a chart's point nearest a query (within 3 cm) is as far from it as
    the mesh's closest point, to MAX_EXCESS, with a unit normal: its slivers (zero-area
    triangles) and the faceted top's steep patches give way to the closest facet's plane."""
    surface = _surface("milk")
    mesh = surface.mesh
    assert (np.linalg.norm(mesh.face_normals, axis=1) == 0).any()  # the slivers are there
    points, faces = trimesh.sample.sample_surface(mesh, 400, seed=2)
    offsets = np.random.default_rng(3).uniform(-0.002, 0.03, (400, 1))
    P = np.vstack([points + offsets * mesh.face_normals[faces], _around(mesh, 400, 0.03, seed=4)])
    exact = np.abs(surface.signed_distances(P))
    P, exact = P[exact < 0.03], exact[exact < 0.03]
    excess = []
    for p, distance in zip(P, exact, strict=True):
        x, n = surface.closest(p)
        assert np.isfinite(x).all() and abs(np.linalg.norm(n) - 1) < 1e-12
        excess.append(abs(np.linalg.norm(x - p) - distance))
    assert max(excess) <= MAX_EXCESS + 1e-12


def test_a_box_edge_is_answered_by_the_face_the_query_is_above():
    """A query beyond an edge of a box has its closest point on that edge; of the two faces
    through it, the chart is the plane of the one the query lies more squarely above."""
    box = MeshSurface(trimesh.creation.box(extents=(0.04, 0.06, 0.02)))
    queries = (([0.023, 0.004, 0.011], [1.0, 0.0, 0.0]), ([0.021, 0.004, 0.013], [0.0, 0.0, 1.0]))
    for p, face_normal in queries:
        x, n = box.closest(np.array(p))
        assert np.allclose(x, [0.02, 0.004, 0.01], atol=1e-15)
        assert np.allclose(n, -np.array(face_normal), atol=1e-15)
