# robosuite 1.5.2's bottle mesh (MIT, see LICENSE here), the textured OBJ as shipped: its UV seams
# split vertices, and a disk inside its neck, where the cap meets it, leaves edges of three faces.
object: {shape: mesh, file: bottle.obj, mass: 0.25, friction: 0.8}
