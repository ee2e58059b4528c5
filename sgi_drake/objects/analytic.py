"""Analytic object surfaces, generic over float and AutoDiffXd.

Each shape is given in its object frame O (origin at the centre of mass, which for these
uniform solids is the centre of symmetry) and offers:
  ``phi(p_O)``, ``phi_gradient(p_O)``: an implicit function, φ < 0 inside, = 0 on the
  surface (a signed distance [m] except for the ellipsoid);
  ``local_chart(p_O, e1_hint)``: a chart (du, dv) centred at the surface point nearest p_O
  (``charts.ImplicitChart``);
  ``frame(u, v)``: the paper's global chart, for the shapes that have one smooth
  parametrisation of the region fingers touch (cylinder, sphere, ellipsoid). The global
  charts' conventions (n inward, t1 = ∂p/∂u / ‖∂p/∂u‖, t2 = n × t1) are the same as the local
  charts'.
The rounded box and the capsule are C¹ (their curvature jumps where a face meets an edge
round): a chart's derivatives are exact within one smooth piece.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .charts import ImplicitChart, basis_from_normal, frame_from_normal, normalized, scalar_value

# Newton's projection onto the surface stops when it moves less than this [m].
PROJECTION_TOLERANCE = 1e-13


def _columns(*cols) -> np.ndarray:
    return np.array(cols).T


def _norm(v):
    return np.sqrt(v @ v)


class _Implicit:
    """Closest points and local charts from ``phi`` and ``phi_gradient``."""


    def closest(self, p_O) -> tuple[np.ndarray, np.ndarray]:
        """The surface point nearest ``p_O`` (3,) [m] and the inward unit normal there
        (floats): φ is a signed distance (‖∇φ‖ = 1), so p − φ∇φ is that point; Newton
        steps along ∇φ then put it on φ = 0 to rounding."""
        x = np.asarray(p_O, dtype=float).copy()
        for _ in range(20):
            g = self.phi_gradient(x)
            step = self.phi(x) / (g @ g) * g
            x = x - step
            if _norm(step) < PROJECTION_TOLERANCE:
                break
        g = self.phi_gradient(x)
        return x, -g / _norm(g)

    def rough_distances(self, points_O: np.ndarray) -> np.ndarray:
        """Signed distances [m] (> 0 outside) of many points (n, 3), vectorised: exact for the
        signed-distance shapes, first order (φ/‖∇φ‖) for the ellipsoid."""
        return np.array([self.phi(p) for p in np.asarray(points_O, dtype=float)])

    def local_chart(self, p_O, e1_hint=None) -> ImplicitChart:
        """A (du, dv) chart centred at the surface point nearest ``p_O``; its e1 follows
        ``e1_hint`` (projected on the tangent plane) where given."""
        origin, n = self.closest(p_O)
        return ImplicitChart(self, origin, basis_from_normal(n, e1_hint), self.chart_radius)

    def coordinates_of(self, p_O) -> np.ndarray:
        """The global (u, v) of the surface point nearest ``p_O`` (shapes with a global chart)."""
        raise NotImplementedError(f"a {type(self).__name__.lower()} has no global (u, v) chart")


@dataclass(frozen=True)
class Cylinder(_Implicit):
    """Solid cylinder of ``radius`` and ``height`` [m], axis along z of O.

    Global chart (u, v) = (θ, z) on the lateral surface: p = (R cos θ, R sin θ, z),
    n = −(cos θ, sin θ, 0).
    """

    radius: float
    height: float

    coordinate_names = ("theta", "z")

    @property
    def chart_radius(self) -> float:
        return 0.5 * min(self.radius, self.height)

    def frame(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        c, s = np.cos(u), np.sin(u)
        p_OC = np.array([self.radius * c, self.radius * s, v])
        R_OC = _columns([-s, c, 0.0], [0.0, 0.0, -1.0], [-c, -s, 0.0])
        return p_OC, R_OC

    def frame_derivatives(self, u: float, v: float):
        """``frame(u, v)`` and its derivatives in closed form (floats): (p_OC (3,), R_OC (3, 3),
        ∂p_OC/∂(u, v) (2, 3), ∂R_OC/∂(u, v) (2, 3, 3)); the sensitivities' AutoDiffXd
        through ``frame`` gives the same (tests/test_sensitivity.py)."""
        p_OC, R_OC = self.frame(u, v)
        c, s = np.cos(u), np.sin(u)
        dp = np.array([[-(self.radius * s), self.radius * c, 0.0], [0.0, 0.0, 1.0]])
        dR = np.zeros((2, 3, 3))
        dR[0] = _columns([-c, -s, 0.0], [0.0, 0.0, 0.0], [s, -c, 0.0])
        return p_OC, R_OC, dp, dR

    def frames_at(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``frame`` at every row of uv (n, 2) of floats at once: (p_OC (n, 3), R_OC (n, 3, 3))."""
        c, s = np.cos(uv[:, 0]), np.sin(uv[:, 0])
        p_OC = np.column_stack([self.radius * c, self.radius * s, uv[:, 1]])
        R_OC = np.zeros((len(uv), 3, 3))
        R_OC[:, 0, 0], R_OC[:, 1, 0], R_OC[:, 2, 1], R_OC[:, 0, 2], R_OC[:, 1, 2] = -s, c, -1.0, -c, -s
        return p_OC, R_OC

    def frame_derivatives_at(self, uv: np.ndarray):
        """``frame_derivatives`` at every row of uv (n, 2) at once: (p_OC, R_OC, dp (n, 2, 3),
        dR (n, 2, 3, 3)), the same numbers."""
        p_OC, R_OC = self.frames_at(uv)
        c, s = np.cos(uv[:, 0]), np.sin(uv[:, 0])
        dp = np.zeros((len(uv), 2, 3))
        dp[:, 0, 0], dp[:, 0, 1], dp[:, 1, 2] = -(self.radius * s), self.radius * c, 1.0
        dR = np.zeros((len(uv), 2, 3, 3))
        dR[:, 0, 0, 0], dR[:, 0, 1, 0], dR[:, 0, 0, 2], dR[:, 0, 1, 2] = -c, -s, s, -c
        return p_OC, R_OC, dp, dR

    def coordinate_error(self, u, v) -> str | None:
        """Why (u, v) is off the lateral surface, or None."""
        if abs(v) > self.height / 2:
            return f"z = {v:.6g} m is beyond the cylinder's half height {self.height / 2:.6g} m"
        return None

    def coordinates_of(self, p_O) -> np.ndarray:
        return np.array([np.arctan2(p_O[1], p_O[0]), p_O[2]])

    def rough_distances(self, points_O: np.ndarray) -> np.ndarray:
        P = np.asarray(points_O, dtype=float)
        d = np.column_stack([np.hypot(P[:, 0], P[:, 1]) - self.radius, np.abs(P[:, 2]) - self.height / 2])
        return np.linalg.norm(np.maximum(d, 0.0), axis=1) + np.minimum(d.max(axis=1), 0.0)

    def phi(self, p):
        rho = np.sqrt(p[0] * p[0] + p[1] * p[1])
        dx, dz = rho - self.radius, abs(p[2]) - self.height / 2
        if dx > 0 and dz > 0:
            return np.sqrt(dx * dx + dz * dz)
        return dx if dx > dz else dz

    def phi_gradient(self, p) -> np.ndarray:
        rho = np.sqrt(p[0] * p[0] + p[1] * p[1])
        dx, dz = rho - self.radius, abs(p[2]) - self.height / 2
        sz = 1.0 if p[2] >= 0 else -1.0
        if dx > 0 and dz > 0:
            d = np.sqrt(dx * dx + dz * dz)
            return np.array([dx * p[0] / (rho * d), dx * p[1] / (rho * d), dz * sz / d])
        if dx > dz:
            return np.array([p[0] / rho, p[1] / rho, 0.0 * rho])
        return np.array([0.0 * rho, 0.0 * rho, sz + 0.0 * rho])


@dataclass(frozen=True)
class Sphere(_Implicit):
    """Solid sphere of ``radius`` [m] centred at O.

    Global chart (u, v) = (θ azimuth, φ polar angle from +z): p = R (sin φ cos θ, sin φ sin θ,
    cos φ). The tangent t1 is undefined at the poles (sin φ = 0).
    """

    radius: float

    coordinate_names = ("theta", "phi")

    @property
    def chart_radius(self) -> float:
        return 0.5 * self.radius

    def frame(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        ct, st = np.cos(u), np.sin(u)
        cp, sp = np.cos(v), np.sin(v)
        radial = np.array([sp * ct, sp * st, cp])
        R_OC = _columns([-st, ct, 0.0], [cp * ct, cp * st, -sp], -radial)
        return self.radius * radial, R_OC

    def frame_derivatives(self, u: float, v: float):
        """``frame(u, v)`` and its derivatives in closed form (as ``Cylinder.frame_derivatives``)."""
        p_OC, R_OC = self.frame(u, v)
        ct, st = np.cos(u), np.sin(u)
        cp, sp = np.cos(v), np.sin(v)
        d_radial = np.array([[-(sp * st), sp * ct, 0.0], [cp * ct, cp * st, -sp]])
        dR = np.empty((2, 3, 3))
        dR[0] = _columns([-ct, -st, 0.0], [-(cp * st), cp * ct, 0.0], -d_radial[0])
        dR[1] = _columns([0.0, 0.0, 0.0], [-(sp * ct), -(sp * st), -cp], -d_radial[1])
        return p_OC, R_OC, self.radius * d_radial, dR

    def frames_at(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``frame`` at every row of uv (n, 2) of floats at once: (p_OC (n, 3), R_OC (n, 3, 3))."""
        ct, st = np.cos(uv[:, 0]), np.sin(uv[:, 0])
        cp, sp = np.cos(uv[:, 1]), np.sin(uv[:, 1])
        radial = np.column_stack([sp * ct, sp * st, cp])
        R_OC = np.empty((len(uv), 3, 3))
        R_OC[:, 0, 0], R_OC[:, 1, 0], R_OC[:, 2, 0] = -st, ct, 0.0
        R_OC[:, 0, 1], R_OC[:, 1, 1], R_OC[:, 2, 1] = cp * ct, cp * st, -sp
        R_OC[:, :, 2] = -radial
        return self.radius * radial, R_OC

    def frame_derivatives_at(self, uv: np.ndarray):
        """``frame_derivatives`` at every row of uv (n, 2) at once (as ``Cylinder.frame_derivatives_at``)."""
        p_OC, R_OC = self.frames_at(uv)
        ct, st = np.cos(uv[:, 0]), np.sin(uv[:, 0])
        cp, sp = np.cos(uv[:, 1]), np.sin(uv[:, 1])
        d_radial = np.zeros((len(uv), 2, 3))
        d_radial[:, 0, 0], d_radial[:, 0, 1] = -(sp * st), sp * ct
        d_radial[:, 1, 0], d_radial[:, 1, 1], d_radial[:, 1, 2] = cp * ct, cp * st, -sp
        dR = np.zeros((len(uv), 2, 3, 3))
        dR[:, 0, 0, 0], dR[:, 0, 1, 0] = -ct, -st
        dR[:, 0, 0, 1], dR[:, 0, 1, 1] = -(cp * st), cp * ct
        dR[:, 1, 0, 1], dR[:, 1, 1, 1], dR[:, 1, 2, 1] = -(sp * ct), -(sp * st), -cp
        dR[:, :, :, 2] = -d_radial
        return p_OC, R_OC, self.radius * d_radial, dR

    def coordinate_error(self, u, v) -> str | None:
        """Why (u, v) is not a regular point of the parametrisation, or None."""
        if not 1e-6 < v < np.pi - 1e-6:
            return f"phi = {v:.6g} rad is at or beyond a pole (need 0 < phi < pi)"
        return None

    def coordinates_of(self, p_O) -> np.ndarray:
        return np.array([np.arctan2(p_O[1], p_O[0]), np.arctan2(np.hypot(p_O[0], p_O[1]), p_O[2])])

    def rough_distances(self, points_O: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.asarray(points_O, dtype=float), axis=1) - self.radius

    def phi(self, p):
        return _norm(p) - self.radius

    def phi_gradient(self, p) -> np.ndarray:
        return p / _norm(p)


@dataclass(frozen=True)
class Ellipsoid(_Implicit):
    """Solid ellipsoid with semi-axes ``radii`` (a, b, c) [m] along x, y, z of O.

    Global chart (u, v) = (θ, φ): p = (a sin φ cos θ, b sin φ sin θ, c cos φ); φ here is
    ‖(x/a, y/b, z/c)‖ − 1 (a level set, not a distance).
    """

    radii: tuple[float, float, float]

    coordinate_names = ("theta", "phi")

    @property
    def chart_radius(self) -> float:
        return 0.5 * min(self.radii)

    def frame(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        a, b, c = self.radii
        ct, st = np.cos(u), np.sin(u)
        cp, sp = np.cos(v), np.sin(v)
        p_OC = np.array([a * sp * ct, b * sp * st, c * cp])
        n = -normalized(np.array([b * c * sp * ct, a * c * sp * st, a * b * cp]))
        return p_OC, frame_from_normal(n, np.array([-a * st, b * ct, 0.0 * u]))

    def coordinate_error(self, u, v) -> str | None:
        if not 1e-6 < v < np.pi - 1e-6:
            return f"phi = {v:.6g} rad is at or beyond a pole (need 0 < phi < pi)"
        return None

    def coordinates_of(self, p_O) -> np.ndarray:
        a, b, c = self.radii
        x, y, z = np.asarray(p_O, float) / np.array([a, b, c])
        return np.array([np.arctan2(y, x), np.arctan2(np.hypot(x, y), z)])

    def closest(self, p_O) -> tuple[np.ndarray, np.ndarray]:
        """The nearest surface point and the inward normal there: x_k = a_k² p_k / (t + a_k²)
        with t the root of Σ (a_k p_k / (t + a_k²))² = 1 above −min a_k² (the normal
        through x passes through p): Newton's method outside, bisection inside."""
        r2 = np.square(self.radii)
        p = np.asarray(p_O, dtype=float)

        def g(t):
            return np.sum(r2 * (p / (t + r2)) ** 2) - 1.0

        if g(0.0) >= 0:  # outside: g is convex and decreasing, so Newton from 0 climbs to the root
            t = 0.0
            for _ in range(100):
                w = p / (t + r2)
                value, slope = np.sum(r2 * w * w) - 1.0, -2.0 * np.sum(r2 * w * w / (t + r2))
                step = -value / slope
                t += step
                if abs(step) <= 1e-16 * max(1.0, abs(t)) + 1e-300:
                    break
        else:  # inside: bisection between the pole of g and 0
            lo, hi = -r2.min() * (1 - 1e-12), 0.0
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if g(mid) > 0 else (lo, mid)
                if hi - lo <= 1e-15 * max(1.0, abs(hi)):
                    break
            t = 0.5 * (lo + hi)
        x = r2 * p / (t + r2)
        x = x / np.sqrt(np.sum(x * x / r2))  # exactly on the surface
        n = x / r2
        return x, -n / _norm(n)

    def rough_distances(self, points_O: np.ndarray) -> np.ndarray:
        P = np.asarray(points_O, dtype=float)
        r = np.array(self.radii)
        s = np.linalg.norm(P / r, axis=1)
        gradient = np.linalg.norm(P / r**2, axis=1) / np.maximum(s, 1e-300)
        return (s - 1.0) / np.maximum(gradient, 1e-300)

    def phi(self, p):
        a, b, c = self.radii
        s = np.array([p[0] / a, p[1] / b, p[2] / c])
        return _norm(s) - 1.0

    def phi_gradient(self, p) -> np.ndarray:
        a, b, c = self.radii
        s = np.array([p[0] / a, p[1] / b, p[2] / c])
        return np.array([s[0] / a, s[1] / b, s[2] / c]) / _norm(s)


@dataclass(frozen=True)
class Capsule(_Implicit):
    """Solid capsule: the points within ``radius`` [m] of the segment of ``length`` [m]
    along z of O, centred at O (Drake's ``Capsule(radius, length)``). Local charts only."""

    radius: float
    length: float

    coordinate_names = ("du", "dv")

    @property
    def chart_radius(self) -> float:
        return 0.5 * self.radius

    def rough_distances(self, points_O: np.ndarray) -> np.ndarray:
        P = np.asarray(points_O, dtype=float).copy()
        P[:, 2] -= np.clip(P[:, 2], -self.length / 2, self.length / 2)
        return np.linalg.norm(P, axis=1) - self.radius

    def _axis_offset(self, p):
        half = self.length / 2
        z = p[2]
        z_c = half if z > half else (-half if z < -half else z)
        return np.array([p[0], p[1], z - z_c])

    def phi(self, p):
        return _norm(self._axis_offset(p)) - self.radius

    def phi_gradient(self, p) -> np.ndarray:
        d = self._axis_offset(p)
        return d / _norm(d)


@dataclass(frozen=True)
class RoundedBox(_Implicit):
    """Solid box of outer ``size`` (x, y, z) [m] centred at O, its edges and corners rounded
    with ``edge_radius`` [m] (the Minkowski sum of a box and a sphere). Local charts only."""

    size: tuple[float, float, float]
    edge_radius: float

    coordinate_names = ("du", "dv")

    @property
    def chart_radius(self) -> float:
        return 0.25 * min(self.size)

    def rough_distances(self, points_O: np.ndarray) -> np.ndarray:
        r = self.edge_radius
        q = np.abs(np.asarray(points_O, dtype=float)) - (np.array(self.size) / 2 - r)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0) - r

    def _q(self, p):
        r = self.edge_radius
        return [abs(p[k]) - (self.size[k] / 2 - r) for k in range(3)]

    def phi(self, p):
        q = self._q(p)
        outside = [qk if qk > 0 else 0.0 * qk for qk in q]
        inside = max(q[0], q[1], q[2])
        inside = inside if inside < 0 else 0.0 * inside
        return np.sqrt(sum(o * o for o in outside) + 1e-300) + inside - self.edge_radius

    def phi_gradient(self, p) -> np.ndarray:
        q = self._q(p)
        signs = [1.0 if p[k] >= 0 else -1.0 for k in range(3)]
        if max(q[0], q[1], q[2]) > 0:
            outside = [qk if qk > 0 else 0.0 * qk for qk in q]
            length = np.sqrt(sum(o * o for o in outside))
            return np.array([signs[k] * outside[k] / length for k in range(3)])
        k = int(np.argmax([scalar_value(qk) for qk in q]))
        g = [0.0 * q[0]] * 3
        g[k] = signs[k] + 0.0 * q[k]
        return np.array(g)


