# The paper's cylinder as a depth sensor would give it: 20 000 points on its surface with
# Gaussian noise of 0.5 mm per coordinate and no normals (objects/cylinder_cloud.ply, made by
# sgi_drake.objects.point_cloud.sample_cloud(cylinder, 20_000, sigma=5e-4, seed=24); #24). The
# grasp is the paper cylinder's (diagrams/cylinder.yaml), its contacts given as points in O; SGI
# moves them in charts fitted to the points (local charts: a cloud has no global (u, v)).
name: cylinder_cloud
object: {shape: point_cloud, file: objects/cylinder_cloud.ply, mass: 0.2, friction: 0.8}
contact_points:
  thumb: [0.026258712, -0.014507931, 0.025860461]
  index: [0.0081718, 0.02886558, 0.039089591]
  middle: [-0.010371896, 0.028150023, 0.028371536]
  ring: [-0.018994394, 0.02322096, 0.007263718]
  little: [-0.022388717, 0.019968609, -0.022869497]
wrist_xyz: [0.1204955139, 0.06797345942, -0.1272196956]
wrist_rpy: [0.6950354066, 0.0371083935, -1.617612155]
initial_q: [-0.09851769797, 0.1964616504, 0.1980402696, 0.1095682197, 0.2194472783, 0.1992153809, 0.1340664251, 0.2042609721, 0.2859417708, 0.1254641028, 0.2421926106, 0.3522946999, 0.1254111614, 0.2576330015, 0.3663578112]
weights: {w1: 0.282954, w2: 5.73396e-19, w3: 0.826693}
sgi:
  epsilon_contact: [0.00012, 0.00012]        # du, dv [m]
  epsilon_wrist: [0.0004, 0.0004, 0.0004, 0.004, 0.004, 0.004]   # x, y, z [m], roll, pitch, yaw [rad]
  delta: 1.0e-4
  max_iterations: 400
  joint_margin: 0.02                         # rad
  collision_margin: 0.001                    # m
