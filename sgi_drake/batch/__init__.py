"""Many grasps, many objects: ``sgi-drake batch MANIFEST.yaml --out DIR``.

``manifest`` reads the manifest into plain ``Job``s, ``job`` runs one (init → SGI → hold
check) in a worker, ``engines`` runs them on a local process pool or on Ray, and ``dataset``
keeps each finished job's row in DIR and merges them into the dataset.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from pathlib import Path

from .manifest import Job, ManifestError, load_manifest

__all__ = ["BatchError", "Job", "ManifestError", "load_manifest", "run_batch"]


class BatchError(ValueError):
    """An --out folder or option the batch cannot use (exit 2)."""


def _progress(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        unit="job",
        disable=not enabled,
        dynamic_ncols=True,
        smoothing=0.1,
        file=sys.stderr,
    )


def run_batch(
    manifest_path,
    out,
    workers: int | None = None,
    ray: str | None = None,
    resume: bool = False,
    job_timeout: float | None = None,
    progress: bool | None = None,
) -> dict:
    """Run every job of the manifest that DIR ``out`` has no row for; returns the run's stats.

    Without ``resume`` ``out`` must hold no results; with it, it must hold those of the same
    manifest (its jobs, compared with ``out/jobs.json``)."""
    from .dataset import finished, read_parts, write_dataset, write_part, write_summary
    from .engines import default_workers, run_local, run_ray

    manifest = load_manifest(manifest_path)
    jobs = [j.to_dict() for j in manifest.jobs]
    if job_timeout is not None:
        for job in jobs:
            job["job_timeout"] = float(job_timeout)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BatchError(f"--out {out}: exists and is not a folder")
    record = out / "jobs.json"
    done = finished(out)
    identity = [{k: v for k, v in j.items() if k != "job_timeout"} for j in jobs]
    if done or record.exists():
        if not resume:
            raise BatchError(
                f"--out {out}: holds the results of a batch ({len(done)} job(s)): --resume "
                "continues it, or choose another folder"
            )
        recorded = json.loads(record.read_text()) if record.exists() else None
        if recorded != json.loads(json.dumps(identity)):
            raise BatchError(
                f"--out {out}: was made by a different manifest (or other files): resume it "
                "with the manifest that made it"
            )
    (out / "parts").mkdir(parents=True, exist_ok=True)
    from .dataset import atomic_write

    atomic_write(record, json.dumps(identity, indent=1))
    ids = [j["job_id"] for j in jobs]
    pending = [j for j in jobs if j["job_id"] not in done]
    asked = workers  # Ray: None means one actor per cluster CPU
    workers = workers or default_workers()
    engine = "ray" if ray else "local process pool"
    bar = _progress(
        len(jobs), len(jobs) - len(pending), sys.stderr.isatty() if progress is None else progress
    )
    counts = {"ok": 0, "held": 0, "ran": 0}

    def on_row(row: dict) -> None:
        write_part(out, row)
        counts["ran"] += 1
        counts["ok"] += row["status"] == "ok"
        counts["held"] += bool(row.get("held"))
        bar.update(1)

    t0 = time.perf_counter()
    try:
        if ray:
            workers = run_ray(pending, ray, on_row, asked)
        else:
            run_local(pending, workers, on_row)
    finally:
        bar.close()
        wall = time.perf_counter() - t0
        # A second Ctrl-C must not cut the merge short: the dataset is written whole.
        held_off = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if held_off else None
        try:
            rows = read_parts(out, ids)
            stats = {
                "manifest": str(manifest_path),
                "engine": engine,
                "workers": workers,
                "jobs": len(jobs),
                "resumed": len(jobs) - len(pending),
                "ran": counts["ran"],
                "ok_this_run": counts["ok"],
                "held_this_run": counts["held"],
                "wall_time_s": wall,
                "rows": len(rows),
            }
            if rows:
                write_dataset(out, rows)
                write_summary(out, rows, stats)
        finally:  # the caller's Ctrl-C back, also when the merge raised
            if held_off:
                signal.signal(signal.SIGINT, previous)
    return stats
