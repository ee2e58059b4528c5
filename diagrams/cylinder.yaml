# The paper's cylinder (Ø 6 cm × 15 cm, 200 g, μ = 0.8), standing upright: gravity is −z of
# the object frame O, which is the cylinder's axis. A five-finger side grasp.
#
# The initial grasp was found by diagrams/find_initial_grasps.py (`... cylinder`): every
# fingertip reaches its contact on its pad with each joint ≥ 0.05 rad from its limits,
# the links keep ≥ 2 mm from each other, the palm and the object, J1 and J2 of every
# finger are flexed (≈ 0.2 rad: a straight finger is singular), and the GFO holds.
# p = contacts (θ [rad], z [m]) in finger order, then the wrist pose X_OH.
#
# Weights: the paper normalises the three terms; here each is 1 at the initial grasp,
# w1 = 1/F0, w2 = M0, w3 = 1/Q0, from the search's output line below (M in SI units,
# m^15, hence the small w2).
name: cylinder
object: {shape: cylinder, radius: 0.03, height: 0.15, mass: 0.2, friction: 0.8}
# z parts at w = 1: F = 2.44567 N, 1/M = 1.21995e+18, Q = 1.27337; clearance 2.30 mm
contacts:
  thumb: [-0.5434530144, 0.01487668691]
  index: [1.330258774, 0.04480841847]
  middle: [1.776401779, 0.02423063765]
  ring: [1.818286242, -0.01173085084]
  little: [1.592110201, -0.04072429368]
wrist_xyz: [0.1731151769, 0.09165940762, -0.06424866829]
wrist_rpy: [1.087435965, 0.2703523454, -1.596159689]
initial_q: [-0.1875209999, 0.186738959, 0.1936803416, 0.03617971619, 0.1869130039, 0.1937175078, 0.05487360509, 0.2091230382, 0.2870711339, 0.1674029373, 0.2060921704, 0.5016055191, 0.1530173169, 0.226781046, 0.5325894844]
weights: {w1: 0.408886, w2: 8.19706e-19, w3: 0.785318}
sgi:
  epsilon_contact: [0.004, 0.0004]           # θ [rad], z [m]
  epsilon_wrist: [0.0004, 0.0004, 0.0004, 0.004, 0.004, 0.004]   # x, y, z [m], roll, pitch, yaw [rad]
  delta: 1.0e-4
  max_iterations: 400
  joint_margin: 0.02                         # rad
  collision_margin: 0.001                    # m
