# Found by `sgi-drake init diagrams/sphere.yaml --seed 0 --fingers thumb,index,middle` (sgi-drake 0.1.0):
# attempt 4 of a seeded search (4.9 s): every fingertip
# on the surface on its pad, joints >= 0.1 rad inside their limits, clearance 3.70 mm, GFO feasible (also at mu/1.25), the hold check holds it.
# At the initial grasp F = 1.22449 N, 1/M = 9.11343e+10, Q = 0.357089;
# the weights make each term of z equal to 1 there (w1 = 1/F0, w2 = M0, w3 = 1/Q0).
name: sphere_three
fingers: [thumb, index, middle]
object: {shape: sphere, radius: 0.02, mass: 0.2, friction: 0.8}
contact_points:
  thumb: [-0.01692842709008489, -0.008704001810514214, -0.006137483909408264]
  index: [-0.008923971526571713, 0.004928565078431375, -0.01720674223845421]
  middle: [0.006435992447256458, -0.0019131680897894409, -0.018839261903776095]
wrist_xyz: [0.006493932314082534, 0.10841518359426947, 0.1332995855624734]
wrist_rpy: [-2.9172041753099736, -0.3218590548427452, -1.8168328754740226]
initial_q: [-0.004976756938170775, 0.1500294850890459, 0.4217666688069963, -0.0485420993794012, 0.27230019345156187,
  0.57850650667068, -0.03069907896098491, 0.3584623485384821, 0.5112887054107439]
weights: {w1: 0.816666, w2: 1.09728e-11, w3: 2.80042}
gravity: [0.0, 0.0, -9.81]
sgi:
  epsilon_contact: [0.0004, 0.0004]
  epsilon_wrist: [0.0004, 0.0004, 0.0004, 0.004, 0.004, 0.004]
  delta: 0.0001
  max_iterations: 400
  joint_margin: 0.02
  collision_margin: 0.001
  chart: local
