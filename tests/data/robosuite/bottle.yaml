# robosuite 1.5.2's bottle mesh (MIT, see LICENSE here), the textured OBJ as shipped: its UV seams
# split vertices, and where the cap meets the body its edges are shared by four faces.
object: {shape: mesh, file: bottle.obj, mass: 0.25, friction: 0.8}
