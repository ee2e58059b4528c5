"""A run's figures (costs.png, hand.png) drawn from plain data by matplotlib's Agg, in this
process or in a helper process.

matplotlib's import and the two figures are ~40 % of a quick ``sgi-drake run`` (1 s and 0.8 s
of 4.5, measured). A command that writes figures therefore starts a helper first
(``start_helper``): it imports matplotlib on another core while the command loads its models
and runs SGI, and draws while the command writes its other files. ``draw`` uses the helper
when one is running and draws here otherwise (or when the helper has died): the same code on
the same data, so the same PNG bytes either way. The helper ignores Ctrl-C (the command
handles it) and ends when its command closes the pipe or exits.

The data are dicts of plain numbers and arrays (``report.cost_data`` and ``report.hand_data``
make them from a run): lengths in metres, in the object frame O.
"""

from __future__ import annotations

import contextlib
import io
import pickle
import subprocess
import sys

DPI = 110
_HELPER: dict = {"process": None}


def png(fig) -> bytes:
    """The Figure ``fig`` as PNG bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    return buf.getvalue()


def _figure(figsize):
    """A matplotlib Figure drawn by Agg, without pyplot (whose import costs more; the figure
    is not registered with any GUI, so nothing needs closing)."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def cost_plot(data: dict):
    """The paper's Fig. 4/6, the weighted cost components against iteration, as a Figure.
    ``data``: iteration, force, manipulability, joint_limits, z (lists), z_true (paper mode's
    re-solved z, or None), scenario, mode, termination, detail, iterations."""
    it = data["iteration"]
    fig = _figure((7, 4))
    ax = fig.add_subplot()
    ax.plot(it, data["force"], label="w1·F (force)")
    ax.plot(it, data["manipulability"], label="w2/M (manipulability)")
    ax.plot(it, data["joint_limits"], label="w3·Q (joint limits)")
    if data["z_true"] is not None:  # paper mode: the state is propagated, never re-solved
        ax.plot(it, data["z"], "k--", label="z (first-order propagated)")
        ax.plot(it, data["z_true"], ":", color="tab:red", lw=2, label="z (true, re-solved at p)")
    else:
        ax.plot(it, data["z"], "k--", label="z")
    if data["iterations"] == 0:
        ax.text(0.5, 0.5, f"0 iterations: {data['termination']}\n{data['detail']}", transform=ax.transAxes,
                ha="center", va="center", fontsize=11, wrap=True,
                bbox={"facecolor": "white", "edgecolor": "grey"})
        ax.set_xlim(-1, 1)
    ax.set_xlabel("iteration")
    ax.set_ylabel("weighted cost")
    ax.set_title(f"{data['scenario']}, {data['mode']} mode: {data['termination']}")
    ax.grid(alpha=0.3)
    ax.legend()
    return fig


def hand_plot(data: dict):
    """The paper's Fig. 3/5 as a Figure, in O [m]. ``data``: object (vertices (n, 3), faces
    (m, 3)), hands [(color, wireframe segments (k, ·, 3), finger chains [(j, 3)])], paths
    (records, contacts, 3), points (·, 3) the axes must show, title."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    fig = _figure((6, 6))
    ax = fig.add_subplot(projection="3d")
    vertices, faces = data["object"]
    ax.plot_trisurf(*vertices.T, triangles=faces, alpha=0.25, color="grey", linewidth=0)
    for color, lines, chains in data["hands"]:
        ax.add_collection3d(Line3DCollection(lines, colors=color, linewidths=0.4, alpha=0.6))
        for pts in chains:
            ax.plot(*pts.T, color=color, lw=1.5, marker="o", ms=2)
    paths = data["paths"]
    for f in range(paths.shape[1]):
        ax.plot(*paths[:, f].T, color="red", lw=2)
    ax.set_title(data["title"])
    ax.set_box_aspect((1, 1, 1))
    points = data["points"]
    center = (points.max(axis=0) + points.min(axis=0)) / 2
    half = (points.max(axis=0) - points.min(axis=0)).max() / 2 + 0.01
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), center, strict=True):
        setter(c - half, c + half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    return fig


_PLOTS = {"costs": cost_plot, "hand": hand_plot}


def draw_here(jobs: list[tuple[str, dict]]) -> list[bytes]:
    """PNG bytes of each (kind, data) job, kind "costs" or "hand", drawn in this process."""
    return [png(_PLOTS[kind](data)) for kind, data in jobs]


def start_helper() -> None:
    """Start this process's figure helper (once; a failure to start leaves ``draw`` drawing
    here)."""
    if _HELPER["process"] is not None or not sys.executable:  # (an embedded interpreter: none)
        return
    try:
        _HELPER["process"] = subprocess.Popen([sys.executable, "-m", __name__], stdin=subprocess.PIPE,
                                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    except (OSError, ValueError):
        _HELPER["process"] = None


def stop_helper() -> None:
    """End the helper, if any. (It is only ever between jobs here: ``draw`` waits for its
    answers, so it holds nothing to finish.)"""
    process, _HELPER["process"] = _HELPER["process"], None
    if process is not None:
        process.kill()
        process.wait()
        for stream in (process.stdin, process.stdout):
            with contextlib.suppress(OSError):  # (a broken pipe: what a dead helper leaves)
                stream.close()


def draw(jobs: list[tuple[str, dict]]) -> list[bytes]:
    """``draw_here``'s PNG bytes, drawn by the helper when one is running."""
    process = _HELPER["process"]
    if process is not None:
        try:
            pickle.dump(jobs, process.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            process.stdin.flush()
            out = pickle.load(process.stdout)
            if isinstance(out, list) and len(out) == len(jobs):
                return out
        except (OSError, EOFError, pickle.UnpicklingError):
            pass
        stop_helper()  # it died or answered wrongly: draw here from now on
    return draw_here(jobs)


def _serve() -> None:
    """The helper: import what drawing needs, then answer each pickled job list on stdin
    with its PNG bytes on stdout, until stdin closes."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import matplotlib.figure  # noqa: F401 (the import is the point: before the first job)
    import mpl_toolkits.mplot3d  # noqa: F401

    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    while True:
        try:
            jobs = pickle.load(stdin)
        except EOFError:
            return
        pickle.dump(draw_here(jobs), stdout, protocol=pickle.HIGHEST_PROTOCOL)
        stdout.flush()


if __name__ == "__main__":
    _serve()
