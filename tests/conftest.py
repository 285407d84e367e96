"""One torch thread per process (a second thread on a 2-core machine under load costs up to 50x), a memoized
``fingerprint.code_text`` in the test process, and the shared ``tmp_results`` and ``tool`` fixtures."""

import importlib.util
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)


import pytest  # noqa: E402

from colalib.pipeline import results  # noqa: E402


@pytest.fixture(autouse=True, scope="session")
def _memoized_code_text():
    """``fingerprint.code_text`` is a pure function of the source text it is given; tests compute the model and
    stage keys of the same modules hundreds of times (a model key parses every module its trainer reaches), which
    was most of the time of the key tests. In the test process it is memoized by that text: the same results (a
    changed module is a new text), parsed once. Subprocesses (papermill kernels, trainer workers) and the pipeline
    itself use the plain function; ``test_code_text_memo_is_the_plain_function`` checks the two agree."""
    from colalib.pipeline import fingerprint

    plain, memo = fingerprint.code_text, {}

    def code_text(source: str) -> str:
        if source not in memo:
            memo[source] = plain(source)
        return memo[source]

    code_text.plain = plain
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fingerprint, "code_text", code_text)
        yield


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
