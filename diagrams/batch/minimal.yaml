# The issue's minimal manifest (#16): four initial grasps of each of the paper's objects from
# `init` (seeds 0-3), corrected SGI, and the hold check in the six gravity directions.
# `sgi-drake batch diagrams/batch/minimal.yaml --out results/minimal` (slow: five-finger
# grasps take `init` minutes each on two cores).
objects: [../cylinder.yaml, ../sphere.yaml]
grasps_per_object: 4
seed: 0
mode: corrected
validate: {hold: true, gravity_directions: 6}
