"""Meshes as users have them (#22): every object mesh file of robosuite read as it comes,
its preparation time (cold and from the cache), and what `init`, `run` and `hold` make of
the objects; a 100 000-triangle mesh prepared and reloaded.

    python benchmarks/bench_meshes.py [--grasp] [--attempts 2] [--fingers thumb,index,middle]
                                      [--big] [--update]

Per file: trimesh's own verdict on the file as loaded (``trimesh.load(process=True)``:
watertight or not), how sgi-drake read it (``mesh_file``: closed, merged, repaired, open),
its bodies, triangles, the mass properties' source, the convex pieces (count, union volume
over the mesh's), and the time to build the object cold (empty caches: reading, repair,
CoACD, the surface) and again from the disk caches in a fresh process's stead (the
in-process cache cleared). With ``--grasp``, per object file (``tests/data/robosuite/*.yaml``):
``init`` (seed 0, ``--attempts`` rounds, the DLR/HIT II's ``--fingers``; when it finds none and
its advice is all the hand's fingers, again with all of them), then corrected SGI and the hold
check of the final grasp. Times also as a ratio to a cvxpy GFO re-solve in the
same run. Writes results/bench/meshes.{json,md}; ``--update`` also benchmarks/meshes.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "robosuite"
sys.path.insert(0, str(ROOT / "benchmarks"))


def _build_times(path: Path, block: dict, scratch: Path) -> dict:
    """Build the object of ``block`` (its file copied into ``scratch``) cold, then from the caches."""
    import trimesh

    from sgi_drake.objects import spec as spec_module
    from sgi_drake.objects.overview import object_overview
    from sgi_drake.scenario import _build

    folder = scratch / path.name
    folder.mkdir()
    shutil.copy(path, folder / path.name)
    spec = _build(spec_module.ObjectSpec, dict(block, file=path.name), "object")
    spec._base = str(folder)
    spec_module._BUILT.clear()
    t = time.perf_counter()
    try:
        data = object_overview(spec)
    except ValueError as err:
        return {"error": str(err).split(": ", 1)[-1]}
    cold = time.perf_counter() - t
    spec_module._BUILT.clear()
    t = time.perf_counter()
    spec_module.build_object(spec)
    warm = time.perf_counter() - t
    loaded = trimesh.load(path, force="mesh", process=True)
    return {"trimesh_watertight_as_loaded": bool(loaded.is_watertight), "state": data["reading"]["state"],
            "notes": data["reading"]["notes"], "bodies": data["reading"]["bodies"],
            "triangles": data["reading"]["triangles_read"], "source": data["mass_properties"]["source"],
            "extents_m": data["extents_m"], "pieces": data["pieces"]["count"],
            "pieces_excess": data["pieces"]["excess_over_volume"],
            "volume_over_hull": (data["volume_m3"] / data["convex_hull_volume_m3"]
                                 if data["volume_m3"] is not None else None),
            "cold_s": cold, "cached_s": warm}


def _grasp(path: Path, attempts: int, fingers: str) -> dict:
    """init (seed 0), corrected SGI and the hold check of the final grasp of one object file."""
    import yaml

    from sgi_drake.grasp_search import find_initial_grasps
    from sgi_drake.hold import hold_check
    from sgi_drake.scenario import load_object_file, load_scenario
    from sgi_drake.sgi import run_sgi

    try:
        spec, block, gravity = load_object_file(path)
    except ValueError as err:
        return {"refused": str(err).split(": ", 2)[-1]}
    if spec.shape == "mesh":  # the scenario is written elsewhere: its mesh by absolute path
        block = dict(block, file=str(spec.path.resolve()))
    t = time.perf_counter()
    found, tally = find_initial_grasps(spec, block, 0, gravity, count=1, attempts=attempts, time_limit=3600,
                                       fingers=fingers.split(","), models={})
    out = {"init_s": time.perf_counter() - t, "init": tally}
    if not found and "What to try: all" in tally:  # as init's advice says: all the hand's fingers
        t = time.perf_counter()
        found, tally = find_initial_grasps(spec, block, 0, gravity, count=1, attempts=attempts,
                                           time_limit=3600, models={})
        out["all_fingers"] = {"init_s": time.perf_counter() - t, "init": tally,
                              "attempt": found[0][0].attempt if found else None}
    if not found:
        return out
    grasp, data = found[0]
    with tempfile.TemporaryDirectory() as folder:
        scenario_path = Path(folder) / "s.yaml"
        scenario_path.write_text(yaml.safe_dump(data, sort_keys=False))
        scenario = load_scenario(scenario_path)
        t = time.perf_counter()
        result = run_sgi(scenario, "corrected")
        out.update(sgi_s=time.perf_counter() - t, termination=result.termination,
                   iterations=result.iterations, z=[result.initial.z, result.final.z],
                   F=[result.initial.F, result.final.F])
        report = hold_check(scenario, result.final, "final")
        out.update(held=bool(report.held), drift_mm=report.translation_drift_m * 1e3)
    return out


def _big(scratch: Path) -> dict:
    """A 100 000-triangle non-convex mesh (a torus, 8 cm): prepared cold, then from the cache."""
    import subprocess

    import trimesh

    torus = trimesh.creation.torus(major_radius=0.03, minor_radius=0.01, major_sections=500,
                                   minor_sections=100)
    folder = scratch / "big"
    folder.mkdir()
    torus.export(folder / "torus.obj")
    (folder / "torus.yaml").write_text("object: {shape: mesh, file: torus.obj, mass: 0.2, friction: 0.8}\n")
    times = []
    for _ in range(2):  # two fresh processes: cold, then from the disk caches (start-up included)
        t = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "sgi_drake.cli", "object", str(folder / "torus.yaml"),
                               "--json"], capture_output=True, text=True, env=dict(os.environ))
        times.append(time.perf_counter() - t)
        if proc.returncode != 0:
            return {"error": proc.stderr.strip()}
        data = json.loads(proc.stdout)
    return {"triangles": len(torus.faces), "cold_s": times[0], "cached_s": times[1],
            "prepare_s_in_process": data["prepare_s"], "pieces": data["pieces"]["count"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grasp", action="store_true", help="also init, run and hold each object file")
    parser.add_argument("--attempts", type=int, default=2)
    parser.add_argument("--fingers", default="thumb,index,middle")
    parser.add_argument("--big", action="store_true", help="also the 100 000-triangle mesh")
    parser.add_argument("--update", action="store_true")
    args = parser.parse_args()
    from bench_init import write_results, yardstick

    scratch = Path(tempfile.mkdtemp(prefix="bench_meshes_"))
    os.environ["XDG_CACHE_HOME"] = str(scratch / "xdg")  # no user-cache hits: cold means cold
    unit = yardstick()
    results = {"yardstick_cvxpy_gfo_s": unit, "files": {}, "objects": {}}
    try:
        for path in sorted(DATA.glob("*.obj")) + sorted(DATA.glob("*.stl")):
            yaml_file = DATA / f"{path.stem}.yaml"
            block = {"shape": "mesh", "mass": 0.2, "friction": 0.8}
            if yaml_file.is_file():  # its size/units, if it gives them
                import yaml

                given = yaml.safe_load(yaml_file.read_text())["object"]
                block.update({k: v for k, v in given.items() if k in ("size", "units", "scale")})
            row = _build_times(path, block, scratch)
            results["files"][path.name] = row
            print(path.name, json.dumps(row), flush=True)
        if args.big:
            results["big"] = _big(scratch)
            print("big", json.dumps(results["big"]), flush=True)
        if args.grasp:
            results["grasp"] = {"attempts": args.attempts, "fingers": args.fingers}
            for path in sorted(DATA.glob("*.yaml")):
                row = _grasp(path, args.attempts, args.fingers)
                results["objects"][path.stem] = row
                print(path.stem, json.dumps(row), flush=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    committed = ROOT / "benchmarks" / "meshes.json"
    if not args.grasp and committed.is_file():  # keep the committed grasp rows (they take ~30 min)
        before = json.loads(committed.read_text())
        if before.get("objects"):
            results["objects"] = before["objects"]
            results["grasp"] = dict(before["grasp"], from_an_earlier_run=True)
    write_results("meshes", results, _markdown(results, unit), args.update)


def _markdown(results: dict, unit: float) -> str:
    lines = ["# Meshes as they come (`python benchmarks/bench_meshes.py`)", "",
             f"Yardstick: a cvxpy GFO re-solve took {unit * 1e3:.2f} ms in this run; × is a time over it.",
             "",
             "| file | trimesh as loaded | read | bodies | triangles | mass properties | volume / hull | "
             "convex pieces (union over volume) | cold [s] (×) | cached [s] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in results["files"].items():
        if "error" in r:
            lines.append(f"| {name} | – | refused: {r['error']} | | | | | | | |")
            continue
        excess = f"{r['pieces_excess'] * 100:+.1f} %" if r["pieces_excess"] is not None else "–"
        as_loaded = "closed" if r["trimesh_watertight_as_loaded"] else "open"
        lines.append(f"| {name} | {as_loaded} | {r['state']} | {r['bodies']} | {r['triangles']} | "
                     f"{r['source']} | {r['volume_over_hull']:.3f} | {r['pieces']} ({excess}) | "
                     f"{r['cold_s']:.2f} ({r['cold_s'] / unit:.0f}) | {r['cached_s']:.3f} |")
    if "big" in results:
        b = results["big"]
        lines += ["", f"A {b.get('triangles', '?')}-triangle torus (8 cm, non-convex), `sgi-drake object` "
                  f"in a fresh process, start-up included: cold {b.get('cold_s', float('nan')):.1f} s, from "
                  f"the caches {b.get('cached_s', float('nan')):.2f} s (building the object "
                  f"{b.get('prepare_s_in_process', float('nan')):.2f} s of it); "
                  f"{b.get('pieces', '?')} convex pieces." if "error" not in b else f"big: {b['error']}"]
    if results["objects"]:
        g = results["grasp"]
        earlier = " (rows of an earlier run of `--grasp`, kept)" if g.get("from_an_earlier_run") else ""
        lines += ["", f"init (seed 0, {g['attempts']} rounds, DLR/HIT II {g['fingers']}), corrected SGI, "
                  f"the hold check of the final grasp{earlier}; where init's advice is all fingers, it is "
                  "followed:", "",
                  "| object file | init | SGI | z | F [N] | hold (final) |", "|---|---|---|---|---|---|"]
        for name, r in results["objects"].items():
            if "refused" in r:
                lines.append(f"| {name} | refused: {r['refused']} | | | | |")
            elif "termination" not in r:
                none = f"none in {r['init_s']:.0f} s: {r['init']}{_all_fingers(r)}"
                lines.append(f"| {name} | {none} | | | | |")
            else:
                found = (f"{r['init_s']:.0f} s" if "all_fingers" not in r else
                         f"none in {r['init_s']:.0f} s{_all_fingers(r)}")
                lines.append(f"| {name} | {found} | {r['termination']}, {r['iterations']} it "
                             f"({r['sgi_s']:.1f} s) | {r['z'][0]:.3f} → {r['z'][1]:.3f} | "
                             f"{r['F'][0]:.3g} → {r['F'][1]:.3g} | "
                             f"{'held' if r['held'] else 'NOT held'} ({r['drift_mm']:.2f} mm) |")
    return "\n".join(lines) + "\n"


def _all_fingers(row: dict) -> str:
    """The retry with all the hand's fingers that init's advice asked for, in words."""
    again = row.get("all_fingers")
    if again is None:
        return ""
    if again["attempt"] is None:
        return f"; all fingers, as its advice says: none in {again['init_s']:.0f} s either: {again['init']}"
    return f"; all fingers, as its advice says: {again['init_s']:.0f} s (attempt {again['attempt']})"


if __name__ == "__main__":
    main()
