"""Many independent jobs on Dask distributed: the engine behind ``glaze sweep`` and ``glaze study``.

glaze does not schedule work itself: jobs are Dask tasks, so a sweep runs on the
``LocalCluster`` glaze starts (one worker process per GPU, or N CPU workers, one thread
each) or on any existing Dask cluster (``--scheduler tcp://HOST:8786``: a SLURM allocation
through dask-jobqueue, a cloud cluster). Progress shows in the Dask dashboard (each task is
named after its job) and on the terminal.

Faults: a job that raises, or whose worker dies (Dask's ``KilledWorker``: on the cluster
glaze starts, ``distributed.scheduler.allowed-failures`` is 0, so the first death is
reported rather than silently retried), is recorded with its error and submitted again,
``retries`` times; ``on_done`` is called for each job as soon as it finishes, so the
caller can save it at once.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from glaze_core.errors import GlazeError

CONNECT_TIMEOUT_S = 5  # a scheduler that does not answer by then is an error, not a wait


@dataclass
class Job:
    """One unit of work: ``fn(payload)`` on a worker; ``name`` keys it in the dashboard and the logs."""

    name: str
    payload: Any
    attempts: int = 0
    errors: list[str] = field(default_factory=list)


def cuda_count() -> int:
    """CUDA devices on this machine (0 when there are none or no driver)."""
    try:
        import warp as wp

        return int(wp.get_cuda_device_count())
    except Exception:  # pragma: no cover - a broken driver counts as none
        return 0


def worker_device(device: str) -> str:
    """The device a job on this Dask worker uses: ``cuda:<worker index mod GPUs>`` for CUDA, else ``device``.

    The LocalCluster glaze starts names its workers 0, 1, ...: one per GPU, each on its own.
    """
    n = cuda_count() if device != "cpu" else 0
    if n == 0 or device not in ("auto", "cuda") and not device.startswith("cuda"):
        return device
    try:
        from distributed import get_worker

        name = str(get_worker().name)
    except ValueError:  # not on a worker (a sequential run)
        return device
    return f"cuda:{int(name) % n}" if name.isdigit() else device


def default_workers(device: str) -> int:
    """One worker per GPU for a CUDA device (or ``auto`` with GPUs present), else one per CPU core."""
    import os

    gpus = cuda_count() if device != "cpu" else 0
    return gpus if gpus else max(1, os.cpu_count() or 1)


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while the worker processes start: they (and the trials they start) inherit the
    ignored signal, so Ctrl-C reaches only this process, which closes the cluster in order; without
    it each worker printed a KeyboardInterrupt traceback. (A Ctrl-C in these seconds is lost.)"""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, device: str = "cpu",
                dashboard: str = ":8787", log: Callable[[str], None] = print) -> Iterator[Any]:
    """A Dask client: of the cluster at ``scheduler``, else of a LocalCluster started (and closed) here."""
    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except ValueError as exc:  # a malformed address
            raise GlazeError(f"--scheduler {scheduler!r}: not a Dask scheduler address ({exc})") from None
        except (OSError, TimeoutError) as exc:
            raise GlazeError(f"--scheduler {scheduler!r}: no Dask scheduler answers there within "
                             f"{CONNECT_TIMEOUT_S} s ({exc})") from None
        log(f"dask: scheduler {scheduler}, {len(client.scheduler_info()['workers'])} workers, "
            f"dashboard {client.dashboard_link}")
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or default_workers(device)
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), _sigint_ignored():
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=dashboard,
                               silence_logs=logging.ERROR)
        client = Client(cluster)
    log(f"dask: LocalCluster of {n} worker(s), dashboard {client.dashboard_link}")
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def _eta(done: int, total: int, t0: float) -> str:
    if done == 0:
        return "ETA –"
    left = (time.perf_counter() - t0) / done * (total - done)
    return f"ETA {left:.0f} s"


def run_jobs(client, fn: Callable[[Any], dict], jobs: Sequence[Job], on_done: Callable[[Job, dict], None],
             retries: int = 1, log: Callable[[str], None] = print, skipped: int = 0) -> None:
    """Run ``fn(job.payload)`` for every job on the cluster; ``on_done(job, result)`` as each finishes.

    ``fn`` returns a dict; ``status`` other than ``"ok"`` (with an ``error``) is a failure,
    as is an exception or the death of its worker (then ``{"status": "failed", "error": ...}``
    is what ``on_done`` gets). A failure is retried ``retries`` times; ``job.errors`` keeps
    every attempt's error. ``skipped`` counts jobs done before (for the progress line).
    """
    from dask.distributed import as_completed

    total = len(jobs) + skipped
    done = skipped
    t0 = time.perf_counter()

    def submit(job: Job):
        job.attempts += 1
        return client.submit(fn, job.payload, key=f"{job.name}-attempt{job.attempts}", pure=False, retries=0)

    futures = {submit(job): job for job in jobs}
    pending = as_completed(list(futures))
    for fut in pending:
        job = futures.pop(fut)
        try:
            result = fut.result()
            error = None if result.get("status") == "ok" else str(result.get("error", "failed"))
        except Exception as exc:  # noqa: BLE001 - any fault of a job is recorded, not raised
            name = type(exc).__name__
            error = f"{name}: the worker running it died" if name == "KilledWorker" else f"{name}: {exc}"
            result = {"status": "failed", "error": error}
        finally:
            fut.release()
        if error is not None:
            job.errors.append(error)
            if job.attempts <= retries:
                log(f"  {job.name}: attempt {job.attempts} failed ({error[:200]}); retrying")
                new = submit(job)
                futures[new] = job
                pending.add(new)
                continue
        done += 1
        on_done(job, result)
        status = "ok" if error is None else f"FAILED: {error[:160]}"
        log(f"  [{done}/{total}] {job.name}: {status}  ({_eta(done - skipped, total - skipped, t0)})")
