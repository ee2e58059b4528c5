# An egg-like ellipsoid (semi-axes 3.5 × 3 × 5 cm), 200 g.
object: {shape: ellipsoid, radii: [0.035, 0.03, 0.05], mass: 0.2, friction: 0.8}
