"""Charts: the contact coordinates (u, v) of a surface, generic over float and AutoDiffXd.

A chart answers ``frame(u, v) → (p_OC, R_OC)`` in the object frame O: the contact point
[m] and the contact frame C as columns [t1, t2, n], with n the *inward* unit normal (the
direction a finger pushes) and t2 = n × t1, so C is right-handed. That is all SGI asks of
an object's surface; the analytic shapes' global charts (``objects.analytic``) follow the
same contract.

Local charts are centred on a contact: (u, v) = (du, dv) [m] along the tangents e1, e2 of
a basis [e1, e2, e3] at the centre o (e3 the inward normal there), and the surface is a
height field over that tangent plane,

    p(u, v) = o + u e1 + v e2 + h(u, v) e3.

``HeightFieldChart`` has h explicit (a quadric fitted to a mesh); ``ImplicitChart`` solves
φ(p(u, v)) = 0 for h (an analytic shape's implicit function). In both, n is the unit
normal of the height field (``HeightFieldChart``) or −∇φ/‖∇φ‖ (``ImplicitChart``), and
t1 = e1 projected on the tangent plane and normalised, so at the centre C = [e1, e2, e3].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# A surface whose normal turns more than this between two charts a step apart has an edge
# there (init's crease checks, SGI's re-centring).
CREASE_ANGLE = np.radians(5.0)
# Faces more than this apart meet at a feature edge (a box's, a rim), which init's fit keeps
# contacts off. Coarse meshes of smooth objects have none (robosuite's lemon and sphere8, our
# rock and bottle: facets at most 24° apart); boxes, a can's or cylinder's rims, robosuite's
# hexagonal bottle have 57 to 482.
FEATURE_EDGE_ANGLE = np.radians(30.0)


def normalized(v):
    """v / ‖v‖ (generic scalar)."""
    return v / np.sqrt(v @ v)


def _cross(a, b) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def frame_from_normal(n, e1) -> np.ndarray:
    """[t1, t2, n] as columns: t1 = e1 projected on the plane ⟂ n, normalised; t2 = n × t1."""
    t1 = normalized(e1 - (e1 @ n) * n)
    return np.array([t1, _cross(n, t1), n]).T


def frame_derivative(e1, t1, n, dn) -> np.ndarray:
    """∂[t1, t2, n] (3, 3, columns) of ``frame_from_normal(n, e1)`` with e1 fixed, from ∂n:
    t1 = s / ‖s‖ with s = e1 − (e1·n) n, so ∂t1 = (∂s − t1 (t1·∂s)) / ‖s‖, and t2 = n × t1."""
    s = e1 - (e1 @ n) * n
    ds = -(e1 @ dn) * n - (e1 @ n) * dn
    dt1 = (ds - (t1 @ ds) * t1) / np.sqrt(s @ s)
    return np.column_stack([dt1, _cross(dn, t1) + _cross(n, dt1), dn])


def basis_from_normal(n: np.ndarray, e1_hint: np.ndarray | None = None) -> np.ndarray:
    """A right-handed float basis [e1, e2, n] (columns) around the unit normal ``n``;
    e1 follows ``e1_hint`` where it is not (nearly) parallel to n."""
    n = np.asarray(n, dtype=float)
    for hint in ([] if e1_hint is None else [np.asarray(e1_hint, float)]) + [np.eye(3)[np.argmin(np.abs(n))]]:
        t = hint - (hint @ n) * n
        if np.linalg.norm(t) > 1e-6 * max(np.linalg.norm(hint), 1e-300):
            return frame_from_normal(n, t)
    raise ValueError("no tangent direction")  # unreachable: the axis least aligned with n works


class ChartError(FloatingPointError):
    """A point a chart cannot reach: the surface stops being a height field over it there
    (an edge, such as a cylinder's rim)."""


@dataclass(frozen=True)
class HeightFieldChart:
    """p(u, v) = o + u e1 + v e2 + h(u, v) e3 with the quadric
    h = c0 + c1 u + c2 v + c3 u² + c4 u v + c5 v² (``coeffs``), valid for √(u² + v²) ≤
    ``radius`` [m]. ``basis`` holds [e1, e2, e3] as columns (e3 inward)."""

    origin: np.ndarray
    basis: np.ndarray
    coeffs: np.ndarray
    radius: float

    coordinate_names = ("du", "dv")

    def height(self, u, v):
        c = self.coeffs
        return c[0] + c[1] * u + c[2] * v + c[3] * u * u + c[4] * u * v + c[5] * v * v

    def frame(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        c = self.coeffs
        e1, e2, e3 = self.basis.T
        h = self.height(u, v)
        h_u = c[1] + 2 * c[3] * u + c[4] * v
        h_v = c[2] + c[4] * u + 2 * c[5] * v
        p_OC = self.origin + u * e1 + v * e2 + h * e3
        n = normalized(_cross(e1 + h_u * e3, e2 + h_v * e3))  # = e3 where the patch is flat
        return p_OC, frame_from_normal(n, e1)

    def frame_derivatives(self, u: float, v: float):
        """``frame(u, v)`` and its derivatives in closed form (floats): (p_OC (3,), R_OC (3, 3),
        ∂p_OC/∂(u, v) (2, 3), ∂R_OC/∂(u, v) (2, 3, 3)). With a = ∂p/∂u = e1 + h_u e3, b = ∂p/∂v
        = e2 + h_v e3 and m = a × b: ∂n = (∂m − n (n·∂m)) / ‖m‖, and t1 = s / ‖s‖ with
        s = e1 − (e1·n) n, t2 = n × t1 differentiated alike (tests/test_sensitivity.py checks
        them against AutoDiffXd through ``frame``)."""
        c = self.coeffs
        e1, e2, e3 = self.basis.T
        u, v = float(u), float(v)
        h_u = c[1] + 2 * c[3] * u + c[4] * v
        h_v = c[2] + c[4] * u + 2 * c[5] * v
        p_OC, R_OC = self.frame(u, v)
        t1, _, n = R_OC.T
        a, b = e1 + h_u * e3, e2 + h_v * e3
        m = _cross(a, b)
        norm_m = np.sqrt(m @ m)
        dR = np.empty((2, 3, 3))
        # ∂a, ∂b along u and v: the height's second derivatives along e3.
        for k, (da, db) in enumerate(((2 * c[3] * e3, c[4] * e3), (c[4] * e3, 2 * c[5] * e3))):
            dm = _cross(da, b) + _cross(a, db)
            dR[k] = frame_derivative(e1, t1, n, (dm - (n @ dm) * n) / norm_m)
        return p_OC, R_OC, np.array([a, b]), dR

    def coordinate_error(self, u, v) -> str | None:
        return _beyond(u, v, self.radius)


@dataclass(frozen=True)
class ImplicitChart:
    """The local chart of the surface φ = 0 of ``shape`` (φ < 0 inside; ``shape.phi(p)``
    and ``shape.phi_gradient(p)`` generic over the scalar type) centred at ``origin``.

    h is found by Newton's method along e3 in floats, then one more Newton step is taken in
    the caller's scalar type from that converged value: the value does not change, and with
    AutoDiffXd the step carries exactly the implicit-function derivative ∂h = −∂φ/(∇φ·e3).
    """

    shape: object
    origin: np.ndarray
    basis: np.ndarray
    radius: float

    coordinate_names = ("du", "dv")
    tolerance = 1e-14  # m: Newton's stopping step on h

    def _height(self, u: float, v: float) -> float:
        """h with φ(o + u e1 + v e2 + h e3) = 0: Newton's method, and bisection over
        |h| ≤ 2·radius where Newton cycles (a piecewise-smooth φ, e.g. at a cylinder's rim)."""
        e1, e2, e3 = self.basis.T
        base = self.origin + u * e1 + v * e2
        phi = self.shape.phi
        h = 0.0
        for _ in range(30):
            p = base + h * e3
            slope = self.shape.phi_gradient(p) @ e3
            if not abs(slope) > 1e-12:
                break
            step = phi(p) / slope
            h -= step
            if abs(step) < self.tolerance:
                return h
        lo, hi = -2 * self.radius, 2 * self.radius  # φ > 0 outside (h < 0), < 0 inside
        if not (phi(base + lo * e3) > 0 > phi(base + hi * e3)):
            raise ChartError(f"the surface is not a height field over this chart at (du, dv) "
                                     f"= ({u:.6g}, {v:.6g}) m")
        while hi - lo > self.tolerance:
            mid = 0.5 * (lo + hi)
            if phi(base + mid * e3) > 0:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    def frame(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        e1, e2, e3 = self.basis.T
        h0 = self._height(scalar_value(u), scalar_value(v))
        base = self.origin + u * e1 + v * e2
        p0 = base + h0 * e3
        h = h0 - self.shape.phi(p0) / (self.shape.phi_gradient(p0) @ e3)
        p_OC = base + h * e3
        n = -normalized(self.shape.phi_gradient(p_OC))
        return p_OC, frame_from_normal(n, e1)

    def frame_derivatives(self, u: float, v: float):
        """``frame(u, v)`` and its derivatives (floats), as ``HeightFieldChart.frame_derivatives``:
        ∂p/∂u = e1 + h_u e3 with h_u = −(g·e1)/(g·e3), g = ∇φ (the implicit function), and
        ∂n = −(∂g − n (n·∂g))/‖g‖ with ∂g = ∇²φ ∂p, the Hessian ∇²φ by AutoDiffXd through
        ``phi_gradient`` at the one point (not through the whole chart: Newton, the frame)."""
        from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

        e1, e2, e3 = self.basis.T
        p_OC, R_OC = self.frame(u, v)
        t1, _, n = R_OC.T
        g = np.asarray(self.shape.phi_gradient(p_OC), dtype=float)
        hessian = ExtractGradient(np.asarray(self.shape.phi_gradient(InitializeAutoDiff(p_OC).flatten()),
                                             dtype=object))
        slope = g @ e3
        dp = np.array([e1 - (g @ e1) / slope * e3, e2 - (g @ e2) / slope * e3])
        norm_g = np.sqrt(g @ g)
        dR = np.empty((2, 3, 3))
        for k in range(2):
            dg = hessian @ dp[k]
            dR[k] = frame_derivative(e1, t1, n, -(dg - (n @ dg) * n) / norm_g)
        return p_OC, R_OC, dp, dR

    def coordinate_error(self, u, v) -> str | None:
        if beyond := _beyond(u, v, self.radius):
            return beyond
        try:
            self._height(float(u), float(v))
        except FloatingPointError as err:
            return str(err)
        return None


def _beyond(u, v, radius: float) -> str | None:
    r = float(np.hypot(u, v))
    if r > radius:
        return f"(du, dv) is {r * 1e3:.3g} mm from the chart's centre, beyond its {radius * 1e3:.3g} mm"
    return None


def scalar_value(x) -> float:
    """The float value of a float or an AutoDiffXd."""
    return float(x.value()) if hasattr(x, "value") else float(x)


def shared_chart(charts, method: str):
    """The one chart serving every contact in ``charts`` when it has ``method`` (a global
    chart's all-contacts-at-once form: ``frames_at``, ``frame_derivatives_at``), else None."""
    first = charts[0] if len(charts) else None
    return first if hasattr(first, method) and all(chart is first for chart in charts) else None


def stacked_patches(charts) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(origins (n, 3), bases (n, 3, 3), coeffs (n, 6)) of ``charts`` when every one is a
    ``HeightFieldChart`` (the compiled ``height_fields`` take them so), else None; a
    ``PatchCharts`` has them stacked already."""
    stacked = getattr(charts, "stacked", None)
    if stacked is not None:
        return stacked
    if not len(charts) or not all(type(chart) is HeightFieldChart for chart in charts):
        return None
    return tuple(np.array([getattr(c, name) for c in charts], dtype=float)
                 for name in ("origin", "basis", "coeffs"))


class PatchCharts(tuple):
    """A tuple of ``HeightFieldChart``s (one per contact) that keeps their arrays stacked
    (``stacked_patches``' answer, made once: SGI's frames and their derivatives read it a few
    times an iteration, the charts change only when re-centred)."""

    def __new__(cls, charts):
        self = super().__new__(cls, charts)
        self.stacked = stacked_patches(tuple(self))
        return self


def chart_frames(charts, uv) -> tuple[np.ndarray, np.ndarray]:
    """Contact positions (nc, 3) and frames (nc, 3, 3): contact i in ``charts[i]`` at uv[i]
    (in floats all at once where one global chart with ``frames_at`` serves every contact, or
    every chart is a quadric patch: ``height_fields``)."""
    if getattr(uv, "dtype", None) == np.float64:
        shared = shared_chart(charts, "frames_at")
        if shared is not None:
            return shared.frames_at(uv)
        patches = stacked_patches(charts)  # a mesh's or a cloud's patches: compiled, all at once
        if patches is not None:
            from .height_fields import frames

            return frames(*patches, np.ascontiguousarray(uv))
    frames = [chart.frame(u, v) for chart, (u, v) in zip(charts, uv, strict=True)]
    return np.array([p for p, _ in frames]), np.array([R for _, R in frames])


def shape_operator(chart, u: float = 0.0, v: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The local second-order shape at chart point (u, v): (principal curvatures κ1 ≥ κ2
    [1/m], principal directions (3, 2) in O as columns). Positive κ bends toward the inward
    normal (a convex object: a sphere of radius R has κ = 1/R twice, a cylinder 1/R and 0).

    From AutoDiffXd through the chart's own ``frame``: with T = [t1, t2], P = ∂p/∂(u, v) and
    N = ∂n/∂(u, v), the shape operator in the tangent basis is S = −(TᵀN)(TᵀP)⁻¹ (dn = −S dp).
    """
    from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

    p_ad, R_ad = chart.frame(*InitializeAutoDiff(np.array([u, v], dtype=float)).flatten())
    P = ExtractGradient(p_ad)
    N = ExtractGradient(R_ad[:, 2])
    R = np.array([[scalar_value(x) for x in row] for row in R_ad])
    T = R[:, :2]
    S = -(T.T @ N) @ np.linalg.inv(T.T @ P)
    S = 0.5 * (S + S.T)  # symmetric in an orthonormal tangent basis (up to rounding)
    kappa, W = np.linalg.eigh(S)
    return kappa[::-1], T @ W[:, ::-1]


class FittedCharts:
    """The queries of a surface whose charts are fitted to data (a mesh's vertices, a cloud's
    points) from its ``fit(p_O, e1_hint) → (HeightFieldChart, rms)`` and its ``vertices``,
    outward ``normals`` and their KD-tree ``tree``."""

    def rough_distances(self, points_O: np.ndarray) -> np.ndarray:
        """Signed distances [m] (> 0 outside) of many points, roughly: to the tangent plane of
        each point's nearest vertex (for searches that need thousands of them; ``closest``
        is the accurate query)."""
        points = np.asarray(points_O, dtype=float)
        _, index = self.tree.query(points)
        return np.einsum("ij,ij->i", points - self.vertices[index], self.normals[index])

    @staticmethod
    def _query(p_O, e1_hint) -> tuple[np.ndarray, np.ndarray, bool]:
        """(p (3,), hint (3,), has_hint): a fit's arguments checked (ValueError if p is not finite)."""
        p = np.asarray(p_O, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)):
            raise ValueError(f"the query point {p_O!r} is not finite")
        if e1_hint is None:
            return p, np.zeros(3), False
        return p, np.asarray(e1_hint, dtype=float).reshape(3), True

    @classmethod
    def _queries(cls, points_O, e1_hints) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``_query`` of many: (P (n, 3), hints (n, 3), has_hint (n,)), checked at once (the
        same ValueError, for the first point that is not finite)."""
        e1_hints = list(e1_hints)
        try:
            P = np.asarray(points_O, dtype=float).reshape(-1, 3)
        except (TypeError, ValueError):
            P = None
        if P is None or len(P) != len(e1_hints) or not np.isfinite(P).all():
            for p, hint in zip(points_O, e1_hints, strict=True):
                cls._query(p, hint)  # (raises at the first point it refuses)
            raise ValueError(f"the query points are not an (n, 3) array of {len(e1_hints)} points")
        has = np.array([hint is not None for hint in e1_hints], dtype=bool)
        if has.all():
            hints = np.asarray(e1_hints, dtype=float).reshape(-1, 3)
        else:
            hints = np.array([np.zeros(3) if hint is None else np.asarray(hint, dtype=float).reshape(3)
                              for hint in e1_hints]).reshape(-1, 3)
        return P, hints, has

    def local_chart(self, p_O: np.ndarray, e1_hint: np.ndarray | None = None) -> HeightFieldChart:
        """The local chart around the surface point nearest ``p_O`` [m, frame O]; see ``fit``."""
        return self.fit(p_O, e1_hint)[0]

    def local_charts(self, points_O, e1_hints) -> tuple[HeightFieldChart, ...]:
        """``local_chart`` at each of ``points_O`` with its hint (``fit_many`` where the surface
        has it: the same charts)."""
        fit_many = getattr(self, "fit_many", None)
        if fit_many is not None:
            return PatchCharts(chart for chart, _ in fit_many(points_O, e1_hints))
        return PatchCharts(self.local_chart(p, hint) for p, hint in zip(points_O, e1_hints, strict=True))

    def closest(self, p_O: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(point (3,) [m], inward unit normal (3,)) in frame O: the local chart's frame at (0, 0)."""
        p, R = self.local_chart(p_O).frame(0.0, 0.0)
        return p, R[:, 2]

    def closest_many(self, points_O: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """``closest`` at each of ``points_O`` (n, 3), the charts fitted all at once
        (``local_charts``): the same answers."""
        out = []
        for chart in self.local_charts(points_O, [None] * len(points_O)):
            p, R = chart.frame(0.0, 0.0)
            out.append((p, R[:, 2]))
        return out
