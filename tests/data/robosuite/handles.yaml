# robosuite 1.5.2's handles mesh (MIT, see LICENSE here), the textured OBJ as shipped: 32 cm long.
object: {shape: mesh, file: handles.obj, mass: 0.4, friction: 0.8}
