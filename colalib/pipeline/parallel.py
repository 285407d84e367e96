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
