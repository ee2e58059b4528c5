"""The quadric patch's arithmetic, compiled: its height and slopes (``_height``), the frame
of a normal (``_frame_from_normal``), and ``HeightFieldChart.frame`` and ``frame_derivatives``
at every contact at once (the mesh's and the point cloud's fits use the first two).

A mesh's or a point cloud's contacts each have their own quadric patch, so SGI asks for one
frame per contact, thousands of times a run: in Python each costs ~35 µs of small-array
calls (the frame) and ~80 µs (its derivatives), for ~200 flops. These kernels take the
patches stacked (``charts.stacked_patches``) and do the same arithmetic in the same order,
in floats, the dot products summed left to right (numpy's may fuse them: the last bit can
differ; tests/test_sensitivity.py compares both with AutoDiffXd through ``frame``).
"""

from __future__ import annotations

import numpy as np

from ..jit import kernel


@kernel
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@kernel
def _frame_from_normal(n, e1):
    """charts.frame_from_normal: columns [t1, n × t1, n], t1 = e1 ⟂ n, normalised."""
    t = e1 - _dot(e1, n) * n
    t = t / np.sqrt(_dot(t, t))
    out = np.empty((3, 3))
    out[:, 0] = t
    out[0, 1] = n[1] * t[2] - n[2] * t[1]
    out[1, 1] = n[2] * t[0] - n[0] * t[2]
    out[2, 1] = n[0] * t[1] - n[1] * t[0]
    out[:, 2] = n
    return out


@kernel
def _height(c, u, v):
    """(h, ∂h/∂u, ∂h/∂v) of the quadric h = c0 + c1 u + c2 v + c3 u² + c4 u v + c5 v² at (u, v)."""
    h = c[0] + c[1] * u + c[2] * v + c[3] * u * u + c[4] * u * v + c[5] * v * v
    return h, c[1] + 2 * c[3] * u + c[4] * v, c[2] + c[4] * u + 2 * c[5] * v


@kernel
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@kernel
def _frame(origin, basis, c, u, v):
    """One patch's (p_OC, R_OC, a = ∂p/∂u, b = ∂p/∂v, t1, n) at (u, v)."""
    e1, e2, e3 = basis[:, 0].copy(), basis[:, 1].copy(), basis[:, 2].copy()
    h, h_u, h_v = _height(c, u, v)
    p = origin + u * e1 + v * e2 + h * e3
    a = e1 + h_u * e3
    b = e2 + h_v * e3
    m = _cross(a, b)
    n = m / np.sqrt(_dot(m, m))
    R = _frame_from_normal(n, e1)
    return p, R, a, b, R[:, 0].copy(), n


@kernel
def frames(origins, bases, coeffs, uv):
    """``HeightFieldChart.frame`` of patch i at uv[i]: (p_OC (n, 3), R_OC (n, 3, 3))."""
    n = uv.shape[0]
    p_OC = np.empty((n, 3))
    R_OC = np.empty((n, 3, 3))
    for i in range(n):
        p, R, _, _, _, _ = _frame(origins[i], bases[i], coeffs[i], uv[i, 0], uv[i, 1])
        p_OC[i] = p
        R_OC[i] = R
    return p_OC, R_OC


@kernel
def frame_derivatives(origins, bases, coeffs, uv):
    """``HeightFieldChart.frame_derivatives`` of patch i at uv[i]: (p_OC (n, 3), R_OC (n, 3,
    3), ∂p_OC/∂(u, v) (n, 2, 3), ∂R_OC/∂(u, v) (n, 2, 3, 3))."""
    n_c = uv.shape[0]
    p_OC = np.empty((n_c, 3))
    R_OC = np.empty((n_c, 3, 3))
    dp = np.empty((n_c, 2, 3))
    dR = np.empty((n_c, 2, 3, 3))
    for i in range(n_c):
        c = coeffs[i]
        e1, e3 = bases[i][:, 0].copy(), bases[i][:, 2].copy()
        p, R, a, b, t1, n = _frame(origins[i], bases[i], c, uv[i, 0], uv[i, 1])
        p_OC[i] = p
        R_OC[i] = R
        dp[i, 0] = a
        dp[i, 1] = b
        m = _cross(a, b)
        norm_m = np.sqrt(_dot(m, m))
        s = e1 - _dot(e1, n) * n
        norm_s = np.sqrt(_dot(s, s))
        for k in range(2):
            # ∂a, ∂b along u and v: the height's second derivatives along e3.
            if k == 0:
                da, db = 2 * c[3] * e3, c[4] * e3
            else:
                da, db = c[4] * e3, 2 * c[5] * e3
            dm = _cross(da, b) + _cross(a, db)
            dn = (dm - _dot(n, dm) * n) / norm_m
            ds = -_dot(e1, dn) * n - _dot(e1, n) * dn
            dt1 = (ds - _dot(t1, ds) * t1) / norm_s
            dR[i, k, :, 0] = dt1
            dR[i, k, :, 1] = _cross(dn, t1) + _cross(n, dt1)
            dR[i, k, :, 2] = dn
    return p_OC, R_OC, dp, dR
