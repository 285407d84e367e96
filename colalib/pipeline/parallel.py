"""How independent tasks (evaluation episodes, dataset episodes, scripted-driver cells) are cut and where they run.

Two backends share one code path in their callers: joblib processes on this machine, or Ray tasks on a cluster
(the default whenever ``RAY_ADDRESS`` is set). A task's result depends only on its arguments (its seeds), never
on which worker ran it, so the split below changes load balance and progress, not a number.
"""

from __future__ import annotations

import math
import os


def split_tasks(seeds: list, n_jobs: int, tasks_per_worker: int | None = None) -> list[list]:
    """Contiguous chunks of ``seeds``, about ``tasks_per_worker`` per worker (at least one seed each);
    ``None``: one seed per chunk."""
    if tasks_per_worker is None:
        return [[s] for s in seeds]
    size = max(1, math.ceil(len(seeds) / (int(n_jobs) * int(tasks_per_worker))))
    return [seeds[i:i + size] for i in range(0, len(seeds), size)]


def default_backend() -> str:
    """``ray`` when a cluster address is set (``RAY_ADDRESS``), else ``joblib``."""
    return "ray" if os.environ.get("RAY_ADDRESS") else "joblib"


def ray_init(n_cpus: int) -> None:
    """Connect to the cluster at ``RAY_ADDRESS``, or start a local instance with ``n_cpus`` CPUs (once)."""
    import ray

    if not ray.is_initialized():
        address = os.environ.get("RAY_ADDRESS")
        ray.init(address=address, **({} if address else {"num_cpus": n_cpus}), include_dashboard=False,
                 log_to_driver=False, configure_logging=False)


def run_jobs(fn, jobs: list[tuple], backend: str | None = None, cpus_per_job: int = 1) -> list:
    """``[fn(*job) for job in jobs]``, in order: one after the other in this process (``joblib``: each job, e.g. a
    training run, already uses this machine's cores), or as Ray tasks of ``cpus_per_job`` CPUs each, all in flight at
    once (``ray``; default when ``RAY_ADDRESS`` is set). ``fn`` must be a module-level function whose result
    depends only on its arguments, so both give the same results."""
    backend = backend or default_backend()
    if backend == "joblib":
        return [fn(*job) for job in jobs]
    if backend != "ray":
        raise ValueError(f"unknown backend {backend!r}; use 'joblib' or 'ray'")
    import ray

    ray_init(max(cpus_per_job, 1))
    task = ray.remote(num_cpus=cpus_per_job)(fn)
    return ray.get([task.remote(*job) for job in jobs])
