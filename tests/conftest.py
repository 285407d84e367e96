"""One torch thread per process (a second thread on a 2-core machine under load costs up to 50x), and the shared
``tmp_results`` and ``tool`` fixtures."""

import importlib.util
import os
from pathlib import Path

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


TOOLS = Path(__file__).resolve().parents[1] / "tools"
"""The repository's scripts (not part of colalib)."""


def load_tool(name: str):
    """``tools/<name>.py`` as a module."""
    spec = importlib.util.spec_from_file_location(name, TOOLS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def tool():
    """A loader of the scripts in ``tools/``: ``tool("oracle_probe")`` is ``tools/oracle_probe.py`` as a module."""
    return load_tool
