"""Mesh objects through the whole pipeline, against the analytic shape they tessellate."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from conftest import cli

from sgi_drake.objects.mesh import write_obj
from sgi_drake.objects.mesh_shapes import tessellated_cylinder, tessellated_sphere
from sgi_drake.resources import diagrams_dir
from sgi_drake.scenario import load_scenario


@pytest.fixture(scope="module", params=["cylinder", "sphere"])
def pair(request, tmp_path_factory):
    """A paper grasp twice: on the analytic shape (local charts) and on a ≥ 20 000-triangle
    tessellation of it (a mesh file), at the same contact points."""
    from sgi_drake.objects.analytic import Cylinder, Sphere

    name = request.param
    folder = tmp_path_factory.mktemp(name)
    if name == "cylinder":
        mesh, shape, steps = tessellated_cylinder(0.03, 0.15, triangles=20_000), Cylinder(0.03, 0.15), 0.00012
    else:
        mesh, shape, steps = tessellated_sphere(0.02, triangles=20_000), Sphere(0.02), 0.0002
    assert len(mesh.faces) >= 20_000
    write_obj(mesh, folder / "shape.obj")
    data = yaml.safe_load((diagrams_dir() / f"{name}.yaml").read_text())
    data["contact_points"] = {f: shape.frame(*uv)[0].tolist() for f, uv in data.pop("contacts").items()}
    data["sgi"]["epsilon_contact"] = [steps, steps]
    analytic = folder / "analytic.yaml"
    analytic.write_text(yaml.safe_dump(data))
    data["object"] = {"shape": "mesh", "file": "shape.obj", "mass": 0.2, "friction": 0.8}
    meshed = folder / "mesh.yaml"
    meshed.write_text(yaml.safe_dump(data))
    return load_scenario(analytic), load_scenario(meshed)


def test_mesh_gives_the_analytic_gfo(pair):
    from sgi_drake.evaluation import evaluate

    a, m = (evaluate(s) for s in pair)
    assert m.F == pytest.approx(a.F, rel=1e-3)
    assert np.abs(m.p_OC - a.p_OC).max() < 1e-5  # the patches' contact points, within 10 µm
    cos = np.einsum("ij,ij->i", m.R_OC[:, :, 2], a.R_OC[:, :, 2])
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.05


def test_mesh_sensitivities_match_differences_within_the_chart(pair):
    """The fitted patch is a polynomial chart: dz/dp by the KKT and IK derivatives against
    Richardson-extrapolated central differences of re-solved evaluations in the same charts."""
    from sgi_drake.sensitivities import sensitivity

    s = pair[1]
    sens = sensitivity(s)
    problem = s.problem()
    p0 = s.initial_parameters
    q0 = sens.evaluation.q

    def z(p):
        return problem.evaluate(p, q0).z

    scale = np.abs(sens.dz_dp).max()
    for i in range(p0.size):
        e = np.zeros_like(p0)
        e[i] = 1.0
        h = 2e-5 if i >= 13 else 2e-6
        d1 = (z(p0 + h * e) - z(p0 - h * e)) / (2 * h)
        d2 = (z(p0 + h / 2 * e) - z(p0 - h / 2 * e)) / h
        assert abs(sens.dz_dp[i] - (4 * d2 - d1) / 3) <= 1e-5 * scale, i


def test_sgi_on_the_mesh_ends_near_the_analytic_run(pair):
    import trimesh

    from sgi_drake.sgi import Sgi

    runs = [Sgi(s, "corrected", max_iterations=40).run() for s in pair]
    (a, m) = runs
    assert m.final.z < m.initial.z - 0.01
    assert m.final.z == pytest.approx(a.final.z, rel=0.02)
    # The final contacts lie on the mesh (≤ 0.5 mm from its facets).
    vertices, faces = pair[1].object_model().triangles
    _, distance, _ = trimesh.proximity.closest_point(trimesh.Trimesh(vertices, faces), m.final.p_OC)
    assert distance.max() < 5e-4


def _mesh_scenario(folder, obj: dict):
    data = yaml.safe_load((diagrams_dir() / "cylinder.yaml").read_text())
    data["contact_points"] = {f: [0.03, 0.0, 0.0] for f in data.pop("contacts")}
    data["object"] = dict({"shape": "mesh", "mass": 0.2, "friction": 0.8}, **obj)
    path = folder / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("case", ["missing", "not a mesh", "two bodies apart", "flat", "absurd scale",
                                  "com without inertia"])
def test_bad_meshes_are_exit_2_naming_the_file(tmp_path, case):
    import trimesh

    box = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    obj = {"file": "m.obj"}
    if case == "not a mesh":
        (tmp_path / "m.obj").write_text("this is not a mesh\n")
    elif case == "two bodies apart":  # (an open mesh is repaired: tests/test_mesh_reading.py)
        apart = box.copy().apply_translation([0.2, 0, 0])
        write_obj(trimesh.util.concatenate([box, apart]), tmp_path / "m.obj")
    elif case == "flat":
        flat = box.copy()
        flat.vertices[:, 2] = 0.0
        write_obj(flat, tmp_path / "m.obj")
    else:
        write_obj(box, tmp_path / "m.obj")
    if case == "absurd scale":
        obj["scale"] = 1e9
    if case == "com without inertia":
        obj["com"] = [0.0, 0.0, 0.0]
    if case == "missing":
        obj["file"] = "nowhere.obj"
    proc = cli("run", _mesh_scenario(tmp_path, obj), "--out", tmp_path / "o")
    assert proc.returncode == 2, proc.stderr[-800:]
    assert "Traceback" not in proc.stderr
    line = proc.stderr.strip()
    assert "\n" not in line, line
    assert ("m.obj" in line or "nowhere.obj" in line or "object.inertia" in line), line
    assert not (tmp_path / "o").exists()
