"""Where jobs run: spawned local worker processes, or Ray tasks with one CPU each."""

from __future__ import annotations

import multiprocessing
import os
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor
from concurrent.futures import wait as wait_futures

from swimbench.bench.jobs import execute, init_worker
from swimbench.bench.plan import Job

class LocalBackend:
    """Spawned worker processes (concurrent.futures); no Ray needed."""

    name = "local"

    def __init__(self, workers: int, out: str | None = None):
        self.workers = workers
        # Ending workers on Ctrl-C leaves the pool's queue semaphores to multiprocessing's
        # resource tracker, which frees them and warns; the warning is noise here.
        if "ignore::UserWarning:multiprocessing.resource_tracker" not in sys.warnoptions:
            sys.warnoptions.append("ignore::UserWarning:multiprocessing.resource_tracker")
        context = multiprocessing.get_context("spawn")
        # one process per core, pinned, when there are no more workers than cores
        counter = context.Value("i", 0) if workers <= default_workers() else None
        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=context,
                                        initializer=init_worker,
                                        initargs=(os.getpid(), out, counter))

    def submit(self, job: Job, out: str):
        return self.pool.submit(execute, job, out)

    def wait(self, handles, timeout: float):
        done, _ = wait_futures(handles, timeout=timeout, return_when=FIRST_COMPLETED)
        return list(done)

    def result(self, handle) -> dict:
        return handle.result()

    def close(self, cancel: bool = False) -> None:
        self.pool.shutdown(wait=True, cancel_futures=cancel)


class RayBackend:
    """The same jobs as Ray tasks with one CPU each, on an existing cluster (``address``) or a
    local one. The results directory must be on a file system every node shares."""

    name = "ray"

    def __init__(self, workers: int | None, address: str | None):
        try:
            import ray  # an optional extra: imported only when asked for
        except ImportError:
            raise ValueError("--backend ray needs Ray: pip install 'swimbench[ray]'") from None
        self.ray = ray
        if not ray.is_initialized():
            local = {} if address else {"include_dashboard": False}
            ray.init(address=address, log_to_driver=False, **local,
                     runtime_env={"env_vars": {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}})
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = workers or cpus
        self.task = ray.remote(num_cpus=1, max_retries=0)(_ray_execute)

    def submit(self, job: Job, out: str):
        return self.task.remote(job, out)

    def wait(self, handles, timeout: float):
        done, _ = self.ray.wait(list(handles), num_returns=1, timeout=timeout)
        return done

    def result(self, handle) -> dict:
        try:
            return self.ray.get(handle)
        except self.ray.exceptions.RayTaskError as err:
            raise err.as_instanceof_cause() from None

    def close(self, cancel: bool = False) -> None:
        self.ray.shutdown()


def _ray_execute(job: Job, out: str) -> dict:
    init_worker(0)
    return execute(job, out)


def make_backend(name: str, workers: int | None, address: str | None, out=None):
    """The backend ``name``; local workers hold ``out``'s workers lock (see
    :func:`swimbench.bench.jobs.init_worker`)."""
    if name == "ray":
        return RayBackend(workers, address)
    if address is not None:
        raise ValueError("--address needs --backend ray")
    return LocalBackend(workers or default_workers(), None if out is None else str(out))


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
               else os.cpu_count() or 1)


def stop_children(backend, running: dict) -> None:
    """End the jobs in flight: Ray tasks are cancelled; local workers (the processes this bench
    started) are terminated. Their partial outputs are checkpoints, never finished results."""
    if backend.name == "ray":
        for handle in running:
            backend.ray.cancel(handle, force=True)
        return
    children = multiprocessing.active_children()
    for child in children:
        child.terminate()
    for child in children:
        child.join(timeout=10)
    backend.close(cancel=True)
