# The paper's cylinder (Ø 6 cm × 15 cm, 200 g, μ = 0.8), standing upright: gravity is −z of
# the object frame O, which is the cylinder's axis. A five-finger side grasp.
#
# The initial grasp was found by diagrams/find_initial_grasps.py (`... cylinder`): every
# fingertip reaches its contact on its pad with each joint ≥ 0.05 rad from its limits,
# the links keep ≥ 2 mm from each other, the palm and the object, and the GFO holds.
# p = contacts (θ [rad], z [m]) in finger order, then the wrist pose X_OH.
#
# Weights: the paper normalises the three terms; here each is 1 at the initial grasp,
# w1 = 1/F0, w2 = M0, w3 = 1/Q0, from the search's output line below (M in SI units,
# m^15, hence the small w2).
name: cylinder
object: {shape: cylinder, radius: 0.03, height: 0.15, mass: 0.2, friction: 0.8}
# z parts at w = 1: F = 4.02513 N, 1/M = 4.50574e+19, Q = 1.14103; clearance 2.53 mm
contacts:
  thumb: [-0.2401751742, -0.006480484756]
  index: [0.8209400884, 0.02902138259]
  middle: [1.592307276, 0.03834362315]
  ring: [1.917292916, 0.006003811867]
  little: [1.885633525, -0.0412599899]
wrist_xyz: [0.09104255641, 0.1553852323, -0.1082339255]
wrist_rpy: [0.5269208684, 0.44597868, -1.593478211]
initial_q: [-0.2001694065, 0.06790491204, 0.0727146193, -0.0753843093, 0.5918844903, 0.09377989244, -0.05598526447, 0.4364869773, 0.1094952978, -0.01356070162, 0.5521808701, 0.2744748991, 0.02406099523, 0.845122212, 0.233960036]
weights: {w1: 0.248439, w2: 2.21939e-20, w3: 0.876401}
sgi:
  epsilon_contact: [0.004, 0.0004]           # θ [rad], z [m]
  epsilon_wrist: [0.0004, 0.0004, 0.0004, 0.004, 0.004, 0.004]   # x, y, z [m], roll, pitch, yaw [rad]
  delta: 1.0e-4
  max_iterations: 400
  joint_margin: 0.02                         # rad
  collision_margin: 0.001                    # m
