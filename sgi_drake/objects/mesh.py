"""Triangle-mesh objects: local surface charts and convex pieces (reading is ``mesh_file``).

``MeshSurface`` gives SGI its contact coordinates on a mesh: around a contact it fits a
smooth quadric height field (``charts.HeightFieldChart``) to the nearby vertices and vertex
normals, so the contact point, its normal and their derivatives vary smoothly instead of
jumping from facet to facet. ``convex_pieces`` splits a non-convex mesh into convex pieces
(CoACD) for collision geometry, cached on disk. ``load_mesh``, ``read_mesh``,
``prepare_mesh`` and ``mass_properties`` (from ``mesh_file``) are public here too.

All lengths are metres; a mesh's coordinates are in its own frame M or, once shifted so
that the centre of mass is the origin, in the object frame O.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
from importlib import metadata
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..jit import kernel
from .cache import cache_roots, create_unique, usable_dir
from .charts import FEATURE_EDGE_ANGLE, FittedCharts, HeightFieldChart
from .height_fields import _dot, _frame_from_normal, _height
from .mesh_file import (  # noqa: F401  (the reading's names, public here too)
    MAX_SCALE,
    MAX_TRIANGLES,
    MESH_EXTENSIONS,
    MIN_SCALE,
    MeshError,
    _name,
    is_closed,
    load_mesh,
    mass_properties,
    prepare_mesh,
    read_mesh,
)

# ----------------------------------------------------------------------------- local charts

# A patch missing its vertices by more than this fraction of its radius (RMS) is no model of
# the surface there (smooth meshes stay under 0.04: the bottle, rock, lemon) and gives way to
# the closest facet's plane.
MAX_FIT_RMS = 0.1
# … or whose point nearest a query is farther from it (or nearer) than the mesh's closest point
# by more than this [m] (smooth meshes: under 2.4 mm, the lemon's queries up to 3 cm off, 0.6 mm
# within 2 mm of it; the milk carton's top: 4.6 cm).
MAX_EXCESS = 0.003
FACET_CUTS_MAX = 64  # a large triangle is cut into at most this many² pieces for the closest-facet index
BRUTE_FORCE_PIECES = 2048  # a mesh of up to this many pieces is searched whole, not through its tree
TIE = 1e-12  # relative: squared distances this close are a tie between facets (see _facing)
ROUGH_EXACT_BELOW = 0.02  # m: rough distances under this are computed exactly




@kernel
def _basis(n, hint, has_hint):
    """charts.basis_from_normal(n, hint if has_hint else None), the same rule."""
    if has_hint:
        t = hint - _dot(hint, n) * n
        if np.sqrt(_dot(t, t)) > 1e-6 * max(np.sqrt(_dot(hint, hint)), 1e-300):
            return _frame_from_normal(n, t)
    k = 0
    for i in range(1, 3):
        if abs(n[i]) < abs(n[k]):
            k = i
    axis = np.zeros(3)
    axis[k] = 1.0
    return _frame_from_normal(n, axis - _dot(axis, n) * n)


@kernel
def _closest_on_triangle(p, a, b, c):
    """The point of triangle abc closest to p (Ericson, Real-Time Collision Detection 5.1.5),
    as barycentric weights (wa, wb, wc); scalar code, no temporaries."""
    ab0, ab1, ab2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    ac0, ac1, ac2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    ap0, ap1, ap2 = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    d1 = ab0 * ap0 + ab1 * ap1 + ab2 * ap2
    d2 = ac0 * ap0 + ac1 * ap1 + ac2 * ap2
    if d1 <= 0 and d2 <= 0:
        return 1.0, 0.0, 0.0
    bp0, bp1, bp2 = p[0] - b[0], p[1] - b[1], p[2] - b[2]
    d3 = ab0 * bp0 + ab1 * bp1 + ab2 * bp2
    d4 = ac0 * bp0 + ac1 * bp1 + ac2 * bp2
    if d3 >= 0 and d4 <= d3:
        return 0.0, 1.0, 0.0
    vc = d1 * d4 - d3 * d2
    if vc <= 0 and d1 >= 0 and d3 <= 0:
        t = d1 / (d1 - d3)
        return 1.0 - t, t, 0.0
    cp0, cp1, cp2 = p[0] - c[0], p[1] - c[1], p[2] - c[2]
    d5 = ab0 * cp0 + ab1 * cp1 + ab2 * cp2
    d6 = ac0 * cp0 + ac1 * cp1 + ac2 * cp2
    if d6 >= 0 and d5 <= d6:
        return 0.0, 0.0, 1.0
    vb = d5 * d2 - d1 * d6
    if vb <= 0 and d2 >= 0 and d6 <= 0:
        t = d2 / (d2 - d6)
        return 1.0 - t, 0.0, t
    va = d3 * d6 - d5 * d4
    if va <= 0 and d4 - d3 >= 0 and d5 - d6 >= 0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return 0.0, 1.0 - t, t
    denom = 1.0 / (va + vb + vc)
    return va * denom, vb * denom, vc * denom


@kernel
def _cholesky_solve(M, rhs):
    """x with M x = rhs for a symmetric positive definite M; ok False if M is not."""
    n = M.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 1e-14 * M[j, j]:
            return rhs, False
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    y = np.empty(n)
    for i in range(n):
        s = rhs[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return x, True


_NB = 10  # the fit's basis: 1, u, v, u², uv, v², u³, u²v, uv², v³


@kernel
def _accumulate(M, rhs, phi, target, w):
    """Add w (phi·x − target)² to the normal equations (upper triangle of M only)."""
    for i in range(_NB):
        if phi[i] != 0.0:
            wp = w * phi[i]
            rhs[i] += wp * target
            for j in range(i, _NB):
                M[i, j] += wp * phi[j]


@kernel
def _quadric_fit(o, B, sel, V, N, radius, cos_feature, fallback, slope_weight):
    """The quadric of HeightFieldChart (basis B at o) that is the second-order Taylor
    expansion at o of a cubic height field fitted by weighted least squares to the selected
    vertices' heights and their inward normals' slopes (Gaussian weights of width radius/2):
    the cubic terms take up the change of curvature across the patch, which would otherwise
    tilt the fitted normal and bias the curvature at o. Vertices whose normal is over the
    feature angle from e3 (another face across a crease, or the far side of a thin part) are
    left out; ``fallback`` holds the closest triangle's corners and inward normal, used when
    fewer than 6 vertices remain. Returns (coeffs [m, 1, 1/m], the quadric's weighted RMS
    height residual at the vertices [m], vertices used, nearest left-out vertex's tangential
    distance [m], ok)."""
    e1 = B[:, 0]
    e2 = B[:, 1]
    e3 = B[:, 2]
    s = radius  # coordinates are fitted in units of the radius: a well-conditioned system
    M = np.zeros((_NB, _NB))
    rhs = np.zeros(_NB)
    phi = np.zeros(_NB)
    used = 0
    total = 0.0
    rejected = np.inf
    abc = np.empty((sel.size, 4))
    for j in range(sel.size):
        i = sel[j]
        x0, x1, x2 = V[i, 0] - o[0], V[i, 1] - o[1], V[i, 2] - o[2]
        a = (x0 * e1[0] + x1 * e1[1] + x2 * e1[2]) / s
        b = (x0 * e2[0] + x1 * e2[1] + x2 * e2[2]) / s
        c = (x0 * e3[0] + x1 * e3[1] + x2 * e3[2]) / s
        mx = -(N[i, 0] * e1[0] + N[i, 1] * e1[1] + N[i, 2] * e1[2])
        my = -(N[i, 0] * e2[0] + N[i, 1] * e2[1] + N[i, 2] * e2[2])
        mz = -(N[i, 0] * e3[0] + N[i, 1] * e3[1] + N[i, 2] * e3[2])
        abc[j, 3] = -1.0
        if not mz > cos_feature:
            if mz > -0.5:  # across a crease (not the far side of a thin part): the patch ends
                rejected = min(rejected, s * np.sqrt(a * a + b * b))
            continue
        w = np.exp(-2.0 * (a * a + b * b))
        abc[j, 0] = a
        abc[j, 1] = b
        abc[j, 2] = c
        abc[j, 3] = w
        aa = a * a
        ab = a * b
        bb = b * b
        phi[:] = (1.0, a, b, aa, ab, bb, aa * a, aa * b, a * bb, bb * b)
        _accumulate(M, rhs, phi, c, w)
        # Slopes h_u = −m·e1 / m·e3 (the height field's normal ∝ −h_u e1 − h_v e2 + e3),
        # weighted as heights over √slope_weight × radius.
        phi[:] = (0.0, 1.0, 0.0, 2 * a, b, 0.0, 3 * aa, 2 * ab, bb, 0.0)
        _accumulate(M, rhs, phi, -mx / mz, slope_weight * w)
        phi[:] = (0.0, 0.0, 1.0, 0.0, a, 2 * b, 0.0, aa, 2 * ab, 3 * bb)
        _accumulate(M, rhs, phi, -my / mz, slope_weight * w)
        used += 1
        total += w
    # A weak pull of the curvature (and a firmer one of the cubic terms) to zero: it only
    # matters where the vertices leave them undetermined (few, or all on one side).
    ridge2 = 1e-9 * total
    ridge3 = 1e-5 * total
    if used < 6:  # too few vertices on this side of a crease: the closest facet, flat
        for k in range(3):
            x = fallback[k] - o
            a = _dot(x, e1) / s
            b = _dot(x, e2) / s
            phi[:] = (1.0, a, b, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            _accumulate(M, rhs, phi, _dot(x, e3) / s, 1.0)
        m = fallback[3]
        mz = _dot(m, e3)
        if mz > 1e-6:
            phi[:] = (0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            _accumulate(M, rhs, phi, -_dot(m, e1) / mz, 1.0)
            phi[:] = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            _accumulate(M, rhs, phi, -_dot(m, e2) / mz, 1.0)
        ridge2 = 1e-3 * (total + 3.0)
        ridge3 = 1.0 * (total + 3.0)
    for k in range(3, 6):
        M[k, k] += ridge2
    for k in range(6, _NB):
        M[k, k] += ridge3
    for i in range(_NB):
        for j in range(i):
            M[i, j] = M[j, i]
    k_scaled, ok = _cholesky_solve(M, rhs)
    coeffs = np.empty(6)
    coeffs[0] = s * k_scaled[0]
    coeffs[1] = k_scaled[1]
    coeffs[2] = k_scaled[2]
    coeffs[3] = k_scaled[3] / s
    coeffs[4] = k_scaled[4] / s
    coeffs[5] = k_scaled[5] / s
    sq = 0.0
    for j in range(sel.size):
        w = abc[j, 3]
        if w >= 0:
            a = abc[j, 0]
            b = abc[j, 1]
            r = (k_scaled[0] + k_scaled[1] * a + k_scaled[2] * b + k_scaled[3] * a * a
                 + k_scaled[4] * a * b + k_scaled[5] * b * b - abc[j, 2])
            sq += w * r * r
    rms = s * np.sqrt(sq / total) if used > 0 else 0.0
    return coeffs, rms, used, rejected, ok


@kernel
def _project(c, q, radius):
    """(u, v) of the patch point closest to q (patch coordinates), within the radius."""
    u = q[0]
    v = q[1]
    for _ in range(10):
        h, hu, hv = _height(c, u, v)
        r0 = u - q[0]
        r1 = v - q[1]
        r2 = h - q[2]
        a11 = 1 + hu * hu
        a12 = hu * hv
        a22 = 1 + hv * hv
        g1 = r0 + hu * r2
        g2 = r1 + hv * r2
        det = a11 * a22 - a12 * a12
        du = (a22 * g1 - a12 * g2) / det
        dv = (a11 * g2 - a12 * g1) / det
        u -= du
        v -= dv
        rho = np.sqrt(u * u + v * v)
        if rho > radius:
            u *= radius / rho
            v *= radius / rho
        if abs(du) + abs(dv) < 1e-14 * radius:
            break
    return u, v


@kernel
def _distances(V, idx, count, origin):
    """|V[idx[j]] − origin| [m] for the first ``count`` indices."""
    d_o = np.empty(count)
    for j in range(count):
        d = 0.0
        for m in range(3):
            d += (V[idx[j], m] - origin[m]) ** 2
        d_o[j] = np.sqrt(d)
    return d_o


@kernel
def _principal_curvature(c):
    """The largest |principal curvature| [1/m] of the quadric at (0, 0) (slopes ~0)."""
    mean = c[3] + c[5]
    return abs(mean) + np.sqrt((c[3] - c[5]) ** 2 + c[4] * c[4])


@kernel
def _squared_distance(p, a, b, c):
    """(|p − x|², wa, wb, wc): the point x = wa a + wb b + wc c of triangle abc closest to p
    (scalar code, no temporaries)."""
    wa, wb, wc = _closest_on_triangle(p, a, b, c)
    d = 0.0
    for m in range(3):
        d += (wa * a[m] + wb * b[m] + wc * c[m] - p[m]) ** 2
    return d, wa, wb, wc


@kernel
def _on_triangle(a, b, c, wa, wb, wc):
    """The point wa a + wb b + wc c (3,)."""
    x = np.empty(3)
    for m in range(3):
        x[m] = wa * a[m] + wb * b[m] + wc * c[m]
    return x


@kernel
def _facing(p, x, n):
    """(p − x)·n: how squarely facet normal n (outward) faces p from x, to break a tie between
    facets that share the closest point (an edge, a corner): the one p lies above wins."""
    return (p[0] - x[0]) * n[0] + (p[1] - x[1]) * n[1] + (p[2] - x[2]) * n[2]


@kernel
def _near_facet(p, idx, dist, count, V, F, VF, FN, FC, FB):
    """(squared distance, facet, point): the closest point to p on the triangles around its
    4 nearest vertices ``idx`` (``dist`` away; the usual answer; not always the closest facet of a coarse
    mesh, whose large triangles may pass nearer p than their corners); the first vertex and one
    of its facets if all those are slivers."""
    n = min(4, count)
    best, face, point, _ = _nearer_facet(p, idx, dist, n, V, F, VF, FN, FC, FB, np.inf, 0.0)
    if face < 0:
        return best, VF[idx[0], 0], V[idx[0]].copy()
    return best, face, point


@kernel
def _nearer_facet(p, idx, dist, count, V, F, VF, FN, FC, FB, known, longest_edge):
    """(squared distance, facet, point, sure): a facet nearer p than ``known`` [m] among those
    around the ``count`` nearest vertices ``idx`` (``dist`` away, ascending) — facet −1 if
    none is — and whether that is certain: a facet nearer than ``known`` has every point
    within ``longest_edge`` of its corners, so a corner among the nearest if the farthest of
    them is beyond ``known`` + ``longest_edge`` (or if they are all the mesh's)."""
    best = known * known
    found = -1
    point = np.zeros(3)
    facing = -np.inf
    limit = known + longest_edge
    for j in range(count):
        if dist[j] > limit:
            break
        for k in range(VF.shape[1]):
            f = VF[idx[j], k]
            if f < 0:
                break
            r2 = 0.0
            for m in range(3):
                r2 += (FC[f, m] - p[m]) ** 2
            reach = np.sqrt(r2) - FB[f]  # no nearer than this: the facet's bounding sphere
            if (reach > 0 and reach * reach > best * (1 + TIE)) or _dot(FN[f], FN[f]) == 0.0:
                continue  # (a tie may still win: _exact_facet's rule)
            d, wa, wb, wc = _squared_distance(p, V[F[f, 0]], V[F[f, 1]], V[F[f, 2]])
            if d <= best * (1 + TIE) and (found >= 0 or d < best):
                x = _on_triangle(V[F[f, 0]], V[F[f, 1]], V[F[f, 2]], wa, wb, wc)
                a = _facing(p, x, FN[f])
                if d < best * (1 - TIE) or a > facing:
                    best, found, point, facing = min(d, best), f, x, a
    sure = count == V.shape[0] or dist[count - 1] > limit
    return best, found, point, sure


@kernel
def _exact_facet(p, candidates, T, centres, bounds, normals, best):
    """(squared distance, index into T, point) of the closest of the ``candidates`` among the
    triangles T (k, 3, 3) nearer p than √``best`` (index −1 if none is): a triangle within
    ``bounds`` of its centre is skipped once |p − centre| − bound exceeds the best so far."""
    found = -1
    point = np.zeros(3)
    facing = -np.inf
    for j in range(candidates.size):
        i = candidates[j]
        r2 = 0.0
        for m in range(3):
            r2 += (centres[i, m] - p[m]) ** 2
        reach = np.sqrt(r2) - bounds[i]
        if reach > 0 and reach * reach > best * (1 + TIE):
            continue
        d, wa, wb, wc = _squared_distance(p, T[i, 0], T[i, 1], T[i, 2])
        if d <= best * (1 + TIE) and (found >= 0 or d < best):
            x = _on_triangle(T[i, 0], T[i, 1], T[i, 2], wa, wb, wc)
            a = _facing(p, x, normals[i])
            if d < best * (1 - TIE) or a > facing:
                best, found, point, facing = min(d, best), i, x, a
    return best, found, point


@kernel
def _exact_facets(P, candidates, best, T, centres, bounds, normals):
    """``_exact_facet`` of each point of P (m, 3) with its row of ``candidates`` (m, k) and its
    ``best`` (m,), in one call: (squared distances (m,), indices (m,), points (m, 3))."""
    m = P.shape[0]
    out = np.empty(m)
    found = np.empty(m, dtype=np.int64)
    points = np.empty((m, 3))
    for j in range(m):
        out[j], found[j], points[j] = _exact_facet(P[j], candidates[j], T, centres, bounds, normals, best[j])
    return out, found, points


@kernel
def _signed_distances(P, idx, kth, T, centres, bounds, PN, reach, piece_face, V, F, FN, EN, VN, FE):
    """(distances, unsure): each point's exact signed distance [m] (> 0 outside) from the
    closest of its candidate pieces ``idx`` (k per point, the k-th ``kth`` away; one row:
    the same for every point), its sign
    from the angle-weighted pseudonormal of the feature it is closest to (Bærentzen and
    Aanæs 2005: the face, an edge or a vertex), and whether a piece beyond the k might be
    nearer (then the caller asks again with more)."""
    n = P.shape[0]
    out = np.empty(n)
    unsure = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        p = P[i]
        best, j, x = _exact_facet(p, idx[i if idx.shape[0] > 1 else 0], T, centres, bounds, PN, np.inf)
        d = np.sqrt(best)
        unsure[i] = kth[i] - reach < d
        f = piece_face[j]
        wa, wb, wc = _closest_on_triangle(x, V[F[f, 0]], V[F[f, 1]], V[F[f, 2]])
        tiny = 1e-9
        zeros = (wa < tiny) + (wb < tiny) + (wc < tiny)
        if zeros == 0:
            normal = FN[f]
        elif zeros == 1:  # faces_unique_edges' order: edges (a, b), (b, c), (c, a)
            normal = EN[FE[f, 1]] if wa < tiny else (EN[FE[f, 2]] if wb < tiny else EN[FE[f, 0]])
        else:
            normal = VN[F[f, 0]] if wa >= tiny else (VN[F[f, 1]] if wb >= tiny else VN[F[f, 2]])
        side = 0.0
        for m in range(3):
            side += (p[m] - x[m]) * normal[m]
        out[i] = d if side >= 0 else -d
    return out, unsure


@kernel
def _local_chart(p, hint, has_hint, idx, dist, V, N, F, VF, FN, k_min, k_floor, r_min, max_turn, max_rms,
                 cos_feature, slope_weight, n_fits, given_face, given_foot):
    """The fit behind MeshSurface.fit: (origin, basis, coeffs, radius, rms). ``given_face``
    and ``given_foot``: the closest facet and point."""
    count = 0
    while count < idx.size and np.isfinite(dist[count]):
        count += 1
    face = given_face
    origin = given_foot.copy()
    fallback = np.empty((4, 3))
    for k in range(3):
        fallback[k] = V[F[face, k]]
    fallback[3] = -FN[face]
    foot = origin.copy()
    # The neighbours' distances from that surface point, not from p (which may be off the
    # surface): the k nearest to p around its foot are the disc nearest the foot.
    d_o = _distances(V, idx, count, origin)
    order = np.argsort(d_o)
    near = idx[:count][order]
    d_o = d_o[order]
    radius = max(r_min, d_o[min(k_min, count) - 1])
    if count == idx.size:  # every neighbour asked for is inside r_min: the data end there
        radius = min(radius, d_o[count - 1])
    radius = max(radius, 1e-12)
    n_sel = 0
    while n_sel < count and d_o[n_sel] <= radius:
        n_sel += 1
    sel = near[:n_sel]
    # The first normal: the weighted mean of the vertex normals on the facet's side.
    n = np.zeros(3)
    nf = fallback[3]
    for j in range(n_sel):
        i = sel[j]
        if -(N[i, 0] * nf[0] + N[i, 1] * nf[1] + N[i, 2] * nf[2]) > cos_feature:
            w = np.exp(-2.0 * (d_o[j] / radius) ** 2)
            for m in range(3):
                n[m] -= w * N[i, m]
    if not _dot(n, n) > 0:
        n = fallback[3].copy()
    n = n / np.sqrt(_dot(n, n))
    B = np.eye(3)
    coeffs = np.zeros(6)
    rms = 0.0
    rejected = np.inf
    used = 0
    it = 0
    shrunk = False
    while it < n_fits:
        B = _basis(n, hint, has_hint)
        coeffs, rms, used, rejected, ok = _quadric_fit(origin, B, sel, V, N, radius, cos_feature, fallback,
                                                       slope_weight)
        if not ok:  # no quadric (a coarse mesh's corner seen edge-on): the closest facet, flat
            B = _basis(fallback[3], hint, has_hint)
            return foot, B, np.zeros(6), _facet_reach(fallback, foot), 0.0
        # A patch turning more than max_turn [rad] over its radius (a fillet, a small
        # feature), or fitted with an RMS residual over max_rms × radius (the curvature
        # changes within it; a quadric's error grows as radius³), is shrunk (once) down to
        # k_floor vertices and fitted again.
        target = radius
        kappa = _principal_curvature(coeffs)
        if kappa * radius > max_turn:
            target = max_turn / kappa
        if rms > max_rms * radius:
            target = min(target, radius * (max_rms * radius / rms) ** (1.0 / 3.0))
        if not shrunk and target < radius and n_sel > k_floor:
            shrunk = True
            radius = max(target, d_o[min(k_floor, count) - 1])
            n_sel = 0
            while n_sel < count and d_o[n_sel] <= radius:
                n_sel += 1
            sel = near[:n_sel]
            continue
        it += 1
        if it == n_fits:
            break
        # Re-centre on the patch point closest to p, with the patch's normal there.
        q = B.T @ (p - origin)
        u, v = _project(coeffs, q, radius)
        h, hu, hv = _height(coeffs, u, v)
        origin = origin + u * B[:, 0] + v * B[:, 1] + h * B[:, 2]
        n = -hu * B[:, 0] - hv * B[:, 1] + B[:, 2]
        n = n / np.sqrt(_dot(n, n))
    origin = origin + coeffs[0] * B[:, 2]  # the origin on the patch: h(0, 0) = 0
    coeffs[0] = 0.0
    if rejected < radius:  # a crease inside the patch: the chart ends at it
        radius = max(rejected, 0.1 * radius)
    if used < 6:  # the facet's plane: valid about as far as the facet reaches
        radius = min(radius, _facet_reach(fallback, origin))
    x = origin - foot
    moved = np.sqrt(_dot(x, x))
    # How much farther from p (or nearer) the patch's point is than the mesh's closest point.
    excess = abs(np.sqrt(_dot(p - origin, p - origin)) - np.sqrt(_dot(p - foot, p - foot)))
    if ((used < 6 and moved > 1e-9 * radius) or not (moved <= radius and rms <= MAX_FIT_RMS * radius)
            or excess > MAX_EXCESS):
        # The facet's plane, at the facet's closest point: where the plane was fitted but its
        # point nearest p lies off the facet (p nearest an edge or a corner of a flat face), or
        # where the patch left its facet, misses its vertices by a fraction of its radius or
        # puts p much farther from (or nearer to) the surface than the mesh does (faces of a
        # coarse mesh around a crease, fitted as one steep height field).
        B = _basis(fallback[3], hint, has_hint)
        return foot, B, np.zeros(6), _facet_reach(fallback, foot), 0.0
    return origin, B, coeffs, radius, rms


@kernel
def _starts(P, idxs, dists, V, F, VF, FN, FC, FB, longest_edge):
    """``MeshSurface._start``'s compiled part at every point of P (n, 3) with its nearest
    vertices (rows of ``idxs``, ``dists``), in one call: (the facet and point near its nearest
    vertices (n,), (n, 3); a nearer facet and point, facet −1 if none; whether that is sure;
    the distance it had to beat (n,))."""
    n = P.shape[0]
    near_face = np.empty(n, dtype=np.int64)
    near_foot = np.empty((n, 3))
    face = np.empty(n, dtype=np.int64)
    foot = np.empty((n, 3))
    sure = np.empty(n, dtype=np.bool_)
    known = np.empty(n)
    for k in range(n):
        dist = dists[k]
        count = 0
        for j in range(dist.size):
            if np.isfinite(dist[j]):
                count += 1
        near, near_face[k], near_foot[k] = _near_facet(P[k], idxs[k], dist, count, V, F, VF, FN, FC, FB)
        # A facet nearer than the nearest vertices' (by more than rounding).
        known[k] = np.sqrt(near) * (1.0 - 1e-9)
        _, face[k], foot[k], sure[k] = _nearer_facet(P[k], idxs[k], dist, count, V, F, VF, FN, FC, FB,
                                                     known[k], longest_edge)
    return near_face, near_foot, face, foot, sure, known


@kernel
def _local_charts(P, hints, has_hints, idxs, dists, V, N, F, VF, FN, k_min, k_floor, r_min, max_turn,
                  max_rms, cos_feature, slope_weight, n_fits, faces, feet):
    """``_local_chart`` at every point of P (n, 3), in one call: origins (n, 3), bases
    (n, 3, 3), coefficients (n, 6), radii and RMS residuals (n,)."""
    n = P.shape[0]
    origins = np.empty((n, 3))
    bases = np.empty((n, 3, 3))
    coeffs = np.empty((n, 6))
    radii = np.empty(n)
    rms = np.empty(n)
    for k in range(n):
        origins[k], bases[k], coeffs[k], radii[k], rms[k] = _local_chart(
            P[k], hints[k], has_hints[k], idxs[k], dists[k], V, N, F, VF, FN, k_min, k_floor, r_min, max_turn,
            max_rms, cos_feature, slope_weight, n_fits, faces[k], feet[k])
    return origins, bases, coeffs, radii, rms


@kernel
def _facet_reach(fallback, origin) -> float:
    """How far [m] from ``origin`` the facet (``fallback``'s corners) reaches: the largest
    distance to its edges' nearest points (at least 1e-12)."""
    reach = 0.0
    for k in range(3):
        a = fallback[k]
        b = fallback[(k + 1) % 3]
        ab = b - a
        t = min(max(_dot(origin - a, ab) / max(_dot(ab, ab), 1e-300), 0.0), 1.0)
        x = a + t * ab - origin
        reach = max(reach, np.sqrt(_dot(x, x)))
    return max(reach, 1e-12)


def _barycentric_grid(n: int) -> np.ndarray:
    """(n², 3, 3): the corners' barycentric weights of a triangle's n × n subdivision."""
    pieces = []
    for i in range(n):
        for j in range(n - i):
            a, b, c = (i, j), (i + 1, j), (i, j + 1)
            pieces.append([a, b, c])
            if j < n - i - 1:
                pieces.append([(i + 1, j), (i + 1, j + 1), (i, j + 1)])
    ij = np.array(pieces, float) / n  # (n², 3, 2): weights of corners 1 and 2
    return np.concatenate([1.0 - ij.sum(axis=2, keepdims=True), ij], axis=2)


class MeshSurface(FittedCharts):
    """Local charts of a closed triangle mesh given in the object frame O [m].

    ``fit(p_O)`` starts from the surface point nearest p_O — the mesh's exact closest point:
    the closest facet around the nearest vertices, unless a facet farther from them is nearer
    (a coarse mesh's long triangles; ``closest_facet``, with ties at an edge going to the facet
    p_O lies most squarely above) — and takes the vertices within max(``r_min``, the
    ``k_min``-th nearest vertex's distance) of it (at most ``k_max``): that distance is the
    chart's radius. It
    fits a cubic height field to their positions and normals by weighted least squares
    (Gaussian weights of width radius / 2; a slope error counts as a height error over
    √``normal_weight`` × radius, since the vertices lie on the surface while vertex normals
    are facet averages, biased where the mesh is irregular) and keeps its second-order
    Taylor expansion, the quadric of ``HeightFieldChart``. A patch whose normal would turn
    more than ``max_turn`` [rad] over the radius (a fillet), or whose quadric misses the
    vertices by more than ``max_rms`` × radius RMS (a fast-changing curvature), is shrunk
    once, keeping at least 10 vertices. The fit is then re-centred on the patch point
    nearest p_O, with the patch's normal there as e3, and repeated (twice), so that
    ``frame(0, 0)`` is the contact point and its inward normal (h(0, 0) = 0; the slopes c1,
    c2 left there are ~1e-10). Vertices whose normal turns more than ``feature_angle``
    [rad] from the patch's (across a crease, or on the far side of a thin part) are left out
    and end the chart's radius there; with fewer than 6 left, the closest facet's plane is
    used, at the closest point. So is it where the patch leaves its facet, misses its
    vertices by over ``MAX_FIT_RMS`` of its radius, or answers more than ``MAX_EXCESS``
    farther from p_O (or nearer) than the mesh does. Zero-area triangles (slivers) are never
    a chart's facet. The basis is ``charts.basis_from_normal(n, e1_hint)``'s.
    ``signed_distances`` are exact (pseudonormal signs) and make ``rough_distances`` exact
    below ``ROUGH_EXACT_BELOW``."""

    def __init__(self, mesh: trimesh.Trimesh, *, k_min: int = 24, k_max: int = 64, r_min: float = 2e-3,
                 max_turn: float = 0.4, max_rms: float = 1e-3, normal_weight: float = 0.01,
                 feature_angle: float = math.radians(40.0)):
        if len(mesh.faces) == 0:
            raise MeshError(f"{_name(mesh)}: the mesh has no triangles")
        self.mesh = mesh
        self.vertices = np.ascontiguousarray(mesh.vertices, dtype=float)
        self.normals = np.ascontiguousarray(mesh.vertex_normals, dtype=float)  # outward
        self.faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
        self.face_normals = np.ascontiguousarray(mesh.face_normals, dtype=float)
        self.vertex_faces = np.ascontiguousarray(mesh.vertex_faces, dtype=np.int64)
        self.tree = cKDTree(self.vertices)
        self.k_min = int(min(k_min, len(self.vertices)))
        self.k_max = int(min(max(k_max, k_min), len(self.vertices)))
        self.k_floor = int(min(10, self.k_min))
        self.r_min = float(r_min)
        self.max_turn = float(max_turn)
        self.max_rms = float(max_rms)
        self.slope_weight = float(normal_weight)
        self.cos_feature = float(math.cos(feature_angle))
        self.fits = 3
        self._facet_index()

    def _facet_index(self) -> None:
        """The exact closest-facet query's index: the triangles, those much larger than the
        median one cut into a grid of smaller ones (a coarse mesh's faces span its whole
        side), with their centres in a KD-tree and the radius of each about its centre."""
        T = self.vertices[self.faces]  # (f, 3, 3)
        bounds = np.linalg.norm(T - T.mean(axis=1, keepdims=True), axis=2).max(axis=1)
        cap = max(2.0 * float(np.median(bounds)), 1e-9)
        cuts = np.minimum(np.ceil(bounds / cap), FACET_CUTS_MAX).astype(int)
        if len(T) <= BRUTE_FORCE_PIECES:  # searched whole: no tree, so no cuts
            cuts[:] = 1
        cuts[~self.face_normals.any(axis=1)] = 0  # slivers: their neighbours hold their points
        parts, parents = [T[cuts == 1]], [np.flatnonzero(cuts == 1)]
        for n in np.unique(cuts[cuts > 1]):
            faces = np.flatnonzero(cuts == n)
            grid = _barycentric_grid(int(n))  # (n², 3 corners, 3 weights)
            parts.append(np.einsum("skw,fwd->fskd", grid, T[faces]).reshape(-1, 3, 3))
            parents.append(np.repeat(faces, len(grid)))
        self._pieces = np.ascontiguousarray(np.concatenate(parts))
        self._piece_face = np.concatenate(parents)
        self._piece_normals = np.ascontiguousarray(self.face_normals[self._piece_face])
        self._piece_centres = np.ascontiguousarray(self._pieces.mean(axis=1))
        self._piece_bounds = np.linalg.norm(self._pieces - self._piece_centres[:, None], axis=2).max(axis=1)
        self._piece_reach = float(self._piece_bounds.max())
        self._piece_tree = cKDTree(self._piece_centres)
        self._all_pieces = np.arange(len(self._pieces), dtype=np.int64)
        self._longest_edge = float(np.linalg.norm(T - np.roll(T, 1, axis=1), axis=2).max())
        self._face_centres = np.ascontiguousarray(T.mean(axis=1))
        self._face_bounds = bounds
        # The pseudonormals that sign a distance (outward): faces', edges' (the sum of their
        # two faces') and vertices' (weighted by the faces' angles there).
        mesh, FN = self.mesh, self.face_normals
        self._face_edges = np.ascontiguousarray(mesh.faces_unique_edges, dtype=np.int64)
        self._edge_normals = np.zeros((len(mesh.edges_unique), 3))
        np.add.at(self._edge_normals, self._face_edges.ravel(), np.repeat(FN, 3, axis=0))
        self._vertex_pseudonormals = np.zeros_like(self.vertices)
        np.add.at(self._vertex_pseudonormals, self.faces.ravel(),
                  (FN[:, None, :] * mesh.face_angles[:, :, None]).reshape(-1, 3))

    def signed_distances(self, points_O: np.ndarray) -> np.ndarray:
        """Exact signed distances [m] (> 0 outside) of points (k, 3) [m, O] from the mesh."""
        P = np.ascontiguousarray(np.asarray(points_O, dtype=float).reshape(-1, 3))
        total = len(self._pieces)
        if total <= BRUTE_FORCE_PIECES:  # every piece for every point: cheaper than a tree
            return self._signed(P, np.arange(total, dtype=np.int64)[None], np.full(len(P), np.inf))[0]
        out, todo = np.empty(len(P)), np.arange(len(P))
        for k in (16, 128):  # the nearest pieces, then more where one beyond might be nearer
            dist, idx = self._piece_tree.query(P[todo], k=min(k, total))
            d, unsure = self._signed(P[todo], idx.astype(np.int64), dist[:, -1])
            out[todo] = d
            todo = todo[unsure]
        for i in todo:  # every piece that may hold a nearer point
            ball = self._piece_tree.query_ball_point(P[i], abs(out[i]) + self._piece_reach)
            out[i] = self._signed(P[i:i + 1], np.array([ball], dtype=np.int64), np.full(1, np.inf))[0][0]
        return out

    def _signed(self, P, idx, kth):
        return _signed_distances(P, idx, kth, self._pieces, self._piece_centres, self._piece_bounds,
                                 self._piece_normals, self._piece_reach, self._piece_face, self.vertices,
                                 self.faces, self.face_normals, self._edge_normals,
                                 self._vertex_pseudonormals, self._face_edges)

    def rough_distances(self, points_O: np.ndarray) -> np.ndarray:
        """Signed distances [m] (> 0 outside): the tangent-plane estimate of FittedCharts,
        made exact (``signed_distances``) where it is under ROUGH_EXACT_BELOW (a coarse mesh's
        vertex normals, averaged over faces at right angles, misjudge points by centimetres)."""
        points = np.asarray(points_O, dtype=float).reshape(-1, 3)
        d = super().rough_distances(points)
        near = d < ROUGH_EXACT_BELOW
        if near.any():
            d[near] = self.signed_distances(points[near])
        return d

    def crease_distances(self, points_O: np.ndarray, cap: float,
                         normals_O: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(d (k,) [m], u (k, 3)): each surface point's distance from the nearest crease edge
        (faces' normals over ``charts.FEATURE_EDGE_ANGLE`` apart) and the unit direction in which it
        grows (from the edge's nearest point to the point; for a point on the edge, into the
        face whose outward normal is nearest −``normals_O`` (inward, (k, 3)) at right angles to
        the edge, or 0 without them); ``cap`` [m] and u = 0 where no crease is nearer than
        ``cap`` (a smooth mesh has none)."""
        if not hasattr(self, "_crease_a"):
            mesh = self.mesh
            sharp = mesh.face_adjacency_angles > FEATURE_EDGE_ANGLE
            edges = mesh.face_adjacency_edges[sharp]
            self._crease_faces = mesh.face_adjacency[sharp]
            self._crease_a = self.vertices[edges[:, 0]]
            self._crease_ab = self.vertices[edges[:, 1]] - self._crease_a
            self._crease_tree = cKDTree(self._crease_a + self._crease_ab / 2) if len(edges) else None
            half = np.linalg.norm(self._crease_ab, axis=1) / 2
            self._crease_reach = float(half.max()) if len(edges) else 0.0
        P = np.asarray(points_O, dtype=float).reshape(-1, 3)
        d, u = np.full(len(P), float(cap)), np.zeros((len(P), 3))
        if self._crease_tree is None:
            return d, u
        for i, near in enumerate(self._crease_tree.query_ball_point(P, cap + self._crease_reach)):
            if not near:
                continue
            a, ab = self._crease_a[near], self._crease_ab[near]
            t = np.clip(np.einsum("ki,ki->k", P[i] - a, ab) / np.einsum("ki,ki->k", ab, ab), 0.0, 1.0)
            offset = P[i] - (a + t[:, None] * ab)
            lengths = np.linalg.norm(offset, axis=1)
            k = int(np.argmin(lengths))
            if lengths[k] >= d[i]:
                continue
            d[i] = lengths[k]
            if lengths[k] > 1e-12 * max(self._crease_reach, 1e-300):
                u[i] = offset[k] / lengths[k]
            elif normals_O is not None:  # on the edge: into the face the point's normal is
                faces = self._crease_faces[near[k]]
                face = faces[int(np.argmax(-self.face_normals[faces] @ normals_O[i]))]
                w = np.cross(self.face_normals[face], ab[k])
                w /= np.linalg.norm(w)
                into = self.vertices[self.faces[face]].mean(axis=0) - P[i]
                u[i] = w if w @ into > 0 else -w
        return d, u

    def closest_facet(self, p_O: np.ndarray) -> tuple[int, np.ndarray, float]:
        """(facet, point (3,), distance [m]): the mesh's exact closest point to ``p_O`` [m, O]."""
        p = self._query(p_O, None)[0]
        return self._closest_facet(p, np.inf)

    def _closest_facet(self, p: np.ndarray, known: float) -> tuple[int, np.ndarray, float]:
        """closest_facet, or facet −1 when nothing is nearer than ``known`` [m]
        (``_closest_facets`` of the one point)."""
        faces, points, distances = self._closest_facets(p[None], np.array([known], dtype=float))
        return int(faces[0]), points[0], float(distances[0])

    def _closest_facets(self, P: np.ndarray, known: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(facets (m,), points (m, 3), distances (m,) [m]): each point of P (m, 3)'s closest
        facet, or facet −1 when nothing is nearer than its ``known``: one pass over every piece
        of a mesh of up to BRUTE_FORCE_PIECES, else KD-tree rounds of growing size until no
        piece left out can be nearer, each round asked once for all the points still open and
        their candidates searched in one compiled call."""
        total = len(self._pieces)
        m = len(P)
        if total <= BRUTE_FORCE_PIECES:  # one pass over every piece: cheaper than tree rounds
            every = np.broadcast_to(self._all_pieces, (m, total))
            best, found, points = _exact_facets(P, every, known * known, self._pieces, self._piece_centres,
                                                self._piece_bounds, self._piece_normals)
            return np.where(found >= 0, self._piece_face[np.maximum(found, 0)], -1), points, np.sqrt(best)
        best, faces, points = known * known, np.full(m, -1, dtype=np.int64), np.zeros((m, 3))
        todo, k = np.arange(m), min(16, total)
        while todo.size:
            dist, idx = self._piece_tree.query(P[todo], k=k)
            dist, idx = dist.reshape(todo.size, -1), idx.reshape(todo.size, -1).astype(np.int64, copy=False)
            best[todo], found, x = _exact_facets(P[todo], idx, best[todo], self._pieces, self._piece_centres,
                                                 self._piece_bounds, self._piece_normals)
            hit = found >= 0
            faces[todo[hit]], points[todo[hit]] = self._piece_face[found[hit]], x[hit]
            if k == total:
                break
            todo = todo[dist[:, -1] - self._piece_reach < np.sqrt(best[todo])]
            k = min(4 * k, total)
        return faces, points, np.sqrt(best)

    def fit(self, p_O: np.ndarray, e1_hint: np.ndarray | None = None) -> tuple[HeightFieldChart, float]:
        """(chart, rms): the local chart around the surface point nearest ``p_O`` [m, frame
        O] and the fit's weighted RMS height residual [m] at the vertices."""
        p, hint, has_hint = self._query(p_O, e1_hint)
        dist, idx = self._neighbours(p)
        face, foot, moved = self._start(p, dist, idx)
        if moved:
            dist, idx = self._neighbours(foot)
        return self._chart(p, hint, has_hint, dist, idx, face, foot)

    def fit_many(self, points_O, e1_hints) -> list[tuple[HeightFieldChart, float]]:
        """``fit`` at each of ``points_O`` with its hint (or None), the same charts: the KD-tree
        asked once for all the points and once for their feet (a call costs ~17 µs, the search
        itself a few), and each compiled step once for all of them (``_starts``,
        ``_local_charts``: a call costs a few µs of argument passing)."""
        P, hints, has_hints = self._queries(points_O, e1_hints)
        if not len(P):
            return []
        dists, idxs = self._neighbours(P)
        near_face, near_foot, face, foot, sure, known = _starts(
            P, idxs, dists, self.vertices, self.faces, self.vertex_faces, self.face_normals,
            self._face_centres, self._face_bounds, self._longest_edge)
        if not sure.all():  # (as _start: the pieces' tree decides)
            face[~sure], foot[~sure], _ = self._closest_facets(P[~sure], known[~sure])
        moved = face >= 0
        face = np.where(moved, face, near_face)
        foot = np.where(moved[:, None], foot, near_foot)
        if moved.any():  # the fits that start at a nearer facet: with the vertices nearest its point
            dists, idxs = dists.copy(), idxs.copy()
            dists[moved], idxs[moved] = self._neighbours(foot[moved])
        origins, bases, coeffs, radii, rms = _local_charts(
            P, hints, has_hints, idxs, dists, self.vertices, self.normals, self.faces, self.vertex_faces,
            self.face_normals, self.k_min, self.k_floor, self.r_min, self.max_turn, self.max_rms,
            self.cos_feature, self.slope_weight, self.fits, face, foot)
        return [(HeightFieldChart(origins[k], bases[k], coeffs[k], float(radii[k])), float(rms[k]))
                for k in range(len(P))]

    def _neighbours(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The k_max nearest vertices of a point (3,) or of each point (n, 3): distances and
        indices, (k,) or (n, k)."""
        dist, idx = self.tree.query(P, k=self.k_max)
        shape = (-1,) if P.ndim == 1 else (len(P), -1)
        return np.reshape(dist, shape), np.reshape(idx, shape).astype(np.int64, copy=False)

    def _start(self, p: np.ndarray, dist: np.ndarray, idx: np.ndarray) -> tuple[int, np.ndarray, bool]:
        """(facet, point, moved): where the fit at ``p`` starts, given its nearest vertices; moved
        when that is a facet nearer than theirs (the fit then takes the vertices nearest it)."""
        count = int(np.isfinite(dist).sum())
        near, near_face, near_foot = _near_facet(p, idx, dist, count, self.vertices, self.faces,
                                                 self.vertex_faces, self.face_normals, self._face_centres,
                                                 self._face_bounds)
        # A facet nearer than the nearest vertices' (by more than rounding): the fit starts
        # there, with the vertices nearest that point.
        known = math.sqrt(near) * (1.0 - 1e-9)
        _, face, foot, sure = _nearer_facet(p, idx, dist, count, self.vertices, self.faces, self.vertex_faces,
                                            self.face_normals, self._face_centres, self._face_bounds, known,
                                            self._longest_edge)
        if not sure:
            face, foot, _ = self._closest_facet(p, known)
        return (face, foot, True) if face >= 0 else (near_face, near_foot, False)

    def _chart(self, p, hint, has_hint, dist, idx, face, foot) -> tuple[HeightFieldChart, float]:
        origin, basis, coeffs, radius, rms = _local_chart(
            p, hint, has_hint, idx, dist, self.vertices, self.normals, self.faces, self.vertex_faces,
            self.face_normals, self.k_min, self.k_floor, self.r_min, self.max_turn, self.max_rms,
            self.cos_feature, self.slope_weight, self.fits, face, foot)
        return HeightFieldChart(origin, basis, coeffs, float(radius)), float(rms)


# ----------------------------------------------------------------------------- convex pieces
# CoACD's own defaults, written out: they are part of the cache key. The other keywords of
# coacd.run_coacd (1.0) may be passed to convex_pieces too.
COACD_DEFAULTS = {"threshold": 0.05, "max_convex_hull": -1, "preprocess_mode": "auto",
                  "preprocess_resolution": 50, "resolution": 2000, "mcts_nodes": 20,
                  "mcts_iterations": 150, "mcts_max_depth": 3, "merge": True, "seed": 0}
COACD_OPTIONS = frozenset(COACD_DEFAULTS) | {"pca", "decimate", "max_ch_vertex", "extrude", "extrude_margin",
                                             "apx_mode", "real_metric"}
# A mesh of more triangles is decomposed as its quadric simplification to SIMPLIFY_TO
# (fast-simplification), if that stays closed.
SIMPLIFY_ABOVE, SIMPLIFY_TO = 20_000, 8_000
_CACHE_FORMAT = 2  # 2: pieces in the file frame M (1: in O)
_MANIFEST = "pieces.json"


def write_obj(mesh: trimesh.Trimesh, path: str | os.PathLike, fmt: str = "%.10g",
              normals: bool = False) -> Path:
    """Write ``mesh`` as an OBJ (vertices formatted with ``fmt``, in the mesh's frame and
    units; with ``normals``, its vertex normals too, which Drake's VTK renderer needs)
    atomically: to a temporary file beside ``path``, then renamed over it."""
    path = Path(path)
    vertices = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64) + 1
    lines = [f"v {fmt % x} {fmt % y} {fmt % z}" for x, y, z in vertices.tolist()]
    if normals:
        lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in np.asarray(mesh.vertex_normals).tolist()]
        lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in faces.tolist()]
    else:
        lines += [f"f {a} {b} {c}" for a, b, c in faces.tolist()]
    tmp = create_unique(path.parent, f".{path.name}.")
    try:
        with open(tmp, "w", encoding="ascii", newline="\n") as out:
            out.write("\n".join(lines) + "\n")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _cached(folder: Path) -> list[Path] | None:
    try:
        manifest = json.loads((folder / _MANIFEST).read_text())
        pieces = [folder / name for name in manifest["pieces"]]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return pieces if pieces and all(p.is_file() for p in pieces) else None


def _mesh_hash(mesh: trimesh.Trimesh, parameters: dict) -> str:
    digest = hashlib.sha256()
    try:
        version = metadata.version("coacd")
    except metadata.PackageNotFoundError:
        version = "unknown"
    digest.update(json.dumps({"format": _CACHE_FORMAT, "coacd": version, "parameters": parameters},
                             sort_keys=True).encode())
    digest.update(np.ascontiguousarray(mesh.vertices, dtype="<f8").tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype="<i8").tobytes())
    return digest.hexdigest()[:32]


def convex_pieces(mesh: trimesh.Trimesh, source_file: str | os.PathLike,
                  cache_dir: str | os.PathLike | None = None, **coacd_options) -> list[Path]:
    """OBJ files of convex pieces covering ``mesh`` (vertices in the mesh's frame, metres):
    its hull if the mesh is convex (volume within 1e-3 of the hull's), else a CoACD
    decomposition (``COACD_DEFAULTS`` updated by ``coacd_options``, e.g. ``threshold``; a
    manifold mesh's ``preprocess_mode`` is "off" unless given) of the mesh or, above
    ``SIMPLIFY_ABOVE`` triangles, of its closed quadric simplification to ``SIMPLIFY_TO``
    triangles.

    Cached by content (the vertices, faces and parameters) in ``cache_dir/<hash>/``; by
    default in ``.sgi_cache/`` beside ``source_file`` if writable, else in
    ``$XDG_CACHE_HOME/sgi_drake`` (or ``~/.cache/sgi_drake``). A cache entry is written in a
    temporary folder and renamed into place, so an interrupted run leaves none half-written."""
    unknown = set(coacd_options) - COACD_OPTIONS
    if unknown:
        raise TypeError(f"unknown CoACD options {sorted(unknown)}; known: {sorted(COACD_OPTIONS)}")
    parameters = {**COACD_DEFAULTS, **coacd_options}
    if "preprocess_mode" not in coacd_options and mesh.is_watertight and mesh.is_winding_consistent:
        # A manifold mesh needs no manifold remesh, which only inflates it: robosuite's milk
        # carton's pieces covered 11.3 % more than its volume with it, 1.5 % without (and
        # took 28 s, against 5.6 s), and a fingertip on a face sank into them.
        parameters["preprocess_mode"] = "off"
    simplify = {"simplify": [SIMPLIFY_ABOVE, SIMPLIFY_TO]} if len(mesh.faces) > SIMPLIFY_ABOVE else {}
    key = _mesh_hash(mesh, {**parameters, **simplify})
    roots = cache_roots(source_file, cache_dir)
    for root in roots:
        hit = _cached(root / key)
        if hit is not None:
            return hit
    root = next((r for r in roots if usable_dir(r)), None)
    if root is None:
        raise MeshError(f"{source_file}: no writable cache folder for its convex pieces "
                        f"(tried {', '.join(map(str, roots))})")
    pieces, simplified = _decompose(mesh, parameters, source_file)
    tmp = create_unique(root, f".{key}.", directory=True)
    try:
        names = [f"piece_{k:03d}.obj" for k in range(len(pieces))]
        for piece, name in zip(pieces, names, strict=True):
            write_obj(piece, tmp / name, fmt="%.17g")
        manifest = {"format": _CACHE_FORMAT, "source": str(source_file), "parameters": parameters,
                    "pieces": names, "volumes": [float(p.volume) for p in pieces],
                    "decomposed_triangles": simplified}
        (tmp / _MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
        try:
            os.rename(tmp, root / key)
        except OSError:  # another run finished the same entry first: use it
            hit = _cached(root / key)
            if hit is None:
                raise
            shutil.rmtree(tmp, ignore_errors=True)
            return hit
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [root / key / name for name in names]


def _decompose(mesh: trimesh.Trimesh, parameters: dict, source_file) -> tuple[list[trimesh.Trimesh], int]:
    """(convex pieces, the triangles CoACD decomposed)."""
    hull = mesh.convex_hull
    if abs(hull.volume - abs(mesh.volume)) <= 1e-3 * hull.volume:
        return [hull], len(mesh.faces)
    if len(mesh.faces) > SIMPLIFY_ABOVE:
        # CoACD's time grows with the triangles (a 100 000-triangle torus: ~2 min here); the
        # pieces need no more detail than a few thousand triangles give (the torus: 0.4 mm).
        simpler = mesh.simplify_quadric_decimation(face_count=SIMPLIFY_TO)
        if is_closed(simpler):
            mesh = simpler
    try:
        import coacd
    except ImportError as err:
        raise MeshError(f"{source_file}: the mesh is not convex, and decomposing it into convex pieces "
                        f"needs the coacd package ({err})") from None

    coacd.set_log_level("error")  # CoACD logs to stdout otherwise
    vertices, faces = np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32)
    try:
        parts = coacd.run_coacd(coacd.Mesh(vertices, faces), **parameters)
    except Exception as err:
        raise MeshError(f"{source_file}: CoACD failed to decompose the mesh "
                        f"({type(err).__name__}: {err})") from None
    pieces = []
    for part_vertices, _ in parts:
        if len(part_vertices) >= 4:
            piece = trimesh.convex.convex_hull(np.asarray(part_vertices, float))
            if piece.volume > 0:
                pieces.append(piece)
    if not pieces:
        raise MeshError(f"{source_file}: CoACD returned no convex pieces")
    return pieces, len(mesh.faces)
