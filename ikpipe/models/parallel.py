"""Independent fits in parallel processes: the MLP's output-group networks, ANFIS's hybrid learning, the GA's runs.

A family with one network per output group (thesis §6.4.2) or one system per J† element (§6.2.1,
§6.2.2) hands :func:`run_jobs` one job per network or system; each job's result depends only on the
job (its data and its own seed), so a model is the same for any number of workers. Processes are spawned, not forked: the parent may hold threads
(MLflow, BLAS) that a fork would copy mid-state, and a script that calls ``fit`` needs the usual
``if __name__ == "__main__":`` guard.
"""

from __future__ import annotations

import multiprocessing
import os
import queue as queue_module
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Callable

Report = Callable[[int, dict], None]          # (epoch or generation, metrics)

_progress_queue = None

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3      # glibc mallopt parameters (malloc.h)


def _keep_freed_memory() -> None:
    """Let glibc's malloc keep freed memory in this (worker) process instead of returning it.

    A GA fitness on the Titan's 12,000 samples allocates a dozen temporaries of ~6 MB; by default
    glibc unmaps or trims them when freed, and faulting the pages back in made each evaluation
    2.2x slower (22 ms against 10 ms). A worker lives for one training, so holding its peak heap
    is cheap. No-op where the C library is not glibc.
    """
    import ctypes

    mallopt = getattr(ctypes.CDLL(None), "mallopt", None)
    if mallopt is not None:
        mallopt(_M_MMAP_THRESHOLD, 1 << 30)
        mallopt(_M_TRIM_THRESHOLD, 1 << 30)


def _worker_init(progress_queue) -> None:
    global _progress_queue
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)     # one BLAS thread per process: the processes are the parallelism
    _keep_freed_memory()
    _progress_queue = progress_queue
    parent = os.getppid()

    def exit_with_parent():  # a killed trainer must not leave workers computing
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=exit_with_parent, daemon=True).start()


def _run_in_worker(work: Callable[[dict, Report], Any], k: int, job: dict) -> tuple[Any, int]:
    """The job's result and how many progress reports it queued."""
    sent = 0

    def report(step: int, metrics: dict) -> None:
        nonlocal sent
        _progress_queue.put((k, step, metrics))
        sent += 1

    return work(job, report), sent


def run_jobs(work: Callable[[dict, Report], Any], jobs: list[dict], workers: int,
             forward: Callable[[int, int, dict], None]) -> list:
    """``work(job, report)`` for every job, in ``workers`` processes when > 1; results in job order.

    ``work`` must be a module-level function (it is pickled to the workers) and reports its
    progress as ``report(step, metrics)``; the parent sees each as ``forward(k, step, metrics)``
    with k the job's index, in-process and from the workers alike. An interrupt (SIGTERM,
    Ctrl-C) or a failed job stops every worker at once.
    """
    if workers <= 1 or len(jobs) <= 1:
        return [work(job, lambda step, metrics, k=k: forward(k, step, metrics)) for k, job in enumerate(jobs)]
    ctx = multiprocessing.get_context("spawn")
    progress = ctx.Queue()
    pool = ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx,
                               initializer=_worker_init, initargs=(progress,))
    try:
        futures = [pool.submit(_run_in_worker, work, k, job) for k, job in enumerate(jobs)]
        received = 0
        # a worker's queue flushes in a thread of its own, so a job can finish before its last
        # reports arrive: read until every finished job's count of reports is in
        while not all(f.done() for f in futures) or received < sum(f.result()[1] for f in futures):
            try:
                forward(*progress.get(timeout=0.2))
                received += 1
            except queue_module.Empty:
                pass
        return [f.result()[0] for f in futures]
    except BaseException:
        # stop the workers now instead of waiting for every queued job. Killing them first makes the
        # executor see a broken pool, so the shutdown below returns at once. (Python 3.14 has
        # pool.terminate_workers(); 3.11 keeps them in _processes.)
        for worker in list(pool._processes.values()):
            worker.terminate()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
