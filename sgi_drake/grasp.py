"""Hard-finger grasp: the grasp matrix G and the external wrench, in the object frame.

The force of contact i is f_i = [ft1, ft2, fn] in its contact frame C_i (columns
[t1, t2, n], n the inward normal). Equilibrium of the object is G f + w_ext = 0 with
wrenches [force; torque about the centre of mass]. All functions are generic over
float and AutoDiffXd (object arrays).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .jit import kernel


def cross(a, b, axis: int = -1) -> np.ndarray:
    """``np.cross`` of 3-vectors along ``axis`` (both arrays, after broadcasting), without
    its moveaxis overhead (~45 µs a call on small arrays; this is ~8 µs)."""
    a, b = np.asarray(a), np.asarray(b)
    ndim = max(a.ndim, b.ndim)
    a = a.reshape((1,) * (ndim - a.ndim) + a.shape)
    b = b.reshape((1,) * (ndim - b.ndim) + b.shape)
    ax = axis % ndim

    def part(x, i):
        index = [slice(None)] * ndim
        index[ax] = i
        return x[tuple(index)]

    a0, a1, a2 = part(a, 0), part(a, 1), part(a, 2)
    b0, b1, b2 = part(b, 0), part(b, 1), part(b, 2)
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.result_type(a, b))
    part(out, 0)[...] = a1 * b2 - a2 * b1
    part(out, 1)[...] = a2 * b0 - a0 * b2
    part(out, 2)[...] = a0 * b1 - a1 * b0
    return out


def skew(p: np.ndarray) -> np.ndarray:
    """The matrix [p]× with [p]× a = p × a."""
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


def grasp_matrix(p_OC: np.ndarray, R_OC: np.ndarray, p_OCm=(0.0, 0.0, 0.0)) -> np.ndarray:
    """G (6 × 3nc): column block i maps f_i (frame C_i) to the wrench about the COM.

    ``p_OC`` (nc, 3) contact positions, ``R_OC`` (nc, 3, 3) contact frames, ``p_OCm``
    the centre of mass, all in the object frame O.
    """
    p_OCm = np.asarray(p_OCm)
    if np.asarray(p_OC).dtype != object and np.asarray(R_OC).dtype != object:  # floats: compiled
        return _grasp_matrix(np.ascontiguousarray(p_OC, dtype=float), np.ascontiguousarray(R_OC, dtype=float),
                             np.asarray(p_OCm, dtype=float).reshape(3))
    blocks = [np.vstack([R, skew(p - p_OCm) @ R]) for p, R in zip(p_OC, R_OC, strict=True)]
    return np.hstack(blocks)


@kernel
def _grasp_matrix(p_OC, R_OC, p_OCm):
    """``grasp_matrix`` of floats: column k of contact i is [R_i e_k; (p_i − c) × R_i e_k]."""
    nc = p_OC.shape[0]
    G = np.empty((6, 3 * nc))
    for i in range(nc):
        rx, ry, rz = p_OC[i, 0] - p_OCm[0], p_OC[i, 1] - p_OCm[1], p_OC[i, 2] - p_OCm[2]
        for k in range(3):
            cx, cy, cz = R_OC[i, 0, k], R_OC[i, 1, k], R_OC[i, 2, k]
            col = 3 * i + k
            G[0, col], G[1, col], G[2, col] = cx, cy, cz
            G[3, col] = ry * cz - rz * cy
            G[4, col] = rz * cx - rx * cz
            G[5, col] = rx * cy - ry * cx
    return G


def external_wrench(mass: float, gravity) -> np.ndarray:
    """w_ext = [m g; 0]: gravity acts at the centre of mass, so it has no torque there."""
    return np.concatenate([mass * np.asarray(gravity, dtype=float), np.zeros(3)])


def frame_from_normal(normal) -> np.ndarray:
    """A right-handed contact frame [t1, t2, n] for a unit inward normal n (float).

    t1 is the projection onto the tangent plane of the coordinate axis least aligned
    with n, so the basis is a smooth function of n away from ties.
    """
    return frames_from_normals(np.reshape(normal, (1, 3)))[0]


def frames_from_normals(normals) -> np.ndarray:
    """``frame_from_normal`` for each row of ``normals`` (nc, 3): R_OC (nc, 3, 3)."""
    n = np.asarray(normals, dtype=float)
    n = n / np.sqrt(np.einsum("ij,ij->i", n, n))[:, None]
    rows = np.arange(n.shape[0])
    k = np.argmin(np.abs(n), axis=1)
    # t1 = e_k − n n_k, normalised; t2 = n × t1.
    t1 = -n * n[rows, k][:, None]
    t1[rows, k] += 1.0
    t1 /= np.sqrt(np.einsum("ij,ij->i", t1, t1))[:, None]
    R = np.empty((n.shape[0], 3, 3))
    R[:, :, 0] = t1
    R[:, 0, 1] = n[:, 1] * t1[:, 2] - n[:, 2] * t1[:, 1]
    R[:, 1, 1] = n[:, 2] * t1[:, 0] - n[:, 0] * t1[:, 2]
    R[:, 2, 1] = n[:, 0] * t1[:, 1] - n[:, 1] * t1[:, 0]
    R[:, :, 2] = n
    return R


@dataclass
class Grasp:
    """A grasp in the object frame O (SI units).

    ``p_OC`` (nc, 3) contact positions, ``R_OC`` (nc, 3, 3) contact frames [t1, t2, n],
    ``mass`` [kg], ``gravity`` [m/s²] (3,), ``p_OCm`` centre of mass (3,),
    ``friction`` the Coulomb coefficient, one value or one per contact.
    """

    p_OC: np.ndarray
    R_OC: np.ndarray
    mass: float
    gravity: np.ndarray
    friction: float | np.ndarray
    p_OCm: np.ndarray = None

    def __post_init__(self):
        self.p_OC = np.asarray(self.p_OC, dtype=float).reshape(-1, 3)
        self.R_OC = np.asarray(self.R_OC, dtype=float).reshape(-1, 3, 3)
        self.gravity = np.asarray(self.gravity, dtype=float)
        self.p_OCm = np.zeros(3) if self.p_OCm is None else np.asarray(self.p_OCm, float)
        self.friction = np.broadcast_to(
            np.asarray(self.friction, dtype=float), (self.num_contacts,)
        ).copy()

    @classmethod
    def from_normals(cls, positions, normals, **kwargs) -> Grasp:
        """A grasp from contact positions and inward normals (tangents chosen for you)."""
        R_OC = frames_from_normals(np.reshape(normals, (-1, 3)))
        return cls(p_OC=positions, R_OC=R_OC, **kwargs)

    @property
    def num_contacts(self) -> int:
        return self.p_OC.shape[0]

    def G(self) -> np.ndarray:
        return grasp_matrix(self.p_OC, self.R_OC, self.p_OCm)

    def w_ext(self) -> np.ndarray:
        return external_wrench(self.mass, self.gravity)
