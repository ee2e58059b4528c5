# robosuite 1.5.2's cube mesh (MIT, see LICENSE here): a unit cube (1 m) that robosuite scales in
# its XML; size: gives it the 5 cm it has there.
object: {shape: mesh, file: cube.obj, size: 0.05, mass: 0.15, friction: 0.8}
