"""Regressions are caught: the smoke run reproduces the committed reference, and nbval fails on a moved metric.

``tests/reference/smoke.json`` (``tools/smoke_reference.py record``) holds one reference for every CPU kind: the
sha256 of every smoke stage output (two tables compared by content, with a tolerance on one float column that is
measured to differ between kinds) and the text of every ``# NBVAL_CHECK_OUTPUT`` cell. ``make test`` runs the smoke
stages in this clone, so comparing their outputs with the reference is two independent runs of the same code,
maybe on two CPU kinds, compared file by file; ``make test``'s nbval step compares the checked cells after
re-executing them. Nothing here skips on a CPU kind the reference has not seen.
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
    ref = tool.load()
    assert ref, "no smoke reference (tests/reference/smoke.json): `make reference` records one"
    return tool, ref


def test_smoke_outputs_reproduce_the_reference(smoke_run):
    tool, ref = _reference()
    moved = tool.compare(ROOT, ref)
    known = "" if tool.cpu_kind() in ref["cpu_kinds"] else " (a CPU kind the reference was not checked on)"
    assert not moved, (f"{len(moved)} smoke outputs differ from the reference recorded at {ref['commit']}{known}; "
                       f"first: {moved[0]}. If the change is intended, record a new reference (`make reference`) and "
                       "commit it with the change; on the same code, `make reference` says which outputs differ")
    assert any(p.endswith("claims.csv") for p in ref["outputs"]), "the claims table is among the compared outputs"


def _table(tmp_path, name, **columns):
    import pandas as pd

    path = tmp_path / name
    pd.DataFrame(columns).to_parquet(path)
    return path


def test_content_comparison_holds_the_tolerance_on_its_column_and_exactness_elsewhere(tmp_path):
    tool = _tool()
    ref = _table(tmp_path, "ref.parquet", action=[1, 2, 3], belief=[0.25, float("nan"), 0.01], speed=[0.5, 0.6, 0.7])
    tol = {"belief": 1e-6}
    assert tool.content_differences(ref, ref, tol) is None
    ulps = _table(tmp_path, "a.parquet", action=[1, 2, 3], belief=[0.25 * (1 + 6e-8), float("nan"), 0.01],
                  speed=[0.5, 0.6, 0.7])
    assert tool.content_differences(ulps, ref, tol) is None  # the measured cross-CPU difference
    far = _table(tmp_path, "b.parquet", action=[1, 2, 3], belief=[0.25, float("nan"), 0.0101], speed=[0.5, 0.6, 0.7])
    assert tool.content_differences(far, ref, tol).startswith("column 'belief' differs beyond rtol 1e-06 at 1 rows")
    speed = _table(tmp_path, "c.parquet", action=[1, 2, 3], belief=[0.25, float("nan"), 0.01],
                   speed=[0.5, 0.6, 0.7 * (1 + 1e-15)])
    assert tool.content_differences(speed, ref, tol) == "column 'speed' differs (compared exactly)"
    nan = _table(tmp_path, "d.parquet", action=[1, 2, 3], belief=[0.25, 0.5, 0.01], speed=[0.5, 0.6, 0.7])
    assert "belief" in tool.content_differences(nan, ref, tol)
    short = _table(tmp_path, "e.parquet", action=[1, 2], belief=[0.25, 0.5], speed=[0.5, 0.6])
    assert tool.content_differences(short, ref, tol).startswith("columns or rows differ")


def _fake_run(root, files: dict[str, bytes]):
    """A smoke run under ``root``: one stage whose manifest lists ``files`` (path under results/smoke/) and one
    executed notebook with a checked cell."""
    import hashlib

    import nbformat

    stage = root / "results" / "smoke" / "03_cola_vs_baselines"
    stage.mkdir(parents=True, exist_ok=True)
    outputs = {}
    for rel, data in files.items():
        (root / "results" / "smoke" / rel).write_bytes(data)
        outputs[f"results/smoke/{rel}"] = hashlib.sha256(data).hexdigest()
    (stage / "manifest.json").write_text(json.dumps({"outputs": outputs, "timings": {}}))
    (stage / "stage.json").write_text(json.dumps({"key": "k03"}))
    nbs = root / "results" / "smoke" / "notebooks"
    nbs.mkdir(parents=True, exist_ok=True)
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("# NBVAL_CHECK_OUTPUT\nprint(1)")
    cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text="1\n")]
    nb.cells.append(cell)
    nbformat.write(nb, nbs / "03_cola_vs_baselines.ipynb")


def test_record_adds_an_agreeing_cpu_kind_and_names_what_a_diverging_one_changed(tmp_path, monkeypatch):
    """A run of the reference's code that agrees (one table within its tolerance) adds its CPU kind; one that differs
    in a hashed output stops, naming it; a run of other code records a new reference with the table's copy."""
    import io

    import pandas as pd

    tool = _tool()
    steps = "results/smoke/03_cola_vs_baselines/steps.parquet"
    monkeypatch.setattr(tool, "BY_CONTENT", {steps: {"belief": 1e-6}})

    def table(belief: float) -> bytes:
        buf = io.BytesIO()
        pd.DataFrame({"action": [1, 2], "belief": [0.5, belief]}).to_parquet(buf)
        return buf.getvalue()

    ref_path, copies = tmp_path / "smoke.json", tmp_path / "copies"
    first, second = tmp_path / "first", tmp_path / "second"
    _fake_run(first, {"03_cola_vs_baselines/summary.csv": b"m,1\n", "03_cola_vs_baselines/steps.parquet": table(0.25)})
    monkeypatch.setattr(tool, "cpu_kind", lambda: "kind A")
    ref = tool.record(first, ref_path, copies=copies)
    assert ref["format"] == 2 and set(ref["cpu_kinds"]) == {"kind A"}
    assert (copies / "03_cola_vs_baselines" / "steps.parquet").read_bytes() == table(0.25)
    assert tool.compare(first, tool.load(ref_path), copies) == []
    # another CPU kind: the table's bytes differ in the last bits of belief, everything else is the same
    _fake_run(second, {"03_cola_vs_baselines/summary.csv": b"m,1\n",
                       "03_cola_vs_baselines/steps.parquet": table(0.25 * (1 + 6e-8))})
    monkeypatch.setattr(tool, "cpu_kind", lambda: "kind B")
    ref = tool.record(second, ref_path, copies=copies)
    assert set(ref["cpu_kinds"]) == {"kind A", "kind B"} and ref["cpu_kinds"]["kind B"]["bytes_differ"] == [steps]
    # a third kind that diverges in a hashed output
    _fake_run(second, {"03_cola_vs_baselines/summary.csv": b"m,2\n",
                       "03_cola_vs_baselines/steps.parquet": table(0.25 * (1 + 6e-8))})
    monkeypatch.setattr(tool, "cpu_kind", lambda: "kind C")
    with pytest.raises(SystemExit, match=r"in 1 places:\n  results/smoke/03_cola_vs_baselines/summary.csv: bytes "
                                         r"differ \(compared by sha256\)"):
        tool.record(second, ref_path, copies=copies)
    assert set(tool.load(ref_path)["cpu_kinds"]) == {"kind A", "kind B"}  # nothing written
    # other code (another stage key): a new reference from this run, on this kind alone
    (second / "results/smoke/03_cola_vs_baselines/stage.json").write_text(json.dumps({"key": "k03 changed"}))
    ref = tool.record(second, ref_path, copies=copies)
    assert set(ref["cpu_kinds"]) == {"kind C"} and ref["keys"] == {"03_cola_vs_baselines": "k03 changed"}
    assert (copies / "03_cola_vs_baselines" / "steps.parquet").read_bytes() == table(0.25 * (1 + 6e-8))
    # the old per-kind layout is refused with the fix
    ref_path.write_text(json.dumps({"kind A": {"outputs": {}}}))
    with pytest.raises(SystemExit, match="make reference"):
        tool.load(ref_path)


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
    tool, ref = _reference()
    broken = {**ref, "check_outputs": {**ref["check_outputs"], "03_cola_vs_baselines": []}}
    path = tmp_path / "smoke.json"
    path.write_text(json.dumps(broken))
    scratch = tmp_path / "repo"
    shutil.copytree(ROOT / "results" / "smoke" / "notebooks", scratch / "results" / "smoke" / "notebooks")
    with pytest.raises(SystemExit, match="03_cola_vs_baselines.ipynb has 2 checked cells, the reference 0"):
        tool.prepare(scratch, path, log=lambda *_: None)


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
