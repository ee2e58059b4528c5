"""`sgi-drake init` (#21): time per accepted grasp and the fraction of rounds that find one,
per object and hand, in-process (models built once) and through the CLI.

    python benchmarks/bench_init.py [--grasps 3] [--attempts 8] [--rows "NAME;…"] [--no-cli] [--update]

``--rows`` re-measures those rows and keeps the others as the committed run measured them
(marked, with that run's yardstick).

Each row searches ``--grasps`` grasps (``find_initial_grasps(count=…)``, seed 0) and reports
the median and p90 wall time per accepted grasp (the search and its static checks; the hold
check, which `init` runs last on every candidate that passes them, separately), the fraction
of rounds (attempts) that found a grasp, and one CLI run (`sgi-drake init … --seed 0`, one
grasp, start-up included). Every time is also given as a ratio to a cvxpy GFO re-solve timed in
the same run (the project's yardstick: these machines differ several-fold in speed).
Writes results/bench/init.{json,md}; ``--update`` also rewrites benchmarks/init.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "robosuite"
# (row, object file, hand, fingers)
ROWS = [
    ("sphere, 3 fingers", ROOT / "diagrams" / "sphere.yaml", None, "thumb,index,middle"),
    ("sphere (paper)", ROOT / "diagrams" / "sphere.yaml", None, None),
    ("cylinder (paper)", ROOT / "diagrams" / "cylinder.yaml", None, None),
    ("ellipsoid", ROOT / "diagrams" / "objects" / "ellipsoid.yaml", None, None),
    ("rounded box", ROOT / "diagrams" / "objects" / "rounded_box.yaml", None, None),
    ("bottle (mesh)", ROOT / "diagrams" / "objects" / "bottle.yaml", None, None),
    ("rock (mesh)", ROOT / "diagrams" / "objects" / "rock.yaml", None, None),
    ("robosuite lemon", DATA / "lemon.yaml", None, None),
    ("robosuite bread", DATA / "bread.yaml", None, None),
    ("robosuite milk", DATA / "milk.yaml", None, None),
    ("robosuite cereal", DATA / "cereal.yaml", None, None),
    ("Shadow, cylinder", ROOT / "diagrams" / "cylinder.yaml", "shadow", None),
    ("Shadow, bottle", ROOT / "diagrams" / "objects" / "bottle.yaml", "shadow", None),
]


def yardstick(repeats: int = 200) -> float:
    """Median seconds of a cvxpy + Clarabel DPP re-solve of the paper cylinder's GFO."""
    sys.path.insert(0, str(ROOT / "tests"))
    from conftest import cvxpy_gfo

    from sgi_drake.evaluation import evaluate
    from sgi_drake.scenario import load_scenario

    s = load_scenario(ROOT / "diagrams" / "cylinder.yaml")
    ev = evaluate(s)
    w, mu = s.problem().w_ext, np.full(5, s.object.friction)
    cvxpy_gfo(ev.G, w, mu)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        cvxpy_gfo(ev.G, w, mu)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def in_process(path: Path, hand, fingers, grasps: int, attempts: int) -> dict:
    import sgi_drake.grasp_search as gs
    from sgi_drake.scenario import load_object_file

    spec, block, gravity = load_object_file(path)
    names = fingers.split(",") if fingers else None
    t0 = time.perf_counter()
    models: dict = {}
    gs.find_initial_grasps(spec, block, 0, gravity, count=1, attempts=1, hand=hand, fingers=names,
                           models=models)  # builds the models (and compiles) outside the timing
    build = time.perf_counter() - t0
    hold_times: list[float] = []
    real_verify = gs.verify

    def timed_verify(scenario, hold=True, checker=None, kinematics=None):  # the hold check's share
        from sgi_drake import hold as hold_module

        real_hold = hold_module.hold_check

        def timed_hold(*args, **kwargs):
            t = time.perf_counter()
            try:
                return real_hold(*args, **kwargs)
            finally:
                hold_times.append(time.perf_counter() - t)

        hold_module.hold_check = timed_hold
        try:
            return real_verify(scenario, hold=hold, checker=checker, kinematics=kinematics)
        finally:
            hold_module.hold_check = real_hold

    gs.verify = timed_verify
    accepted, searched, rounds = [], [], 0
    try:
        last, last_hold = time.perf_counter(), 0.0

        def progress(line: str) -> None:
            nonlocal last, last_hold, rounds
            rounds += 1
            if ": grasp " in line:
                now, held = time.perf_counter(), float(np.sum(hold_times))
                accepted.append(now - last)
                searched.append(now - last - (held - last_hold))  # without the hold checks
                last, last_hold = now, held

        found, tally = gs.find_initial_grasps(spec, block, 0, gravity, count=grasps, attempts=attempts,
                                              time_limit=3600, hand=hand, fingers=names, models=models,
                                              progress=progress)
    finally:
        gs.verify = real_verify
    per = np.array(accepted) if accepted else np.array([np.nan])
    search = np.array(searched) if searched else np.array([np.nan])
    return {"build_s": build, "grasps": len(found), "rounds": rounds,
            "accepted_fraction": len(found) / max(rounds, 1), "median_s": float(np.median(per)),
            "p90_s": float(np.percentile(per, 90)), "search_median_s": float(np.median(search)),
            "search_p90_s": float(np.percentile(search, 90)), "hold_checks": len(hold_times),
            "hold_s_total": float(np.sum(hold_times)),
            "hold_s_median": float(np.median(hold_times or [np.nan])),
            "reasons": tally}


def cli(path: Path, hand, fingers, attempts: int) -> dict:
    with tempfile.TemporaryDirectory() as folder:
        command = [sys.executable, "-m", "sgi_drake.cli", "init", str(path), "--out", f"{folder}/s.yaml",
                   "--seed", "0", "--attempts", str(attempts), "--quiet"]
        command += (["--hand", hand] if hand else []) + (["--fingers", fingers] if fingers else [])
        t0 = time.perf_counter()
        proc = subprocess.run(command, capture_output=True, text=True)
        return {"wall_s": time.perf_counter() - t0, "exit": proc.returncode}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grasps", type=int, default=3)
    parser.add_argument("--attempts", type=int, default=8)
    parser.add_argument("--rows", default=None, help="row names separated by ; (default all)")
    parser.add_argument("--no-cli", action="store_true")
    parser.add_argument("--update", action="store_true")
    args = parser.parse_args()
    chosen = None if args.rows is None else args.rows.split(";")
    unit = yardstick()
    results = {"yardstick_cvxpy_gfo_s": unit, "grasps_asked": args.grasps, "attempts": args.attempts,
               "complete": False, "rows": {}}
    earlier = _earlier_rows() if chosen is not None else {}
    for name, path, hand, fingers in ROWS:
        if chosen is not None and name not in chosen:  # kept as the committed run measured it
            if name in earlier:
                results["rows"][name] = earlier[name]
            continue
        if hand == "shadow":
            import importlib.util

            if importlib.util.find_spec("gymnasium_robotics") is None:
                continue
        row = in_process(path, hand, fingers, args.grasps, args.attempts)
        row["yardstick_s"] = unit
        if not args.no_cli:
            row["cli"] = cli(path, hand, fingers, args.attempts)
        results["rows"][name] = row
        print(name, json.dumps(row), flush=True)
        _write(results, unit, args.update)  # a run stopped early keeps its rows
    results["complete"] = True
    _write(results, unit, args.update)


def _earlier_rows() -> dict:
    """The committed run's rows, each with its own run's yardstick, marked as earlier."""
    committed = ROOT / "benchmarks" / "init.json"
    if not committed.is_file():
        return {}
    before = json.loads(committed.read_text())
    rows = before.get("rows", {})
    for row in rows.values():
        row.setdefault("yardstick_s", before["yardstick_cvxpy_gfo_s"])
        row["earlier_run"] = True
    return rows


def _write(results: dict, unit: float, update: bool) -> None:
    lines = ["# `sgi-drake init` benchmark (`python benchmarks/bench_init.py`)", "",
             f"Yardstick: a cvxpy GFO re-solve took {unit * 1e3:.2f} ms in this run; "
             "× columns are times over it." + ("" if results["complete"] else " (Rows so far: the run was "
                                                "stopped before its last rows.)"), "",
             "| object | grasps / rounds | per grasp: median [s] (×) | p90 [s] "
             "| of it, the search: median [s] (×) | hold checks (median s) | CLI, one grasp [s] |",
             "|---|---|---|---|---|---|---|"]
    for name, r in results["rows"].items():
        cli_s = f"{r['cli']['wall_s']:.1f} (exit {r['cli']['exit']})" if "cli" in r else "–"
        u = r.get("yardstick_s", unit)
        mark = f" † ({u * 1e3:.1f} ms)" if r.get("earlier_run") else ""
        lines.append(f"| {name}{mark} | {r['grasps']} / {r['rounds']} "
                     f"| {r['median_s']:.1f} ({r['median_s'] / u:.0f}) "
                     f"| {r['p90_s']:.1f} | {r['search_median_s']:.2f} ({r['search_median_s'] / u:.0f}) "
                     f"| {r['hold_checks']} ({r['hold_s_median']:.1f}) | {cli_s} |")
    if any(r.get("earlier_run") for r in results["rows"].values()):
        lines += ["", "† A row of an earlier run (`--rows` re-measured the others), with that run's "
                  "yardstick: its × column is over that."]
    lines += ["", "Per grasp: the wall time from one accepted grasp to the next, in-process (models built "
              "once), "
              "the hold checks of every candidate that passed the static checks included (their count and "
              "median are a column); the search: the same without the hold checks. Reasons per row:", ""]
    lines += [f"- {name}: {r['reasons']}" for name, r in results["rows"].items()]
    write_results("init", results, "\n".join(lines) + "\n", update)


def write_results(stem: str, results: dict, text: str, update: bool) -> None:
    """results/bench/STEM.{json,md}, and with ``update`` benchmarks/STEM.{json,md}; prints the table."""
    folders = [ROOT / "results" / "bench"] + ([ROOT / "benchmarks"] if update else [])
    for folder in folders:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / f"{stem}.json").write_text(json.dumps(results, indent=1))
        (folder / f"{stem}.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
