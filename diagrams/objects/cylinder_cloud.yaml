# The paper's cylinder as 20 000 noisy points (σ = 0.5 mm, no normals): cylinder_cloud.ply, made by
# sgi_drake.objects.point_cloud.sample_cloud (see ../cylinder_cloud.yaml). `sgi-drake init` on it
# searches a grasp on the cloud, as on a mesh.
object: {shape: point_cloud, file: cylinder_cloud.ply, mass: 0.2, friction: 0.8}
