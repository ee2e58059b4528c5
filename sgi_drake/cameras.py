"""Simulated depth cameras: what a robot sees of the object, as one point cloud in W.

``add_cameras`` adds ``count`` Drake ``RgbdSensor``s (VTK, headless) on a ring around the
object; per camera an ``ObjectDepth`` system keeps the object's pixels of its depth image
(the label image is the segmentation) and adds depth noise, and a ``DepthImageToPointCloud``
turns them into points in W; one ``ObjectCloud`` system estimates the normals per camera
(``PointCloud.EstimateNormals``, turned towards that camera; points seen over 80° from their
normal, at the silhouette, dropped), joins the cameras' clouds
(``Concatenate``), crops them to the object's bounding ball and downsamples them on a voxel
grid (``VoxelizedDownSample``): its output port ``point_cloud`` is a ``PointCloud`` in W with
normals, the input of an ``SgiController`` built with ``point_cloud_input=True`` (or of any
system of the user's). The points are VTK's drawing of the object: a curved shape is drawn
as facets (the cylinder's side lies up to ~0.4 mm inside its true surface).

``camera_cloud`` does the same without a hand: the cloud N cameras see of an object alone.

Cameras look at the object's origin from ``distance`` [m], ``elevation`` [rad] above its xy
plane (with 3 or more, every other one as far below it), at azimuths spread evenly over 360°
from ``azimuth`` [rad] (one camera: at ``azimuth``; in a Diagram with a grasp, by default
the azimuth of the contacts' mean outward normal, so that one camera sees the side the
fingers touch). Depth noise is Gaussian along each pixel's ray, σ = ``noise`` [m], seeded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

RENDERER = "sgi_vtk"
GRAZING = math.radians(80.0)  # points seen further from their normal are dropped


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
    image's y axis (down) as close to −z_W as the view allows. With 3 cameras or more, every
    other one looks from ``elevation`` below the xy plane instead of above (the object is
    held in the hand, not standing on a table: its underside is there to be seen)."""
    from pydrake.math import RigidTransform, RotationMatrix

    poses = []
    for k in range(settings.count):
        azimuth = (settings.azimuth or 0.0) + 2 * math.pi * k / settings.count
        elevation = settings.elevation if k % 2 == 0 or settings.count < 3 else -settings.elevation
        c = math.cos(elevation)
        p_WC = settings.distance * np.array([c * math.cos(azimuth), c * math.sin(azimuth),
                                             math.sin(elevation)])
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


def make_camera_system_classes():
    """The ``ObjectDepth`` and ``ObjectCloud`` LeafSystem classes, defined on first use
    (importing this module does not import pydrake)."""
    from pydrake.common.value import Value
    from pydrake.perception import BaseField, Concatenate, Fields, PointCloud
    from pydrake.systems.framework import LeafSystem
    from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I

    class ObjectDepth(LeafSystem):
        """Input ports ``depth`` (32F [m]) and ``label`` (16I); output ``depth``: the object's
        pixels only (the others +inf, "too far"), with Gaussian noise of ``noise`` [m] along
        the rays (seeded: the same image gives the same noise)."""

        def __init__(self, settings: CameraSettings, object_labels, seed: int):
            super().__init__()
            self._labels = np.array(sorted(int(label) for label in object_labels))
            self._noise, self._seed = float(settings.noise), int(seed)
            self._depth_in = self.DeclareAbstractInputPort("depth", Value(ImageDepth32F()))
            self._label_in = self.DeclareAbstractInputPort("label", Value(ImageLabel16I()))
            self._depth_out = self.DeclareAbstractOutputPort(
                "depth", lambda: Value(ImageDepth32F(settings.width, settings.height)), self._calc_depth)

        def _calc_depth(self, context, output):
            depth = np.array(self._depth_in.Eval(context).data, dtype=np.float32)
            label = np.array(self._label_in.Eval(context).data)
            keep = np.isin(label, self._labels) & np.isfinite(depth)
            if self._noise > 0:
                rng = np.random.default_rng(self._seed)
                depth = depth + rng.normal(scale=self._noise, size=depth.shape).astype(np.float32)
            image = output.get_mutable_value()
            image.mutable_data[:] = np.where(keep, depth, np.float32(np.inf))

    class ObjectCloud(LeafSystem):
        """Input ports ``cloud_k`` (camera k's points in W, from ``DepthImageToPointCloud``);
        output ``point_cloud``: their points within ``radius`` [m] of the origin, with normals
        (``EstimateNormals``, each camera's turned towards it), joined (``Concatenate``) and
        downsampled (``VoxelizedDownSample``, ``voxel`` [m]): one ``PointCloud`` in W."""

        def __init__(self, settings: CameraSettings, poses, radius: float):
            super().__init__()
            self._voxel = float(settings.voxel)
            self._cameras = [np.asarray(X.translation()) for X in poses]
            self._radius = float(radius)
            self._cloud_in = [self.DeclareAbstractInputPort(f"cloud_{k}", Value(PointCloud()))
                              for k in range(settings.count)]
            fields = Fields(BaseField.kXYZs | BaseField.kNormals)
            self._cloud_port = self.DeclareAbstractOutputPort(
                "point_cloud", lambda: Value(PointCloud(0, fields)), self._calc_cloud)
            self._PointCloud, self._Concatenate = PointCloud, Concatenate
            self._fields = Fields(BaseField.kXYZs)
            self._fields_normals = Fields(BaseField.kXYZs | BaseField.kNormals)

        def get_point_cloud_output_port(self):
            return self._cloud_port

        def _calc_cloud(self, context, output):
            clouds = []
            for port, p_WC in zip(self._cloud_in, self._cameras, strict=True):
                xyz = np.asarray(port.Eval(context).xyzs())
                keep = np.all(np.isfinite(xyz), axis=0) & (np.linalg.norm(xyz, axis=0) <= self._radius)
                cloud = self._PointCloud(int(keep.sum()), self._fields)
                cloud.mutable_xyzs()[:] = xyz[:, keep]
                if cloud.size() < 3:
                    continue
                cloud.EstimateNormals(radius=max(5 * self._voxel, 4e-3), num_closest=30)
                normals = np.asarray(cloud.normals())
                ray = p_WC[:, None] - xyz[:, keep]
                cos = np.einsum("ij,ij->j", normals, ray) / np.linalg.norm(ray, axis=0)
                # Turned towards the camera; points seen at over GRAZING from their normal (at
                # the silhouette, where the fit has a line of points) are dropped.
                good = np.abs(cos) >= math.cos(GRAZING)
                view = self._PointCloud(int(good.sum()), self._fields_normals)
                view.mutable_xyzs()[:] = xyz[:, keep][:, good]
                view.mutable_normals()[:] = normals[:, good] * np.sign(cos[good])
                clouds.append(view)
            if not clouds:
                output.set_value(self._PointCloud(0, self._fields))
                return
            joined = self._Concatenate(clouds) if len(clouds) > 1 else clouds[0]
            output.set_value(joined.VoxelizedDownSample(self._voxel))

    return ObjectDepth, ObjectCloud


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
    """Add the cameras (and a VTK renderer, if the scene graph has none of that name) and
    the pipeline of ``body``'s pixels to a cloud to ``builder``: per camera an ``RgbdSensor``,
    an ``ObjectDepth`` (the label image as segmentation, the noise) and a
    ``DepthImageToPointCloud`` (in W), then one ``ObjectCloud``, returned (its
    ``point_cloud`` output in W). ``radius`` [m]: the crop ball about the origin."""
    from pydrake.common.value import AbstractValue
    from pydrake.geometry import MakeRenderEngineVtk, RenderEngineVtkParams
    from pydrake.perception import BaseField, DepthImageToPointCloud
    from pydrake.systems.primitives import ConstantValueSource
    from pydrake.systems.sensors import PixelType, RgbdSensor

    settings.check()
    if not scene_graph.HasRenderer(RENDERER):
        scene_graph.AddRenderer(RENDERER, MakeRenderEngineVtk(RenderEngineVtkParams()))
    poses = camera_poses(settings)
    labels = object_labels(plant, scene_graph, body)
    ObjectDepth, ObjectCloud = make_camera_system_classes()
    cloud = builder.AddSystem(ObjectCloud(settings, poses, radius))
    cloud.set_name("object_cloud")
    info, camera = _camera(settings)
    world = plant.GetBodyFrameIdOrThrow(plant.world_body().index())
    for k, X_WC in enumerate(poses):
        sensor = builder.AddSystem(RgbdSensor(world, X_WC, camera))
        sensor.set_name(f"camera_{k}")
        builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
        depth = builder.AddSystem(ObjectDepth(settings, labels, seed=settings.seed + k))
        depth.set_name(f"object_depth_{k}")
        builder.Connect(sensor.depth_image_32F_output_port(), depth.GetInputPort("depth"))
        builder.Connect(sensor.label_image_output_port(), depth.GetInputPort("label"))
        to_cloud = builder.AddSystem(DepthImageToPointCloud(info, PixelType.kDepth32F, 1.0, BaseField.kXYZs))
        to_cloud.set_name(f"depth_to_cloud_{k}")
        builder.Connect(depth.GetOutputPort("depth"), to_cloud.depth_image_input_port())
        pose = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X_WC)))
        builder.Connect(pose.get_output_port(), to_cloud.camera_pose_input_port())
        builder.Connect(to_cloud.point_cloud_output_port(), cloud.GetInputPort(f"cloud_{k}"))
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
