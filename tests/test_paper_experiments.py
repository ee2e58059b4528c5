"""#13: the paper's two experiments (Figs. 3-6) on the rounded-link hand: initial grasps with
room to move, a sphere that converges, paper mode that runs as long as the paper's."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from sgi_drake.scenario import load_scenario
from sgi_drake.sgi import Sgi, object_pose_in_hand

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name in ("cylinder", "sphere"):
        scenario = load_scenario(DIAGRAMS / f"{name}.yaml")
        for mode in ("corrected", "paper"):
            out[name, mode] = Sgi(scenario, mode).run()
    return out


@pytest.mark.parametrize("name", ["cylinder", "sphere"])
def test_initial_grasps_have_room(name):
    scenario = load_scenario(DIAGRAMS / f"{name}.yaml")
    sgi = Sgi(scenario)
    first = sgi.start()
    report = sgi.checker.check(first.q, object_pose_in_hand(first.p))
    assert report.min_distance >= 1e-3 and report.tip_penetration <= 1e-6  # SceneGraph, every pair
    assert first.min_joint_margin >= 0.1
    assert scenario.sgi.collision_margin > 0


def _monotone_within(values, noise):
    """Every value within ``noise`` of the lowest one so far."""
    values = np.asarray(values)
    return bool(np.all(values - np.minimum.accumulate(values) <= noise))


def test_sphere_corrected_converges_with_clearance(runs):
    r = runs["sphere", "corrected"]
    assert r.termination == "converged"
    assert r.min_collision_distance > 0
    first, last = r.records[0], r.records[-1]
    assert last.F < first.F and last.inv_manipulability < 0.8 * first.inv_manipulability
    assert last.joint_limit_measure < first.joint_limit_measure
    assert _monotone_within([x.F for x in r.records], 1e-3)


def test_cylinder_corrected_converges_and_improves(runs):
    r = runs["cylinder", "corrected"]
    assert r.termination == "converged" and r.final.z <= 2.060  # no worse than the old hand's run
    assert r.min_collision_distance >= r.records[0].min_collision_distance - 2e-3 > 0


def test_paper_mode_on_the_cylinder_runs_as_long_as_the_papers(runs):
    r = runs["cylinder", "paper"]
    assert r.iterations >= 100
    assert r.termination == "converged" and "stalled" in r.detail
    assert r.min_joint_margin >= 0.0  # never beyond a limit
    F = [x.F for x in r.records]
    inv_M = np.array([x.inv_manipulability for x in r.records])
    # F rises by ≤ 3 % over the first ~10 steps, while 1/M halves (every parameter moves by
    # its ε, whatever its share of ∂z/∂p), then falls steadily.
    assert F[-1] < 0.7 * F[0] and max(F) < 1.05 * F[0] and _monotone_within(F[10:], 0.02)
    assert inv_M[10] < 0.6 * inv_M[0] and inv_M[-1] < 0.35 * inv_M[0]  # falls fast …
    assert abs(inv_M[-1] - inv_M[len(inv_M) // 2]) < 0.15 * inv_M[0]  # … then stays low
    assert r.records[-1].joint_limit_measure < r.records[0].joint_limit_measure
    # The first-order drift is reported: the propagated z is below the true one.
    assert r.records[-1].z < r.records[-1].z_true and r.max_equilibrium_residual > 0


def test_paper_mode_on_the_sphere_ends_at_its_collision_margin_not_a_joint_limit(runs):
    r = runs["sphere", "paper"]
    assert r.termination == "collision" and r.min_joint_margin > 0.05
    assert r.records[-1].z_true < r.records[0].z_true


def test_figures_and_trace_of_a_paper_run(tmp_path):
    out = tmp_path / "cyl-paper"
    proc = run_cli("run", DIAGRAMS / "cylinder.yaml", "--mode", "paper", "--out", out, "--quiet")
    assert proc.returncode == 0, proc.stderr
    for figure in ("costs.png", "hand.png"):
        assert (out / figure).read_bytes()[:4] == b"\x89PNG"
    with open(out / "trace.csv", newline="") as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) >= 101
    F = [float(row["F"]) for row in rows]
    assert _monotone_within(F[10:], 0.02) and F[-1] < 0.7 * F[0]
    assert min(float(row["min_joint_margin"]) for row in rows) >= 0.0
