"""One torch thread per process (a second thread on a 2-core machine under load costs up to 50x), and the shared
``tmp_results`` fixture."""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)


import pytest  # noqa: E402

from colalib.pipeline import results  # noqa: E402


@pytest.fixture
def tmp_results(tmp_path, monkeypatch):
    """``results.ROOT`` pointed at a scratch directory: whatever the test trains or writes stays there."""
    monkeypatch.setattr(results, "ROOT", tmp_path)
    return tmp_path
