"""What an SGI run leaves behind: trace.csv, summary.json and two figures, each written
to a temporary file and renamed, so an interrupted run leaves no half-written file."""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np


def atomic_write(path: Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as stream:
            stream.write(data.encode() if isinstance(data, str) else data)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# The files a run folder may hold: ``run_directory`` replaces only folders made of these.
RUN_FILES = frozenset({"trace.csv", "summary.json", "costs.png", "hand.png", "hold.json",
                       "recording.html"})


class OutputError(Exception):
    """An output path that cannot be written (named, with the reason)."""


class OutputBusy(OutputError):
    """Another run is writing the same output folder."""


def check_writable_file(path: Path, what: str) -> None:
    """Raise OutputError unless a file can be written at ``path`` (before any work)."""
    path = Path(path)
    if str(path) in ("", "."):
        raise OutputError(f"{what}: an empty path")
    if path.is_dir():
        raise OutputError(f"{what} {path}: is a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=path.parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise OutputError(f"{what} {path}: cannot write there: {err.strerror}") from None


@contextmanager
def run_directory(out: Path):
    """A temporary folder beside ``out`` to write a run's files into; when the block ends
    without an error it replaces ``out`` as a whole (so ``out`` never mixes two runs' files),
    otherwise it is removed. A lock on ``out`` is held meanwhile: a second run into the
    same folder raises OutputBusy. Checked before any work: ``out`` is a folder (or absent)
    holding only a run's files (``RUN_FILES``), under a writable folder."""
    import fcntl
    import shutil

    out = Path(out)
    if str(out) in ("", "."):
        raise OutputError("--out: an empty path")
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: is a file, not a folder")
    if out.is_dir():
        foreign = sorted(p.name for p in out.iterdir() if p.name not in RUN_FILES)
        if foreign:
            raise OutputError(f"--out {out}: holds files that are not a run's ({', '.join(foreign[:3])}"
                              f"{', …' if len(foreign) > 3 else ''}); a run replaces its folder whole, "
                              "so choose another")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        lock = open(out.parent / f".{out.name}.lock", "a")  # noqa: SIM115 (held until the end)
    except OSError as err:
        raise OutputError(f"--out {out}: cannot write there: {err.strerror}") from None
    try:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputBusy(f"--out {out}: another run is writing this folder now") from None
        try:
            tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
        except OSError as err:
            raise OutputError(f"--out {out}: cannot write there: {err.strerror}") from None
        try:
            yield tmp
            os.chmod(tmp, 0o777 & ~_umask())
            if out.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
                os.replace(out, old / out.name)
                os.replace(tmp, out)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    finally:
        lock.close()


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def trace_columns(parameter_names: list[str], joint_names: list[str] | None = None) -> list[str]:
    """trace.csv's header. The fingers are those of ``parameter_names`` (``<finger>.<u>``,
    two per contact, then the wrist's six); ``joint_names`` (``<finger>.j<k>``) default to 3
    independent joints a finger, the DLR/HIT II's."""
    fingers = [n.split(".")[0] for n in parameter_names[:-6:2]]
    joint_names = joint_names or [f"{f}.j{k}" for f in fingers for k in range(3)]
    cols = ["iteration"] + [f"p.{n}" for n in parameter_names]
    cols += [f"q.{n}" for n in joint_names]
    cols += [f"f.{f}.{c}" for f in fingers for c in ("ft1", "ft2", "fn")]
    cols += [f"lambda.{k}" for k in range(6)] + [f"mu.{f}" for f in fingers]
    cols += ["z", "F", "inv_manipulability", "joint_limit_measure", "z_true"]
    cols += [f"step.{n}" for n in parameter_names]
    cols += ["dz_predicted", "dz_realised", "equilibrium_residual", "min_joint_margin",
             "min_collision_distance", "wall_time_s"]
    # Added in #14 (at the end, so older columns keep their places): the contact points in O,
    # which local charts' p (re-centred to 0 every iteration) does not show.
    cols += [f"contact.{f}.{c}" for f in fingers for c in "xyz"]
    return cols


def trace_csv(result, parameter_names: list[str], joint_names: list[str] | None = None) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(trace_columns(parameter_names, joint_names))
    for r in result.records:
        writer.writerow([r.iteration, *r.p, *r.q, *np.ravel(r.forces), *r.lam, *r.mu, r.z, r.F,
                         r.inv_manipulability, r.joint_limit_measure, r.z_true, *r.step,
                         r.dz_predicted, r.dz_realised, r.equilibrium_residual, r.min_joint_margin,
                         r.min_collision_distance, r.wall_time_s, *np.ravel(r.contact_points)])
    return out.getvalue()


SCHEMA_VERSION = "1.0"  # of summary.json, hold.json, the gfo and sensitivity JSON (sgi_drake/schemas)


def _grasp_summary(ev, scenario=None) -> dict:
    out = {"p": ev.p.tolist(), "q": ev.q.tolist(), "z": ev.z, "F": ev.F,
           "inv_manipulability": ev.inv_manipulability, "joint_limit_measure": ev.joint_limit_measure,
           "forces_local": ev.forces_local.tolist(), "contacts": list(ev.gfo.contacts)}
    if scenario is not None:
        from .evaluation import joint_torques, rpy_matrix, split_parameters

        _, p_OH, rpy = split_parameters(ev.p)
        p_OC, R_OC = ev.p_OC, ev.R_OC
        X_OH = np.eye(4)
        X_OH[:3, :3], X_OH[:3, 3] = rpy_matrix(*rpy), p_OH
        out.update({"contact_points": p_OC.tolist(), "contact_normals": R_OC[:, :, 2].tolist(),
                    "forces_world": ev.forces_world.tolist(), "X_OH": X_OH.tolist(),
                    "joint_torques": joint_torques(ev).tolist()})
        if ev.effort is not None:
            out.update({"effort_limits": [float(e) if np.isfinite(e) else None for e in ev.effort],
                        "max_torque_ratio": ev.torque_ratio,
                        "torques_within_limits": ev.torques_within_limits,
                        "torque_active": [int(j) for j in ev.gfo.torque_active]})
    return out


def _object_summary(spec) -> dict:
    """The object block as given (its kind's keys), a mesh's file with its sha256 and how it
    was read, and the mass properties with their source."""
    from .objects.overview import reading_summary
    from .objects.spec import build_object, file_digest

    out = {k: getattr(spec, k) for k in sorted(spec.given_keys() | {"shape", "mass", "friction"})}
    built = build_object(spec)
    out["mass_properties"] = built.mass_properties
    if spec.has_file:
        out["file"], out["sha256"] = str(spec.path), file_digest(spec.path)
        out["reading"] = reading_summary(built)
    return out


def summary(result, verification: dict | None = None, scenario=None) -> dict:
    """summary.json (schema: sgi_drake/schemas/summary.schema.json)."""
    out = {
        "schema_version": SCHEMA_VERSION,
        "scenario": result.scenario, "mode": result.mode, "iterations": result.iterations,
        "termination": result.termination, "detail": result.detail,
        "initial": _grasp_summary(result.initial, scenario), "final": _grasp_summary(result.final, scenario),
        "min_joint_limit_margin": result.min_joint_margin,
        "min_joint_margin": result.min_joint_margin,  # the name before schema 1.0, kept
        "min_collision_distance": result.min_collision_distance,
        "max_equilibrium_residual": result.max_equilibrium_residual,
        "wall_time_s": result.wall_time_s,
    }
    if scenario is not None:
        w, g = scenario.weights, scenario.sgi
        out.update({"scenario_file": scenario.source, "parameters": scenario.parameter_names(),
                    "weights": {"w1": w.w1, "w2": w.w2, "w3": w.w3},
                    "sgi_settings": {"epsilon_contact": list(g.epsilon_contact),
                                     "epsilon_wrist": list(g.epsilon_wrist), "delta": g.delta,
                                     "max_iterations": g.max_iterations, "joint_margin": g.joint_margin,
                                     "collision_margin": g.collision_margin, "chart": scenario.chart},
                    "object": _object_summary(scenario.object),
                    "hand": {"name": scenario.hand_model().name, "file": scenario.hand_model().source,
                             "fingers": list(scenario.finger_names)},
                    "torque_limits": bool(scenario.torque_limits)})
    if verification is not None:
        out["verification"] = verification
    return out


def verify_final(scenario, result) -> dict:
    """Re-solve GFO and IK at the final p from scratch (a new problem: its own GFO program,
    cold start; IK from the scenario's first guess) and compare with the logged final state.
    The hand's kinematics, a pure function of q, is the run's (building it parses the hand)."""
    from .evaluation import GraspProblem

    fresh = GraspProblem(scenario, scenario.problem().kinematics).evaluate(result.final.p)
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


def _figure(figsize):
    """A matplotlib Figure drawn by Agg, without pyplot (whose import is most of a run's
    start-up; the figure is not registered with any GUI, so nothing needs closing)."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def cost_figure(result, weights) -> bytes:
    """The paper's Fig. 4/6 as PNG bytes (``cost_plot``)."""
    return _png(cost_plot(result, weights))


def cost_plot(result, weights):
    """The paper's Fig. 4/6: the weighted cost components against iteration (a Figure); in
    paper mode the true z beside the propagated one; a 0-iteration run says so."""
    it = [r.iteration for r in result.records]
    fig = _figure((7, 4))
    ax = fig.add_subplot()
    ax.plot(it, [weights.w1 * r.F for r in result.records], label="w1·F (force)")
    ax.plot(it, [weights.w2 * r.inv_manipulability for r in result.records], label="w2/M (manipulability)")
    ax.plot(it, [weights.w3 * r.joint_limit_measure for r in result.records], label="w3·Q (joint limits)")
    if result.mode == "paper":  # the state is propagated, never re-solved: show both
        ax.plot(it, [r.z for r in result.records], "k--", label="z (first-order propagated)")
        ax.plot(it, [r.z_true for r in result.records], ":", color="tab:red", lw=2,
                label="z (true, re-solved at p)")
    else:
        ax.plot(it, [r.z for r in result.records], "k--", label="z")
    if result.iterations == 0:
        ax.text(0.5, 0.5, f"0 iterations: {result.termination}\n{result.detail}", transform=ax.transAxes,
                ha="center", va="center", fontsize=11, wrap=True,
                bbox={"facecolor": "white", "edgecolor": "grey"})
        ax.set_xlim(-1, 1)
    ax.set_xlabel("iteration")
    ax.set_ylabel("weighted cost")
    ax.set_title(f"{result.scenario}, {result.mode} mode: {result.termination}")
    ax.grid(alpha=0.3)
    ax.legend()
    return fig


def hand_figure(scenario, result) -> bytes:
    """The paper's Fig. 3/5: initial (green) and final (blue) hand, contact paths (red),
    drawn in the object frame from the model's collision geometry and kinematics."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    from .evaluation import rpy_matrix, split_parameters

    problem = scenario.problem()
    kin = problem.kinematics
    checker = problem.collision_checker()  # SGI's: the run built it already
    fig = _figure((6, 6))
    ax = fig.add_subplot(projection="3d")
    _draw_object(ax, scenario)
    drawn = []
    for ev, color in ((result.initial, "tab:green"), (result.final, "tab:blue")):
        _, p_OH, rpy = split_parameters(ev.p)
        R_OH = rpy_matrix(*rpy)
        # The model's collision geometry (capsules, spheres, boxes), the shapes the clearance
        # is measured on, as wireframes in O: every grid's rows and columns, one collection.
        lines = []
        for grid in checker.hand_surfaces(ev.q):
            grid_O = np.einsum("ij,jnm->nmi", R_OH, grid) + p_OH  # (n, m, 3)
            lines.extend(grid_O)
            lines.extend(grid_O.transpose(1, 0, 2))
            drawn.append(grid_O.reshape(-1, 3))
        ax.add_collection3d(Line3DCollection(lines, colors=color, linewidths=0.4, alpha=0.6))
        for chain in kin.finger_chains(ev.q):
            pts = chain @ R_OH.T + p_OH
            ax.plot(*pts.T, color=color, lw=1.5, marker="o", ms=2)
    paths = np.array([r.contact_points for r in result.records])
    for f in range(paths.shape[1]):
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
    return _png(fig)


def _draw_object(ax, scenario) -> None:
    vertices, faces = scenario.object_model().drawing_mesh()
    ax.plot_trisurf(*vertices.T, triangles=faces, alpha=0.25, color="grey", linewidth=0)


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
    atomic_write(files["trace"], trace_csv(result, names, scenario.problem().kinematics.joint_names))
    atomic_write(files["costs"], cost_figure(result, scenario.weights))
    atomic_write(files["hand"], hand_figure(scenario, result))
    atomic_write(files["summary"], json.dumps(summary(result, verification, scenario), indent=2) + "\n")
    return files
