"""Simulated depth cameras: what a robot sees of the object, as one point cloud in W.

``add_cameras`` adds ``count`` Drake ``RgbdSensor``s (VTK, headless) on a ring around the
object, each turning its depth image into points with ``DepthImageToPointCloud``, and one
``ObjectCloud`` system that keeps the object's pixels (the label image is the segmentation),
adds depth noise, estimates the normals per camera (``PointCloud.EstimateNormals``, turned
towards that camera), joins the cameras' clouds (``Concatenate``), crops them to the object's
bounding sphere and downsamples them on a voxel grid (``VoxelizedDownSample``): its output
port ``point_cloud`` is a ``PointCloud`` in W with normals, the input of an ``SgiController``
built with ``point_cloud_input=True`` (or any system of the user's).

``camera_cloud`` does the same without a hand: the cloud N cameras see of an object alone.

Cameras look at the object's origin from ``distance`` [m], ``elevation`` [rad] above its xy
plane, at azimuths spread evenly over 360° from ``azimuth`` [rad] (one camera: at
``azimuth``; in a Diagram with a grasp, by default the azimuth of the contacts' mean outward
normal, so that one camera sees the side the fingers touch). Depth noise is Gaussian along
each pixel's ray, σ = ``noise`` [m], seeded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

RENDERER = "sgi_vtk"


@dataclass(frozen=True)
class CameraSettings:
    """The cameras' ring and images (lengths m, angles rad)."""

    count: int = 3
    distance: float = 0.35
    elevation: float = math.radians(30.0)
    azimuth: float | None = None  # None: facing the grasp (see ``facing_azimuth``), else 0 alone
    width: int = 640
    height: int = 480
    fov_y: float = math.radians(45.0)
    noise: float = 0.0  # depth σ along the ray [m]
    voxel: float = 1e-3  # the downsampling grid [m]
    seed: int = 0

    def check(self) -> None:
        """ValueError naming the setting that is out of range."""
        if not 1 <= self.count <= 12:
            raise ValueError(f"cameras: between 1 and 12, got {self.count}")
        if not (math.isfinite(self.noise) and 0 <= self.noise <= 0.01):
            raise ValueError(f"noise: a depth σ between 0 and 0.01 m, got {self.noise:g}")
        if not 0.1 <= self.distance <= 3.0:
            raise ValueError(f"distance: between 0.1 and 3 m, got {self.distance:g}")
        if not 1e-4 <= self.voxel <= 0.01:
            raise ValueError(f"voxel: between 0.1 and 10 mm, got {self.voxel:g}")


def facing_azimuth(inward_normals: np.ndarray) -> float:
    """The azimuth [rad] of the mean outward normal of a grasp's contacts (inward normals
    (nc, 3) in O): a camera there sees the contacts' side."""
    outward = -np.asarray(inward_normals, dtype=float).sum(axis=0)
    return float(math.atan2(outward[1], outward[0]))


def camera_poses(settings: CameraSettings) -> list:
    """X_WC of each camera: at ``distance`` from the origin, looking at it along its +z, its
    image's y axis (down) as close to −z_W as the view allows."""
    from pydrake.math import RigidTransform, RotationMatrix

    poses = []
    for k in range(settings.count):
        azimuth = (settings.azimuth or 0.0) + 2 * math.pi * k / settings.count
        c = math.cos(settings.elevation)
        p_WC = settings.distance * np.array([c * math.cos(azimuth), c * math.sin(azimuth),
                                             math.sin(settings.elevation)])
        z = -p_WC / np.linalg.norm(p_WC)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        poses.append(RigidTransform(RotationMatrix(np.column_stack([x, np.cross(z, x), z])), p_WC))
    return poses


def _camera(settings: CameraSettings):
    from pydrake.geometry import ClippingRange, DepthRange, DepthRenderCamera, RenderCameraCore
    from pydrake.math import RigidTransform
    from pydrake.systems.sensors import CameraInfo

    info = CameraInfo(settings.width, settings.height, settings.fov_y)
    near, far = 0.5 * settings.distance, 2.0 * settings.distance
    core = RenderCameraCore(RENDERER, info, ClippingRange(0.5 * near, 1.5 * far), RigidTransform())
    return info, DepthRenderCamera(core, DepthRange(near, far))


def make_object_cloud_class():
    """The ``ObjectCloud`` LeafSystem class, defined on first use (pydrake-free import)."""
    from pydrake.common.value import Value
    from pydrake.perception import BaseField, Concatenate, Fields, PointCloud
    from pydrake.systems.framework import LeafSystem
    from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I

    class ObjectCloud(LeafSystem):
        """Input ports ``depth_k`` and ``label_k`` per camera k (32F depth [m], 16I labels);
        output ``point_cloud``: the object's pixels of every camera, with depth noise, as one
        ``PointCloud`` in W with normals (each camera's turned towards it), cropped to a ball
        of ``radius`` [m] about the origin and downsampled to ``voxel`` [m]."""

        def __init__(self, settings: CameraSettings, poses, object_labels, radius: float):
            super().__init__()
            self._settings = settings
            self._poses = [(np.asarray(X.rotation().matrix()), np.asarray(X.translation())) for X in poses]
            self._labels = np.array(sorted(int(label) for label in object_labels))
            self._radius = float(radius)
            self._depth_ports = [self.DeclareAbstractInputPort(f"depth_{k}", Value(ImageDepth32F()))
                                 for k in range(settings.count)]
            self._label_ports = [self.DeclareAbstractInputPort(f"label_{k}", Value(ImageLabel16I()))
                                 for k in range(settings.count)]
            self._cloud_port = self.DeclareAbstractOutputPort(
                "point_cloud", lambda: Value(PointCloud(0, Fields(BaseField.kXYZs | BaseField.kNormals))),
                self._calc_cloud)
            self._PointCloud, self._Concatenate, self._Fields, self._BaseField = (
                PointCloud, Concatenate, Fields, BaseField)

        def get_point_cloud_output_port(self):
            return self._cloud_port

        def _calc_cloud(self, context, output):
            s = self._settings
            info_f = s.height / (2 * math.tan(s.fov_y / 2))  # the focal length [px]
            rng = np.random.default_rng(s.seed)
            clouds = []
            for k, (R_WC, p_WC) in enumerate(self._poses):
                depth = np.array(self._depth_ports[k].Eval(context).data, dtype=float)[:, :, 0]
                label = np.array(self._label_ports[k].Eval(context).data)[:, :, 0]
                keep = np.isin(label, self._labels) & np.isfinite(depth)
                v, u = np.nonzero(keep)
                z = depth[v, u]
                if s.noise > 0:
                    z = z + rng.normal(scale=s.noise, size=z.shape)
                x = (u - (s.width - 1) / 2) * z / info_f
                y = (v - (s.height - 1) / 2) * z / info_f
                p_C = np.column_stack([x, y, z])
                p_W = p_C @ R_WC.T + p_WC
                p_W = p_W[np.linalg.norm(p_W, axis=1) <= self._radius]
                cloud = self._PointCloud(len(p_W), self._Fields(self._BaseField.kXYZs))
                cloud.mutable_xyzs()[:] = p_W.T
                if len(p_W) >= 3:
                    cloud.EstimateNormals(radius=max(5 * s.voxel, 4e-3), num_closest=30)
                    normals = cloud.mutable_normals()
                    toward = (p_WC[:, None] - p_W.T)
                    flip = np.einsum("ij,ij->j", normals, toward) < 0
                    normals[:, flip] *= -1.0
                clouds.append(cloud)
            joined = self._Concatenate(clouds) if len(clouds) > 1 else clouds[0]
            down = joined.VoxelizedDownSample(s.voxel) if joined.size() else joined
            output.set_value(down)

    return ObjectCloud


def object_labels(plant, scene_graph, body) -> list:
    """The render labels of ``body``'s perception geometry (what its pixels carry)."""
    inspector = scene_graph.model_inspector()
    labels = []
    for geometry in plant.GetVisualGeometriesForBody(body):
        props = inspector.GetPerceptionProperties(geometry)
        if props is not None and props.HasProperty("label", "id"):
            labels.append(int(props.GetProperty("label", "id")))
    return labels


def hide_from_cameras(plant, scene_graph, model_instances) -> None:
    """Take the perception role from the geometry of ``model_instances`` (the hand): the
    cameras then see the object as before the hand reached it."""
    from pydrake.geometry import Role

    source = plant.get_source_id()
    for instance in model_instances:
        for index in plant.GetBodyIndices(instance):
            for geometry in plant.GetVisualGeometriesForBody(plant.get_body(index)):
                scene_graph.RemoveRole(source, geometry, Role.kPerception)


def add_cameras(builder, plant, scene_graph, body, settings: CameraSettings, radius: float):
    """Add the cameras (and a VTK renderer, if the scene graph has none of that name) and the
    ``ObjectCloud`` of ``body``'s pixels to ``builder``; returns the ``ObjectCloud`` (its
    ``point_cloud`` output in W). ``radius`` [m]: the crop ball about the origin."""
    from pydrake.geometry import MakeRenderEngineVtk, RenderEngineVtkParams
    from pydrake.systems.sensors import RgbdSensor

    settings.check()
    if not scene_graph.HasRenderer(RENDERER):
        scene_graph.AddRenderer(RENDERER, MakeRenderEngineVtk(RenderEngineVtkParams()))
    poses = camera_poses(settings)
    labels = object_labels(plant, scene_graph, body)
    cloud = builder.AddSystem(make_object_cloud_class()(settings, poses, labels, radius))
    cloud.set_name("object_cloud")
    _, camera = _camera(settings)
    world = plant.GetBodyFrameIdOrThrow(plant.world_body().index())
    for k, X_WC in enumerate(poses):
        sensor = builder.AddSystem(RgbdSensor(world, X_WC, camera))
        sensor.set_name(f"camera_{k}")
        builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
        builder.Connect(sensor.depth_image_32F_output_port(), cloud.GetInputPort(f"depth_{k}"))
        builder.Connect(sensor.label_image_output_port(), cloud.GetInputPort(f"label_{k}"))
    return cloud


def cloud_arrays(cloud) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, 3), unit normals (n, 3)) of a Drake ``PointCloud``, its non-finite ones dropped."""
    points = np.asarray(cloud.xyzs()).T.copy()
    normals = np.asarray(cloud.normals()).T.copy() if cloud.has_normals() else np.full_like(points, np.nan)
    keep = np.all(np.isfinite(points), axis=1) & np.all(np.isfinite(normals), axis=1)
    normals = normals[keep]
    return points[keep], normals / np.linalg.norm(normals, axis=1, keepdims=True)


def camera_cloud(obj, settings: CameraSettings) -> tuple[np.ndarray, np.ndarray]:
    """(points, outward unit normals) in O [m] that ``settings``' cameras see of the
    ``GraspedObject`` ``obj`` alone (O = W)."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    instance = obj.add_to(plant)
    body = plant.GetBodyByName(obj.name, instance)
    plant.WeldFrames(plant.world_frame(), body.body_frame())
    plant.Finalize()
    cloud = add_cameras(builder, plant, scene_graph, body, settings, radius=1.5 * obj.extent)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    return cloud_arrays(cloud.get_point_cloud_output_port().Eval(cloud.GetMyContextFromRoot(context)))
