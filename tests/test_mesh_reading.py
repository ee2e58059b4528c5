"""Reading meshes as users have them (sgi_drake/objects/mesh_file.py): every object mesh of
robosuite as shipped, seams, soups, holes, bodies, scenes, units, sizes and bad files;
mass properties against trimesh, closed forms and the repaired surfaces' own bounds."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import cli

from sgi_drake.objects import mesh_file
from sgi_drake.objects.mesh_file import MeshError, is_closed, mass_properties, prepare_mesh, read_mesh
from sgi_drake.objects.spec import ObjectSpec, build_object
from sgi_drake.scenario import ScenarioError, load_object_file

DATA = Path(__file__).parent / "data" / "robosuite"
# How each of robosuite's 17 object mesh files reads (see tests/data/robosuite/README.md).
STATES = {
    "bottle.obj": "repaired", "bottle.stl": "repaired", "bread.obj": "merged", "bread.stl": "closed",
    "can.obj": "merged", "can.stl": "merged", "cereal.obj": "merged", "cereal.stl": "closed",
    "cube.obj": "merged", "cylinder.obj": "merged", "handles.obj": "merged", "handles.stl": "merged",
    "lemon.obj": "merged", "lemon.stl": "closed", "milk.obj": "merged", "milk.stl": "closed",
    "sphere8.obj": "repaired",
}


def _trimesh_merged(path: Path) -> trimesh.Trimesh:
    """The same file merged by trimesh alone (its own rounding merge, seams ignored)."""
    loaded = trimesh.load(path, force="mesh", process=False)
    mesh = trimesh.Trimesh(loaded.vertices, loaded.faces, process=False)
    mesh.merge_vertices(merge_tex=True, merge_norm=True, digits_vertex=6)
    f = mesh.faces
    mesh.update_faces((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]))  # collapsed
    return mesh


@pytest.mark.parametrize("name", sorted(STATES))
def test_every_robosuite_mesh_reads_closed_with_trimeshs_mass_properties(name):
    prepared = read_mesh(DATA / name)
    assert prepared.state == STATES[name], prepared.notes
    assert is_closed(prepared.mesh) and prepared.bodies == 1
    com, inertia = mass_properties(prepared.mesh, 0.2)
    if prepared.state != "repaired":
        reference = _trimesh_merged(DATA / name)
        assert reference.is_watertight and reference.is_winding_consistent  # trimesh agrees: closed
        reference.density = 0.2 / reference.volume
        assert np.allclose(com, reference.center_mass, rtol=0, atol=1e-9)
        assert np.allclose(inertia, reference.moment_inertia, rtol=1e-9, atol=1e-15)
    else:  # the repair adds nothing beyond the convex hull and keeps the closed parts' volume
        hull = prepared.mesh.convex_hull.volume
        assert 0 < prepared.mesh.volume <= hull * (1 + 1e-9)


def test_a_textured_obj_and_its_stl_are_the_same_solid():
    for name in ("bread", "cereal", "lemon", "milk", "can", "handles", "bottle"):
        obj, stl = read_mesh(DATA / f"{name}.obj").mesh, read_mesh(DATA / f"{name}.stl").mesh
        assert np.isclose(obj.volume, stl.volume, rtol=1e-6), name
        assert np.allclose(obj.center_mass, stl.center_mass, atol=1e-6), name  # STL: float32


def _box_soup(extents, textured: bool) -> str:
    """An OBJ of a box whose 6 faces each list their own 4 corners (and texture coordinates),
    as exporters write textured meshes: 24 vertices for 8 positions."""
    box = trimesh.creation.box(extents=extents)
    lines, faces = [], []
    for k in range(6):
        tri = box.faces[2 * k: 2 * k + 2]
        corners = list(dict.fromkeys(tri.ravel().tolist()))
        base = len(lines) // (2 if textured else 1)
        for j, c in enumerate(corners):
            lines.append("v {:.17g} {:.17g} {:.17g}".format(*box.vertices[c]))
            if textured:
                lines.append(f"vt {j % 2} {j // 2}")
        index = {c: base + j + 1 for j, c in enumerate(corners)}
        faces += ["f " + " ".join(f"{index[c]}/{index[c]}" if textured else str(index[c]) for c in t)
                  for t in tri.tolist()]
    return "\n".join(lines + faces) + "\n"


def test_seams_are_merged_and_holes_filled_exactly(tmp_path):
    path = tmp_path / "box.obj"
    path.write_text(_box_soup((0.02, 0.03, 0.04), textured=True))
    prepared = read_mesh(path)
    assert prepared.state == "merged" and len(prepared.mesh.vertices) == 8
    assert np.isclose(prepared.mesh.volume, 0.02 * 0.03 * 0.04, rtol=1e-12)
    # A box with one side missing (two triangles), and a cylinder without its top cap.
    box = trimesh.creation.box(extents=(0.02, 0.03, 0.04))
    side = box.face_normals[:, 2] > 0.5  # the two triangles of the top
    trimesh.Trimesh(box.vertices, box.faces[~side], process=False).export(tmp_path / "open_box.ply")
    repaired = read_mesh(tmp_path / "open_box.ply")
    assert repaired.state == "repaired" and "filled 1 holes (4 boundary edges)" in repaired.notes[-1]
    assert np.isclose(repaired.mesh.volume, 0.02 * 0.03 * 0.04, rtol=1e-12)
    assert np.allclose(repaired.mesh.center_mass, 0.0, atol=1e-15)
    cylinder = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=64)
    top = cylinder.triangles_center[:, 2] > 0.05 - 1e-9
    trimesh.Trimesh(cylinder.vertices, cylinder.faces[~top], process=False).export(tmp_path / "cup.ply")
    cup = read_mesh(tmp_path / "cup.ply")
    assert cup.state == "repaired"
    assert np.isclose(cup.mesh.volume, cylinder.volume, rtol=1e-12)  # the fan is the cap it lost
    # Without the repair (load_mesh(require_closed=False)) the mesh stays as it was, open.
    assert read_mesh(tmp_path / "cup.ply", repair=False).state == "open"


def test_faces_inside_the_solid_are_dropped(tmp_path, monkeypatch):
    """Two boxes glued face to face, each with its own copy of the shared face (as a cap is
    modelled on a bottle's neck): the shared face's edges carry four faces. Reading drops the
    four triangles inside the solid; what is left is trimesh's watertight box of both."""
    a = trimesh.creation.box(extents=(0.02, 0.03, 0.04))
    b = a.copy()
    b.apply_translation((0.0, 0.0, 0.04))
    glued = trimesh.Trimesh(np.vstack([a.vertices, b.vertices]), np.vstack([a.faces, b.faces + 8]))
    glued.merge_vertices()
    assert (np.unique(np.sort(glued.edges, axis=1), axis=0, return_counts=True)[1] == 4).sum() == 4
    glued.export(tmp_path / "glued.ply")
    prepared = read_mesh(tmp_path / "glued.ply")
    assert prepared.state == "closed" and "dropped 4 faces inside the solid" in prepared.notes[-1]
    mesh = prepared.mesh
    assert mesh.is_watertight and mesh.is_winding_consistent and len(mesh.faces) == 20
    whole = trimesh.creation.box(extents=(0.02, 0.03, 0.08))
    whole.apply_translation((0.0, 0.0, 0.02))
    assert np.isclose(mesh.volume, whole.volume, rtol=1e-12)
    assert np.allclose(mesh.center_mass, whole.center_mass, atol=1e-15)
    # robosuite's bottle: its cap's disk and the hole filling's fan against it (10 faces).
    bottle = read_mesh(DATA / "bottle.obj")
    assert "dropped 10 faces inside the solid" in bottle.notes[-1]
    assert bottle.mesh.is_watertight and bottle.mesh.is_winding_consistent
    monkeypatch.setattr(mesh_file, "_drop_internal_faces", lambda mesh: (mesh, 0))
    membranes = read_mesh(DATA / "bottle.obj").mesh  # closed, but not a 2-manifold
    assert not membranes.is_watertight and len(membranes.faces) == len(bottle.mesh.faces) + 10
    # Nothing of the solid changes: the two membranes' contributions cancel.
    assert np.isclose(bottle.mesh.volume, membranes.volume, rtol=1e-12)
    assert np.allclose(bottle.mesh.center_mass, membranes.center_mass, rtol=0, atol=1e-15)


def test_a_hole_with_a_wavy_rim_gets_the_watertight_remesh(tmp_path):
    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.03)
    c = ball.triangles_center
    keep = c[:, 2] < 0.012 * np.sin(3 * np.arctan2(c[:, 1], c[:, 0]))  # cut along a wavy rim
    trimesh.Trimesh(ball.vertices, ball.faces[keep], process=False).export(tmp_path / "wavy.obj")
    prepared = read_mesh(tmp_path / "wavy.obj")
    assert prepared.state == "repaired" and "winding number" in prepared.notes[-1]
    assert is_closed(prepared.mesh) and prepared.mesh.is_watertight
    # The solid kept is the ball below the rim: between the ball below its lowest and its
    # highest rim point, less than the ball, and the remesh follows the surface it kept.
    volume = prepared.mesh.volume

    def cap_below(z):  # volume of the ball below height z
        h = 0.03 + z
        return np.pi * h * h * (3 * 0.03 - h) / 3

    assert cap_below(-0.012) < volume < cap_below(0.012)
    kept = ball.vertices[ball.vertices[:, 2] < -0.013]
    distance = np.abs(trimesh.proximity.signed_distance(prepared.mesh, kept))
    assert distance.max() < 0.06 / mesh_file.REMESH_CELLS  # within a grid cell of the true surface


def test_bodies_that_touch_are_joined_and_apart_are_refused(tmp_path):
    a = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    b = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    b.apply_translation([0.02, 0.0, 0.0])  # overlapping by half
    trimesh.util.concatenate([a, b]).export(tmp_path / "overlap.stl")
    joined = read_mesh(tmp_path / "overlap.stl")
    assert joined.bodies == 2 and "boolean union" in joined.notes[-1]
    assert np.isclose(joined.mesh.volume, 0.06 * 0.04 * 0.04, rtol=1e-9)  # not 2 × 0.04³
    b.apply_translation([0.08, 0.0, 0.0])
    trimesh.util.concatenate([a, b]).export(tmp_path / "apart.stl")
    with pytest.raises(MeshError, match=r"2 bodies in 2 groups that do not touch"):
        read_mesh(tmp_path / "apart.stl")


def test_a_glb_scene_is_joined_with_its_transforms(tmp_path):
    scene = trimesh.Scene()
    box = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    scene.add_geometry(box, node_name="a", geom_name="box")
    scene.add_geometry(box, node_name="b", geom_name="box",
                       transform=trimesh.transformations.translation_matrix([0.02, 0.0, 0.0]))
    path = tmp_path / "two.glb"
    path.write_bytes(scene.export(file_type="glb"))
    prepared = read_mesh(path)
    assert np.isclose(prepared.mesh.volume, 2 * 0.02**3, rtol=1e-6)
    assert np.allclose(prepared.mesh.extents, [0.04, 0.02, 0.02], rtol=1e-6)


def test_a_glb_that_instances_one_mesh_too_often_is_refused_before_joining(tmp_path, monkeypatch):
    scene = trimesh.Scene()
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.01)  # 320 triangles
    for k in range(8):
        scene.add_geometry(ball, node_name=f"n{k}", geom_name="ball",
                           transform=trimesh.transformations.translation_matrix([0.005 * k, 0, 0]))
    path = tmp_path / "bomb.glb"
    path.write_bytes(scene.export(file_type="glb"))
    assert path.stat().st_size < 40_000
    monkeypatch.setattr(mesh_file, "MAX_TRIANGLES", 2000)
    with pytest.raises(MeshError, match="the scene places 2560 triangles, more than the limit of 2000"):
        read_mesh(path)


def _object(tmp_path, block: str) -> Path:
    path = tmp_path / "object.yaml"
    path.write_text(f"object: {{shape: mesh, mass: 0.2, friction: 0.8, {block}}}\n")
    return path


def test_units_and_size_set_the_scale(tmp_path):
    cylinder = trimesh.creation.cylinder(radius=30.0, height=150.0, sections=64)  # millimetres
    cylinder.export(tmp_path / "cyl_mm.stl")
    cylinder.apply_scale(1 / 25.4)
    cylinder.export(tmp_path / "cyl_in.stl")
    mm, _, _ = load_object_file(_object(tmp_path, "file: cyl_mm.stl, units: mm"))
    inch, _, _ = load_object_file(_object(tmp_path, "file: cyl_in.stl, units: in"))
    sized, _, _ = load_object_file(_object(tmp_path, "file: cyl_mm.stl, size: 0.15"))
    ref = trimesh.creation.cylinder(radius=0.03, height=0.15, sections=64)
    ref.density = 0.2 / ref.volume
    for spec in (mm, inch, sized):
        built = build_object(spec)
        assert np.allclose(built.inertia, ref.moment_inertia, rtol=1e-6, atol=1e-16)  # STL: float32
        assert built.mass_properties["source"] == "closed"
    for block, fragment in [
        ("file: cyl_mm.stl", "the mesh is 150 m across after scaling"),
        ("file: cyl_mm.stl, units: km", "object.units: must be one of m, cm, mm, in"),
        ("file: cyl_mm.stl, size: 0.15, units: mm", "object.units: give size or units/scale, not both"),
        ("file: cyl_mm.stl, size: 0.005", "object.size: must be between 0.01 and 0.4 m"),
        ("file: cyl_mm.stl, size: [0.1, 0.1, 0.1]", "object.size: a mesh's size is one number"),
        ("file: cyl_mm.stl, units: mm, scale: 0.05", "is 0.75 cm across after scaling"),
    ]:
        with pytest.raises(ScenarioError, match=fragment.replace("+", r"\+").replace("[", r"\[")):
            load_object_file(_object(tmp_path, block))


def test_given_mass_properties_override_and_say_so(tmp_path):
    box = trimesh.creation.box(extents=(0.04, 0.05, 0.06))
    box.export(tmp_path / "box.stl")
    spec, _, _ = load_object_file(_object(tmp_path, "file: box.stl, com: [0.001, 0, 0], "
                                                    "inertia: [1.0e-4, 1.0e-4, 1.0e-4, 0, 0, 0]"))
    props = build_object(spec).mass_properties
    assert props == {"mass": 0.2, "com": [0.001, 0.0, 0.0], "inertia": [1e-4, 1e-4, 1e-4, 0.0, 0.0, 0.0],
                     "source": "given"}
    analytic = build_object(ObjectSpec("cylinder", 0.2, 0.8, radius=0.03, height=0.15)).mass_properties
    assert analytic["source"] == "analytic" and analytic["com"] == [0.0, 0.0, 0.0]
    assert np.isclose(analytic["inertia"][2], 0.2 * 0.03**2 / 2, rtol=1e-15)


def test_prepared_meshes_are_cached_by_content(tmp_path):
    source = tmp_path / "lemon.obj"
    source.write_bytes((DATA / "lemon.obj").read_bytes())
    first = prepare_mesh(source, 1.0, cache_dir=tmp_path / "cache")
    entries = list((tmp_path / "cache").glob("mesh_*.npz"))
    assert len(entries) == 1 and not list((tmp_path / "cache").glob(".*tmp"))
    again = prepare_mesh(source, 1.0, cache_dir=tmp_path / "cache")
    assert np.array_equal(again.mesh.faces, first.mesh.faces) and again.state == first.state
    assert again.notes == first.notes and np.array_equal(again.mesh.vertices, first.mesh.vertices)
    prepare_mesh(source, 1e-2, cache_dir=tmp_path / "cache")  # another scale: another entry
    assert len(list((tmp_path / "cache").glob("mesh_*.npz"))) == 2
    source.write_bytes(source.read_bytes() + b"# edited\n")  # other bytes: another entry
    prepare_mesh(source, 1.0, cache_dir=tmp_path / "cache")
    assert len(list((tmp_path / "cache").glob("mesh_*.npz"))) == 3


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "sgi_drake.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=600)


def test_object_command_describes_a_robosuite_mesh(tmp_path):
    proc = _cli("object", DATA / "bottle.yaml", "--json", "--png", tmp_path / "bottle.png")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    import jsonschema

    from sgi_drake.resources import schemas_dir

    schema = json.loads((schemas_dir() / "object.schema.json").read_text())
    jsonschema.Draft202012Validator(schema).validate(data)
    assert data["reading"]["state"] == "repaired" and data["mass_properties"]["source"] == "repaired"
    assert data["pieces"]["count"] >= 1 and 0 <= data["pieces"]["excess_over_volume"] < 0.2
    assert np.isclose(data["volume_m3"], read_mesh(DATA / "bottle.obj").mesh.volume, rtol=1e-12)
    assert (tmp_path / "bottle.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = _cli("object", DATA / "cube.yaml")
    assert text.returncode == 0 and "read merged" in text.stdout and "mass properties (closed)" in text.stdout
    analytic = _cli("object", Path(__file__).parents[1] / "diagrams" / "cylinder.yaml", "--json")
    assert analytic.returncode == 0, analytic.stderr
    jsonschema.Draft202012Validator(schema).validate(json.loads(analytic.stdout))
    with pytest.raises(jsonschema.ValidationError):  # the schema can fail
        jsonschema.Draft202012Validator(schema).validate({**data, "pieces": {"count": 0}})


@pytest.mark.parametrize("content, fragment", [
    (b"", "no triangles"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\nf 1 3 2\nf 2 3 4\n", "degenerate"),
    (b"v 0 0 0\nv nan 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n", "non-finite"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no triangles"),
])
def test_bad_mesh_files_exit_2_naming_the_file(tmp_path, content, fragment):
    (tmp_path / "bad.obj").write_bytes(content)
    proc = cli("object", _object(tmp_path, "file: bad.obj"))
    assert proc.returncode == 2 and fragment in proc.stderr and "bad.obj" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_missing_mesh_outside_the_tree_and_an_oversized_file_exit_2(tmp_path, monkeypatch):
    proc = _cli("object", _object(tmp_path, "file: ../../nowhere/else.obj"))
    assert proc.returncode == 2 and "no such mesh file" in proc.stderr and "else.obj" in proc.stderr
    monkeypatch.setattr(mesh_file, "MAX_TRIANGLES", 100)
    with pytest.raises(MeshError, match="lemon.obj: .*limit"):
        read_mesh(DATA / "lemon.obj")


def test_the_summary_object_block_reports_the_reading_and_validates():
    import jsonschema

    from sgi_drake.report import _object_summary
    from sgi_drake.resources import schemas_dir

    schema = json.loads((schemas_dir() / "summary.schema.json").read_text())["properties"]["object"]
    spec, _, _ = load_object_file(DATA / "sphere8.yaml")
    block = _object_summary(spec)
    jsonschema.Draft202012Validator(schema).validate(block)
    assert block["reading"]["state"] == "repaired" and block["reading"]["triangles_read"] == 336
    assert block["mass_properties"]["source"] == "repaired" and block["size"] == 0.06
    broken = dict(block, mass_properties=dict(block["mass_properties"], source="guessed"))
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.Draft202012Validator(schema).validate(broken)


def test_the_row_codes_agree_with_numpys_unique_rows():
    rng = np.random.default_rng(3)
    for width, high in ((2, 50), (3, 20), (3, 2_000_000)):  # the last one past the int64 codes
        rows = rng.integers(0, high, size=(5000, width))
        keys, first, inverse, count = mesh_file._unique_rows(rows)
        expected, first_np, inverse_np, count_np = np.unique(rows, axis=0, return_index=True,
                                                             return_inverse=True, return_counts=True)
        assert np.array_equal(keys, expected) and np.array_equal(count, count_np)
        assert np.array_equal(first, first_np)
        assert np.array_equal(inverse, inverse_np.ravel()) and np.array_equal(keys[inverse], rows)
