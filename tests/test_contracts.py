"""#12: every output validates against its shipped JSON Schema, bad input is exit 2 with one
clear line before any work, and a run's folder is never mixed or half-written."""

from __future__ import annotations

import csv
import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jsonschema
import pytest
from conftest import cli, interruptible, run_cli

from sgi_drake.resources import schemas_dir

ROOT = Path(__file__).resolve().parents[1]
CYLINDER = ROOT / "diagrams" / "cylinder.yaml"
GRASP = {"mass": 0.2, "gravity": [0, 0, -9.81], "com": [0, 0, 0], "friction": 0.8,
         "contacts": [{"position": [0.03, 0, 0], "normal": [-1, 0, 0]},
                      {"position": [-0.015, 0.026, 0.01], "normal": [0.5, -0.866, 0]},
                      {"position": [-0.015, -0.026, -0.01], "normal": [0.5, 0.866, 0]}]}


def schema(name: str) -> dict:
    document = json.loads((schemas_dir() / f"{name}.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(document)
    return document


def validate(instance, name: str) -> None:
    jsonschema.Draft202012Validator(schema(name)).validate(instance)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "cyl"
    proc = run_cli("run", CYLINDER, "--out", out, "--max-iterations", "3", "--quiet")
    assert proc.returncode == 0, proc.stderr
    return out


def test_summary_validates_and_has_the_sgi_issue_keys(short_run):
    summary = json.loads((short_run / "summary.json").read_text())
    validate(summary, "summary")
    assert summary["schema_version"] == "1.0"
    assert summary["min_joint_limit_margin"] == summary["min_joint_margin"]
    assert summary["scenario_file"].endswith("cylinder.yaml")
    props = summary["object"]["mass_properties"]  # the paper's cylinder: 200 g, Ø 6 cm × 15 cm
    m, r, h = 0.2, 0.03, 0.15
    assert props["source"] == "analytic" and props["com"] == [0, 0, 0] and props["mass"] == m
    assert props["inertia"] == pytest.approx([m * (3 * r * r + h * h) / 12] * 2 + [m * r * r / 2, 0, 0, 0],
                                             rel=1e-14, abs=0)
    for grasp in ("initial", "final"):
        g = summary[grasp]
        assert len(g["contact_points"]) == len(g["contact_normals"]) == 5
        assert all(abs(sum(c * c for c in n) - 1) < 1e-12 for n in g["contact_normals"])
        # Contacts on the cylinder's side: radius 3 cm from the axis.
        assert all(abs((p[0] ** 2 + p[1] ** 2) ** 0.5 - 0.03) < 1e-12 for p in g["contact_points"])
        assert g["X_OH"][3] == [0, 0, 0, 1] and len(g["joint_torques"]) == 15
    # The schema can fail: a renamed key does not validate.
    broken = dict(summary)
    broken["min_joint_limit_margins"] = broken.pop("min_joint_limit_margin")
    with pytest.raises(jsonschema.ValidationError):
        validate(broken, "summary")


def test_trace_rows_validate(short_run):
    with open(short_run / "trace.csv", newline="") as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 4
    for row in rows:
        values = {k: (int(v) if k == "iteration" else float(v)) for k, v in row.items()}
        validate(values, "trace")
    with pytest.raises(jsonschema.ValidationError):
        validate({**values, "bogus_column": 1.0}, "trace")


def test_gfo_answers_validate(tmp_path):
    infeasible = {**GRASP, "contacts": [{"position": [0.03, 0, 0], "normal": [-1, 0, 0]},
                                        {"position": [0.03, 0.01, 0], "normal": [-1, 0, 0]}]}
    path = tmp_path / "g.jsonl"
    path.write_text(json.dumps(GRASP) + "\n" + json.dumps(infeasible) + "\n")
    proc = run_cli("gfo", path)
    answers = [json.loads(line) for line in proc.stdout.splitlines()]
    assert [a["status"] for a in answers] == ["optimal", "infeasible"]
    for answer in answers:
        validate(answer, "gfo")


def test_sensitivity_json_validates():
    proc = run_cli("sensitivity", CYLINDER, "--json")
    assert proc.returncode == 0, proc.stderr
    validate(json.loads(proc.stdout), "sensitivity")


def test_hold_json_validates_one_report_and_gravity_directions(tmp_path):
    one = run_cli("hold", CYLINDER, "--grasp", "initial", "--duration", "0.2", "--json")
    assert one.returncode == 0, one.stderr
    report = json.loads(one.stdout)
    validate(report, "hold")
    assert report["time_step_s"] == 2.5e-4 and "creep_rate_m_per_s" in report
    assert report["mass_properties"]["source"] == "analytic" and report["mass_properties"]["mass"] == 0.2
    six = run_cli("hold", CYLINDER, "--grasp", "initial", "--duration", "0.1", "--gravity-directions", "6",
                  "--json", timeout=600)
    assert six.returncode == 0, six.stderr
    directions = json.loads(six.stdout)
    validate(directions, "hold")
    gravity = [d["gravity"] for d in directions["directions"]]
    assert gravity == [[9.81, 0, 0], [-9.81, 0, 0], [0, 9.81, 0], [0, -9.81, 0], [0, 0, 9.81], [0, 0, -9.81]]
    # Re-planned per direction: the commanded forces balance each gravity.
    for d in directions["directions"]:
        total = [sum(f[k] for f in d["gfo_forces"]) for k in range(3)]
        assert all(abs(total[k] + 0.2 * d["gravity"][k]) < 1e-9 for k in range(3))
    demo_style = {"schema_version": "1.0", "initial": {k: v for k, v in report.items()
                                                       if k not in ("schema_version", "scenario")},
                  "final": {k: v for k, v in report.items() if k not in ("schema_version", "scenario")}}
    validate(demo_style, "hold")


def test_hold_directions_without_holding_forces_are_not_held_not_exit_2():
    """#23: the committed three-finger sphere grasp has no forces that hold it against ±x, ±y
    or +z at μ/1.25: those directions are "not held" with the GFO's reason, in the JSON (its
    schema) and the table, and the check exits 0."""
    three = ROOT / "diagrams" / "sphere_three.yaml"
    proc = run_cli("hold", three, "--grasp", "initial", "--duration", "0.1", "--gravity-directions", "6",
                   "--json", timeout=600)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    validate(out, "hold")
    infeasible = [d for d in out["directions"] if d.get("feasible") is False]
    assert len(infeasible) == 5 and not out["held"]
    assert all("not force closure" in d["reason"] and d["held"] is False for d in infeasible)
    assert [d["gravity"] for d in out["directions"] if "history" in d] == [[0, 0, -9.81]]
    table = run_cli("hold", three, "--grasp", "initial", "--duration", "0.1", "--gravity-directions", "6",
                    timeout=600)
    assert table.returncode == 0 and table.stdout.count("not simulated") == 5, table.stdout


# --- bad input: exit 2, one line, no traceback, before any work -----------------------------
def _scenario(tmp_path, text: str | bytes, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


def _edited(**changes) -> str:
    import yaml

    data = yaml.safe_load(CYLINDER.read_text())
    for key, value in changes.items():
        target = data
        *parents, last = key.split("__")
        for p in parents:
            target = target[p]
        target[last] = value
    return yaml.safe_dump(data)


def _refused(proc, *fragments):
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-500:])
    assert "Traceback" not in proc.stderr
    line = proc.stderr.strip()
    assert "\n" not in line and len(line) < 400, line
    for fragment in fragments:
        assert fragment in line, line
    return line


BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join([f'*{chr(97 + i)}'] * 9)}]\n" for i in range(8))


@pytest.mark.parametrize("case, text, fragment", [
    ("undecodable bytes", b"name: cyl\xff\xfe\n", "not UTF-8"),
    ("binary garbage", bytes(range(256)) * 4, "not UTF-8"),
    ("alias bomb", BOMB, "aliases"),
    ("path in name", _edited(name="../../x"), "name: must be a plain name"),
    ("huge repr quoted", _edited(sgi__delta="x" * 100_000), "sgi.delta: expected a number"),
])
def test_bad_scenario_files(tmp_path, case, text, fragment):
    start = time.perf_counter()
    proc = cli("run", _scenario(tmp_path, text), "--out", tmp_path / "o")
    _refused(proc, fragment)
    assert time.perf_counter() - start < 30
    assert not (tmp_path / "o").exists()


def test_initial_q_outside_the_limits(tmp_path):
    import yaml

    data = yaml.safe_load(CYLINDER.read_text())
    data["initial_q"][4] = 5.0
    proc = cli("run", _scenario(tmp_path, yaml.safe_dump(data)), "--out", tmp_path / "o")
    _refused(proc, "initial_q[4]", "outside the joint's limits")


@pytest.mark.parametrize("command", ["run", "sensitivity", "hold", "simulate"])
def test_an_unreachable_initial_grasp_is_bad_input(tmp_path, command):
    """The wrist 0.8 m away: every command names the finger and the distance, exit 2 (#26)."""
    import yaml

    data = yaml.safe_load(CYLINDER.read_text())
    data["wrist_xyz"][0] += 0.8
    proc = cli(command, _scenario(tmp_path, yaml.safe_dump(data)))
    _refused(proc, "thumb: fingertip cannot reach its contact point (remaining distance 7")


def test_initial_grasp_breaking_the_margins(tmp_path):
    proc = cli("run", _scenario(tmp_path, _edited(sgi__joint_margin=0.3)), "--out", tmp_path / "o")
    _refused(proc, "joint_margin")
    proc = cli("run", _scenario(tmp_path, _edited(sgi__collision_margin=0.004)), "--out", tmp_path / "o")
    _refused(proc, "collision_margin")
    assert not (tmp_path / "o").exists()


def test_output_paths_are_checked_before_the_run(tmp_path):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    _refused(cli("run", CYLINDER, "--out", ""), "--out: an empty path")
    _refused(cli("run", CYLINDER, "--out", a_file), "is a file")
    _refused(cli("run", CYLINDER, "--out", a_file / "sub"), "cannot write there")
    _refused(cli("run", CYLINDER, "--out", "/proc/sgi-drake-test"), "cannot write there")
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    _refused(cli("run", CYLINDER, "--out", foreign), "not a run's")
    assert (foreign / "notes.txt").read_text() == "keep me"
    _refused(cli("hold", CYLINDER, "--html", tmp_path), "is a directory")
    _refused(cli("hold", CYLINDER, "--html", a_file / "x.html"), "cannot write there")


@pytest.mark.parametrize("option, value, fragment", [
    ("--friction", "1e308", "--friction: at most 10"),
    ("--mass", "1e308", "--mass: at most 1000 kg"),
    ("--friction-margin", "1e308", "--friction-margin: at most 100"),
    ("--time-step", "1", "--time-step: at most"),
    ("--time-step", "0", "--time-step: must be a finite number > 0"),
    ("--gravity-directions", "7", "--gravity-directions: expected 1 to 6"),
])
def test_hold_values_out_of_range(option, value, fragment):
    _refused(cli("hold", CYLINDER, option, value), fragment)


def test_sensitivity_messages_and_negative_p(tmp_path):
    proc = cli("sensitivity", _scenario(tmp_path, _edited(wrist_xyz=[1.0, 1.0, 1.0])))
    line = _refused(proc, "its initial grasp is not valid")
    assert "--p" not in line
    p = [-0.54, 0.0149, 1.33, 0.0448, 1.776, 0.0242, 1.818, -0.0117, 1.592, -0.0407,
         0.1731, 0.0917, -0.0642, 1.0874, 0.2704, -1.5962]
    text = ",".join(map(str, p))
    ok = cli("sensitivity", CYLINDER, "--p", text, "--json")
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["p"][0] == -0.54
    nan = cli("sensitivity", CYLINDER, "--p", text.replace("-0.54", "nan", 1))
    _refused(nan, "--p: value 1 (nan) is not a finite number")


# --- nothing lost, nothing mixed -----------------------------------------------------------
def _old_run(out: Path) -> dict:
    out.mkdir(parents=True)
    files = {"summary.json": '{"old": true}\n', "trace.csv": "old\n"}
    for name, text in files.items():
        (out / name).write_text(text)
    return files


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
@pytest.mark.parametrize("delay", [0.03, 0.05, 0.3, 0.45, 0.6, 1.5, 2.5])
def test_a_signal_at_any_moment_leaves_the_old_or_the_new_run_whole(tmp_path, delay, signum):
    """Including during pydrake's imports (where an interrupt used to come out as
    "ImportError: initialization failed") and just before or after publishing."""
    out = tmp_path / "cyl"
    old = _old_run(out)
    proc = subprocess.Popen([sys.executable, "-m", "sgi_drake.cli", "run", str(CYLINDER), "--out", str(out),
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=interruptible)
    time.sleep(delay)
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=120)
    assert "ImportError" not in stderr, stderr
    if "Fatal Python error: init_import_site" in stderr:
        # CPython's own start-up (site's .pth files), before any of our code ran: the
        # interpreter exits 1 with its own message and nothing of ours has touched the folder.
        assert proc.returncode == 1 and stderr.rstrip().endswith("KeyboardInterrupt"), stderr
    elif proc.returncode == -signum:  # the default exit, before main() installed its handler
        assert "Traceback" not in stderr or stderr.rstrip().endswith("KeyboardInterrupt"), stderr
    else:
        assert proc.returncode in (0, 130), (proc.returncode, stderr)
        assert "Traceback" not in stderr, stderr
    names = sorted(p.name for p in out.iterdir())
    if names == ["costs.png", "hand.png", "summary.json", "trace.csv"]:
        # The new run, whole (it was published before the signal arrived, or finished).
        assert "schema_version" in json.loads((out / "summary.json").read_text())
    else:  # interrupted before publishing: the old run, untouched
        assert proc.returncode != 0
        assert {n: (out / n).read_text() for n in names} == old
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".cyl.") and p.name != ".cyl.lock"]
    assert leftovers == []


def test_an_interrupt_that_c_code_turned_into_another_error_exits_130(monkeypatch, capsys):
    """A SIGTERM while numba loaded a cached kernel came out as "SystemError: CPUDispatcher(…)
    returned a result with an exception set", a traceback and exit 1 (a clean CI run, the
    signal at 2.5 s): an error whose causes or contexts hold a KeyboardInterrupt is the
    interrupt, exit 130, and any other error is not."""
    from sgi_drake import cli

    def load(command):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise SystemError("CPUDispatcher(<function _forward>) returned a result with an exception set")  # noqa: B904 (as numba: the interrupt its context)

    monkeypatch.setattr(cli, "_load_heavy_modules", load)
    assert cli.main(["run", "x.yaml"]) == 130
    assert capsys.readouterr().err.strip() == "sgi-drake: interrupted"
    monkeypatch.setattr(cli, "_load_heavy_modules", lambda command: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        cli.main(["run", "x.yaml"])


def test_a_signal_inside_a_callback_from_c_is_delivered_once_it_has_returned():
    """A SIGTERM 1.5 s into `run` arrived inside llvmlite's object-cache callback (numba loading
    a kernel): raised there, the KeyboardInterrupt was "ignored" by ctypes and the interpreter
    crashed (exit −11, a clean CI run). The handler, called from a frame of llvmlite's code,
    raises nothing and sends the signal again; delivered outside, the real signal raises."""
    from sgi_drake.cli.common import _on_sigterm

    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        callback = compile("_on_sigterm(signal.SIGTERM, sys._getframe())", "/site-packages/llvmlite/binding/"
                           "executionengine.py", "exec")
        exec(callback, {"_on_sigterm": _on_sigterm, "signal": signal, "sys": sys})  # returns: deferred
        with pytest.raises(KeyboardInterrupt):
            time.sleep(2.0)  # the signal comes back within ~5 ms, here
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_a_second_run_into_a_busy_folder_is_refused(tmp_path):
    out = tmp_path / "cyl"
    old = _old_run(out)
    with open(tmp_path / ".cyl.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a run in progress holds it
        proc = run_cli("run", CYLINDER, "--out", out, "--quiet")
    assert proc.returncode == 5 and "another run is writing" in proc.stderr
    assert {p.name: p.read_text() for p in out.iterdir()} == old
    done = run_cli("run", CYLINDER, "--out", out, "--quiet", "--max-iterations", "2")
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == ["costs.png", "hand.png", "summary.json", "trace.csv"]


def test_two_concurrent_runs_never_mix(tmp_path):
    out = tmp_path / "cyl"
    command = [sys.executable, "-m", "sgi_drake.cli", "run", str(CYLINDER), "--out", str(out), "--quiet"]
    procs = [subprocess.Popen([*command, "--max-iterations", str(n)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for n in (5, 7)]
    codes = [p.wait(timeout=300) for p in procs]
    assert sorted(codes) in ([0, 0], [0, 5]), codes
    summary = json.loads((out / "summary.json").read_text())
    with open(out / "trace.csv") as stream:
        rows = sum(1 for _ in stream) - 1
    assert rows == summary["iterations"] + 1  # trace and summary from the same run
    assert not os.path.exists(out / "hold.json")
