"""`sgi-drake gfo`: answers, exit codes and bad input, through the real console script."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import run_cli

GOOD = {"mass": 0.2, "gravity": [0, 0, -9.81], "com": [0, 0, 0], "friction": 0.8,
        "contacts": [{"position": [0.03, 0, 0], "normal": [-1, 0, 0]},
                     {"position": [-0.015, 0.026, 0.01], "normal": [0.5, -0.866, 0]},
                     {"position": [-0.015, -0.026, -0.01], "normal": [0.5, 0.866, 0]}]}
INFEASIBLE = {**GOOD, "contacts": [{"position": [0.03, 0, 0], "normal": [-1, 0, 0]},
                                   {"position": [0.03, 0.01, 0], "normal": [-1, 0, 0]}]}


def run(*args, stdin: str | None = None):
    return run_cli(*args, stdin=stdin, timeout=120)


def test_one_grasp_from_file(tmp_path):
    path = tmp_path / "g.json"
    path.write_text(json.dumps(GOOD))
    out = run("gfo", str(path))
    assert out.returncode == 0, out.stderr
    answer = json.loads(out.stdout)
    assert answer["status"] == "optimal"
    assert set(answer) >= {"F", "forces_world", "forces_local", "lambda", "mu", "contacts",
                           "kkt_residual"}
    f = np.array(answer["forces_world"])
    # Equilibrium of forces in the world frame: Σ f_i = −m g.
    np.testing.assert_allclose(f.sum(axis=0), [0, 0, 0.2 * 9.81], atol=1e-12)
    assert answer["F"] == pytest.approx(np.linalg.norm(np.array(answer["forces_local"])[:, 2]))
    assert len(answer["lambda"]) == 6 and len(answer["mu"]) == 3


def test_stdin_and_infeasible_exit_code():
    out = run("gfo", "-", stdin=json.dumps(INFEASIBLE))
    assert out.returncode == 3
    answer = json.loads(out.stdout)
    assert answer["status"] == "infeasible" and answer["reason"]
    assert "\n" not in answer["reason"]


def test_jsonl_answers_valid_lines_and_names_bad_ones(tmp_path):
    path = tmp_path / "many.jsonl"
    bad = {**GOOD, "mass": -1}
    path.write_text("\n".join([json.dumps(GOOD), json.dumps(bad), "{oops", json.dumps(INFEASIBLE)]))
    out = run("gfo", str(path))
    assert out.returncode == 2
    answers = [json.loads(line) for line in out.stdout.splitlines()]
    assert [a["status"] for a in answers] == ["optimal", "infeasible"]
    errors = out.stderr.strip().splitlines()
    assert errors[0].startswith(f"{path}:2: field 'mass'")
    assert errors[1].startswith(f"{path}:3: malformed JSON")


def _with(**changes):
    grasp = json.loads(json.dumps(GOOD))
    for key, value in changes.items():
        target = grasp
        *parents, last = key.split("__")
        for p in parents:
            target = target[int(p)] if p.isdigit() else target[p]
        if value is KeyError:
            del target[last]
        else:
            target[last] = value
    return grasp


BAD_CASES = {
    "mass zero": (_with(mass=0), "field 'mass': must be > 0"),
    "mass string": (_with(mass="0.2"), "field 'mass': expected a number"),
    "mass bool": (_with(mass=True), "field 'mass': expected a number"),
    "friction negative": (_with(friction=-0.1), "field 'friction': must be > 0"),
    "missing gravity": (_with(gravity=KeyError), "field 'gravity': missing"),
    "extra field": (_with(colour="red"), "field 'colour': unknown field"),
    "short com": (_with(com=[0, 0]), "field 'com': expected a list of 3 numbers"),
    "zero normal": (_with(contacts__1__normal=[0, 0, 0]), "field 'contacts[1].normal': is the zero vector"),
    "missing position": (_with(contacts__0__position=KeyError), "field 'contacts[0].position': missing"),
    "one contact": (_with(contacts=[GOOD["contacts"][0]]), "field 'contacts': need at least 2"),
    "not an object": ([1, 2], "grasp: expected a JSON object"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_input_exits_2_naming_the_field(tmp_path, case):
    grasp, message = BAD_CASES[case]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(grasp))
    out = run("gfo", str(path))
    assert out.returncode == 2
    assert out.stdout == ""
    assert f"{path}:1: {message}" in out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize("text, message", [
    ('{"mass": NaN}', "field 'mass': nan is not a finite number"),
    ('{"mass": 0.2,\n "friction": }', ":2: malformed JSON"),
])
def test_non_finite_and_malformed_json(tmp_path, text, message):
    path = tmp_path / "bad.json"
    full = text if "NaN" not in text else json.dumps({**GOOD, "mass": float("nan")})
    path.write_text(full)
    out = run("gfo", str(path))
    assert out.returncode == 2 and message in out.stderr and out.stdout == ""


def test_unreadable_and_wrong_kind_of_file(tmp_path):
    out = run("gfo", str(tmp_path / "missing.json"))
    assert out.returncode == 2 and "cannot read" in out.stderr
    other = tmp_path / "grasp.txt"
    other.write_text("{}")
    out = run("gfo", str(other))
    assert out.returncode == 2 and "expected a .json or .jsonl file" in out.stderr


def test_help_is_fast_and_documents_exit_codes():
    out = run("--help")
    assert out.returncode == 0 and "exit codes" in out.stdout
    probe = subprocess.run(
        [sys.executable, "-c", "import sys, sgi_drake, sgi_drake.cli; "
         "print(any(m.startswith('pydrake') for m in sys.modules))"],
        capture_output=True, text=True, timeout=60)
    assert probe.stdout.strip() == "False"
