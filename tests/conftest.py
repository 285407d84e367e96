"""One torch thread per process (a second thread on a 2-core machine under load costs up to 50x), a memoized
``fingerprint.code_text`` in the test process, the units of work of ``make test``'s pytest-xdist workers, which
tests wait for ``make test``'s smoke stages (``after_smoke``), and the shared ``smoke_run``, ``tmp_results`` and
``tool`` fixtures."""

import importlib.util
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)


import pytest  # noqa: E402

from colalib.pipeline import results  # noqa: E402


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """The units ``make test`` (``--dist loadgroup``) hands to its pytest-xdist workers: a test file, or a notebook
    (its cells run in order on one kernel), goes to one worker whole, as ``--dist loadfile`` would send it, so a
    file's module-scoped fixtures (a Ray instance, a trained classifier) start once; but each case of a test marked
    ``spread`` is a unit of its own. Without that, one file's slow cases queued on one worker while the other sat
    idle: the shipped notebooks' test (nine notebook runs) alone took 120 s at the end of the queue."""
    for item in items:
        path = item.nodeid.split("::")[0]
        if item.get_closest_marker("spread") is None:
            item.add_marker(pytest.mark.xdist_group(path))
        if "smoke_run" in getattr(item, "fixturenames", ()) or path.endswith(".ipynb"):
            item.add_marker(pytest.mark.after_smoke)


REQUIRE_SMOKE = os.environ.get("COLA_REQUIRE_SMOKE") == "1"
"""Set by ``make test`` for the tests it runs after its smoke stages: there, smoke results that are not valid are a
failure, not a reason to skip."""


@pytest.fixture(scope="session")
def smoke_run():
    """The smoke run's results in this checkout, valid for the code (``make test`` makes them, and runs every test
    that uses this fixture after its smoke stages, ``-m after_smoke``; the tests that do not use it run beside
    those stages). Without them a test skips, or fails under ``make test``. Returns ``Pipeline("smoke")``."""
    from colalib.pipeline.stages import STAGES, Pipeline

    pipe = Pipeline("smoke")
    stale = [s for s in STAGES if pipe.problems(s)]
    if stale:
        why = f"no valid smoke results (stale or missing: {', '.join(stale)})"
        if REQUIRE_SMOKE:
            pytest.fail(f"{why}, though make test's smoke stages ran first")
        pytest.skip(f"{why}: `make test` runs the smoke pipeline before the tests that need it")
    return pipe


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
