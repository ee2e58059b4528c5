"""Local surface geometry of the grasped objects, generic over float and AutoDiffXd.

Every function takes the surface coordinates (u, v) and returns, in the object frame
O (origin at the centre of mass):
  ``p_OC``: the contact position [m], shape (3,);
  ``R_OC``: the contact frame C as columns [t1, t2, n], with n the *inward* unit
  normal (the direction a finger pushes) and t1 = ∂p/∂u / ‖∂p/∂u‖, t2 = n × t1, so
  C is right-handed.
Scalars may be floats or ``AutoDiffXd``; arrays then have ``dtype=object``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _columns(*cols) -> np.ndarray:
    return np.array(cols).T


@dataclass(frozen=True)
class Cylinder:
    """Cylinder of ``radius`` and ``height`` [m], axis along z of O.

    (u, v) = (θ, z): p = (R cos θ, R sin θ, z), n = −(cos θ, sin θ, 0).
    """

    radius: float
    height: float

    coordinate_names = ("theta", "z")

    def frame(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        c, s = np.cos(u), np.sin(u)
        p_OC = np.array([self.radius * c, self.radius * s, v])
        R_OC = _columns([-s, c, 0.0], [0.0, 0.0, -1.0], [-c, -s, 0.0])
        return p_OC, R_OC

    def coordinate_error(self, u, v) -> str | None:
        """Why (u, v) is off the lateral surface, or None."""
        if abs(v) > self.height / 2:
            return f"z = {v:.6g} m is beyond the cylinder's half height {self.height / 2:.6g} m"
        return None


@dataclass(frozen=True)
class Sphere:
    """Sphere of ``radius`` [m] centred at O.

    (u, v) = (θ azimuth, φ polar angle from +z): p = R (sin φ cos θ, sin φ sin θ, cos φ).
    The tangent t1 is undefined at the poles (sin φ = 0).
    """

    radius: float

    coordinate_names = ("theta", "phi")

    def frame(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        ct, st = np.cos(u), np.sin(u)
        cp, sp = np.cos(v), np.sin(v)
        radial = np.array([sp * ct, sp * st, cp])
        R_OC = _columns([-st, ct, 0.0], [cp * ct, cp * st, -sp], -radial)
        return self.radius * radial, R_OC

    def coordinate_error(self, u, v) -> str | None:
        """Why (u, v) is not a regular point of the parametrisation, or None."""
        if not 1e-6 < v < np.pi - 1e-6:
            return f"phi = {v:.6g} rad is at or beyond a pole (need 0 < phi < pi)"
        return None


def surface_frames(surface, uv) -> tuple[np.ndarray, np.ndarray]:
    """Contact positions (nc, 3) and frames (nc, 3, 3) for coordinates ``uv`` (nc, 2)."""
    frames = [surface.frame(u, v) for u, v in uv]
    return np.array([p for p, _ in frames]), np.array([R for _, R in frames])
