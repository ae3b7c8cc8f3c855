"""Where ``label_log`` runs: in this process, in N worker processes, or as Ray tasks.

A backend maps a list of ``LogTask`` to an iterator of ``LogResult`` in completion order. Worker
processes (spawned, so no CUDA state is inherited) each build the models once; with several GPUs
each worker is pinned to its own. Ray tasks take one GPU each when the cluster has GPUs and are
retried when a worker dies; every node must see the dataset folder (a shared file system).
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import TYPE_CHECKING

from otas_logs.errors import UsageError
from otas_logs.jobs.label_log import LogResult, LogTask, label_log
from otas_logs.progress import Progress, no_progress

if TYPE_CHECKING:
    from multiprocessing.queues import Queue

    from ray import ObjectRef

__all__ = ["Backend", "in_process", "ray_tasks", "worker_processes"]

Backend = Callable[[list[LogTask]], Iterator[LogResult]]


def in_process(tasks: list[LogTask], progress: Progress = no_progress) -> Iterator[LogResult]:
    """One log after the other in this process; ``progress`` is told of each log's frames (the
    other backends report per log only: bars from several workers would interleave).

    Args:
        tasks: The logs to label.
        progress: Told of each frame the models see.

    Yields:
        Each log's result, in the order of ``tasks``.
    """
    for task in tasks:
        yield label_log(task, progress=progress)


def worker_processes(workers: int, gpus: int = 0) -> Backend:
    """``workers`` spawned processes; worker i sees GPU i % gpus only (when there are GPUs).

    Each worker builds the models once and gets its share of the CPU threads; a worker that dies
    fails its log, not the job.

    Args:
        workers: How many processes.
        gpus: The GPUs to spread them over; 0: ``CUDA_VISIBLE_DEVICES`` is left as it is.

    Returns:
        The backend: it maps a list of tasks to their results, in completion order.

    Raises:
        UsageError: ``workers`` is less than 1.
    """
    if workers < 1:
        raise UsageError(f"`workers` {workers}: must be at least 1")

    def run(tasks: list[LogTask]) -> Iterator[LogResult]:
        context = multiprocessing.get_context("spawn")
        slots = context.Queue()
        for i in range(workers):
            slots.put(i)
        threads = max(1, (os.cpu_count() or 1) // workers)
        with ProcessPoolExecutor(
            workers, mp_context=context, initializer=_init_worker, initargs=(slots, gpus, threads)
        ) as pool:
            futures = {pool.submit(label_log, t): t for t in tasks}
            pending = set(futures)
            try:
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for future in done:
                        yield _result_or_failure(future.result, futures[future])
            finally:
                for future in pending:
                    future.cancel()

    return run


def _result_or_failure(get: Callable[[], LogResult], task: LogTask) -> LogResult:
    """The task's result; a worker that died (killed, out of memory) fails that log, not the job."""
    try:
        return get()
    except Exception as err:  # BrokenProcessPool, Ray's task errors after its retries
        return LogResult(
            task.stem, "failed", error=f"the worker died: {type(err).__name__}: {err}".splitlines()[0]
        )


def _init_worker(slots: Queue[int], gpus: int, threads: int) -> None:
    slot = slots.get()
    if gpus:
        os.environ["CUDA_VISIBLE_DEVICES"] = str(slot % gpus)  # before any CUDA call in this process
    import torch  # noqa: PLC0415

    torch.set_num_threads(threads)


def ray_tasks(
    address: str | None, *, num_cpus: int | None = None, retries: int = 2, gpus_per_task: float = 1.0
) -> Backend:
    """Ray tasks on the cluster at ``address`` (None: ``RAY_ADDRESS``, else a local instance
    with ``num_cpus``).

    Each log is a task of one CPU (and ``gpus_per_task`` GPUs when the cluster has GPUs), placed
    by Ray on any node: none is pinned, so a task whose node is removed runs on another. Every
    node must see the dataset folder, or the dataset and the logs are in object storage. Unless
    Ray is running already, the backend starts (or connects to) it and shuts it down after.

    Args:
        address: The Ray cluster, e.g. ``ray://head:10001`` or ``head:6379``; None: ``RAY_ADDRESS``
            when set, else a local instance.
        num_cpus: The CPUs of a local instance; None: all of them.
        retries: How many times a task whose worker process or node died is retried.
        gpus_per_task: The GPUs a task asks for on a cluster with GPUs (the preset's
            ``runtime.gpus_per_task``).

    Returns:
        The backend: it maps a list of tasks to their results, in completion order.

    Raises:
        UsageError: Ray is not installed.
    """
    try:
        import ray  # noqa: PLC0415
    except ImportError as err:
        raise UsageError(
            "`use_ray` needs Ray: pip install 'otas-logs[ray]' (or pip install 'ray[default]')"
        ) from err

    def run(tasks: list[LogTask]) -> Iterator[LogResult]:
        started = not ray.is_initialized()
        if started:
            cluster = address or os.environ.get("RAY_ADDRESS")
            kwargs = {"address": cluster, "runtime_env": _worker_env()} if cluster else {"num_cpus": num_cpus}
            ray.init(**kwargs, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
        try:
            gpus = gpus_per_task if ray.cluster_resources().get("GPU", 0) else 0
            remote = ray.remote(label_log).options(num_cpus=1, num_gpus=gpus, max_retries=retries)
            refs = {remote.remote(t): t for t in tasks}
            pending = list(refs)
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                ref: ObjectRef[LogResult] = done[0]  # ray.wait does not keep the result type

                def fetch(ref: ObjectRef[LogResult] = ref) -> LogResult:
                    return ray.get(ref)

                yield _result_or_failure(fetch, refs[ref])
        finally:
            if started:
                ray.shutdown()

    return run


# where an S3-compatible store is, passed on to the workers (never a credential: each node finds
# its own in the environment, a profile or its instance role)
_FORWARDED = ("AWS_ENDPOINT_URL", "AWS_DEFAULT_REGION", "AWS_REGION")


def _worker_env() -> dict:
    forwarded = {k: os.environ[k] for k in _FORWARDED if k in os.environ}
    return {"env_vars": forwarded} if forwarded else {}
