"""The SGI LeafSystem in a simulated Diagram, the Meshcat recording, and a real browser."""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_browser_shows_a_scene, run_cli

from sgi_drake.scenario import load_scenario

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"


@pytest.fixture(scope="module")
def cylinder():
    return load_scenario(DIAGRAMS / "cylinder.yaml")


def test_fingertips_and_wrist_follow_sgi_within_1mm(cylinder):
    from sgi_drake.systems import simulate

    report = simulate(cylinder, max_iterations=8)
    assert report.iterations == 8 and report.termination == "max_iterations"
    # The monitor stopped the simulation at the update that ended SGI.
    assert report.sim_time == pytest.approx(8 * 0.05, abs=1e-3)
    settled = report.fingertip_errors[1:]  # from the second update on
    assert len(settled) >= 6
    assert max(settled) < 1e-3 and max(report.wrist_errors[1:]) < 1e-3


def test_ports_are_as_documented_and_the_diagram_builds_twice(cylinder):
    from pydrake.math import RigidTransform
    from pydrake.systems.framework import PortDataType

    from sgi_drake.systems import SgiStatus, build_sgi_diagram

    for _ in range(2):
        diagram, sgi_hand, _ = build_sgi_diagram(cylinder, max_iterations=2)
        controller = sgi_hand.controller
        sizes = {"wrist_positions": 6, "finger_positions": 15, "finger_torques": 15, "contact_forces": 15}
        for name, size in sizes.items():
            port = controller.GetOutputPort(name)
            assert port.get_data_type() == PortDataType.kVectorValued and port.size() == size
        context = diagram.CreateDefaultContext()
        sub = controller.GetMyContextFromRoot(context)
        X_WH = controller.GetOutputPort("wrist_pose").Eval(sub)
        assert isinstance(X_WH, RigidTransform)
        np.testing.assert_allclose(X_WH.translation(), cylinder.wrist_xyz, atol=1e-12)
        status = controller.GetOutputPort("status").Eval(sub)
        assert isinstance(status, SgiStatus) and status.iteration == 0 and status.termination == ""
        forces = controller.GetOutputPort("contact_forces").Eval(sub).reshape(5, 3)
        # The GFO forces balance gravity: Σ f = −m g.
        np.testing.assert_allclose(forces.sum(axis=0), [0, 0, 0.2 * 9.81], atol=1e-9)
        assert controller.GetInputPort("hand_state").size() == 40


def _html(tmp_path, scenario):
    from pydrake.geometry import StartMeshcat

    from sgi_drake.systems import simulate

    path = tmp_path / "recording.html"
    report = simulate(scenario, max_iterations=4, meshcat=StartMeshcat(), html_path=path)
    assert report.html_bytes == path.stat().st_size
    return path


def test_recording_is_self_contained(tmp_path, cylinder):
    html = _html(tmp_path, cylinder).read_text()
    assert not re.search(r"<script[^>]+src=", html), "external script"
    assert not re.search(r"<link[^>]+stylesheet", html), "external style sheet"
    assert "sgi/paths/thumb" in html or "paths" in html


def test_headless_chromium_shows_the_scene_offline(tmp_path, cylinder):
    shot = assert_browser_shows_a_scene(_html(tmp_path, cylinder), tmp_path)
    shutil.copy(shot, Path(os.environ.get("SGI_SCREENSHOT", tmp_path / "kept.png")))


def test_diagram_command_writes_graphviz(tmp_path):

    out = tmp_path / "picture"
    proc = run_cli("diagram", DIAGRAMS / "cylinder.yaml", "--out", out, timeout=120)
    assert proc.returncode == 0, proc.stderr
    written = out.with_suffix(".svg") if shutil.which("dot") else out.with_suffix(".dot")
    text = written.read_text()
    assert "sgi" in text and "plant" in text


def test_simulate_rejects_bad_options():

    cases = ((["--time-cap", "0"], "--time-cap"), (["--max-iterations", "0"], "--max-iterations"))
    for args, message in cases:
        proc = run_cli("simulate", DIAGRAMS / "cylinder.yaml", *args, timeout=120)
        assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


def test_the_sgi_state_lives_in_the_context(cylinder):
    from pydrake.systems.analysis import Simulator

    from sgi_drake.systems import build_sgi_diagram, set_initial_state

    diagram, sgi_hand, _ = build_sgi_diagram(cylinder, max_iterations=10)
    controller = sgi_hand.controller
    status = controller.get_status_output_port()
    first = Simulator(diagram)
    set_initial_state(sgi_hand, first.get_mutable_context())
    first.AdvanceTo(0.151)
    advanced = status.Eval(controller.GetMyContextFromRoot(first.get_context()))
    assert advanced.iteration == 3 and advanced.z < cylinder.problem().evaluate(cylinder.initial_parameters).z
    # A second simulation of the same Diagram starts from the initial grasp again.
    second = Simulator(diagram)
    set_initial_state(sgi_hand, second.get_mutable_context())
    assert status.Eval(controller.GetMyContextFromRoot(second.get_context())).iteration == 0
    second.AdvanceTo(0.151)
    again = status.Eval(controller.GetMyContextFromRoot(second.get_context()))
    assert again.iteration == 3 and again.z == pytest.approx(advanced.z, rel=1e-12)
