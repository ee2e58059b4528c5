# robosuite's 5 cm cube (tests/data/robosuite/cube.obj, MIT) with all five fingers, as init found it
# (seed 0, attempt 0) before it checked the surface 0.1 mm around each contact: the little
# finger's contact lies on an edge (z = 0.025 on the −y face), and SGI's first step takes it
# onto the top face (tests/test_sgi.py).
name: cube_edge_grasp
object:
  shape: mesh
  file: robosuite/cube.obj
  size: 0.05
  mass: 0.15
  friction: 0.8
contact_points:
  thumb:
  - -0.0029744958040732153
  - 0.025
  - -0.011784938472492104
  index:
  - 0.023215076355516836
  - 0.012618025538062842
  - -0.025
  middle:
  - 0.00843152650332213
  - -0.013329605491717786
  - -0.025
  ring:
  - 0.0015142434418095477
  - -0.025
  - -0.010400629063572
  little:
  - 0.003702551945996585
  - -0.025
  - 0.025
wrist_xyz:
- 0.16134570048179758
- 0.023338239409169313
- 0.08925324674735191
wrist_rpy:
- -2.3221008105693315
- -0.377386211612319
- 2.407809013648756
initial_q:
- -0.12065677360404811
- 0.17306917105459213
- 0.2966467641105468
- -0.131799007640966
- 0.16438023237323005
- 0.7420701785186213
- -0.13172547763955023
- 0.1607397554425711
- 0.5542683210145972
- 0.006166447331664269
- 0.16141389877844503
- 0.5240324116443077
- 0.030584784855866402
- 0.2663725983478376
- 0.5306233104307946
weights:
  w1: 1.10246
  w2: 8.71004e-19
  w3: 1.02659
gravity:
- 0.0
- 0.0
- -9.81
sgi:
  epsilon_contact:
  - 0.0004
  - 0.0004
  epsilon_wrist:
  - 0.0004
  - 0.0004
  - 0.0004
  - 0.004
  - 0.004
  - 0.004
  delta: 0.0001
  max_iterations: 400
  joint_margin: 0.02
  collision_margin: 0.001
  chart: local
