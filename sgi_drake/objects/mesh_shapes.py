"""Finely tessellated reference solids (closed, outward winding, centred at the origin, metres).

They have closed-form surfaces, volumes and inertias, so a mesh pipeline (charts fitted to
vertices, mass properties of a triangle soup) can be checked against exact values.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh


def tessellated_sphere(radius: float, triangles: int = 20_000) -> trimesh.Trimesh:
    """An icosphere of ``radius`` [m] with at least ``triangles`` faces (20·4^s of them)."""
    subdivisions = 0
    while 20 * 4**subdivisions < triangles:
        subdivisions += 1
    return trimesh.creation.icosphere(subdivisions=subdivisions, radius=float(radius))


def tessellated_cylinder(radius: float, height: float, triangles: int = 20_000) -> trimesh.Trimesh:
    """A closed cylinder of ``radius`` and ``height`` [m], axis z, z ∈ [−h/2, h/2], with at
    least ``triangles`` faces: a regular grid on the side (cells about as tall as they are
    wide) and concentric rings on the caps, so every region has vertices of its own."""
    n_theta = 16
    while True:
        n_z = max(1, math.ceil(height * n_theta / (2 * math.pi * radius)))
        n_r = max(1, math.ceil(n_theta / (2 * math.pi)))
        if 2 * n_theta * n_z + 2 * n_theta * (2 * n_r - 1) >= triangles:
            break
        n_theta += 4
    theta = 2 * math.pi * np.arange(n_theta) / n_theta
    ring = np.column_stack([np.cos(theta), np.sin(theta)])
    vertices = []
    # Side rings k = 0 … n_z from bottom to top.
    for z in np.linspace(-height / 2, height / 2, n_z + 1):
        vertices.append(np.column_stack([radius * ring, np.full(n_theta, z)]))
    # Cap rings j = 1 … n_r − 1 (radius r j / n_r) below and above; the rims are side rings.
    cap_radii = radius * np.arange(1, n_r) / n_r
    for z in (-height / 2, height / 2):
        for rho in cap_radii:
            vertices.append(np.column_stack([rho * ring, np.full(n_theta, z)]))
    vertices = np.vstack(vertices + [np.array([[0.0, 0.0, -height / 2], [0.0, 0.0, height / 2]])])
    centre = {-1: len(vertices) - 2, 1: len(vertices) - 1}

    def side(k, i):
        return k * n_theta + i % n_theta

    def cap(sign, j, i):  # ring j = 0 … n_r of the cap (0 the centre, n_r the rim)
        if j == n_r:
            return side(0 if sign < 0 else n_z, i)
        base = (n_z + 1) * n_theta + (0 if sign < 0 else n_r - 1) * n_theta
        return base + (j - 1) * n_theta + i % n_theta

    faces = []
    for k in range(n_z):
        for i in range(n_theta):
            a, b, c, d = side(k, i), side(k, i + 1), side(k + 1, i + 1), side(k + 1, i)
            faces += [(a, b, c), (a, c, d)]
    for sign in (-1, 1):
        for i in range(n_theta):
            tri = (centre[sign], cap(sign, 1, i), cap(sign, 1, i + 1))
            faces.append(tri if sign > 0 else tri[::-1])
        for j in range(1, n_r):
            for i in range(n_theta):
                a, b = cap(sign, j, i), cap(sign, j, i + 1)
                c, d = cap(sign, j + 1, i + 1), cap(sign, j + 1, i)
                quad = [(a, d, c), (a, c, b)]
                faces += quad if sign > 0 else [t[::-1] for t in quad]
    return trimesh.Trimesh(vertices, np.array(faces), process=True)
