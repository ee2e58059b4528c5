# The paper's sphere (Ø 4 cm, 200 g, μ = 0.8); gravity is −z of the object frame O.
# A five-finger fingertip grasp.
#
# The initial grasp was found by diagrams/find_initial_grasps.py (`... sphere`): every
# fingertip reaches its contact on its pad with each joint ≥ 0.05 rad from its limits,
# J1 and J2 flexed by ≥ 0.1 rad, and the GFO holds.
#
# KNOWN LIMITATION: neighbouring fingers' links overlap by up to 1 mm. With the spec's
# primitive geometry (§6: the proximal links are 23 mm wide boxes on a 26.8 mm finger
# pitch), four fingertips cannot converge on a 4 cm sphere without their boxes touching:
# SNOPT with the grasp's constraints reaches a minimum signed distance of −1.0 mm and no
# better (the search's refinement step). The collision margin below therefore tolerates
# −1 mm, so SGI never makes the overlap worse than at the start; rounder primitives for
# the proximal links would remove it.
#
# Weights: each term is 1 at the initial grasp, w1 = 1/F0, w2 = M0, w3 = 1/Q0.
name: sphere
object: {shape: sphere, radius: 0.02, mass: 0.2, friction: 0.8}
# z parts at w = 1: F = 2.4334 N, 1/M = 3.87951e+18, Q = 0.950048; clearance -0.97 mm
contacts:
  thumb: [-0.8565008956, 0.250802154]
  index: [2.092317833, 0.6012546369]
  middle: [2.282706267, 1.425343475]
  ring: [1.859366527, 2.008006917]
  little: [1.396266054, 2.694916821]
wrist_xyz: [0.1700358729, 0.0774907377, 0.01168294795]
wrist_rpy: [1.610889302, -0.0009605062513, -1.526585504]
initial_q: [-0.1827790507, 0.2244661003, 0.4331127522, 0.1532851347, 0.486482311, 0.3232364577, 0.1307011838, 0.3002301238, 0.510742663, 0.06842085721, 0.1712453526, 0.7649847657, -0.0145407953, 0.5797058029, 0.09999984647]
weights: {w1: 0.410948, w2: 2.57765e-19, w3: 1.05258}
sgi:
  epsilon_contact: [0.004, 0.004]            # θ, φ [rad]
  epsilon_wrist: [0.0004, 0.0004, 0.0004, 0.004, 0.004, 0.004]   # x, y, z [m], roll, pitch, yaw [rad]
  delta: 1.0e-4
  max_iterations: 400
  joint_margin: 0.02                         # rad
  collision_margin: -0.001                   # m: see the known limitation above
