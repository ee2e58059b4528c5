"""What an SGI run leaves behind: trace.csv, summary.json and two figures, each written
to a temporary file and renamed, so an interrupted run leaves no half-written file."""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .models import FINGERS


def atomic_write(path: Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as stream:
            stream.write(data.encode() if isinstance(data, str) else data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def trace_columns(parameter_names: list[str]) -> list[str]:
    cols = ["iteration"] + [f"p.{n}" for n in parameter_names]
    cols += [f"q.{f}.j{k}" for f in FINGERS for k in range(3)]
    cols += [f"f.{f}.{c}" for f in FINGERS for c in ("ft1", "ft2", "fn")]
    cols += [f"lambda.{k}" for k in range(6)] + [f"mu.{f}" for f in FINGERS]
    cols += ["z", "F", "inv_manipulability", "joint_limit_measure", "z_true"]
    cols += [f"step.{n}" for n in parameter_names]
    cols += ["dz_predicted", "dz_realised", "equilibrium_residual", "min_joint_margin",
             "min_collision_distance", "wall_time_s"]
    return cols


def trace_csv(result, parameter_names: list[str]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(trace_columns(parameter_names))
    for r in result.records:
        writer.writerow([r.iteration, *r.p, *r.q, *np.ravel(r.forces), *r.lam, *r.mu, r.z, r.F,
                         r.inv_manipulability, r.joint_limit_measure, r.z_true, *r.step,
                         r.dz_predicted, r.dz_realised, r.equilibrium_residual, r.min_joint_margin,
                         r.min_collision_distance, r.wall_time_s])
    return out.getvalue()


def _grasp_summary(ev) -> dict:
    return {"p": ev.p.tolist(), "q": ev.q.tolist(), "z": ev.z, "F": ev.F,
            "inv_manipulability": ev.inv_manipulability, "joint_limit_measure": ev.joint_limit_measure,
            "forces_local": ev.forces_local.tolist(), "contacts": list(ev.gfo.contacts)}


def summary(result, verification: dict | None = None) -> dict:
    out = {
        "scenario": result.scenario, "mode": result.mode, "iterations": result.iterations,
        "termination": result.termination, "detail": result.detail,
        "initial": _grasp_summary(result.initial), "final": _grasp_summary(result.final),
        "min_joint_margin": result.min_joint_margin,
        "min_collision_distance": result.min_collision_distance,
        "max_equilibrium_residual": result.max_equilibrium_residual,
        "wall_time_s": result.wall_time_s,
    }
    if verification is not None:
        out["verification"] = verification
    return out


def verify_final(scenario, result) -> dict:
    """Re-solve GFO and IK at the final p from scratch (a new model, cold start) and
    compare with the logged final state."""
    from .evaluation import GraspProblem

    fresh = GraspProblem(scenario).evaluate(result.final.p)
    last = result.records[-1]
    return {
        "z_error": abs(fresh.z - result.final.z),
        "F_error": abs(fresh.F - result.final.F),
        "q_error": float(np.abs(fresh.q - result.final.q).max()),
        "logged_state_F_error": abs(fresh.F - last.F),
        "logged_state_force_error": float(np.abs(fresh.forces_local - last.forces).max()),
    }


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return buf.getvalue()


def cost_figure(result, weights) -> bytes:
    """The paper's Fig. 4/6: the weighted cost components against iteration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    it = [r.iteration for r in result.records]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(it, [weights.w1 * r.F for r in result.records], label="w1·F (force)")
    ax.plot(it, [weights.w2 * r.inv_manipulability for r in result.records], label="w2/M (manipulability)")
    ax.plot(it, [weights.w3 * r.joint_limit_measure for r in result.records], label="w3·Q (joint limits)")
    ax.plot(it, [r.z for r in result.records], "k--", label="z")
    ax.set_xlabel("iteration")
    ax.set_ylabel("weighted cost")
    ax.set_title(f"{result.scenario}, {result.mode} mode: {result.termination}")
    ax.grid(alpha=0.3)
    ax.legend()
    data = _png(fig)
    plt.close(fig)
    return data


def hand_figure(scenario, result) -> bytes:
    """The paper's Fig. 3/5: initial (green) and final (blue) hand, contact paths (red),
    drawn in the object frame from the model's kinematics."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .evaluation import rpy_matrix, split_parameters
    from .surfaces import surface_frames

    kin = scenario.problem().kinematics
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    _draw_object(ax, scenario)
    drawn = []
    for ev, color in ((result.initial, "tab:green"), (result.final, "tab:blue")):
        _, p_OH, rpy = split_parameters(ev.p)
        R_OH = rpy_matrix(*rpy)
        for chain in kin.finger_chains(ev.q):
            pts = chain @ R_OH.T + p_OH
            ax.plot(*pts.T, color=color, lw=2.5, marker="o", ms=3)
            drawn.append(pts)
        palm = kin.palm_outline() @ R_OH.T + p_OH
        ax.plot(*palm.T, color=color, lw=1.5)
        drawn.append(palm)
    paths = np.array([surface_frames(scenario.surface, split_parameters(r.p)[0])[0] for r in result.records])
    for f in range(len(FINGERS)):
        ax.plot(*paths[:, f].T, color="red", lw=2)
    ax.set_title(f"{result.scenario}: initial (green), final (blue), contact paths (red)")
    ax.set_box_aspect((1, 1, 1))
    points = np.vstack(drawn + [paths.reshape(-1, 3), np.zeros((1, 3))])
    center = (points.max(axis=0) + points.min(axis=0)) / 2
    half = (points.max(axis=0) - points.min(axis=0)).max() / 2 + 0.01
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), center, strict=True):
        setter(c - half, c + half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    data = _png(fig)
    plt.close(fig)
    return data


def _draw_object(ax, scenario) -> None:
    o = scenario.object
    u = np.linspace(0, 2 * np.pi, 40)
    if o.shape == "cylinder":
        z = np.linspace(-o.height / 2, o.height / 2, 2)
        U, Z = np.meshgrid(u, z)
        ax.plot_surface(o.radius * np.cos(U), o.radius * np.sin(U), Z, alpha=0.25, color="grey")
    else:
        v = np.linspace(0, np.pi, 20)
        U, V = np.meshgrid(u, v)
        ax.plot_surface(o.radius * np.sin(V) * np.cos(U), o.radius * np.sin(V) * np.sin(U),
                        o.radius * np.cos(V), alpha=0.25, color="grey")


def write_outputs(out_dir: Path, scenario, result, verification: dict | None = None) -> dict[str, Path]:
    """trace.csv, summary.json, costs.png and hand.png in ``out_dir``."""
    out_dir = Path(out_dir)
    names = scenario.parameter_names()
    files = {
        "trace": out_dir / "trace.csv",
        "summary": out_dir / "summary.json",
        "costs": out_dir / "costs.png",
        "hand": out_dir / "hand.png",
    }
    atomic_write(files["trace"], trace_csv(result, names))
    atomic_write(files["costs"], cost_figure(result, scenario.weights))
    atomic_write(files["hand"], hand_figure(scenario, result))
    atomic_write(files["summary"], json.dumps(summary(result, verification), indent=2) + "\n")
    return files
