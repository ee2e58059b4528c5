"""Mesh objects: local charts fitted to fine meshes of a sphere and a cylinder against their
closed forms (point, normal, curvature, AutoDiffXd derivatives), mass properties, refused
inputs, and the cached convex decomposition."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from sgi_drake.objects import mesh as mesh_module
from sgi_drake.objects import mesh_file
from sgi_drake.objects.charts import basis_from_normal, stacked_patches
from sgi_drake.objects.mesh import (
    MAX_TRIANGLES,
    MeshError,
    MeshSurface,
    convex_pieces,
    load_mesh,
    mass_properties,
    write_obj,
)
from sgi_drake.objects.mesh_shapes import tessellated_cylinder, tessellated_sphere

ROOT = Path(__file__).resolve().parents[1]
BOTTLE = ROOT / "models" / "meshes" / "bottle.obj"
SPHERE_R = 0.02
CYLINDER_R, CYLINDER_H = 0.03, 0.15


@pytest.fixture(scope="module")
def sphere():
    mesh = tessellated_sphere(SPHERE_R, triangles=20_000)
    assert len(mesh.faces) >= 20_000
    return MeshSurface(mesh)


@pytest.fixture(scope="module")
def cylinder():
    mesh = tessellated_cylinder(CYLINDER_R, CYLINDER_H, triangles=20_000)
    assert len(mesh.faces) >= 20_000 and mesh.is_watertight
    return MeshSurface(mesh)


def principal_curvatures(chart):
    """(κ, directions in (u, v)) of the height field at (0, 0), inward normal: the shape
    operator I⁻¹ II from the quadric's coefficients (positive = curving towards e3)."""
    c = chart.coeffs
    slope = np.array([c[1], c[2]])
    first = np.eye(2) + np.outer(slope, slope)
    second = np.array([[2 * c[3], c[4]], [c[4], 2 * c[5]]]) / np.sqrt(1 + slope @ slope)
    kappa, vectors = np.linalg.eig(np.linalg.solve(first, second))
    return kappa.real, vectors.real


def test_sphere_charts_match_the_sphere(sphere):
    rng = np.random.default_rng(1)
    for _ in range(50):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        p_O = (SPHERE_R + rng.uniform(-2e-4, 2e-4)) * d  # up to 0.2 mm off the surface
        hint = rng.normal(size=3)
        chart, rms = sphere.fit(p_O, hint)
        p, R = chart.frame(0.0, 0.0)
        assert np.linalg.norm(p - SPHERE_R * d) < 5e-6  # the surface point nearest p_O
        assert abs(np.linalg.norm(p) - SPHERE_R) < 5e-6
        assert np.arccos(min(1.0, R[:, 2] @ -d)) < 1e-3  # inward normal
        assert np.allclose(chart.basis, basis_from_normal(chart.basis[:, 2], hint), atol=1e-12)
        assert np.allclose(chart.origin, p, atol=1e-15) and chart.coeffs[0] == 0
        kappa, _ = principal_curvatures(chart)
        assert np.all(np.abs(kappa * SPHERE_R - 1) < 0.05), kappa
        assert 0 <= rms < 5e-6
        assert 1e-3 < chart.radius < 1e-2
        # Away from the centre the patch stays on the sphere.
        u, v = 0.5 * chart.radius * np.array([np.cos(1.0), np.sin(1.0)])
        assert abs(np.linalg.norm(chart.frame(u, v)[0]) - SPHERE_R) < 5e-6


def test_cylinder_charts_match_the_cylinder(cylinder):
    rng = np.random.default_rng(2)
    axis = np.array([0.0, 0.0, 1.0])
    for _ in range(50):
        theta = rng.uniform(0, 2 * np.pi)
        z = rng.uniform(-CYLINDER_H / 2 + 0.015, CYLINDER_H / 2 - 0.015)  # away from the rims
        radial = np.array([np.cos(theta), np.sin(theta), 0.0])
        surface = CYLINDER_R * radial + z * axis
        chart = cylinder.local_chart(surface + rng.uniform(-2e-4, 2e-4) * radial, e1_hint=axis)
        p, R = chart.frame(0.0, 0.0)
        assert np.linalg.norm(p - surface) < 5e-6
        assert np.arccos(min(1.0, R[:, 2] @ -radial)) < 1e-3
        assert np.linalg.norm(chart.basis[:, 0] - axis) < 1e-3  # e1 follows the hint
        kappa, vectors = principal_curvatures(chart)
        around = np.argmax(kappa)
        assert abs(kappa[around] * CYLINDER_R - 1) < 0.05
        assert abs(kappa[1 - around] * CYLINDER_R) < 0.05  # ~0 along the axis
        along = chart.basis[:, :2] @ vectors[:, 1 - around]
        assert abs(abs(along @ axis) / np.linalg.norm(along) - 1) < 1e-3
    point, normal = cylinder.closest(np.array([0.04, 0.0, 0.01]))  # 1 cm outside
    assert np.allclose(point, [CYLINDER_R, 0.0, 0.01], atol=5e-6)
    assert np.allclose(normal, [-1.0, 0.0, 0.0], atol=1e-3)


def test_chart_derivatives_by_autodiff_match_finite_differences(sphere, cylinder):
    from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

    rng = np.random.default_rng(3)
    charts = [sphere.local_chart(SPHERE_R * np.array([0.6, 0.0, 0.8]), np.array([1.0, 0.0, 0.0])),
              cylinder.local_chart(np.array([0.0, CYLINDER_R, 0.02]), np.array([0.0, 0.0, 1.0]))]
    for chart in charts:
        assert np.any(np.abs(chart.coeffs[3:]) > 1.0)  # curved: the derivatives vary
        for _ in range(5):
            uv = rng.uniform(-0.5, 0.5, size=2) * chart.radius
            ad = InitializeAutoDiff(uv)
            p, R = chart.frame(ad[0, 0], ad[1, 0])
            assert p.dtype == object and R.dtype == object
            values = np.concatenate([ExtractValue(p).ravel(), ExtractValue(R.reshape(-1)).ravel()])
            gradient = np.vstack([ExtractGradient(p), ExtractGradient(R.reshape(-1))])

            def frame_vector(w, chart=chart):
                q, S = chart.frame(w[0], w[1])
                return np.concatenate([q, S.ravel()])

            assert np.allclose(values, frame_vector(uv), atol=1e-15)
            step = 1e-6
            fd = np.column_stack([(frame_vector(uv + step * e) - frame_vector(uv - step * e)) / (2 * step)
                                  for e in np.eye(2)])
            assert np.max(np.abs(gradient - fd)) <= 1e-7


def test_bottle_shoulder_charts_match_the_profile():
    """The generated bottle's shoulder r(z) = R − (R − Rn) S(t), S the quintic smoothstep
    (models/meshes/generate_meshes.py): point, normal and both principal curvatures, across
    the convex-to-concave change."""
    R, Rn, z_s, length = 0.032, 0.013, 0.085, 0.045
    surface = MeshSurface(load_mesh(BOTTLE))
    rng = np.random.default_rng(4)

    def profile(z):
        t = (z - z_s) / length
        s0, s1, s2 = t**3 * (10 - 15 * t + 6 * t**2), 30 * t**2 * (1 - t) ** 2, 60 * t * (1 - t) * (1 - 2 * t)
        return R - (R - Rn) * s0, -(R - Rn) * s1 / length, -(R - Rn) * s2 / length**2

    concave = 0
    for z in rng.uniform(0.092, 0.123, size=20):
        theta = rng.uniform(0, 2 * np.pi)
        radial = np.array([np.cos(theta), np.sin(theta), 0.0])
        r, _, _ = profile(z)
        chart = surface.local_chart(r * radial + [0, 0, z], e1_hint=[0.0, 0.0, 1.0])
        p, frame = chart.frame(0.0, 0.0)
        r_true, slope, second = profile(p[2])
        assert abs(np.hypot(p[0], p[1]) - r_true) / np.sqrt(1 + slope**2) < 5e-6
        normal = -(radial - slope * np.array([0, 0, 1.0])) / np.sqrt(1 + slope**2)
        assert np.arccos(min(1.0, normal @ frame[:, 2])) < 2e-3
        kappa_meridian = -second / (1 + slope**2) ** 1.5  # < 0 where the shoulder is concave
        kappa_parallel = 1 / (r_true * np.sqrt(1 + slope**2))
        kappa, vectors = principal_curvatures(chart)
        directions = chart.basis[:, :2] @ vectors
        along = np.argmax(np.abs(directions[2]) / np.linalg.norm(directions, axis=0))  # the meridian
        assert abs(kappa[along] - kappa_meridian) < 4.0, (kappa, kappa_meridian)  # [1/m]
        assert abs(kappa[1 - along] / kappa_parallel - 1) < 0.02
        concave += kappa_meridian < -5
    assert concave >= 5


def test_charts_fitted_all_at_once_are_those_fitted_one_by_one():
    """``local_charts`` (one KD-tree call for every contact, one for their feet) gives each
    contact the chart ``local_chart`` fits alone, and ``closest_many`` what ``closest`` gives, to
    the bit: on the bottle and on a coarse
    box (whose large facets start some fits off the nearest vertices), points on and off the
    surface, with and without hints."""
    rng = np.random.default_rng(9)
    for mesh in (load_mesh(BOTTLE), trimesh.creation.box((0.06, 0.04, 0.03))):
        surface = MeshSurface(mesh)
        points = mesh.sample(12, seed=3) + rng.normal(scale=0.002, size=(12, 3))
        hints = [rng.normal(size=3) if k % 3 else None for k in range(12)]
        alone = [surface.local_chart(p, hint) for p, hint in zip(points, hints, strict=True)]
        together = surface.local_charts(points, hints)
        for one, chart in zip(together, alone, strict=True):
            for name in ("origin", "basis", "coeffs", "radius"):
                np.testing.assert_array_equal(getattr(one, name), getattr(chart, name))
        # (They come stacked, as the compiled frames take them: the same arrays.)
        for kept, stacked in zip(together.stacked, stacked_patches(tuple(alone)), strict=True):
            np.testing.assert_array_equal(kept, stacked)
        # ``closest_many`` (init's fit asks it for every fingertip and its curvature probes),
        # also from inside and far outside, where the nearest vertices cannot vouch for the
        # closest facet and the pieces' tree is asked for several points at once
        centre = mesh.bounds.mean(axis=0)
        far = centre + (mesh.sample(10, seed=4) - centre) * np.linspace(0.5, 1.6, 10)[:, None]
        for (x, n), p in zip(surface.closest_many(np.vstack([points, far])), np.vstack([points, far]),
                             strict=True):
            x_alone, n_alone = surface.closest(p)
            np.testing.assert_array_equal(x, x_alone)
            np.testing.assert_array_equal(n, n_alone)
        # A point that is not finite among them is refused as ``local_chart`` refuses it.
        bad = points.copy()
        bad[5, 1] = np.nan
        with pytest.raises(ValueError) as alone_error:
            surface.local_chart(bad[5])
        with pytest.raises(ValueError) as many_error:
            surface.local_charts(bad, hints)
        assert str(many_error.value) == str(alone_error.value)
        assert surface.local_charts(np.zeros((0, 3)), []) == ()
    # Near the centre of a fine sphere every facet is about as near: the pieces' tree is asked
    # in rounds of growing size for all the points still open.
    sphere = MeshSurface(trimesh.creation.icosphere(subdivisions=4, radius=0.03))
    points = rng.normal(scale=0.002, size=(6, 3))
    for (x, n), p in zip(sphere.closest_many(points), points, strict=True):
        x_alone, n_alone = sphere.closest(p)
        np.testing.assert_array_equal(x, x_alone)
        np.testing.assert_array_equal(n, n_alone)


def test_coarse_box_gives_flat_charts_ending_at_the_edges():
    box = MeshSurface(trimesh.creation.box(extents=(0.04, 0.06, 0.02)))
    chart = box.local_chart(np.array([0.005, -0.01, 0.0105]))
    p, R = chart.frame(0.0, 0.0)
    assert np.allclose(p, [0.005, -0.01, 0.01], atol=1e-9)
    assert np.allclose(R[:, 2], [0.0, 0.0, -1.0], atol=1e-9)
    assert np.max(np.abs(chart.coeffs)) < 1e-6
    assert chart.radius <= 0.04


def test_a_coarse_meshs_corner_gives_the_closest_facets_plane():
    """robosuite's milk carton (123 vertices): above a corner of its top no quadric can be
    fitted (the nearest facet is seen edge-on and its few vertices' normals average across
    the creases), which was a ValueError ending init's draws; the chart is then the closest
    facet's plane: flat, its origin on the mesh (trimesh's distance), its normal the inward
    normal of a facet through that point."""
    from sgi_drake.objects.spec import build_object
    from sgi_drake.scenario import load_object_file

    spec, _, _ = load_object_file(Path(__file__).parent / "data" / "robosuite" / "milk.yaml")
    surface = build_object(spec).surface
    mesh = surface.mesh
    chart = surface.local_chart(np.array([-0.026824381014200274, -0.0487629047478077, 0.10076100465929186]))
    x, R = chart.frame(0.0, 0.0)
    assert np.max(np.abs(chart.coeffs)) == 0.0 and chart.radius > 0
    assert trimesh.proximity.closest_point(mesh, [x])[1][0] < 1e-9
    triangles = mesh.vertices[mesh.faces]
    through = [f for f in range(len(mesh.faces))
               if np.linalg.norm(trimesh.triangles.closest_point(triangles[f:f + 1], [x])[0] - x) < 1e-9]
    assert any(np.allclose(R[:, 2], -mesh.face_normals[f], atol=1e-12) for f in through), R[:, 2]


def test_mass_properties_of_the_cylinder_match_the_solid_cylinder():
    mesh = tessellated_cylinder(CYLINDER_R, CYLINDER_H, triangles=20_000)
    mass = 0.7
    p_MCm, I_Cm = mass_properties(mesh, mass)
    assert np.linalg.norm(p_MCm) < 1e-3 * CYLINDER_R
    r2, h2 = CYLINDER_R**2, CYLINDER_H**2
    expected = np.diag([mass * (3 * r2 + h2) / 12, mass * (3 * r2 + h2) / 12, mass * r2 / 2])
    assert np.all(np.abs(np.diag(I_Cm) / np.diag(expected) - 1) < 1e-3), np.diag(I_Cm) / np.diag(expected)
    assert np.max(np.abs(I_Cm - np.diag(np.diag(I_Cm)))) < 1e-6 * expected[2, 2]
    # Shifted off the origin: the same inertia about the (shifted) centre of mass.
    shifted = mesh.copy()
    shifted.apply_translation([0.01, -0.02, 0.03])
    p2, I2 = mass_properties(shifted, mass)
    assert np.allclose(p2, p_MCm + [0.01, -0.02, 0.03], atol=1e-12)
    assert np.allclose(I2, I_Cm, rtol=1e-9, atol=1e-15)
    # Wound inside out (negative volume): the same solid.
    inverted = trimesh.Trimesh(mesh.vertices, mesh.faces[:, ::-1], process=False)
    assert inverted.volume < 0
    p3, I3 = mass_properties(inverted, mass)
    assert np.allclose(p3, p_MCm, atol=1e-12) and np.allclose(I3, I_Cm, rtol=1e-9)
    with pytest.raises(MeshError, match="mass"):
        mass_properties(mesh, 0.0)


def test_load_mesh_round_trip_and_scale(tmp_path):
    mesh = tessellated_cylinder(30.0, 150.0, triangles=2_000)  # millimetres
    path = write_obj(mesh, tmp_path / "cylinder_mm.obj")
    loaded = load_mesh(path, scale=1e-3)
    assert loaded.is_watertight and len(loaded.faces) == len(mesh.faces)
    assert np.isclose(loaded.volume, mesh.volume * 1e-9, rtol=1e-9)
    assert np.allclose(loaded.extents, [0.06, 0.06, 0.15], rtol=1e-6)
    inverted = trimesh.Trimesh(mesh.vertices, mesh.faces[:, ::-1], process=False)
    loaded = load_mesh(write_obj(inverted, tmp_path / "inverted.obj"), scale=1e-3)
    assert loaded.volume > 0  # the winding is turned outward on loading
    for ext in ("stl", "ply"):
        mesh.export(tmp_path / f"c.{ext}")
        assert np.isclose(load_mesh(tmp_path / f"c.{ext}", 1e-3).volume, mesh.volume * 1e-9, rtol=1e-6)


def _refused(path, match, **kwargs):
    with pytest.raises(MeshError, match=match) as info:
        load_mesh(path, **kwargs)
    assert str(path) in str(info.value)
    return str(info.value)


def test_bad_mesh_files_are_refused_with_their_name(tmp_path, monkeypatch, capsys):
    _refused(tmp_path / "missing.obj", "no such")
    text = tmp_path / "notes.obj"
    text.write_text("these are my notes\nnot a mesh at all\n")
    _refused(text, "no triangles")
    stl = tmp_path / "notes.stl"
    stl.write_text("solid? no.\n")
    _refused(stl, "no triangles|cannot parse")
    ply = tmp_path / "garbage.ply"
    ply.write_bytes(b"\x00\x01\x02 garbage")
    _refused(ply, "cannot parse")
    unsupported = tmp_path / "mesh.xyz"
    unsupported.write_text("1 2 3\n")
    _refused(unsupported, "unsupported")
    box = trimesh.creation.box(extents=(0.02, 0.03, 0.04))
    open_box = write_obj(trimesh.Trimesh(box.vertices, box.faces[:-1], process=False), tmp_path / "open.obj")
    assert len(load_mesh(open_box, require_closed=False).faces) == 11  # as read: open
    assert len(load_mesh(open_box).faces) == 12  # its one-triangle hole filled
    monkeypatch.setattr(mesh_file, "_fill_holes", lambda vertices, faces: None)
    monkeypatch.setattr(mesh_file, "_winding_remesh", lambda vertices, faces: None)
    message = _refused(open_box, "not closed")  # when the repair cannot close it
    assert "com and inertia" in message
    monkeypatch.undo()
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 0]],
                           [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4], [0, 4, 1], [1, 4, 2]], process=False)
    _refused(write_obj(flat, tmp_path / "flat.obj"), "degenerate|no volume")
    closed = write_obj(box, tmp_path / "box.obj")
    for scale in (0.0, 1e9, float("nan"), float("inf"), -1.0):
        _refused(closed, "scale", scale=scale)
    big = write_obj(tessellated_sphere(0.02, triangles=1_000), tmp_path / "big.obj")
    monkeypatch.setattr(mesh_file, "MAX_TRIANGLES", 500)
    assert "500" in _refused(big, "triangles")
    monkeypatch.setattr(mesh_file, "MAX_TRIANGLES", 100_000)
    assert len(load_mesh(big).faces) == 1280
    assert MAX_TRIANGLES == 200_000
    assert "Traceback" not in capsys.readouterr().err


def _union_volume(piece_paths, bounds, samples=20_000):
    """Monte Carlo volume of the union of convex pieces (inside = all halfspaces)."""
    rng = np.random.default_rng(0)
    lo, hi = bounds
    points = rng.uniform(lo, hi, size=(samples, 3))
    inside = np.zeros(samples, dtype=bool)
    for path in piece_paths:
        equations = ConvexHull(trimesh.load(path, force="mesh").vertices).equations
        for chunk in range(0, samples, 1000):
            block = slice(chunk, chunk + 1000)
            inside[block] |= np.max(points[block] @ equations[:, :3].T + equations[:, 3], axis=1) <= 1e-12
    return inside.mean() * np.prod(hi - lo)


def test_convex_pieces_of_the_bottle_are_cached(tmp_path):
    bottle = load_mesh(BOTTLE)
    assert bottle.volume < 0.95 * bottle.convex_hull.volume  # concave: not its hull
    start = time.perf_counter()
    pieces = convex_pieces(bottle, BOTTLE, cache_dir=tmp_path)
    first = time.perf_counter() - start
    assert len(pieces) >= 2
    assert all(p.is_file() and p.parent.parent == tmp_path for p in pieces)
    assert abs(_union_volume(pieces, bottle.bounds) / bottle.volume - 1) < 0.1
    for path in pieces:  # in the mesh's own frame
        piece = trimesh.load(path, force="mesh")
        assert np.all(piece.bounds[0] >= bottle.bounds[0] - 2e-3)
        assert np.all(piece.bounds[1] <= bottle.bounds[1] + 2e-3)
    start = time.perf_counter()
    again = convex_pieces(bottle, BOTTLE, cache_dir=tmp_path)
    assert again == pieces and time.perf_counter() - start < min(0.5, first / 5)
    assert [p.name for p in tmp_path.iterdir()] == [pieces[0].parent.name]  # no temporary left
    # A different mesh (or parameter) is a different entry.
    other = convex_pieces(bottle, BOTTLE, cache_dir=tmp_path, threshold=0.2)
    assert other[0].parent != pieces[0].parent


def test_convex_mesh_is_one_piece_cached_beside_its_file(tmp_path, monkeypatch):
    ball = tessellated_sphere(0.02, triangles=1_000)
    source = write_obj(ball, tmp_path / "ball.obj")

    def no_coacd(*args, **kwargs):
        raise AssertionError("CoACD called on a convex mesh")

    monkeypatch.setattr("coacd.run_coacd", no_coacd)
    pieces = convex_pieces(ball, source)
    assert len(pieces) == 1 and pieces[0].parent.parent == tmp_path / ".sgi_cache"
    piece = trimesh.load(pieces[0], force="mesh")
    assert np.isclose(piece.volume, ball.volume, rtol=1e-6)
    # The folder beside the file is not writable: the user cache instead.
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    real = mesh_module.usable_dir
    monkeypatch.setattr(mesh_module, "usable_dir", lambda folder: "xdg" in str(folder) and real(folder))
    shifted = ball.copy()
    shifted.apply_translation([0.01, 0.0, 0.0])
    pieces = convex_pieces(shifted, source)
    assert pieces[0].parent.parent == tmp_path / "xdg" / "sgi_drake"
    assert np.allclose(trimesh.load(pieces[0], force="mesh").bounds, shifted.bounds, atol=1e-9)


def test_an_interrupted_decomposition_leaves_no_cache_entry(tmp_path, monkeypatch):
    ball = tessellated_sphere(0.02, triangles=100)
    calls = []

    def failing_write(mesh, path, fmt="%.10g"):
        calls.append(path)
        raise KeyboardInterrupt

    monkeypatch.setattr(mesh_module, "write_obj", failing_write)
    with pytest.raises(KeyboardInterrupt):
        convex_pieces(ball, tmp_path / "ball.obj", cache_dir=tmp_path / "cache")
    assert calls and list((tmp_path / "cache").iterdir()) == []
    monkeypatch.undo()
    pieces = convex_pieces(ball, tmp_path / "ball.obj", cache_dir=tmp_path / "cache")
    assert len(pieces) == 1 and pieces[0].is_file()


def test_a_large_mesh_is_decomposed_as_its_closed_simplification(tmp_path, monkeypatch):
    torus = trimesh.creation.torus(major_radius=0.03, minor_radius=0.01, major_sections=60, minor_sections=24)
    monkeypatch.setattr(mesh_module, "SIMPLIFY_ABOVE", 2000)
    monkeypatch.setattr(mesh_module, "SIMPLIFY_TO", 600)
    assert len(torus.faces) == 2880
    pieces = convex_pieces(torus, tmp_path / "torus.obj", cache_dir=tmp_path)
    manifest = json.loads((pieces[0].parent / "pieces.json").read_text())
    assert manifest["decomposed_triangles"] == 600
    # The pieces still cover the torus: their union's volume is close to its own.
    union = mesh_file.union_of_pieces(pieces)
    assert 0.95 < union.volume / torus.volume < 1.25


def test_a_manifold_meshs_pieces_hug_it(tmp_path):
    """robosuite's milk carton and bottle read manifold: CoACD runs without its manifold
    remesh, and the pieces' union (sampled) covers their volume to 3 % (the carton: 11.3 % with
    the remesh)."""
    milk = load_mesh(ROOT / "tests" / "data" / "robosuite" / "milk.stl")
    assert milk.is_watertight and milk.is_winding_consistent
    pieces = convex_pieces(milk, ROOT / "tests" / "data" / "robosuite" / "milk.stl", cache_dir=tmp_path)
    manifest = json.loads((pieces[0].parent / "pieces.json").read_text())
    assert manifest["parameters"]["preprocess_mode"] == "off"
    around = milk.bounds + np.array([[-0.005], [0.005]])  # pieces may bulge past the mesh's box
    assert abs(_union_volume(pieces, around, 60_000) / milk.volume - 1) < 0.03
    remeshed = convex_pieces(milk, ROOT / "tests" / "data" / "robosuite" / "milk.stl", cache_dir=tmp_path,
                             preprocess_mode="auto")
    assert _union_volume(remeshed, around, 60_000) / milk.volume - 1 > 0.06  # what "off" mends
    # robosuite's bottle reads manifold once the faces inside it are dropped (+9.8 % before).
    bottle = load_mesh(ROOT / "tests" / "data" / "robosuite" / "bottle.obj")
    pieces = convex_pieces(bottle, ROOT / "tests" / "data" / "robosuite" / "bottle.obj", cache_dir=tmp_path)
    around = bottle.bounds + np.array([[-0.005], [0.005]])
    assert abs(_union_volume(pieces, around, 60_000) / bottle.volume - 1) < 0.03
