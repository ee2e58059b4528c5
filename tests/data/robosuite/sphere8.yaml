# robosuite 1.5.2's sphere8 mesh (MIT, see LICENSE here): a unit sphere with two open rings (its
# holes are filled on reading); size: makes it 6 cm across.
object: {shape: mesh, file: sphere8.obj, size: 0.06, mass: 0.15, friction: 0.8}
