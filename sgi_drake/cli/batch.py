"""`sgi-drake batch MANIFEST --out DIR`: a validated grasp dataset."""

from __future__ import annotations

import sys

from .common import (
    EXIT_OK,
    EXIT_SOLVER_FAILED,
    InputError,
    _command,
)


def cmd_batch(args) -> int:
    import math

    from ..batch import BatchError, ManifestError, run_batch
    from ..batch.engines import WorkersLost

    if args.workers is not None and not 1 <= args.workers <= 4096:
        raise InputError(f"--workers: must be between 1 and 4096, got {args.workers}")
    if args.job_timeout is not None and not (math.isfinite(args.job_timeout) and args.job_timeout > 0):
        raise InputError(f"--job-timeout: must be a positive number of seconds, got {args.job_timeout}")
    if args.ray is not None:
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise InputError("--ray: Ray is not installed (pip install sgi-drake[ray])")
    try:
        stats = run_batch(args.manifest, args.out, args.workers, args.ray, args.resume, args.job_timeout,
                          progress=None if not args.quiet else False)
    except (ManifestError, BatchError) as err:
        raise InputError(str(err)) from None
    except WorkersLost as err:
        print(f"sgi-drake batch: {err}", file=sys.stderr)
        return EXIT_SOLVER_FAILED
    rate = stats["ran"] / stats["wall_time_s"] if stats["wall_time_s"] > 0 else 0.0
    print(f"{args.out}: {stats['rows']}/{stats['jobs']} jobs have rows ({stats['ran']} ran now, "
          f"{stats['ok_this_run']} ok, {stats['held_this_run']} held; {stats['wall_time_s']:.1f} s, "
          f"{rate:.3g} jobs/s on {stats['workers']} worker(s), {stats['engine']}); see {args.out}/summary.md")
    return EXIT_OK


def register(sub) -> None:
    """Add the command to the sub-parsers ``sub``."""
    batch = _command(sub, "batch", "make a validated grasp dataset: init, SGI and the hold check for every "
                     "object and seed of a manifest, on a process pool or a Ray cluster",
                     "Each job (object, seed) runs `init` with its seed, SGI on the scenario it writes "
                     "and the hold check of the final grasp (1-6 gravity directions); its row is written "
                     "to DIR/parts/ the moment it finishes, and DIR/grasps.parquet, grasps.jsonl and "
                     "summary.md are rebuilt from the parts at the end. A job that raises or runs past "
                     "--job-timeout is a failed row; a killed batch loses only the jobs in flight: "
                     "--resume runs the rest.")
    batch.add_argument("manifest", metavar="MANIFEST", help="the manifest YAML (sgi_drake/batch/manifest.py)")
    batch.add_argument("--out", metavar="DIR", required=True, help="the dataset folder")
    batch.add_argument("--workers", type=int, default=None, help="processes (default: the number of "
                       "cores) or, with --ray, actors (default: the cluster's CPUs)")
    batch.add_argument("--ray", metavar="auto|ADDRESS", default=None,
                       help="run on Ray: auto joins or starts a local instance, ADDRESS joins a cluster")
    batch.add_argument("--resume", action="store_true", help="run only the jobs DIR has no row for")
    batch.add_argument("--job-timeout", type=float, default=None, metavar="S",
                       help="seconds a job may take (default: the manifest's job_timeout, 3600)")
    batch.add_argument("--quiet", action="store_true", help="no progress bar")
    batch.set_defaults(func=cmd_batch)

