"""Run independent tasks in parallel: in-process, local processes, or a Dask cluster.

One call, :func:`run_tasks`, maps a picklable module-level function over picklable
tasks and returns the results in task order, whatever ran them. Each task must be
self-contained and deterministic (seeded from its own arguments), so one worker, N
processes and a Dask cluster give the same results. The feature study fans out one
task per (scheme, count, place); the seeded experiments of the other packages can fan
out one task per seed the same way.

Dask (``dask.distributed``) is optional and imported only when ``scheduler`` is given.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, TypeVar

__all__ = ["default_workers", "run_tasks"]

_log = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")

ProgressFn = Callable[[Iterable[Any], int], Iterator[Any]]


def default_workers() -> int:
    """Return the number of CPU cores this process may use (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _worker_init() -> None:
    """Keep each worker process to one thread: the parallelism is across processes."""
    import cv2

    cv2.setNumThreads(1)


def run_tasks(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    *,
    workers: int = 1,
    scheduler: str | Any | None = None,
    progress: ProgressFn | None = None,
) -> list[R]:
    """Apply ``fn`` to every task and return the results in task order.

    Parameters
    ----------
    fn : callable
        A module-level (picklable) function of one task.
    tasks : sequence
        Picklable task descriptions.
    workers : int
        Local worker processes; 1 runs in this process (no pickling, easiest to debug).
        Ignored when ``scheduler`` is given.
    scheduler : str or dask.distributed.Client or None
        A Dask scheduler address (``tcp://host:8786``, or the address of a
        ``LocalCluster``) or an existing ``Client``; None runs locally.
    progress : callable or None
        ``progress(iterable, total)`` wrapping the stream of completions, e.g.
        :func:`exanav.pipeline.cli.common.progress`; called with results as they complete.

    Returns
    -------
    list
        ``[fn(t) for t in tasks]``, computed in parallel.

    Raises
    ------
    ValueError
        If ``workers`` is not a positive integer.
    ImportError
        If ``scheduler`` is given but ``dask.distributed`` is not installed.
    """
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise ValueError(f"workers={workers!r} must be a positive integer (1 = in-process)")
    tasks = list(tasks)
    if not tasks:
        return []
    if scheduler is not None:
        stream = _dask_stream(fn, tasks, scheduler)
    elif workers == 1 or len(tasks) == 1:
        stream = ((i, fn(t)) for i, t in enumerate(tasks))
    else:
        stream = _process_stream(fn, tasks, min(int(workers), len(tasks)))
    if progress is not None:
        stream = progress(stream, len(tasks))
    results: list[Any] = [None] * len(tasks)
    done = [False] * len(tasks)
    for index, value in stream:
        results[index] = value
        done[index] = True
    if not all(done):  # pragma: no cover - a backend lost a task without raising
        missing = [i for i, d in enumerate(done) if not d]
        raise RuntimeError(f"tasks {missing[:10]} returned no result")
    return results


def _process_stream(fn: Callable[[T], R], tasks: list[T], workers: int) -> Iterator[tuple[int, R]]:
    """Yield ``(index, result)`` from a spawn-context process pool as tasks complete.

    Spawn, not fork: the parent may hold Warp, OpenCV or CUDA threads, which a forked
    child would inherit in an undefined state.
    """
    context = multiprocessing.get_context("spawn")
    _log.info("running %d tasks on %d local processes", len(tasks), workers)
    with ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_worker_init
    ) as pool:
        pending: dict[Future[R], int] = {pool.submit(fn, t): i for i, t in enumerate(tasks)}
        try:
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    index = pending.pop(future)
                    yield index, future.result()
        finally:
            for future in pending:
                future.cancel()


def _dask_stream(fn: Callable[[T], R], tasks: list[T], scheduler: Any) -> Iterator[tuple[int, R]]:
    """Yield ``(index, result)`` from a Dask cluster as tasks complete."""
    try:
        from dask.distributed import Client, as_completed
    except ImportError as exc:
        raise ImportError(
            f"scheduler={scheduler!r} needs dask.distributed; install it with "
            f"`pip install 'dask[distributed]'` or run without --scheduler"
        ) from exc
    own = not isinstance(scheduler, Client)
    client = Client(scheduler) if own else scheduler
    _log.info("running %d tasks on dask scheduler %s", len(tasks), client.scheduler.address)
    try:
        futures = client.map(fn, tasks, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for future in as_completed(futures):
                yield index[future.key], future.result()
        finally:
            client.cancel(futures)
    finally:
        if own:
            client.close()
