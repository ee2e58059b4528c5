# robosuite 1.5.2's can mesh (MIT, see LICENSE here), the textured OBJ as shipped (closed once its
# vertices are merged by position).
object: {shape: mesh, file: can.obj, mass: 0.35, friction: 0.8}
