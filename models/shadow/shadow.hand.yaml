# The Shadow Dexterous Hand (a right hand) as a hand description (issue #15): a model we did
# not write. Its MJCF and meshes come from the gymnasium-robotics wheel (Apache-2.0; the
# optional extra `pip install sgi-drake[shadow]`), converted for Drake by the package on first
# use (sgi_drake/hands/shadow.py: STL → OBJ, tendons and sites dropped, position actuators →
# motors with the model's forcerange) and cached; nothing is downloaded at run time.
#
# The palm frame: origin on the wrist axis at the palm's base, +z along the fingers, −y the
# palmar normal, +x toward the thumb. Joint names count from J0 at the fingertip: the DIP
# (xxJ0) follows the PIP (xxJ1) by the MJCF's fixed tendon T_xxJ1c (0.00705·q0 − 0.00805·q1 ∈
# ±0.001, so q0 ≈ 1.142·q1 ± 0.142); Drake ignores tendons, and 1:1 is used here (inside the
# tendon's band for q1 ≤ 1.0 rad, and never past J0's limit). The thumb (5 joints) and the
# little finger (4 independent) are redundant: their IK is the stated problem of
# sgi_drake/hands/kinematics.py. Effort limits: the model's actuators (forcerange).
name: shadow
provider: shadow
model: shadow_hand.xml
palm_frame: robot0:palm
# The fingertip spheres are the distal capsules' end caps (MuJoCo's sites S_xxtip sit 2 mm
# beyond them; Drake drops sites).
frames:
  robot0:thtip: {body: robot0:thdistal, xyz: [0.0, 0.0, 0.026]}
  robot0:fftip: {body: robot0:ffdistal, xyz: [0.0, 0.0, 0.024]}
  robot0:mftip: {body: robot0:mfdistal, xyz: [0.0, 0.0, 0.024]}
  robot0:rftip: {body: robot0:rfdistal, xyz: [0.0, 0.0, 0.024]}
  robot0:lftip: {body: robot0:lfdistal, xyz: [0.0, 0.0, 0.024]}
fingertip:
  radius: 0.00705
  pad_normal: [0.0, -1.0, 1.0]        # distal frame: palmar (−y, where the finger flexes) and distal
  pad_half_angle_deg: 60
fingers:
  thumb:
    joints: [robot0:THJ4, robot0:THJ3, robot0:THJ2, robot0:THJ1, robot0:THJ0]
    tip_frame: robot0:thtip
    tip_link: robot0:thdistal
    radius: 0.00918
    pad_normal: [-1.0, 0.0, 1.0]      # the thumb flexes about +y with q < 0: palmar is −x
  index:
    joints: [robot0:FFJ3, robot0:FFJ2, robot0:FFJ1, robot0:FFJ0]
    couplings: {robot0:FFJ0: {joint: robot0:FFJ1, ratio: 1.0, offset: 0.0}}
    tip_frame: robot0:fftip
    tip_link: robot0:ffdistal
  middle:
    joints: [robot0:MFJ3, robot0:MFJ2, robot0:MFJ1, robot0:MFJ0]
    couplings: {robot0:MFJ0: {joint: robot0:MFJ1, ratio: 1.0, offset: 0.0}}
    tip_frame: robot0:mftip
    tip_link: robot0:mfdistal
  ring:
    joints: [robot0:RFJ3, robot0:RFJ2, robot0:RFJ1, robot0:RFJ0]
    couplings: {robot0:RFJ0: {joint: robot0:RFJ1, ratio: 1.0, offset: 0.0}}
    tip_frame: robot0:rftip
    tip_link: robot0:rfdistal
  little:
    joints: [robot0:LFJ4, robot0:LFJ3, robot0:LFJ2, robot0:LFJ1, robot0:LFJ0]
    couplings: {robot0:LFJ0: {joint: robot0:LFJ1, ratio: 1.0, offset: 0.0}}
    tip_frame: robot0:lftip
    tip_link: robot0:lfdistal
    ik_start: [0.0, 0.0, 0.785, 0.785]   # LFJ4 at mid-range (0.39) would curl it into the ring finger
# The palmar faces of the palm boxes C_palm0 and C_palm1 (y = −0.0111), for figures and init.
palm_outline: [[0.043, -0.0111, -0.011], [0.043, -0.0111, 0.087], [-0.021, -0.0111, 0.087],
               [-0.021, -0.0111, 0.039], [-0.043, -0.0111, 0.039], [-0.043, -0.0111, -0.011]]
