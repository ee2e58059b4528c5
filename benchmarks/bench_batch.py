"""Batch engines: grasps per second on 1 and 2 local workers and on 2 Ray actors, and each
engine's per-job overhead (not a test: `python benchmarks/bench_batch.py [--jobs N]`).

The same manifest (three-finger DLR/HIT grasps of the paper's sphere, seeds 0…N−1: init with
up to 20 draws, 50 SGI iterations, the hold check under the scenario's gravity) runs on each
engine into a fresh folder. A job's own time is what its worker measured (``time_total_s``);
the engine's overhead per job is (workers × wall − Σ job time) / jobs, with wall the batch's
(``run_batch``'s, from the manifest to the merged dataset): spawning and importing in the
workers (or creating the Ray actors), pickling, the driver's part files, and workers idle at
the end. Starting Ray itself (``ray.init``) is timed apart. Writes benchmarks/batch.md
(``--update``) or prints it.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = """objects: [{sphere}]
fingers: [thumb, index, middle]
grasps_per_object: {jobs}
seed: 0
mode: corrected
validate: {{hold: true, gravity_directions: {directions}}}
sgi: {{max_iterations: 50}}
init: {{attempts: 20, time_limit: 300}}
"""


def run(engine: str, workers: int, manifest: Path, folder: Path) -> dict:
    from sgi_drake.batch import run_batch

    out = folder / f"{engine}-{workers}"
    shutil.rmtree(out, ignore_errors=True)
    startup = 0.0
    if engine == "ray":
        import ray

        t0 = time.perf_counter()
        ray.init(num_cpus=workers, log_to_driver=False, include_dashboard=False)
        startup = time.perf_counter() - t0
        try:
            stats = run_batch(manifest, out, workers=workers, ray="auto", progress=False)
        finally:
            ray.shutdown()
    else:
        stats = run_batch(manifest, out, workers=workers, progress=False)
    wall = stats["wall_time_s"]
    rows = [json.loads(line) for line in (out / "grasps.jsonl").read_text().splitlines()]
    job_time = sum(r["time_total_s"] for r in rows)
    n = len(rows)
    return {
        "engine": engine,
        "workers": workers,
        "jobs": n,
        "wall_s": wall,
        "startup_s": startup,
        "jobs_per_s": n / wall,
        "ok": sum(r["status"] == "ok" for r in rows),
        "held": sum(bool(r["held"]) for r in rows),
        "mean_job_s": job_time / n,
        "overhead_per_job_s": (workers * wall - job_time) / n,
        "overhead_fraction": (workers * wall - job_time) / job_time,
        "rows": {r["job_id"]: (r["status"], r.get("final_z")) for r in rows},
        "split_s": {k: sum(r.get(f"time_{k}_s") or 0.0 for r in rows) / n for k in ("init", "sgi", "hold")},
        "hold_directions_checked": sum(len(r.get("hold_held") or []) for r in rows),
        "validated_per_core_hour": sum(bool(r["held"]) for r in rows) / (workers * wall) * 3600,
    }


def markdown(results: list, jobs: int, directions: int = 0) -> str:
    one = next((r for r in results if r["engine"] == "local" and r["workers"] == 1), results[0])
    checks = (f"the hold check in {directions} gravity directions, init asking for contacts that can hold "
              "in all of them" if directions else "one hold check")
    lines = [
        "# Batch engines" if not directions else f"# A batch validated in {directions} gravity directions",
        "",
        f"`python benchmarks/bench_batch.py --jobs {jobs}"
        + (f" --directions {directions} --engines local-2" if directions else "")
        + f"` on this machine (2 cores): {jobs} jobs of three-finger sphere grasps (init with up to 20 "
        f"draws, 50 SGI iterations, {checks}); Ray's own start (ray.init) is not in the wall time.",
        "",
        "| engine | workers | wall s | jobs/s | speed-up | ok | held | mean job s | overhead per job s | "
        "overhead / job time |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r['engine']} | {r['workers']} | {r['wall_s']:.1f} | {r['jobs_per_s']:.3f} | "
            f"{r['jobs_per_s'] / one['jobs_per_s']:.2f}× | {r['ok']} | {r['held']} | {r['mean_job_s']:.2f} | "
            f"{r['overhead_per_job_s']:.2f} | {100 * r['overhead_fraction']:.1f} % |"
        )
    lines += ["", "A job's mean time split: " + "; ".join(
        f"{r['engine']}-{r['workers']}: init {r['split_s']['init']:.1f} s, SGI {r['split_s']['sgi']:.1f} s, "
        f"hold {r['split_s']['hold']:.1f} s ({r['hold_directions_checked']} directions checked in all); "
        f"{r['validated_per_core_hour']:.0f} validated grasps per core-hour" for r in results) + "."]
    same = all(r["rows"] == one["rows"] for r in results)
    lines += [
        "",
        f"Every engine gave the same rows (status and final z per job): {'yes' if same else 'NO'}.",
        "",
    ]
    two = next((r for r in results if r["engine"] == "local" and r["workers"] == 2), None)
    if two:
        per_job = two["mean_job_s"] + two["overhead_per_job_s"]
        validated = max(two["held"], 1) / two["jobs"]
        lines += [
            "Projection (a calculation from the 2-worker run, not a simulation): a validated grasp costs "
            f"{per_job / validated:.1f} core-seconds here ({per_job:.2f} s a job, {100 * validated:.0f} % of "
            "jobs validated), so 1 million validated grasps take "
            f"{1e6 * per_job / validated / 3600:.0f} core-hours: "
            + ", ".join(
                f"{1e6 * per_job / validated / n / 86400:.1f} days on {n} cores" for n in (64, 512, 4096)
            )
            + " (jobs are independent; the overhead measured here is per job, so it scales with them).",
            "",
        ]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=16)
    parser.add_argument("--no-ray", action="store_true")
    parser.add_argument("--directions", type=int, default=0, help="validate.gravity_directions (default 0)")
    parser.add_argument("--engines", default=None, help="e.g. local-1,local-2,ray-2 (default all three)")
    parser.add_argument("--update", action="store_true", help="write benchmarks/batch.md (batch_six.md "
                        "with --directions)")
    args = parser.parse_args(argv)
    folder = Path(tempfile.mkdtemp(prefix="sgi-bench-batch-"))
    manifest = folder / "manifest.yaml"
    manifest.write_text(MANIFEST.format(sphere=ROOT / "diagrams" / "sphere.yaml", jobs=args.jobs,
                                        directions=args.directions))
    engines = [("local", 1), ("local", 2)] + ([] if args.no_ray else [("ray", 2)])
    if args.engines:
        engines = [(e.split("-")[0], int(e.split("-")[1])) for e in args.engines.split(",")]
    results = [run(engine, workers, manifest, folder) for engine, workers in engines]
    text = markdown(results, args.jobs, args.directions)
    stem = "batch_six" if args.directions else "batch"
    if args.update:
        from sgi_drake.report import atomic_write

        atomic_write(ROOT / "benchmarks" / f"{stem}.md", text)
        atomic_write(
            ROOT / "benchmarks" / f"{stem}.json",
            json.dumps([{k: v for k, v in r.items() if k != "rows"} for r in results], indent=2) + "\n",
        )
    print(text)
    shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
