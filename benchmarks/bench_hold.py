"""The hold check's verdicts and cost (#23): how short a hold gives the verdicts of the 2 s
one, and what a 6-direction check costs.

    python benchmarks/bench_hold.py [--grasps benchmarks/hold_grasps.json] [--workers 2]
                                    [--limit N] [--update]

Every grasp of the set (``hold_grasp_set.py``: init's search without its hold check) is held
in the 6 gravity directions of ``hold --gravity-directions 6`` with the reference hold of
2 s (the CLI's default), stopping only once a direction is out of bounds (then not held,
whatever the length). A prefix of a hold's history is exactly the history a shorter hold
records (the same fixed-step simulation, the same samples), so ``hold.verdict`` of each
prefix is the verdict of a check with that ``duration``; the table compares them with the 2 s
verdicts. Then the cost: one 6-direction check per grasp of a few, at the shorter duration the
library uses, in wall seconds of one core and as a ratio to a cvxpy GFO re-solve timed in the
same run (the project's yardstick). Writes results/bench/hold.{json,md}; ``--update`` also
benchmarks/hold.{json,md}. The committed study's histories are benchmarks/hold_rows.jsonl.gz
(every direction's 2 s history, 10 ms apart): ``gunzip -c benchmarks/hold_rows.jsonl.gz >
results/bench/hold_rows.jsonl`` and ``--resume`` re-make the tables without simulating (for
trying another verdict rule on them, ``hold.verdict``).

``--time-step H`` holds the same grasps with the plant's step H instead of the library's
(``hold.TIME_STEP``, 0.25 ms) and compares each direction's 2 s verdict with the committed
study's (``--reference``, default benchmarks/hold_rows.jsonl.gz): whether a cheaper step gives
the same verdicts. Writes results/bench/hold_step_<H in µs>.{json,md} (``--update``: also in
benchmarks/), its histories in results/bench/hold_rows_<H in µs>.jsonl.
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_init import ROOT, write_results, yardstick  # noqa: E402
from hold_grasp_set import SETS  # noqa: E402

REFERENCE_S = 2.0
PREFIXES_S = (0.1, 0.2, 0.3, 0.5, 1.0)


def _scenario(entry: dict):
    """The Scenario of a grasp-set entry (its mesh file relative to the set's object file)."""
    import yaml

    from sgi_drake.scenario import load_scenario

    path = {row: p for row, p, *_ in SETS}[entry["set"]]
    data = json.loads(json.dumps(entry["scenario"]))
    if "file" in data["object"]:  # relative to the set's object file
        data["object"]["file"] = str((path.parent / data["object"]["file"]).resolve())
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
        yaml.safe_dump(data, f, sort_keys=False)
    try:
        return load_scenario(f.name)
    finally:
        Path(f.name).unlink()


def hold_grasp(entry: dict, duration: float = REFERENCE_S, time_step: float | None = None) -> dict:
    """The 6 directions of one grasp: per direction feasible, dropped, the history, wall s
    (the plant's step ``time_step``, default the library's)."""
    from sgi_drake.evaluation import evaluate
    from sgi_drake.hold import TIME_STEP, InfeasibleDirection, hold_check_directions

    scenario = _scenario(entry)
    ev = evaluate(scenario)
    t0 = time.perf_counter()
    reports = hold_check_directions(scenario, ev, "initial", 6, duration=duration, stop_when_decided=True,
                                    time_step=TIME_STEP if time_step is None else time_step)
    wall = time.perf_counter() - t0
    out = []
    for r in reports:
        if isinstance(r, InfeasibleDirection):
            out.append({"feasible": False, "reason": r.reason})
            continue
        out.append({"feasible": True, "held": r.held, "dropped": r.dropped_at_s is not None,
                    "stopped_at_s": r.stopped_at_s, "wall_s": r.wall_time_s,
                    "history": [[round(t, 4), d, a] for t, d, a in r.history]})
    return {"set": entry["set"], "directions": out, "wall_s": wall}


def prefix_verdicts(direction: dict) -> dict:
    """The verdict of every prefix length (and the reference) of one direction's history."""
    from sgi_drake.hold import verdict

    if not direction["feasible"]:
        return {str(T): False for T in (*PREFIXES_S, REFERENCE_S)}
    h = direction["history"]
    out = {}
    for T in (*PREFIXES_S, REFERENCE_S):
        prefix = [s for s in h if s[0] <= T + 1e-9]
        # Stopped (out of bounds) or dropped before T: every longer hold is not held either.
        ended = h[-1][0] < T - 1e-9
        out[str(T)] = False if ended else verdict(prefix).held
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grasps", type=Path, default=ROOT / "benchmarks" / "hold_grasps.json")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--limit", type=int, default=None)
    parser.add_argument("--timing-grasps", type=int, default=6)
    parser.add_argument("--rows", type=Path, default=ROOT / "results" / "bench" / "hold_rows.jsonl",
                        help="every grasp's histories, one JSON line each, written as they come")
    parser.add_argument("--resume", action="store_true", help="keep the rows --rows has, run the rest")
    parser.add_argument("--update", action="store_true")
    parser.add_argument("--time-step", type=float, default=None,
                        help="hold with this plant step [s] and compare with --reference's verdicts")
    parser.add_argument("--reference", type=Path, default=ROOT / "benchmarks" / "hold_rows.jsonl.gz")
    args = parser.parse_args()
    entries = json.loads(args.grasps.read_text())[: args.limit]
    if args.time_step is not None:
        return step_study(args, entries)
    t0 = time.perf_counter()
    rows = _hold_all(hold_grasp, entries, args.rows, args.resume, args.workers)
    study_s = time.perf_counter() - t0
    for row in rows:
        for d in row["directions"]:
            d["verdicts"] = prefix_verdicts(d)
    # The cost of the library's 6-direction check, alone on one core.
    from sgi_drake.hold import VALIDATION_DURATION

    unit = yardstick()
    timing = [hold_grasp(e, VALIDATION_DURATION)["wall_s"] for e in entries[: args.timing_grasps]]
    results = {"yardstick_cvxpy_gfo_s": unit, "grasps": len(rows), "reference_s": REFERENCE_S,
               "validation_duration_s": VALIDATION_DURATION, "study_wall_s": study_s,
               "six_direction_wall_s": timing, "rows": [{k: v for k, v in r.items() if k != "directions"}
                                                       | {"directions": [{k: v for k, v in d.items()
                                                                          if k != "history"}
                                                                         for d in r["directions"]]}
                                                       for r in rows]}
    write_results("hold", results, _table(results, rows, unit), args.update)


def _hold_all(hold, entries: list, rows_path: Path, resume: bool, workers: int) -> list[dict]:
    """Every entry's ``hold(entry)`` row on ``workers`` processes, each written to ``rows_path``
    (one JSON line) as it comes; with ``resume`` the rows the file has are kept, the rest run."""
    rows_path.parent.mkdir(parents=True, exist_ok=True)
    rows = _read_rows(rows_path) if resume and rows_path.exists() else []
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool, \
            open(rows_path, "a" if rows else "w") as out:
        for k, row in enumerate(pool.map(hold, entries[len(rows):]), start=len(rows)):
            rows.append(row)
            out.write(json.dumps(row) + "\n")
            out.flush()
            shown = [d.get("held", "infeasible") for d in row["directions"]]
            print(f"{k + 1}/{len(entries)} {row['set']}: {shown} {row['wall_s']:.1f} s", flush=True)
    return rows


def _read_rows(path: Path) -> list[dict]:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as f:
        return [json.loads(line) for line in f if line.strip()]


def step_study(args, entries: list) -> None:
    """``--time-step``: the grasp set held at another plant step, its 2 s verdicts against the
    reference study's, and the wall time against the reference's, direction by direction."""
    from functools import partial

    reference = _read_rows(args.reference)[: len(entries)]
    tag = f"{args.time_step * 1e6:.0f}us"
    hold = partial(hold_grasp, duration=REFERENCE_S, time_step=args.time_step)
    t0 = time.perf_counter()
    rows = _hold_all(hold, entries, ROOT / "results" / "bench" / f"hold_rows_{tag}.jsonl", args.resume,
                     args.workers)
    study_s = time.perf_counter() - t0
    unit = yardstick()
    pairs = []  # (set, reference verdict, this step's verdict, reference wall, this wall)
    key = str(REFERENCE_S)
    for ref, row in zip(reference, rows, strict=True):
        if ref["set"] != row["set"]:
            raise SystemExit(f"--reference row {ref['set']!r} is not this set's {row['set']!r}")
        for a, b in zip(ref["directions"], row["directions"], strict=True):
            pairs.append((row["set"], prefix_verdicts(a)[key], prefix_verdicts(b)[key],
                          a.get("wall_s", 0.0), b.get("wall_s", 0.0)))
    held_ref = sum(p[1] for p in pairs)
    held = sum(p[2] for p in pairs)
    agree = sum(p[1] == p[2] for p in pairs)
    only_here = sum(p[2] and not p[1] for p in pairs)
    only_ref = sum(p[1] and not p[2] for p in pairs)
    grasps_agree = sum(all(p[1] == p[2] for p in pairs[6 * i : 6 * i + 6]) for i in range(len(rows)))
    wall_ref = sum(p[3] for p in pairs)
    wall = sum(p[4] for p in pairs)
    results = {"time_step_s": args.time_step, "reference": str(args.reference.relative_to(ROOT)),
               "grasps": len(rows), "directions": len(pairs), "held_reference": held_ref, "held": held,
               "agree": agree, "held_only_here": only_here, "held_only_at_reference": only_ref,
               "grasps_all_directions_agree": grasps_agree, "wall_s": wall, "wall_reference_s": wall_ref,
               "study_wall_s": study_s, "yardstick_cvxpy_gfo_s": unit,
               "disagreements": [{"grasp": i // 6, "direction": i % 6, "set": p[0], "reference": p[1],
                                  "here": p[2]} for i, p in enumerate(pairs) if p[1] != p[2]]}
    text = "\n".join([
        f"# The hold check at a plant step of {args.time_step * 1e3:g} ms against the library's "
        f"0.25 ms (`python benchmarks/bench_hold.py --time-step {args.time_step:g}`)", "",
        f"{len(rows)} grasps × 6 gravity directions = {len(pairs)} directions, each held 2 s as "
        f"`hold --gravity-directions 6` does (stopped once out of bounds); the reference is "
        f"`{results['reference']}` (the library's step).", "",
        "| step | held | agree with 0.25 ms | held only here | held only at 0.25 ms "
        "| grasps whose 6 verdicts all agree |",
        "|---|---|---|---|---|---|",
        f"| 0.25 ms | {held_ref} | {len(pairs)} | 0 | 0 | {len(rows)} |",
        f"| {args.time_step * 1e3:g} ms | {held} | {agree} | {only_here} | {only_ref} | {grasps_agree} |", "",
        f"Simulated wall time, all directions: {wall:.0f} s here, {wall_ref:.0f} s in the reference study "
        f"(another run, so the ratio carries the machines' difference too); this run's yardstick, a cvxpy "
        f"GFO re-solve: {unit * 1e3:.2f} ms.", ""])
    write_results(f"hold_step_{tag}", results, text, args.update)


def _table(results: dict, rows: list, unit: float) -> str:
    directions = [d for r in rows for d in r["directions"]]
    reference = [d["verdicts"][str(REFERENCE_S)] for d in directions]
    lines = ["# The hold check: verdicts of shorter holds, and the 6-direction cost "
             "(`python benchmarks/bench_hold.py`)", "",
             f"{results['grasps']} grasps × 6 gravity directions = {len(directions)} checks "
             f"({sum(not d['feasible'] for d in directions)} with no holding forces at μ/1.25: not held, "
             f"not simulated); held at the {REFERENCE_S:g} s reference: {sum(reference)}.", "",
             "| hold [s] | held | agree with 2 s | held only here | held only at 2 s |",
             "|---|---|---|---|---|"]
    for T in (*PREFIXES_S, REFERENCE_S):
        v = [d["verdicts"][str(T)] for d in directions]
        lines.append(f"| {T:g} | {sum(v)} | {sum(a == b for a, b in zip(v, reference, strict=True))} "
                     f"| {sum(a and not b for a, b in zip(v, reference, strict=True))} "
                     f"| {sum(b and not a for a, b in zip(v, reference, strict=True))} |")
    per_set: dict = {}
    for r in rows:
        s = per_set.setdefault(r["set"], [0, 0, 0, 0, 0, 0])
        s[0] += 1
        s[1] += sum(d["verdicts"][str(REFERENCE_S)] for d in r["directions"])
        s[2] += all(d["verdicts"][str(REFERENCE_S)] for d in r["directions"])
        for d in r["directions"]:
            if not d["feasible"]:
                s[3] += 1
            elif d["history"][-1][0] < REFERENCE_S - 1e-9 or d["dropped"]:
                s[4] += 1
            elif not d["verdicts"][str(REFERENCE_S)]:
                s[5] += 1
    lines += ["", "Why a direction is not held: no forces at the contacts resist that gravity at μ/1.25 "
              "(the GFO is infeasible: not force closure for that wrench), the object leaves the "
              "2 mm / 2° bounds (or drops) within the 2 s, or it stays in bounds but its creep over the "
              "second second "
              "reaches them before 60 s.", "",
              "| grasp set | grasps | directions held (2 s) | grasps held in all 6 | not held: no forces "
              "| left the bounds | creep |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {name} | {n} | {held} of {6 * n} | {every} | {gfo} | {left} | {creep} |"
              for name, (n, held, every, gfo, left, creep) in per_set.items()]
    t = np.array(results["six_direction_wall_s"])
    lines += ["", f"A 6-direction check with the library's {results['validation_duration_s']:g} s hold "
              f"(`hold_check_directions`, one Diagram for all directions, stopped once out of bounds), one "
              f"core, {len(t)} grasps: median {np.median(t):.2f} s "
              f"({np.median(t) / unit:.0f}× the yardstick, "
              f"a cvxpy GFO re-solve of {unit * 1e3:.2f} ms in this run), max {t.max():.2f} s."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
