# robosuite 1.5.2's cylinder mesh (MIT, see LICENSE here): 2 m across as shipped; size: makes it 8 cm.
object: {shape: mesh, file: cylinder.obj, size: 0.08, mass: 0.2, friction: 0.8}
