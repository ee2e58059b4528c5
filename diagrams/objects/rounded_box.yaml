# A rounded box (6 × 4 × 12 cm, 5 mm edge radius), 200 g.
object: {shape: box, size: [0.06, 0.04, 0.12], edge_radius: 0.005, mass: 0.2, friction: 0.8}
