"""JupyterLab exploration: a notebook whose stage results are valid loads them instead of recomputing.

Each shipped default stage notebook is executed as a reader would run it (``RECOMPUTE`` left at ``None``): it must
run top to bottom, say that it loads, write nothing, and print the same rounded metrics (its
``# NBVAL_CHECK_OUTPUT`` cell) as the run that made the results, in a clone with no model weights; a shipped stage
that is stale for this code (listed in the README's status block, which ``tests/test_report.py`` checks against
``make status``) is left out until the next full default run. At ``smoke`` the same holds through nbval: ``make
test`` re-executes every smoke notebook loading the smoke run's results (``tools/smoke_reference.py prepare``),
compares its checked cells with the reference and, in a last checked cell, the digest of ``results/smoke/``.
"""

import hashlib
import importlib.util
import json
import os
import subprocess
from pathlib import Path

import nbformat
import pytest

from colalib.pipeline import results, runner
from colalib.pipeline.stages import STAGES, Pipeline

ROOT = results.ROOT


def _tree_digest(paths) -> dict:
    out = {}
    for base in paths:
        for p in sorted(Path(base).rglob("*")):
            if p.is_file() and "models" not in p.relative_to(ROOT).parts:
                out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _check_output(nb) -> list[str]:
    """The stream text of every ``# NBVAL_CHECK_OUTPUT`` cell (the smoke reference tool's reading of them)."""
    spec = importlib.util.spec_from_file_location("smoke_reference", ROOT / "tools" / "smoke_reference.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    return tool.check_outputs(nb)


def _stderr_and_text(nb) -> str:
    return "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs
                   if o.output_type == "stream")


@pytest.mark.spread  # nine notebooks, ~10 s each: one unit each, so they do not queue on one pytest worker
@pytest.mark.parametrize("stage", STAGES)
def test_shipped_notebooks_load_valid_results_instead_of_recomputing(stage, tmp_path):
    preset = "default"
    pipe = Pipeline(preset)
    problems = pipe.problems(stage)
    if problems:
        pytest.skip(f"shipped {preset}/{stage} is stale for this code ({'; '.join(problems)}): the README status "
                    "block lists it")
    watched = [ROOT / "results" / preset, results.figure_dir(preset)]
    before = _tree_digest(watched)
    env = {**os.environ, "MPLBACKEND": "Agg", "PYDEVD_DISABLE_FILE_VALIDATION": "1"}
    out = tmp_path / f"{stage}.ipynb"
    subprocess.run([*runner.PAPERMILL, "--no-progress-bar", "-k", "python3", "--cwd", str(ROOT),
                    str(ROOT / "notebooks" / f"{stage}.ipynb"), str(out), "-p", "PRESET", preset],
                   check=True, env=env, capture_output=True)
    ran = nbformat.read(out, as_version=4)
    assert f"Loading the results of {preset}/{stage}" in _stderr_and_text(ran), stage
    made = nbformat.read(pipe.executed(stage), as_version=4)
    assert _check_output(ran) == _check_output(made), stage
    assert _tree_digest(watched) == before, "a notebook showing shipped results wrote into the results"


def test_executed_notebooks_show_every_figure_they_save(smoke_run):
    """Each executed smoke notebook carries an image output for every PNG its stage saves (stage.save_figure and
    stage.save_png display what they write), so a reader of results/<preset>/notebooks/ sees the figures."""
    pipe = smoke_run
    for stage in STAGES:
        manifest = json.loads((pipe.stage_dir(stage) / "manifest.json").read_text())
        saved = [p for p in manifest["outputs"] if p.endswith(".png")]
        nb = nbformat.read(pipe.executed(stage), as_version=4)
        shown = sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)
        assert shown >= len(saved), f"{stage}: saves {len(saved)} PNGs, shows {shown}"
