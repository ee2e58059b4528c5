"""`sgi-drake batch` (#16): manifests refused before any work, the dataset and its schema,
per-job seeds (a row is what `init` + `run` give for that seed), resume after a kill, job
timeouts and Ctrl-C (the Ray cluster against the local pool: tests/test_batch_ray.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import cli, interruptible, run_cli

ROOT = Path(__file__).resolve().parents[1]
SPHERE = ROOT / "diagrams" / "sphere.yaml"
# Cheap jobs: three-finger sphere grasps from one round of init without its own hold check
# (init.hold: false), 5 SGI iterations, no hold check of the final grasp unless asked.
MANIFEST = """objects: [{objects}]
fingers: [thumb, index, middle]
grasps_per_object: {count}
seed: {seed}
mode: corrected
validate: {{hold: {hold}, gravity_directions: {directions}}}
sgi: {{max_iterations: 5}}
init: {{attempts: 1, time_limit: 60, hold: false}}
"""
# Fields that depend on the machine or the run, not on the job.
RUN_FIELDS = ("time_init_s", "time_sgi_s", "time_hold_s", "time_total_s", "worker")


def _manifest(tmp_path, count=4, hold="false", directions=0, objects=None, name="m.yaml", seed=0) -> Path:
    path = tmp_path / name
    path.write_text(
        MANIFEST.format(
            objects=objects or str(SPHERE), count=count, hold=hold, directions=directions, seed=seed
        )
    )
    return path


def _rows(out: Path) -> dict:
    return {r["job_id"]: r for r in map(json.loads, (out / "grasps.jsonl").read_text().splitlines())}


def _job_fields(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in RUN_FIELDS}


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("objects: [nowhere.yaml]\n", "objects[0]: no such file 'nowhere.yaml'"),
        ("objects: []\n", "objects: expected a list"),
        ("objects: [{sphere}]\nmode: fast\n", "mode: must be one of corrected, paper"),
        ("objects: [{sphere}]\ngrasps_per_object: 0\n", "grasps_per_object: expected an integer"),
        ("objects: [{sphere}]\nhand: shadw\n", "hand: unknown hand 'shadw'"),
        ("objects: [{sphere}]\nfingers: [thumb, pinky]\n", "fingers: 'pinky' is not a finger"),
        (
            "objects: [{sphere}]\nvalidate: {{hold: true, gravity_directions: 7}}\n",
            "validate.gravity_directions",
        ),
        ("objects: [{sphere}]\nworkers: 3\n", "workers: unknown key"),
        ("objects: [{{folder: .}}]\n", "objects[0].folder: no mesh files"),
        ("objects: [{bad}]\n", "objects[0]:"),
    ],
)
def test_bad_manifests_are_refused_before_any_work(tmp_path, text, fragment):
    bad = tmp_path / "bad.yaml"
    bad.write_text("object: {shape: cube, mass: 0.2, friction: 0.8}\n")
    manifest = tmp_path / "m.yaml"
    manifest.write_text(text.format(sphere=SPHERE, bad=bad))
    proc = cli("batch", manifest, "--out", tmp_path / "out", "--quiet")
    assert proc.returncode == 2, proc.stderr
    assert fragment in proc.stderr and str(manifest) in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()


def test_a_batch_writes_a_dataset_whose_rows_are_what_init_and_run_give(tmp_path):
    import jsonschema
    import pyarrow.parquet as pq

    from sgi_drake.resources import schemas_dir

    # Two jobs on the sphere, two on a 40 cm ball that no pad grasp of this hand holds: both
    # kinds of row.
    ball = tmp_path / "ball.yaml"
    ball.write_text("object: {shape: sphere, radius: 0.2, mass: 0.2, friction: 0.8}\n")
    manifest = _manifest(tmp_path, count=2, seed=8, hold="true", objects=f"{SPHERE}, {ball}")
    out = tmp_path / "out"
    proc = run_cli("batch", manifest, "--out", out, "--workers", 2, "--quiet", timeout=900)
    assert proc.returncode == 0, proc.stderr
    assert "4/4 jobs have rows" in proc.stdout
    rows = _rows(out)
    assert sorted(rows) == sorted(f"{o}-seed{k}" for o in ("sphere", "ball") for k in (8, 9)), sorted(rows)
    schema = json.loads((schemas_dir() / "grasp_row.schema.json").read_text())
    for row in rows.values():
        jsonschema.validate(row, schema)
    table = pq.read_table(out / "grasps.parquet")
    assert table.schema.metadata[b"schema_version"] == b"1.0"
    assert {r["job_id"]: r for r in table.to_pylist()} == rows  # the same rows in both files
    ok = [r for r in rows.values() if r["status"] == "ok"]
    failed = [r for r in rows.values() if r["status"] == "failed"]
    assert (
        ok and failed and all(r["error"].startswith("RuntimeError: init: no feasible grasp") for r in failed)
    )
    for r in ok:  # per-job seeds: the row is `init` with that seed, then SGI on its scenario
        from sgi_drake.grasp_search import find_initial_grasp
        from sgi_drake.scenario import load_object_file

        spec, block, gravity = load_object_file(SPHERE)
        grasp, _ = find_initial_grasp(
            spec, block, r["seed"], gravity, attempts=1, time_limit=60, fingers=["thumb", "index", "middle"],
            hold=False,
        )
        assert r["initial_contact_points"] == pytest.approx(grasp.contact_points.ravel().tolist(), abs=1e-12)
        assert r["final_z"] < r["initial_z"] and r["iterations"] == 5
        assert r["held"] is not None and len(r["hold_held"]) == 1  # under the scenario's gravity
    summary = (out / "summary.md").read_text()
    assert f"| ok (init + SGI ran) | {len(ok)}/4" in summary and "jobs/s" in summary
    for plot in ("z_reduction.png", "force_vs_weight.png", "hold_per_object.png"):
        assert (out / plot).stat().st_size > 1000
    # The same folder again: refused without --resume; with it, nothing is left to run.
    again = run_cli("batch", manifest, "--out", out, "--quiet")
    assert again.returncode == 2 and "--resume" in again.stderr
    resumed = run_cli("batch", manifest, "--out", out, "--resume", "--quiet")
    assert resumed.returncode == 0 and "(0 ran now" in resumed.stdout, resumed.stdout
    # Another manifest into it: refused.
    other = _manifest(tmp_path, count=5, name="other.yaml")
    proc = run_cli("batch", other, "--out", out, "--resume", "--quiet")
    assert proc.returncode == 2 and "different manifest" in proc.stderr


def test_a_killed_batch_loses_only_the_jobs_in_flight_and_resume_completes_it(tmp_path):
    manifest = _manifest(tmp_path, count=6)
    out = tmp_path / "out"
    batch = subprocess.Popen(
        [sys.executable, "-m", "sgi_drake.cli", "batch", manifest, "--out", out, "--workers", "2", "--quiet"],
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    deadline = time.time() + 300
    while time.time() < deadline and len(list((out / "parts").glob("*.json"))) < 2:
        time.sleep(0.1)
    os.killpg(batch.pid, signal.SIGKILL)  # the driver and its workers, at once
    batch.wait()
    parts = list((out / "parts").glob("*.json"))
    assert 2 <= len(parts) < 6
    for part in parts:
        json.loads(part.read_text())  # every part is whole: written atomically
    proc = run_cli("batch", manifest, "--out", out, "--resume", "--quiet", timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert f"({6 - len(parts)} ran now" in proc.stdout, proc.stdout
    rows = _rows(out)
    assert len(rows) == 6
    assert not list(out.rglob(".*.json.*")) and not list(out.rglob(".grasps*"))  # no temporary files


def test_jobs_past_the_timeout_are_failed_rows_and_ctrl_c_stops_with_130(tmp_path):
    # One job per worker: each is its worker's first, which builds the search's models (seconds),
    # so it always outlasts the timeout (a later job can end sooner: a draw finding nothing).
    manifest = _manifest(tmp_path, count=2)
    out = tmp_path / "timeout"
    proc = run_cli(
        "batch", manifest, "--out", out, "--workers", 2, "--job-timeout", 0.5, "--quiet", timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    rows = _rows(out)
    assert len(rows) == 2 and all(
        r["status"] == "failed" and r["error"].startswith("timeout") for r in rows.values()
    )
    # Ctrl-C: exit 130, whole parts, and the rest for --resume. (30 jobs of ~0.5 s: the signal
    # must arrive before the last, even when this process wakes seconds late on a loaded machine.)
    out = tmp_path / "interrupted"
    batch = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sgi_drake.cli",
            "batch",
            _manifest(tmp_path, count=30, name="i.yaml"),
            "--out",
            out,
            "--workers",
            "1",
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=interruptible,
    )
    deadline = time.time() + 300
    while time.time() < deadline and not list((out / "parts").glob("*.json")):
        time.sleep(0.1)
    batch.send_signal(signal.SIGINT)
    time.sleep(0.05)
    batch.send_signal(signal.SIGINT)  # impatient: twice
    _, stderr = batch.communicate(timeout=120)
    assert batch.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    parts = {p.stem for p in (out / "parts").glob("*.json")}
    for part in (out / "parts").glob("*.json"):
        json.loads(part.read_text())
    assert set(_rows(out)) == parts and (out / "summary.md").is_file()  # the merge ran whole
    assert 1 <= len(parts) < 30  # stopped part-way


@pytest.mark.parametrize("name, jobs", [("minimal", 8), ("sphere_three_finger", 660)])
def test_the_committed_manifests_load(name, jobs):
    from sgi_drake.batch import load_manifest

    manifest = load_manifest(ROOT / "diagrams" / "batch" / f"{name}.yaml")
    assert len(manifest.jobs) == jobs and len({j.job_id for j in manifest.jobs}) == jobs


def test_diversity_is_the_mean_pairwise_contact_distance_and_the_joint_spread():
    """summary.md's diversity per object (#23), against a closed form: three grasps whose
    contacts sit 0, 3 mm along x and 4 mm along y from the first (pairwise 3, 4 and 5 mm), and
    one joint at 0, 0.1, 0.2 rad (standard deviation √(2/3)·0.1) beside one that never moves."""
    from sgi_drake.batch.dataset import diversity

    base = np.array([[0.01, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.03]])
    shifts = [np.zeros(3), np.array([3e-3, 0, 0]), np.array([0, 4e-3, 0])]
    rows = [{"final_contact_points": (base + d).ravel().tolist(), "final_q": [0.1 * k, 0.5]}
            for k, d in enumerate(shifts)]
    apart, spread = diversity(rows)
    assert apart == pytest.approx(4e-3, abs=1e-15)
    assert spread == pytest.approx(np.sqrt(2 / 3) * 0.1 / 2, abs=1e-15)
    assert diversity(rows[:1]) is None
