"""Regressions are caught: the smoke run reproduces the committed reference, and nbval fails on a moved metric.

``tests/reference/smoke.json`` (``tools/smoke_reference.py record``) holds, per CPU kind, the sha256 of every smoke
stage output and the text of every ``# NBVAL_CHECK_OUTPUT`` cell. ``make test`` runs the smoke stages in this
clone, so comparing their outputs with the reference is two independent runs of the same code compared file by
file (end-to-end determinism); ``make test``'s nbval step compares the checked cells after re-executing them.
"""

import importlib.util
import json
import shutil
import subprocess
import sys

import nbformat
import pytest

from colalib.pipeline import results
from colalib.pipeline.stages import STAGES

ROOT = results.ROOT


def _tool():
    spec = importlib.util.spec_from_file_location("smoke_reference", ROOT / "tools" / "smoke_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _reference():
    tool = _tool()
    entry = tool.load().get(tool.cpu_kind())
    if entry is None:
        pytest.skip("no smoke reference for this CPU kind; `python tools/smoke_reference.py record` adds one")
    return tool, entry


def test_smoke_outputs_reproduce_the_reference_to_the_bit(smoke_run):
    tool, entry = _reference()
    now = tool.output_digests(ROOT)
    moved = sorted(p for p in set(now) | set(entry["outputs"]) if now.get(p) != entry["outputs"].get(p))
    assert not moved, (f"{len(moved)} smoke outputs differ from the reference recorded at {entry['commit']} "
                       f"(first: {moved[:5]}); if the change is intended, record a new reference "
                       "(`make reference`) and commit it with the change")
    claims = [p for p in now if p.endswith("claims.csv")]
    assert claims, "the claims table is among the compared outputs"


def test_timings_are_kept_apart_from_the_outputs(smoke_run):
    """Files of measured wall times are listed under the manifests' ``timings``, so the outputs can reproduce."""
    timings = {}
    for stage in STAGES:
        timings.update(json.loads((smoke_run.stage_dir(stage) / "manifest.json").read_text())["timings"])
    assert "results/smoke/05_k_tradeoff/params_timing.csv" in timings
    assert not set(timings) & set(_tool().output_digests(ROOT))


@pytest.fixture
def reference_copy(tmp_path, smoke_run):
    """07_report's prepared nbval notebook (the current code, the reference's checked outputs) in a scratch dir."""
    _reference()
    src = ROOT / "results" / "smoke" / "nbval" / "07_report.ipynb"
    if not src.exists():
        pytest.skip("`make test` prepares results/smoke/nbval/ (tools/smoke_reference.py prepare) before pytest")
    dst = tmp_path / "07_report.ipynb"
    shutil.copy(src, dst)
    return dst


def _nbval(path):
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", "--nbval-lax",
                           "--nbval-current-env", "--nbval-sanitize-with", str(ROOT / "tests" / "nbval_sanitize.cfg"),
                           str(path)], cwd=path.parent, capture_output=True, text=True)


def test_nbval_fails_when_a_checked_metric_changes(reference_copy):
    """(That the unchanged reference passes is `make test`'s own nbval step on results/smoke/nbval/.)"""
    nb = nbformat.read(reference_copy, as_version=4)
    cell = next(c for c in nb.cells if c.cell_type == "code" and c.source.startswith("# NBVAL_CHECK_OUTPUT"))
    text = cell.outputs[0]["text"]
    lines = text.splitlines(keepends=True)
    lines[0] = lines[0].rstrip("\n") + " (a deliberately changed metric)\n"
    cell.outputs[0]["text"] = "".join(lines)
    nbformat.write(nb, reference_copy)
    bad = _nbval(reference_copy)
    # exactly the one changed cell fails, on its output, not on an execution error
    assert bad.returncode != 0 and "mismatch" in bad.stdout.lower() and "1 failed" in bad.stdout, bad.stdout[-2000:]


def test_prepare_refuses_a_reference_whose_checked_cells_do_not_match(tmp_path, monkeypatch, smoke_run):
    tool, entry = _reference()
    broken = {tool.cpu_kind(): {**entry, "check_outputs": {**entry["check_outputs"], "03_cola_vs_baselines": []}}}
    ref = tmp_path / "smoke.json"
    ref.write_text(json.dumps(broken))
    scratch = tmp_path / "repo"
    shutil.copytree(ROOT / "results" / "smoke" / "notebooks", scratch / "results" / "smoke" / "notebooks")
    with pytest.raises(SystemExit, match="03_cola_vs_baselines.ipynb has 2 checked cells, the reference 0"):
        tool.prepare(scratch, ref, log=lambda *_: None)


def test_record_drops_other_cpu_kinds_recorded_for_other_code(tmp_path, smoke_run):
    """Recording for this CPU kind keeps another kind's entry only when it was recorded with the same smoke stage
    keys (the same code); one recorded for other code, or before keys were recorded, goes."""
    tool = _tool()
    keys = tool.stage_keys(ROOT)
    assert set(keys) == set(STAGES)
    ref = tmp_path / "smoke.json"
    stale = {**keys, "03_cola_vs_baselines": "0" * 20}
    ref.write_text(json.dumps({"same code": {"keys": keys}, "other code": {"keys": stale}, "no keys": {}}))
    entry = tool.record(ROOT, ref)
    kept = json.loads(ref.read_text())
    assert entry["keys"] == keys
    assert set(kept) == {"same code", tool.cpu_kind()}


def test_prepared_notebooks_load_the_results_and_check_that_they_stay_untouched(tmp_path, smoke_run):
    """nbval's notebooks load the smoke run's results (papermill's ``RECOMPUTE = True`` turned to ``False``) and end
    with a checked cell printing ``results_digest``, whose expected text is the digest at ``prepare`` time; the digest
    follows every results file but the model cache and nbval's own folder."""
    tool = _tool()
    scratch = tmp_path / "repo"
    smoke = scratch / "results" / "smoke"
    shutil.copytree(ROOT / "results" / "smoke" / "notebooks", smoke / "notebooks")
    (smoke / "03_cola_vs_baselines").mkdir()
    (smoke / "03_cola_vs_baselines" / "summary.csv").write_text("method,mean\ncola,1.0\n")
    written = tool.prepare(scratch, tmp_path / "no-reference.json", log=lambda *_: None)
    assert len(written) == len(STAGES)
    digest = tool.results_digest(smoke)
    for path in written:
        nb = nbformat.read(path, as_version=4)
        injected = next(c for c in nb.cells if "injected-parameters" in c.metadata.get("tags", []))
        assert "RECOMPUTE = False" in injected.source and "RECOMPUTE = True" not in injected.source
        last = nb.cells[-1]
        assert last.source.startswith("# NBVAL_CHECK_OUTPUT") and str(smoke) in last.source
        assert last.outputs[0]["text"] == f"results/smoke digest {digest}\n"
        namespace = {}  # the cell's code is the tool's function: run it here, as the kernel would
        exec(last.source.split("\nprint(")[0], namespace)
        assert namespace["results_digest"](smoke) == digest
    for ignored in ("models/x.pt", "nbval/x.ipynb"):
        (smoke / ignored).parent.mkdir(exist_ok=True)
        (smoke / ignored).write_text("scratch")
    assert tool.results_digest(smoke) == digest
    (smoke / "03_cola_vs_baselines" / "summary.csv").write_text("method,mean\ncola,1.1\n")
    assert tool.results_digest(smoke) != digest
