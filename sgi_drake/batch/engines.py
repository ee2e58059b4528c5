"""Where the jobs run: a local process pool (spawn), or Ray actors on a cluster.

Both call ``on_row(row)`` in the driver as each job finishes, with the plain row that
``job.run_job`` made in a worker. Each worker process (or actor) keeps its own models
between jobs (``job._MODELS``). A job whose worker dies is not recorded: the local pool
reports it as lost (``--resume`` runs it), Ray gives it to another actor.
"""

from __future__ import annotations

import os
from collections import deque


class WorkersLost(RuntimeError):
    """Jobs were left without a row because their workers died."""


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


def _worker_start() -> None:
    """A pool worker ignores Ctrl-C (the driver stops the batch, and the workers, itself) and
    imports what its jobs need before the first one (``job.warm_up``)."""
    import signal

    from .job import warm_up

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    warm_up()


def run_local(jobs: list[dict], workers: int, on_row) -> None:
    """The jobs on ``workers`` spawned processes, at most 2 per worker queued at a time."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    from .job import run_job

    queue = deque(jobs)
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_start
    )
    running: dict = {}
    lost = []
    try:
        while queue or running:
            while queue and len(running) < 2 * workers:
                job = queue.popleft()
                running[pool.submit(run_job, job)] = job
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                job = running.pop(future)
                try:
                    on_row(future.result())
                except BrokenProcessPool:
                    lost.append(job["job_id"])
        if lost:
            raise WorkersLost(
                f"{len(lost)} job(s) lost with a worker process that died "
                f"(first: {lost[0]}); --resume runs them"
            )
    except BaseException:
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _ray_worker_class():
    import ray

    @ray.remote(num_cpus=1)
    class Worker:
        """One Ray actor: a process that keeps its models between jobs."""

        def __init__(self):
            from sgi_drake.batch.job import warm_up

            warm_up()

        def run(self, job: dict) -> dict:
            from sgi_drake.batch.job import run_job

            return run_job(job)

        def pid(self) -> int:
            return os.getpid()

    return Worker


def connect_ray(address: str):
    """``auto``: join the local Ray instance, or start one; otherwise join ``address``."""
    import ray

    if ray.is_initialized():
        return ray
    if address == "auto":
        try:
            ray.init(address="auto", log_to_driver=False)
        except (ConnectionError, RuntimeError):
            ray.init(log_to_driver=False)
    else:
        ray.init(address=address, log_to_driver=False)
    return ray


def run_ray(jobs: list[dict], address: str, on_row, workers: int | None = None) -> int:
    """The jobs on Ray actors (one per cluster CPU, or ``workers``); a job whose actor or node
    dies goes to another actor. Returns the number of actors."""
    from ray.exceptions import RayActorError, WorkerCrashedError

    ray = connect_ray(address)
    count = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    Worker = _ray_worker_class()  # noqa: N806 (a class)
    actors = deque(Worker.options(max_restarts=0).remote() for _ in range(count))
    queue = deque(jobs)
    running: dict = {}
    while queue or running:
        while queue and actors:
            actor = actors.popleft()
            job = queue.popleft()
            running[actor.run.remote(job)] = (actor, job)
        if not running:
            raise WorkersLost(f"every Ray actor died; {len(queue)} job(s) left (--resume runs them)")
        done, _ = ray.wait(list(running), num_returns=1)
        for ref in done:
            actor, job = running.pop(ref)
            try:
                row = ray.get(ref)
            except (RayActorError, WorkerCrashedError):
                queue.appendleft(job)  # its actor (or node) died: another actor takes the job
                continue
            actors.append(actor)
            on_row(row)
    return count
