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
# z parts at w = 1: F = 2.37745 N, 1/M = 1.29529e+18, Q = 1.25627; clearance 2.26 mm
contacts:
  thumb: [-0.5444602356, 0.01422948338]
  index: [1.336040797, 0.04369790782]
  middle: [1.796860155, 0.02321157146]
  ring: [1.808256578, -0.008546984747]
  little: [1.595489818, -0.04240907684]
wrist_xyz: [0.172570608, 0.09228957483, -0.06514875351]
wrist_rpy: [1.087492497, 0.2646001284, -1.592015052]
initial_q: [-0.1931459352, 0.1849863022, 0.1884912894, 0.03872727286, 0.1921169875, 0.1976425704, 0.05990435656, 0.2363633931, 0.2493830378, 0.1197884089, 0.2010708962, 0.4946846008, 0.1658321051, 0.2248598674, 0.5449620368]
weights: {w1: 0.420619, w2: 7.72028e-19, w3: 0.796007}
sgi:
  epsilon_contact: [0.004, 0.0004]           # θ [rad], z [m]
  epsilon_wrist: [0.0004, 0.0004, 0.0004, 0.004, 0.004, 0.004]   # x, y, z [m], roll, pitch, yaw [rad]
  delta: 1.0e-4
  max_iterations: 400
  joint_margin: 0.02                         # rad
  collision_margin: 0.001                    # m
