"""Point-cloud objects (#24): charts fitted to clouds of a sphere and a cylinder against their
closed-form curvatures at stated noise, the normals' orientation, the reconstruction, the
whole pipeline against the analytic shape, and refused clouds (exit 2)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from sgi_drake.objects.point_cloud import (
    CURVATURE_NOISE,
    PointCloudError,
    PointCloudSurface,
    estimate_normals,
    read_cloud,
    reconstruct,
    write_cloud,
)
from sgi_drake.resources import diagrams_dir
from sgi_drake.scenario import load_scenario

SPHERE_R = 0.02
CYLINDER_R, CYLINDER_H = 0.03, 0.15


def sphere_cloud(count: int, sigma: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * SPHERE_R + rng.normal(scale=sigma, size=d.shape), d


def cylinder_side_cloud(count: int, sigma: float, seed: int = 0):
    """The cylinder's side only (|z| ≤ 5 cm): the charts tested stay 1 cm from the rims."""
    rng = np.random.default_rng(seed)
    theta, z = rng.uniform(0, 2 * np.pi, count), rng.uniform(-0.05, 0.05, count)
    radial = np.column_stack([np.cos(theta), np.sin(theta), np.zeros(count)])
    points = CYLINDER_R * radial + np.outer(z, [0, 0, 1.0])
    return points + rng.normal(scale=sigma, size=points.shape), radial


def principal_curvatures(chart) -> np.ndarray:
    """The quadric's principal curvatures at (0, 0) [1/m] (slopes ~0 there), ascending."""
    c = chart.coeffs
    return np.linalg.eigvalsh(np.array([[2 * c[3], c[4]], [c[4], 2 * c[5]]]))


def curvature_tolerance(surface: PointCloudSurface, radius: float, kappa: float) -> float:
    """What a fit may miss a principal curvature by [1/m]: five standard deviations of the
    noise's share, CURVATURE_NOISE · σ / (r³ √(π ρ)) (σ the noise, ρ the points per m²,
    r the fit radius), plus 6 % of κ (the quartic terms over the radius a quadric leaves
    out: (r/R)² / 4 ≤ 5 % at r ≤ 0.45 R), plus 1 1/m."""
    noise = CURVATURE_NOISE * surface.noise / (radius**3 * math.sqrt(math.pi * surface.density))
    return 5 * noise + 0.06 * abs(kappa) + 1.0


@pytest.mark.parametrize("sigma", [0.0, 2.5e-4, 5e-4])
def test_sphere_cloud_charts_match_the_sphere(sigma):
    points, outward = sphere_cloud(20_000, sigma)
    surface = PointCloudSurface(points, estimate_normals(points))
    assert surface.noise == pytest.approx(sigma, rel=0.15, abs=2e-6)  # the fit's residual is the noise
    rng = np.random.default_rng(1)
    for _ in range(40):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        chart = surface.local_chart(SPHERE_R * d + rng.uniform(-2e-4, 2e-4) * d)
        p, R = chart.frame(0.0, 0.0)
        assert np.linalg.norm(p - SPHERE_R * d) < 1e-5 + 0.3 * sigma
        assert (
            np.degrees(np.arccos(min(1.0, R[:, 2] @ -d))) < 0.2 + 8e3 * sigma
        )  # inward normal, ° (4° at 0.5 mm)
        kappa = principal_curvatures(chart)
        assert np.all(
            np.abs(kappa - 1 / SPHERE_R) < curvature_tolerance(surface, chart.radius, 1 / SPHERE_R)
        ), kappa


@pytest.mark.parametrize("sigma", [0.0, 5e-4])
def test_cylinder_cloud_charts_match_the_cylinder(sigma):
    points, _ = cylinder_side_cloud(30_000, sigma)
    surface = PointCloudSurface(points, estimate_normals(points))
    rng = np.random.default_rng(2)
    for _ in range(40):
        theta, z = rng.uniform(0, 2 * np.pi), rng.uniform(-0.035, 0.035)
        radial = np.array([np.cos(theta), np.sin(theta), 0.0])
        chart = surface.local_chart(CYLINDER_R * radial + [0, 0, z], e1_hint=np.array([0.0, 0, 1]))
        p, R = chart.frame(0.0, 0.0)
        assert abs(np.hypot(p[0], p[1]) - CYLINDER_R) < 1e-5 + 0.3 * sigma
        assert np.degrees(np.arccos(min(1.0, R[:, 2] @ -radial))) < 0.2 + 8e3 * sigma
        low, high = principal_curvatures(chart)
        assert abs(high - 1 / CYLINDER_R) < curvature_tolerance(surface, chart.radius, 1 / CYLINDER_R)
        assert abs(low) < curvature_tolerance(surface, chart.radius, 0.0)


def test_estimated_normals_point_outwards():
    """All of them at σ = 0.5 mm; at 1 mm (half the point spacing) a few in 10 000 flip."""
    for cloud, flipped, angle in (
        (sphere_cloud(20_000, 5e-4), 0, 6),
        (cylinder_side_cloud(20_000, 5e-4), 0, 6),
        (sphere_cloud(20_000, 1e-3), 5e-4, 12),
    ):
        points, outward = cloud
        normals = estimate_normals(points)
        cos = np.einsum("ij,ij->i", normals, outward)
        assert np.mean(cos <= 0) <= flipped, f"{np.sum(cos <= 0)} of {len(cos)} point inwards"
        assert np.median(np.degrees(np.arccos(np.clip(cos, -1, 1)))) < angle


def test_the_reconstruction_is_the_closed_solid():
    for sigma in (0.0, 5e-4):
        points, _ = sphere_cloud(20_000, sigma)
        solid = reconstruct(points, estimate_normals(points))
        assert solid.is_watertight and solid.volume > 0
        assert solid.volume == pytest.approx(4 / 3 * np.pi * SPHERE_R**3, rel=0.01)
        error = np.abs(np.linalg.norm(solid.vertices, axis=1) - SPHERE_R)
        assert np.sqrt(np.mean(error**2)) < 2e-5 + 0.3 * sigma


def test_a_sparse_patch_is_an_error_not_a_wild_fit():
    points, _ = sphere_cloud(20_000, 0.0)
    keep = points[:, 2] < 0.015  # a hole at the top of the sphere
    surface = PointCloudSurface(points[keep], estimate_normals(points[keep]))
    with pytest.raises(PointCloudError, match=r"only \d+ points within .* too sparse"):
        surface.local_chart(np.array([0.0, 0.0, SPHERE_R]))
    surface.local_chart(np.array([SPHERE_R, 0.0, 0.0]))  # where the cloud is, a chart


def test_cloud_files_round_trip(tmp_path):
    points, normals = sphere_cloud(500, 0.0)
    for suffix in (".ply", ".npy", ".xyz", ".pcd"):
        for given in (normals, None):
            path = write_cloud(tmp_path / f"c{suffix}", points, given)
            read, read_normals, _ = read_cloud(path)
            expected, order = np.unique(points, axis=0, return_index=True)  # read_cloud's order
            assert np.abs(read - expected).max() < 1e-8
            assert (read_normals is None) == (given is None)
            if given is not None:
                assert np.abs(read_normals - normals[order]).max() < 1e-6


@pytest.fixture(scope="module")
def cylinder_pair(tmp_path_factory):
    """The paper's cylinder grasp on the analytic cylinder and on a 20 000-point cloud of it
    (σ = 0.5 mm, normals estimated), at the same contact points."""
    from sgi_drake.objects.analytic import Cylinder
    from sgi_drake.objects.point_cloud import sample_cloud

    folder = tmp_path_factory.mktemp("cloud")
    data = yaml.safe_load((diagrams_dir() / "cylinder.yaml").read_text())
    shape = Cylinder(CYLINDER_R, CYLINDER_H)
    data["contact_points"] = {f: shape.frame(*uv)[0].tolist() for f, uv in data.pop("contacts").items()}
    data["sgi"]["epsilon_contact"] = [0.00012, 0.00012]
    (folder / "analytic.yaml").write_text(yaml.safe_dump(data))
    exact = load_scenario(folder / "analytic.yaml")
    points, _ = sample_cloud(exact.object_model(), 20_000, sigma=5e-4, seed=3)
    write_cloud(folder / "cloud.ply", points)
    data["object"] = {"shape": "point_cloud", "file": "cloud.ply", "mass": 0.2, "friction": 0.8}
    (folder / "cloud.yaml").write_text(yaml.safe_dump(data))
    return exact, load_scenario(folder / "cloud.yaml")


def test_cloud_sensitivities_match_differences_within_the_charts(cylinder_pair):
    """The fitted patches are polynomial charts: dz/dp by the KKT and IK derivatives against
    Richardson-extrapolated central differences of re-solved evaluations in the same charts."""
    from sgi_drake.sensitivities import sensitivity

    s = cylinder_pair[1]
    sens = sensitivity(s)
    problem, p0, q0 = s.problem(), s.initial_parameters, sens.evaluation.q
    scale = np.abs(sens.dz_dp).max()
    for i in range(p0.size):
        e = np.zeros_like(p0)
        e[i] = 1.0
        h = 2e-5 if i >= 13 else 2e-6
        d1 = (problem.evaluate(p0 + h * e, q0).z - problem.evaluate(p0 - h * e, q0).z) / (2 * h)
        d2 = (problem.evaluate(p0 + h / 2 * e, q0).z - problem.evaluate(p0 - h / 2 * e, q0).z) / h
        assert abs(sens.dz_dp[i] - (4 * d2 - d1) / 3) <= 1e-5 * scale, i


def test_sgi_on_the_cloud_ends_near_the_analytic_run_and_on_the_true_surface(cylinder_pair):
    from sgi_drake.sgi import Sgi

    exact, cloud = cylinder_pair
    a, c = (Sgi(s, "corrected", max_iterations=40).run() for s in (exact, cloud))
    assert c.final.z < c.initial.z - 0.5
    assert c.final.z == pytest.approx(a.final.z, rel=0.03)
    p = c.final.p_OC
    side = np.abs(p[:, 2]) < CYLINDER_H / 2 - 1e-3
    assert side.all()
    assert np.abs(np.hypot(p[:, 0], p[:, 1]) - CYLINDER_R).max() < 1e-3  # the target at σ = 0.5 mm
    built = cloud.object_model()
    assert built.mass_source == "reconstructed"
    assert built.mass_properties["inertia"][2] == pytest.approx(0.2 * CYLINDER_R**2 / 2, rel=0.02)


def _write_bad(folder, case: str):
    points, normals = sphere_cloud(2000, 0.0)
    name = "c.xyz"
    if case == "empty":
        (folder / name).write_text("")
    elif case == "nan":
        points[7, 1] = np.nan
        write_cloud(folder / name, points)
    elif case == "one plane":
        points[:, 2] = 0.0
        write_cloud(folder / name, points)
    elif case == "too few points":
        write_cloud(folder / name, points[:50])
    elif case == "not numbers":
        (folder / name).write_text("x y z\n1 2 three\n")
    elif case == "unknown kind":
        name = "c.obj"
        (folder / name).write_text("v 0 0 0\n")
    elif case == "too large":
        write_cloud(folder / name, points * 100)
    return name


@pytest.mark.parametrize(
    "case", ["empty", "nan", "one plane", "too few points", "not numbers", "unknown kind", "too large"]
)
def test_bad_clouds_are_exit_2_naming_the_file(tmp_path, case):
    name = _write_bad(tmp_path, case)
    data = yaml.safe_load((diagrams_dir() / "sphere.yaml").read_text())
    data["contact_points"] = {f: [0.02, 0.0, 0.0] for f in data.pop("contacts")}
    data["object"] = {"shape": "point_cloud", "file": name, "mass": 0.2, "friction": 0.8}
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(data))
    done = subprocess.run(
        [sys.executable, "-m", "sgi_drake.cli", "object", str(tmp_path / "s.yaml")],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert done.returncode == 2, done.stderr
    assert name in done.stderr and "Traceback" not in done.stderr
    expected = {
        "empty": "distinct points",
        "nan": "non-finite",
        "one plane": "one plane",
        "too few points": "at least 200",
        "not numbers": "not a readable",
        "unknown kind": "must be one of",
        "too large": "outside the 1 to 40 cm",
    }[case]
    assert expected in done.stderr, done.stderr


def test_init_finds_a_grasp_on_a_cloud_that_lies_on_the_true_cylinder(tmp_path):
    """`init` on the committed 20 000-point cloud of the cylinder (σ = 0.5 mm, no normals):
    a grasp with every init check passed on the cloud, its contacts within 1 mm of the true
    cylinder's surface."""
    out = tmp_path / "grasp.yaml"
    cloud = diagrams_dir() / "objects" / "cylinder_cloud.yaml"
    command = [sys.executable, "-m", "sgi_drake.cli", "init", str(cloud), "--out", str(out), "--quiet"]
    done = subprocess.run(command, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    grasp = load_scenario(out)
    assert grasp.object.shape == "point_cloud"
    for p in grasp.contact_points.values():
        x, y, z = p
        on_side = abs(abs(z) - CYLINDER_H / 2) > 2e-3
        off = abs(np.hypot(x, y) - CYLINDER_R) if on_side else abs(abs(z) - CYLINDER_H / 2)
        assert off < 1e-3, p
