# robosuite 1.5.2's lemon mesh (MIT, see LICENSE here), closed as shipped.
object: {shape: mesh, file: lemon.stl, mass: 0.15, friction: 0.8}
