# A dataset of three-finger DLR/HIT grasps of the paper's sphere (README, "Many grasps"):
# `sgi-drake batch diagrams/batch/sphere_three_finger.yaml --out results/sphere_three_finger`.
# Each seed: `init` (up to 20 draws), corrected SGI, then the hold check of the final grasp
# under the planned gravity (gravity_directions: 0; a three-finger fingertip grasp planned for
# −z does not hold against gravity along ±x, ±y or +z, which the 6-direction test would ask).
objects: [../sphere.yaml]
fingers: [thumb, index, middle]
grasps_per_object: 660
seed: 0
mode: corrected
validate: {hold: true, gravity_directions: 0}
sgi: {max_iterations: 100}
init: {attempts: 20, time_limit: 300}
