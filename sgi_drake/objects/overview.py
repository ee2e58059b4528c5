"""What sgi-drake makes of an object (``sgi-drake object``): its size, how its mesh was
read, its mass properties and their source, its convex pieces and how well they fit, and a
picture of the surface beside the pieces."""

from __future__ import annotations

import io
import time
from pathlib import Path

import numpy as np

from .spec import ObjectSpec, build_object, file_digest


def object_overview(spec: ObjectSpec, prepare_s: float | None = None) -> dict:
    """A plain-data account of ``spec`` as built (lengths m, volumes m³, mass kg, frames
    as in ``GraspedObject``); ``prepare_s`` is the time building it took (timed here unless
    given: an object already built in this process takes ~0 s)."""
    import trimesh

    t = time.perf_counter()
    built = build_object(spec)
    prepare_s = time.perf_counter() - t if prepare_s is None else prepare_s
    vertices, faces = built.drawing_mesh(max_faces=10**9)
    surface = trimesh.Trimesh(vertices, faces, process=False)
    out = {"shape": spec.shape, "extents_m": [float(x) for x in surface.extents],
           "mass_properties": built.mass_properties, "prepare_s": prepare_s}
    if not spec.has_file:
        out["pieces"] = {"count": len(built.pieces), "kinds": sorted({p[0] for p in built.pieces})}
        return out
    from .mesh_file import is_closed, union_of_pieces

    paths = [Path(p[1][0]) for p in built.pieces]
    union = union_of_pieces(paths)
    volume = float(abs(surface.volume)) if is_closed(surface) else None
    hull = float(surface.convex_hull.volume)
    out.update({
        "file": str(spec.path), "sha256": file_digest(spec.path), "scale": spec.mesh_scale(),
        "reading": reading_summary(built),
        "volume_m3": volume, "convex_hull_volume_m3": hull,
        "pieces": {"count": len(paths), "folder": str(paths[0].parent),
                   "union_volume_m3": float(union.volume),
                   # how much the pieces add to the solid (> 0: they bulge past it; CoACD's concavity)
                   "excess_over_volume": None if volume is None else float(union.volume / volume - 1.0)},
    })
    return out


def reading_summary(built) -> dict:
    """How a mesh file was read: {state, notes, bodies, triangles_read, triangles} (``mesh_file``)."""
    state, notes, bodies, triangles_read = built.reading
    return {"state": state, "notes": list(notes), "bodies": bodies, "triangles_read": triangles_read,
            "triangles": len(built.triangles[1])}


def overview_lines(spec: ObjectSpec, data: dict) -> list[str]:
    """``object_overview``'s data as the lines ``sgi-drake object`` prints."""
    mp = data["mass_properties"]
    e = np.array(data["extents_m"]) * 100
    lines = [f"{spec.shape}: extents {e[0]:.3g} × {e[1]:.3g} × {e[2]:.3g} cm, mass {mp['mass']:g} kg"]
    if "reading" in data:
        r = data["reading"]
        head = f"file {data['file']} (sha256 {data['sha256'][:12]}…, ×{data['scale']:g} to metres): "
        if r["state"] == "cloud":
            lines.append(head + f"{r['triangles_read']} points; the solid reconstructed from them has "
                         f"{r['triangles']} triangles")
        else:
            lines.append(head + f"read {r['state']}, {r['bodies']} bod{'y' if r['bodies'] == 1 else 'ies'}, "
                         f"{r['triangles_read']} triangles in the file, {r['triangles']} used")
        lines += [f"  {note}" for note in r["notes"]]
        volume = data["volume_m3"]
        lines.append(f"volume {volume * 1e6:.4g} cm³" if volume is not None else "volume: undefined (open)")
        lines[-1] += f", convex hull {data['convex_hull_volume_m3'] * 1e6:.4g} cm³"
        p = data["pieces"]
        excess = p["excess_over_volume"]
        lines.append(f"{p['count']} convex piece{'s' if p['count'] != 1 else ''} for collisions, their union "
                     f"{p['union_volume_m3'] * 1e6:.4g} cm³"
                     + (f" ({excess * 100:+.2f} % of the volume)" if excess is not None else "")
                     + f", in {p['folder']}")
    else:
        lines.append(f"collision shapes: {data['pieces']['count']} ({', '.join(data['pieces']['kinds'])})")
    com, I = mp["com"], mp["inertia"]
    lines.append(f"mass properties ({mp['source']}): com [{', '.join(f'{x:.6g}' for x in com)}] m, inertia "
                 f"[Ixx, Iyy, Izz, Ixy, Ixz, Iyz] [{', '.join(f'{x:.5g}' for x in I)}] kg·m²")
    lines.append(f"prepared in {data['prepare_s']:.2f} s")
    return lines


def overview_png(spec: ObjectSpec) -> bytes:
    """A PNG picture of the object's surface (left) and its collision pieces (right), in O [cm]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import trimesh
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    built = build_object(spec)
    vertices, faces = built.drawing_mesh()
    figure = plt.figure(figsize=(10, 5))
    panels = [("surface", [(vertices, faces)])]
    if spec.has_file:
        pieces = []
        for _, (file,), _, p_OG in built.pieces:
            piece = trimesh.load(file, force="mesh", process=False)
            pieces.append((np.asarray(piece.vertices) + p_OG, np.asarray(piece.faces)))
        panels.append((f"{len(pieces)} convex pieces", pieces))
    colours = plt.get_cmap("tab10")
    for k, (title, meshes) in enumerate(panels):
        axes = figure.add_subplot(1, len(panels), k + 1, projection="3d")
        if k == 0 and spec.shape == "point_cloud":  # the points themselves, not the solid made of them
            points = built.surface.points
            shown = points[:: max(1, len(points) // 5000)] * 100
            axes.scatter(*shown.T, s=0.5, c=shown[:, 2], cmap="viridis", depthshade=False)
            title = f"{len(points)} points ({len(shown)} drawn)"
            meshes = []
        for j, (V, F) in enumerate(meshes):
            colour = colours(j % 10) if len(meshes) > 1 else (0.2, 0.5, 0.9)
            axes.add_collection3d(Poly3DCollection(V[F] * 100, facecolor=colour, edgecolor=(0, 0, 0, 0.15),
                                                   linewidth=0.2, alpha=0.8))
        r = float(np.abs(vertices).max()) * 100
        axes.set(xlim=(-r, r), ylim=(-r, r), zlim=(-r, r), xlabel="x [cm]", ylabel="y [cm]", zlabel="z [cm]",
                 title=title)
        axes.set_box_aspect((1, 1, 1))
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110)
    plt.close(figure)
    return buffer.getvalue()
