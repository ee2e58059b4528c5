"""`sgi-drake gfo`: answers, exit codes and bad input, through the real console script."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import cli, run_cli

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
    out = cli("gfo", str(path))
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
    out = cli("gfo", str(path))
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


def _line(**changes) -> str:
    return json.dumps(_with(**changes))


def test_jsonl_bad_lines_never_stop_the_batch(tmp_path):
    """Huge integers, deep nesting and overflowing values are input errors naming FILE:LINE;
    every valid line is answered, with its line number; lines count "\\n" only."""
    good = json.dumps(GOOD)
    lines = [
        good,                                                     # 1
        good.replace('"mass": 0.2', '"mass": ' + "9" * 400),      # 2: 400-digit integer
        good.replace('"mass": 0.2', '"mass": ' + "9" * 5000),     # 3: 5000-digit integer
        "[" * 100_000 + "]" * 100_000,                            # 4: 100 000-deep nesting
        _line(mass=1e308),                                        # 5: m g overflows
        _line(contacts__0__normal=[1e308, 1e308, 0]),             # 6: |n| overflows
        _line(contacts__0__position=[1e308, 0, 0]),               # 7: torques overflow
        good,                                                     # 8
        _line(mass="a\x0cb\x0bc\x85d\u2028e"),                    # 9: separators inside a line
        _line(mass=1e-30),                                        # 10: tiny but fine
        "",                                                       # 11: blank, skipped
        _line(mass=1e12),                                         # 12: huge but fine
    ]
    path = tmp_path / "batch.jsonl"
    path.write_text("\n".join(lines), encoding="utf-8")
    out = run("gfo", str(path))
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    answers = [json.loads(line) for line in out.stdout.splitlines()]
    assert [a["line"] for a in answers] == [1, 8, 10, 12]
    assert all(a["status"] == "optimal" for a in answers)
    F0 = answers[0]["F"]
    assert answers[2]["F"] == pytest.approx(F0 * 1e-30 / 0.2, rel=1e-9)
    assert answers[3]["F"] == pytest.approx(F0 * 1e12 / 0.2, rel=1e-9)
    errors = dict(line.split(": ", 1) for line in out.stderr.strip().splitlines())
    assert sorted(errors) == sorted(f"{path}:{n}" for n in (2, 3, 4, 5, 6, 7, 9))
    assert errors[f"{path}:2"].startswith("field 'mass'")
    assert errors[f"{path}:3"].startswith("field 'mass'")
    assert "nested too deeply" in errors[f"{path}:4"]
    assert errors[f"{path}:5"].startswith("field 'mass'") and "overflows" in errors[f"{path}:5"]
    assert errors[f"{path}:6"].startswith("field 'contacts[0].normal'")
    assert errors[f"{path}:7"].startswith("field 'contacts[0].position'")
    assert errors[f"{path}:9"].startswith("field 'mass': expected a number")


def test_batch_builds_one_program_per_contact_count_and_friction(tmp_path, monkeypatch, capsys):
    import sgi_drake.gfo as gfo
    from sgi_drake.cli import main

    built = []
    real_init = gfo.GfoSolver.__init__

    def counting_init(self, num_contacts, friction, solver=None):
        built.append((num_contacts, float(np.ravel(friction)[0])))
        real_init(self, num_contacts, friction, solver)

    monkeypatch.setattr(gfo.GfoSolver, "__init__", counting_init)
    four = {**GOOD, "contacts": GOOD["contacts"] + [{"position": [0, 0, 0.03], "normal": [0, 0, -1]}]}
    grasps = [GOOD] * 5 + [four] * 3 + [{**GOOD, "friction": 0.5}] * 2 + [GOOD]
    path = tmp_path / "b.jsonl"
    path.write_text("\n".join(json.dumps(g) for g in grasps) + "\n")
    assert main(["gfo", str(path)]) == 0
    assert sorted(built) == [(3, 0.5), (3, 0.8), (4, 0.8)]
    assert len(capsys.readouterr().out.splitlines()) == len(grasps)
