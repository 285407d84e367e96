"""How independent tasks (evaluation episodes, dataset episodes, scripted-driver cells) are cut and where they run.

Two backends share one code path in their callers: joblib processes on this machine, or Ray tasks on a cluster
(the default whenever ``RAY_ADDRESS`` is set). A task's result depends only on its arguments (its seeds), never
on which worker ran it, so the split below changes load balance and progress, not a number.
"""

from __future__ import annotations

import math
import os
import warnings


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


#: How many times a local Ray instance is started before its startup error is raised. Ray gives its raylet a
#: fixed 30 s to register (``ray/_private/node.py``); on a 2-core machine that is busy (a pipeline beside the
#: test suite) that was seen to run out once, and a second start succeeded.
RAY_LOCAL_START_ATTEMPTS = 3


def ray_init(n_cpus: int) -> None:
    """Connect to the cluster at ``RAY_ADDRESS``, or start a local instance with ``n_cpus`` CPUs (once).

    A local instance whose node times out during startup is shut down and started again, up to
    ``RAY_LOCAL_START_ATTEMPTS`` times; a cluster address is tried once (its failure is the cluster's to fix)."""
    import ray

    if ray.is_initialized():
        return
    address = os.environ.get("RAY_ADDRESS")
    kwargs = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
    if address:
        ray.init(address=address, **kwargs)
        return
    for attempt in range(1, RAY_LOCAL_START_ATTEMPTS + 1):
        try:
            ray.init(num_cpus=n_cpus, **kwargs)
            return
        except Exception as err:  # Ray raises a bare Exception for this
            if "timed out during startup" not in str(err) or attempt == RAY_LOCAL_START_ATTEMPTS:
                raise
            warnings.warn(f"local Ray instance timed out during startup (attempt {attempt} of "
                          f"{RAY_LOCAL_START_ATTEMPTS}, machine busy?); starting it again", RuntimeWarning,
                          stacklevel=2)
            ray.shutdown()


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
