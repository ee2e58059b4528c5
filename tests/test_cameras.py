"""Simulated depth cameras and SGI planning on what they see (#24): the cloud against the true
cylinder, the noise it carries, the Diagram with cameras, a user-wired recorded cloud, and the
views SGI cannot start on (exit 3) or settings it refuses (exit 2)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from sgi_drake.cameras import CameraSettings, camera_cloud
from sgi_drake.resources import diagrams_dir
from sgi_drake.scenario import load_scenario

R, H = 0.03, 0.15


@pytest.fixture(scope="module")
def cylinder():
    return load_scenario(diagrams_dir() / "cylinder.yaml")


def _radial(points):
    return np.hypot(points[:, 0], points[:, 1])


def test_the_cameras_see_the_cylinder_where_it_is(cylinder):
    obj = cylinder.object_model()
    points, normals = camera_cloud(obj, CameraSettings(count=3, azimuth=0.0))
    side = np.abs(points[:, 2]) < H / 2 - 2e-3
    assert len(points) > 20_000 and side.mean() > 0.7
    # Noise-free, the points are VTK's drawing of the cylinder: facets (≤ 0.5 mm chords), averaged in voxels.
    error = np.abs(_radial(points[side]) - R)
    assert error.max() < 5e-4 and error.mean() < 2.5e-4
    top = points[:, 2] > H / 2 - 1e-4
    assert top.any() and np.abs(points[top, 2] - H / 2).max() < 3e-4  # the cameras, 30° up, see the top
    outward = np.column_stack([points[side, :2] / _radial(points[side])[:, None], np.zeros(side.sum())])
    cos = np.einsum("ij,ij->i", normals[side], outward)
    assert np.all(cos > 0) and np.median(np.degrees(np.arccos(np.clip(cos, -1, 1)))) < 3
    # Three cameras see all the way round; one sees its half.
    azimuths = np.degrees(np.arctan2(points[side, 1], points[side, 0]))
    assert np.histogram(azimuths, bins=36, range=(-180, 180))[0].min() > 50
    one, _ = camera_cloud(obj, CameraSettings(count=1, azimuth=0.0))
    one = one[np.abs(one[:, 2]) < H / 2 - 2e-3]  # its side points (the top is seen whole)
    seen = np.abs(np.degrees(np.arctan2(one[:, 1], one[:, 0])))
    assert seen.max() < 95 and len(one) < len(points) / 2


def test_the_depth_noise_is_in_the_cloud(cylinder):
    points, _ = camera_cloud(cylinder.object_model(), CameraSettings(count=3, noise=1e-3, azimuth=0.0))
    side = np.abs(points[:, 2]) < H / 2 - 5e-3
    rms = np.sqrt(np.mean((_radial(points[side]) - R) ** 2))
    # σ along the rays, partly averaged by the 1 mm voxels (~1.5 points a voxel here).
    assert 0.3e-3 < rms < 1.0e-3, rms


def test_sgi_plans_on_what_three_cameras_see(cylinder, tmp_path):
    from pydrake.geometry import StartMeshcat

    from sgi_drake.systems import simulate

    meshcat = StartMeshcat()
    report = simulate(cylinder, max_iterations=8, cameras=CameraSettings(count=3, noise=5e-4),
                      cloud_folder=tmp_path, meshcat=meshcat, html_path=tmp_path / "recording.html")
    assert meshcat.HasPath("/drake/sgi/cloud")  # the recording shows the cloud
    assert (tmp_path / "recording.html").stat().st_size == report.html_bytes > 0
    c = report.cloud
    assert report.iterations == 8 and c["points"] > 20_000
    assert (tmp_path / c["file"].split("/")[-1]).is_file()
    # The final grasp, re-evaluated on the true cylinder: as good as SGI thought, on its surface.
    assert c["z_true"] == pytest.approx(c["z_cloud"], rel=0.02)
    assert c["z_true"] < 3.0 - 0.05  # lower than the start (z = 3 on the true cylinder)
    assert c["contact_distance"] < 1e-3
    assert max(report.fingertip_errors) < 2e-3


def test_a_recorded_cloud_on_the_point_cloud_port(cylinder, tmp_path):
    """The user's route: add_sgi_hand with the point_cloud input left open, fed a recorded
    cloud (here what three cameras saw, as a Drake PointCloud in W)."""
    from pydrake.common.value import AbstractValue
    from pydrake.perception import BaseField, Fields, PointCloud
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource

    from sgi_drake.systems import add_sgi_hand, set_initial_state

    points, normals = camera_cloud(cylinder.object_model(), CameraSettings(count=3, azimuth=0.0))
    cloud = PointCloud(len(points), Fields(BaseField.kXYZs | BaseField.kNormals))
    cloud.mutable_xyzs()[:] = points.T
    cloud.mutable_normals()[:] = normals.T
    builder = DiagramBuilder()
    sgi_hand = add_sgi_hand(builder, cylinder, max_iterations=3, point_cloud_input=True,
                            cloud_folder=tmp_path)
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(cloud)))
    builder.Connect(source.get_output_port(), sgi_hand.controller.get_point_cloud_input_port())
    simulator = Simulator(builder.Build())
    set_initial_state(sgi_hand, simulator.get_mutable_context())
    simulator.AdvanceTo(0.16)
    controller = sgi_hand.controller
    assert controller.planning_error is None and controller.cloud_points == len(points)
    assert controller.cloud_scenario.object.shape == "point_cloud"
    it = controller.iterate(controller.GetMyContextFromRoot(simulator.get_context()))
    assert len(it.records) == 4 and it.current.z < it.initial.z


def _simulate(*args):
    return subprocess.run([sys.executable, "-m", "sgi_drake.cli", "simulate",
                           str(diagrams_dir() / "cylinder.yaml"), *args], capture_output=True, text=True)


def test_one_camera_cannot_see_the_thumbs_contact_exit_3():
    """One camera facing the grasp sees the thumb's contact on the cylinder edge-on (the thumb
    opposes the fingers): too few points there for a chart, a clear exit 3."""
    done = _simulate("--cameras", "1", "--max-iterations", "2")
    assert done.returncode == 3, done.stderr
    assert "cannot start on the cameras' cloud" in done.stderr and "too sparse" in done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.parametrize("args, message", [(["--cameras", "0"], "--cameras: between 1 and 12"),
                                           (["--noise", "-1"], "--noise: a depth σ"),
                                           (["--cameras", "2", "--noise", "nan"], "--noise")])
def test_bad_camera_settings_are_exit_2(args, message):
    done = _simulate(*args)
    assert done.returncode == 2 and message in done.stderr, done.stderr
