"""One batch job: plain data in (a ``Job`` as a dict), plain data out (a dataset row).

A job runs what a person would: ``init`` for its seed, SGI on the scenario it wrote, and the
hold check of the final grasp (under the scenario's gravity, or in 1–6 gravity directions).
pydrake objects never cross a process boundary; each worker keeps its models (the search's
plants and collision checkers, per hand, fingers and object) in ``_MODELS`` between jobs.
Whatever goes wrong inside a job becomes a ``failed`` row with the error, never an exception
out of ``run_job``; a job past its ``job_timeout`` fails with ``timeout``.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import threading
import time
import traceback
from pathlib import Path

import numpy as np

SCHEMA_VERSION = "1.0"
_MODELS: dict = {}  # this worker's search models, reused across its jobs


class JobTimeout(BaseException):
    """The job's time is up. (A BaseException, as KeyboardInterrupt: library code that
    catches Exception must not swallow it.)"""


# What a job imports, imported once when a worker starts: a timer that fires inside pydrake's
# C++ module initialisation would leave pydrake unusable in that process for good.
WARM_UP = ("pydrake.common.value", "pydrake.math", "pydrake.autodiffutils", "pydrake.solvers",
           "pydrake.geometry", "pydrake.multibody.tree", "pydrake.multibody.math", "pydrake.multibody.plant",
           "pydrake.multibody.parsing", "pydrake.multibody.inverse_kinematics", "pydrake.systems.framework",
           "pydrake.systems.analysis", "pydrake.systems.primitives", "sgi_drake.jit", "scipy.optimize",
           "scipy.spatial", "sgi_drake.evaluation", "sgi_drake.sensitivities", "sgi_drake.sgi",
           "sgi_drake.hold", "sgi_drake.grasp_search", "sgi_drake.collision", "sgi_drake.gfo_ipm",
           "sgi_drake.kkt_compiled", "sgi_drake.objects.mesh")


def warm_up() -> None:
    """Import everything a job needs (a worker does this before its first job)."""
    import importlib

    for name in WARM_UP:
        importlib.import_module(name)


_FIRED = []  # the alarm of the job running now went off (library code may have turned it into
# another exception, or swallowed it: the job is past its time all the same)


def _alarm(signum, frame):
    _FIRED.append(True)
    raise JobTimeout()


def _grasp(prefix: str, ev) -> dict:
    """The flat row fields of one grasp (``prefix`` initial or final), SI units, in O."""
    from ..evaluation import rpy_matrix, split_parameters

    _, p_OH, rpy = split_parameters(ev.p)
    X_OH = np.eye(4)
    X_OH[:3, :3], X_OH[:3, 3] = rpy_matrix(*rpy), p_OH
    return {
        f"{prefix}_p": ev.p.tolist(),
        f"{prefix}_q": ev.q.tolist(),
        f"{prefix}_X_OH": X_OH.ravel().tolist(),
        f"{prefix}_contact_points": ev.p_OC.ravel().tolist(),
        f"{prefix}_contact_normals": ev.R_OC[:, :, 2].ravel().tolist(),
        f"{prefix}_forces": ev.forces_world.ravel().tolist(),
        f"{prefix}_F": float(ev.F),
        f"{prefix}_inv_manipulability": float(ev.inv_manipulability),
        f"{prefix}_joint_limit_measure": float(ev.joint_limit_measure),
        f"{prefix}_z": float(ev.z),
        f"{prefix}_max_torque_ratio": float(ev.torque_ratio),
    }


def empty_row(job: dict) -> dict:
    """The row's identity fields (the rest filled by the job)."""
    return {
        "schema_version": SCHEMA_VERSION,
        "job_id": job["job_id"],
        "object": job["object_id"],
        "object_file": job["object_file"],
        "object_sha256": job["object_sha256"],
        "mass_properties": None,
        "hand": job["hand"] or "dlr_hit_ii",
        "fingers": list(job["fingers"]),
        "seed": job["seed"],
        "mode": job["mode"],
        "status": "failed",
        "error": "",
        "termination": None,
        "iterations": None,
        "init_attempt": None,
        "held": None,
        "hold_held": [],
        "hold_gravity": [],
        "hold_drift_m": [],
        "hold_rotation_deg": [],
        "time_init_s": 0.0,
        "time_sgi_s": 0.0,
        "time_hold_s": 0.0,
        "time_total_s": 0.0,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
    }


def run_job(job: dict) -> dict:
    """The row of ``job`` (a ``Job.to_dict()``); never raises for a failing job."""
    row = empty_row(job)
    t0 = time.perf_counter()
    timer = threading.current_thread() is threading.main_thread() and math.isfinite(job["job_timeout"])
    if timer:
        previous = signal.signal(signal.SIGALRM, _alarm)
        signal.setitimer(signal.ITIMER_REAL, job["job_timeout"])
    _FIRED.clear()
    try:
        _run(job, row)
        row["status"] = "ok"
    except JobTimeout:
        pass  # below
    except Exception as err:  # noqa: BLE001 (a job's failure is data: the batch goes on)
        row["error"] = f"{type(err).__name__}: {err}"
        row["traceback"] = traceback.format_exc(limit=6)[-2000:]
    finally:
        if timer:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
    if _FIRED:  # past its time, whatever the code it interrupted made of the alarm
        row.update(status="failed", error=f"timeout: the job ran past job_timeout = {job['job_timeout']:g} s")
        row.pop("traceback", None)
        _MODELS.clear()  # the interrupted job may have left them half-updated: the next job rebuilds
    row["time_total_s"] = time.perf_counter() - t0
    return row


def _run(job: dict, row: dict) -> None:
    import tempfile

    import yaml

    from ..grasp_search import NoGraspFound, find_initial_grasp
    from ..hands.description import hand_path
    from ..hold import GRAVITY_DIRECTIONS, VALIDATION_DURATION, InfeasibleDirection, hold_check_directions
    from ..objects.spec import ObjectSpec, build_object
    from ..scenario import _build, load_scenario
    from ..sgi import run_sgi
    from .manifest import digest

    if job.get("hand_sha256") and digest(hand_path(job["hand"] or "dlr_hit_ii")) != job["hand_sha256"]:
        raise RuntimeError(f"the hand description {job['hand'] or 'dlr_hit_ii'} changed since the batch was "
                           "made (its jobs.json): rerun it into a new folder")
    if digest(Path(job["object_file"])) != job["object_sha256"]:
        raise RuntimeError(f"{job['object_file']} changed since the batch was made (its jobs.json)")
    block = dict(job["object_block"])
    spec = _build(ObjectSpec, block, "object")
    t = time.perf_counter()
    row["mass_properties"] = build_object(spec).mass_properties
    try:
        grasp, data = find_initial_grasp(
            spec,
            block,
            job["seed"],
            list(job["gravity"]),
            attempts=job["attempts"],
            time_limit=job["time_limit"],
            name=job["job_id"].replace("/", "_"),
            hand=job["hand"] or None,
            fingers=list(job["fingers"]) or None,
            models=_MODELS,
            hold=job.get("init_hold", True),
            gravity_directions=(job["gravity_directions"] or 0) if job["hold"] else 0,  # as validated
        )
    except NoGraspFound as err:
        row["time_init_s"] = time.perf_counter() - t
        raise RuntimeError(f"init: {err}") from None
    row["time_init_s"] = time.perf_counter() - t
    row["init_attempt"] = grasp.attempt
    if job["max_iterations"] is not None:
        data["sgi"]["max_iterations"] = job["max_iterations"]
    with tempfile.TemporaryDirectory() as tmp:  # through the strict loader, as `run` reads it
        path = Path(tmp) / "scenario.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        scenario = load_scenario(path)
        scenario.object._base = str(Path(job["object_file"]).parent)
    t = time.perf_counter()
    result = run_sgi(scenario, job["mode"])
    row["time_sgi_s"] = time.perf_counter() - t
    row.update(termination=result.termination, iterations=result.iterations)
    row.update(_grasp("initial", result.initial))
    row.update(_grasp("final", result.final))
    if job["hold"]:
        t = time.perf_counter()
        g = float(np.linalg.norm(scenario.gravity))
        gravities = (
            [g * np.asarray(d, float) for d in GRAVITY_DIRECTIONS[: job["gravity_directions"]]]
            if job["gravity_directions"]
            else [np.asarray(scenario.gravity, float)]
        )
        # The field's gravity test, each direction with its own forces, one Diagram for all.
        reports = hold_check_directions(scenario, result.final, "final", gravities=gravities,
                                        duration=VALIDATION_DURATION, stop_when_decided=True)
        for gravity, report in zip(gravities, reports, strict=True):
            feasible = not isinstance(report, InfeasibleDirection)  # no forces at the contacts resist it
            row["hold_held"].append(bool(report.held))
            row["hold_gravity"].append(gravity.tolist())
            row["hold_drift_m"].append(float(report.translation_drift_m) if feasible else float("nan"))
            row["hold_rotation_deg"].append(float(report.rotation_drift_deg) if feasible else float("nan"))
        row["time_hold_s"] = time.perf_counter() - t
        row["held"] = all(row["hold_held"])
