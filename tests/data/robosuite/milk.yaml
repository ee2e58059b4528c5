# robosuite 1.5.2's milk mesh (MIT, see LICENSE here), closed as shipped.
object: {shape: mesh, file: milk.stl, mass: 0.15, friction: 0.8}
