# A larger cylinder than the paper's (Ø 8 cm × 15 cm): the object block is the only truth.
object: {shape: cylinder, radius: 0.04, height: 0.15, mass: 0.2, friction: 0.8}
