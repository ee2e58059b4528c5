# The paper's cylinder (Ø 6 cm × 15 cm, 200 g, μ = 0.8), standing upright: gravity is −z of
# the object frame O, which is the cylinder's axis. A five-finger side grasp.
#
# The initial grasp was found by the object-specific search that preceded `sgi-drake init`
# (diagrams/find_initial_grasps.py, removed in #14: see the git history; kept, not
# regenerated, because the paper experiments of #13 are measured on it): every
# fingertip reaches its contact on its pad with each joint ≥ 0.1 rad from its limits,
# the links keep ≥ 2.5 mm from each other, the palm and the object (SceneGraph, the
# rounded proximal links of models/sdf/generate_hand.py), J1 and J2 of every finger are
# flexed (≈ 0.2 rad: a straight finger is singular), and the GFO holds.
# p = contacts (θ [rad], z [m]) in finger order, then the wrist pose X_OH.
#
# Weights: the paper normalises the three terms; here each is 1 at the initial grasp,
# w1 = 1/F0, w2 = M0, w3 = 1/Q0, from the search's output line below (M in SI units,
# m^15, hence the small w2).
name: cylinder
object: {shape: cylinder, radius: 0.03, height: 0.15, mass: 0.2, friction: 0.8}
# z parts at w = 1: F = 3.53414 N, 1/M = 1.744e+18, Q = 1.20964; clearance 2.51 mm
contacts:
  thumb: [-0.504760343, 0.02586046058]
  index: [1.294916768, 0.03908959063]
  middle: [1.923812827, 0.02837153554]
  ring: [2.256407859, 0.007263717916]
  little: [2.413267949, -0.02286949747]
wrist_xyz: [0.1204955139, 0.06797345942, -0.1272196956]
wrist_rpy: [0.6950354066, 0.0371083935, -1.617612155]
initial_q: [-0.09851769797, 0.1964616504, 0.1980402696, 0.1095682197, 0.2194472783, 0.1992153809, 0.1340664251, 0.2042609721, 0.2859417708, 0.1254641028, 0.2421926106, 0.3522946999, 0.1254111614, 0.2576330015, 0.3663578112]
weights: {w1: 0.282954, w2: 5.73396e-19, w3: 0.826693}
sgi:
  epsilon_contact: [0.004, 0.0004]           # θ [rad], z [m]
  epsilon_wrist: [0.0004, 0.0004, 0.0004, 0.004, 0.004, 0.004]   # x, y, z [m], roll, pitch, yaw [rad]
  delta: 1.0e-4
  max_iterations: 400
  joint_margin: 0.02                         # rad
  collision_margin: 0.001                    # m
