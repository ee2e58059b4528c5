# The paper's sphere (Ø 4 cm, 200 g, μ = 0.8); gravity is −z of the object frame O.
# A five-finger fingertip grasp.
#
# The initial grasp was found by the object-specific search that preceded `sgi-drake init`
# (diagrams/find_initial_grasps.py, removed in #14: see the git history; kept, not
# regenerated, because the paper experiments of #13 are measured on it): every
# fingertip reaches its contact on its pad with each joint ≥ 0.1 rad from its limits,
# J1 and J2 flexed by ≥ 0.1 rad, every link ≥ 1 mm from every other link, the palm and
# the object (1.03 mm, index and middle fingertips: the 21 mm wide fingertips leave
# little room around a 4 cm sphere), and the GFO holds. With the spec's 23 mm boxes as
# proximal links no such grasp exists (they overlapped by 1 mm); the rounded proximal
# links of models/sdf/generate_hand.py allow it. The collision margin below lets SGI
# close that gap to 0.2 mm.
#
# Weights: each term is 1 at the initial grasp, w1 = 1/F0, w2 = M0, w3 = 1/Q0.
name: sphere
object: {shape: sphere, radius: 0.02, mass: 0.2, friction: 0.8}
# z parts at w = 1: F = 2.62837 N, 1/M = 3.20413e+18, Q = 0.869386; clearance 1.03 mm
contacts:
  thumb: [-0.7477662877, 0.646576161]
  index: [2.006548795, 0.2862599055]
  middle: [1.859860532, 1.067799232]
  ring: [2.007411112, 1.806066421]
  little: [1.345214921, 2.416709857]
wrist_xyz: [0.178856766, 0.06612291836, 0.009133234451]
wrist_rpy: [1.51653259, 0.2644670237, -1.578123865]
initial_q: [-0.1483373308, 0.1949287104, 0.5139601591, 0.09157989457, 0.4626307181, 0.2959304983, 0.05603683068, 0.1279476598, 0.7842323586, 0.03431096833, 0.2516011445, 0.5000322417, -0.07818210045, 0.5426216402, 0.1258881336]
weights: {w1: 0.380464, w2: 3.12097e-19, w3: 1.15024}
sgi:
  epsilon_contact: [0.004, 0.004]            # θ, φ [rad]
  epsilon_wrist: [0.0004, 0.0004, 0.0004, 0.004, 0.004, 0.004]   # x, y, z [m], roll, pitch, yaw [rad]
  delta: 1.0e-4
  max_iterations: 400
  joint_margin: 0.02                         # rad
  collision_margin: 0.0002                   # m
