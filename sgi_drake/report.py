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

from . import figures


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


def cost_data(result, weights) -> dict:
    """``figures.cost_plot``'s data of an SGI run: its weighted cost components per record."""
    records = result.records
    paper = result.mode == "paper"  # the state is propagated, never re-solved: show both
    return {"iteration": [r.iteration for r in records],
            "force": [weights.w1 * r.F for r in records],
            "manipulability": [weights.w2 * r.inv_manipulability for r in records],
            "joint_limits": [weights.w3 * r.joint_limit_measure for r in records],
            "z": [r.z for r in records], "z_true": [r.z_true for r in records] if paper else None,
            "scenario": result.scenario, "mode": result.mode, "termination": result.termination,
            "detail": result.detail, "iterations": result.iterations}


def cost_figure(result, weights) -> bytes:
    """The paper's Fig. 4/6 as PNG bytes (``cost_plot``)."""
    return figures.png(cost_plot(result, weights))


def cost_plot(result, weights):
    """The paper's Fig. 4/6: the weighted cost components against iteration (a Figure); in
    paper mode the true z beside the propagated one; a 0-iteration run says so."""
    return figures.cost_plot(cost_data(result, weights))


def hand_data(scenario, result) -> dict:
    """``figures.hand_plot``'s data of an SGI run, in the object frame O: the initial (green)
    and final (blue) hand as the model's collision geometry (the shapes the clearance is
    measured on: every grid's rows and columns) and finger chains, the contact paths."""
    from .evaluation import rpy_matrix, split_parameters

    problem = scenario.problem()
    kin = problem.kinematics
    checker = problem.collision_checker()  # SGI's: the run built it already
    hands, drawn = [], []
    for ev, color in ((result.initial, "tab:green"), (result.final, "tab:blue")):
        _, p_OH, rpy = split_parameters(ev.p)
        R_OH = rpy_matrix(*rpy)
        lines = []
        for grid in checker.hand_surfaces(ev.q):
            grid_O = np.einsum("ij,jnm->nmi", R_OH, grid) + p_OH  # (n, m, 3)
            lines.extend(grid_O)
            lines.extend(grid_O.transpose(1, 0, 2))
            drawn.append(grid_O.reshape(-1, 3))
        hands.append((color, lines, [chain @ R_OH.T + p_OH for chain in kin.finger_chains(ev.q)]))
    paths = np.array([r.contact_points for r in result.records])
    return {"object": scenario.object_model().drawing_mesh(), "hands": hands, "paths": paths,
            "points": np.vstack(drawn + [paths.reshape(-1, 3), np.zeros((1, 3))]),
            "title": f"{result.scenario}: initial (green), final (blue), contact paths (red)"}


def hand_figure(scenario, result) -> bytes:
    """The paper's Fig. 3/5 as PNG bytes: initial (green) and final (blue) hand, contact
    paths (red), drawn in the object frame from the model's collision geometry and kinematics."""
    return figures.png(figures.hand_plot(hand_data(scenario, result)))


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
    # (Drawn by the command's figure helper when it started one: see ``figures``.)
    costs, hand = figures.draw([("costs", cost_data(result, scenario.weights)),
                                ("hand", hand_data(scenario, result))])
    atomic_write(files["costs"], costs)
    atomic_write(files["hand"], hand)
    atomic_write(files["summary"], json.dumps(summary(result, verification, scenario), indent=2) + "\n")
    return files
