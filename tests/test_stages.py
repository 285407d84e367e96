"""The pipeline runner: input keys, plans, trust of results by hash, and a stage killed mid-run."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import nbformat
import pytest

from colalib.pipeline import notebook, results, runner
from colalib.pipeline.stages import STAGES, Pipeline, Stage, modules_used

ROOT = results.ROOT

FAKE_CODE = '''import hashlib, json, os, pathlib, time
out = pathlib.Path("results") / PRESET / NAME
out.mkdir(parents=True, exist_ok=True)
(out / "a.csv").write_text("x\\n1\\n")
pathlib.Path("started_" + NAME).write_text("1")
time.sleep(float(os.environ.get("FAKE_SLEEP", "0")))
digest = hashlib.sha256((out / "a.csv").read_bytes()).hexdigest()
(out / "manifest.json").write_text(json.dumps({"outputs": {f"results/{PRESET}/{NAME}/a.csv": digest}}))'''
FAKE_STAGES = {"s1": Stage("s1", artifacts=("s1/model.bin",)), "s2": Stage("s2", ("s1",)),
               "s3": Stage("s3", ("s1",))}


def _fake_repo(root: Path, stages: dict | None = None, preset: str = "smoke") -> Path:
    """A repository with tiny notebook stages (``FAKE_STAGES`` unless given: s2 and s3 depend on s1) that write
    results like real ones."""
    (root / "notebooks").mkdir(parents=True)
    (root / "colalib").mkdir()
    (root / "environment.lock").write_text("pandas==1\n")
    for name in stages or FAKE_STAGES:
        nb = nbformat.v4.new_notebook()
        params = nbformat.v4.new_code_cell(f'PRESET = "{preset}"')
        params.metadata["tags"] = ["parameters"]
        nb.cells = [params, nbformat.v4.new_code_cell(f'NAME = "{name}"\n' + FAKE_CODE)]
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
        nbformat.write(nb, root / "notebooks" / f"{name}.ipynb")
    return root


def _pipe(root):
    return Pipeline("smoke", root=root, stages=FAKE_STAGES)


def test_every_notebook_is_a_stage_and_upstreams_come_first():
    names = sorted(p.stem for p in (results.ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
    assert names == list(STAGES)
    order = list(STAGES)
    for s in STAGES.values():
        assert all(order.index(u) < order.index(s.name) for u in s.upstream)


def test_modules_used_follows_imports_transitively():
    used = modules_used(results.ROOT / "notebooks" / "03_cola_vs_baselines.ipynb")
    assert {f"colalib.{m}" for m in ("adapt.cola", "adapt.trpo", "adapt.baselines", "adapt.belief", "learn.nets",
                                     "sim.env", "sim.weather", "pipeline.notebook", "adapt", "sim")} <= set(used)
    # the stage graph and runner decide whether a stage runs, never what it computes: not inputs
    assert not {"colalib.pipeline.stages", "colalib.pipeline.runner"} & set(used)


def test_key_follows_code_not_notebook_metadata(tmp_path):
    root = _fake_repo(tmp_path)
    k1 = _pipe(root).key("s2")
    nb = nbformat.read(root / "notebooks" / "s1.ipynb", as_version=4)
    nb.metadata["opened_in"] = "jupyterlab"
    nbformat.write(nb, root / "notebooks" / "s1.ipynb")
    assert _pipe(root).key("s2") == k1
    nb.cells[1].source += "\n# edited"
    nbformat.write(nb, root / "notebooks" / "s1.ipynb")
    assert _pipe(root).key("s2") != k1  # an upstream edit changes the downstream key too
    (root / "environment.lock").write_text("pandas==2\n")
    assert Pipeline("smoke", root=root, stages=FAKE_STAGES).key("s1") != k1


def test_keys_in_one_process_follow_every_edit_of_a_module_through_the_caches(tmp_path):
    """The key caches (stages._CLOSURES, stages._DIGESTS) are keyed by file contents: a module edited in place
    between two keys of one process changes the key (code) or not (docstring), a new import brings its module into
    the inputs, and every cached key equals the one computed with empty caches."""
    from colalib.pipeline import stages

    root = _fake_repo(tmp_path)
    (root / "colalib" / "__init__.py").write_text("")
    (root / "colalib" / "a.py").write_text('"""A."""\nX = 1\n')
    (root / "colalib" / "b.py").write_text("Y = 2\n")
    nb = nbformat.read(root / "notebooks" / "s1.ipynb", as_version=4)
    nb.cells[1].source = "import colalib.a\n" + nb.cells[1].source
    nbformat.write(nb, root / "notebooks" / "s1.ipynb")

    def key_and_inputs():
        pipe = _pipe(root)
        got = (pipe.key("s1"), sorted(pipe.inputs("s1")))
        stages._CLOSURES.clear()
        stages._DIGESTS.clear()
        pipe = _pipe(root)
        assert (pipe.key("s1"), sorted(pipe.inputs("s1"))) == got  # the caches change nothing
        return got

    k0, inputs0 = key_and_inputs()
    assert "colalib/a.py" in inputs0 and "colalib/b.py" not in inputs0
    key_and_inputs()  # fill the caches again
    (root / "colalib" / "a.py").write_text('"""A, documented again."""\nX = 1\n')
    assert key_and_inputs()[0] == k0
    (root / "colalib" / "a.py").write_text('"""A."""\nX = 3\n')
    k1, _ = key_and_inputs()
    assert k1 != k0
    (root / "colalib" / "a.py").write_text('"""A."""\nimport colalib.b\nX = 1\n')
    k2, inputs2 = key_and_inputs()
    assert "colalib/b.py" in inputs2 and k2 not in (k0, k1)
    (root / "colalib" / "b.py").write_text("Y = 5\n")
    assert key_and_inputs()[0] not in (k0, k1, k2)
    (root / "colalib" / "a.py").write_text('"""A."""\nX = 1\n')
    assert key_and_inputs() == (k0, inputs0)


def test_a_stage_over_the_training_seeds_runs_them_first_and_tracks_them(tmp_path):
    """A stage with ``seed_runs`` (stage 08) at a preset with a seed study: the runner runs the preset's own stages,
    then brings that stage of each training-seed run up to date (in its own results folder), then the stage; its key
    holds theirs, and a seed run whose result is broken makes it invalid and is rerun alone."""
    from colalib.pipeline.stages import STUDY_SEEDS

    stages = {"s1": Stage("s1"), "agg": Stage("agg", ("s1",), seed_runs="s1")}
    root = _fake_repo(tmp_path / "repo", stages, preset="default")
    pipe = Pipeline("default", root=root, stages=stages)
    seeds = [f"default-seed{k}" for k in STUDY_SEEDS["default"]]
    assert [p.preset.name for p in pipe.seed_pipelines("agg")] == seeds and pipe.seed_pipelines("s1") == []
    assert Pipeline("smoke", root=root, stages=stages).seed_pipelines("agg") == []
    def batches(pipe):
        return [(p.preset.name, names) for p, names in runner.schedule(pipe)]

    assert batches(pipe) == [("default", ["s1"]), *((s, ["s1"]) for s in seeds), ("default", ["agg"])]
    lines = []
    times = runner.run(pipe, log=lines.append)
    assert set(times) == {"s1", "agg"} | {f"{s}/s1" for s in seeds}
    started = [line.split()[1].rstrip(":") for line in lines if line.endswith("running")]
    assert started == ["default/s1", *(f"{s}/s1" for s in seeds), "default/agg"]  # this preset's own stages first
    for s in seeds:  # the seed runs ran their s1 only, in their own folders
        assert (root / "results" / s / "s1" / "manifest.json").exists()
        assert not (root / "results" / s / "agg").exists()
    pipe = Pipeline("default", root=root, stages=stages)
    assert pipe.plan() == []
    (root / "results" / seeds[1] / "s1" / "a.csv").write_text("x\n")  # a seed run's result broken
    assert any(seeds[1] in p for p in pipe.problems("agg")) and pipe.plan() == ["agg"]
    assert batches(pipe) == [(seeds[1], ["s1"]), ("default", ["agg"])]  # what `plan` prints
    assert set(runner.run(pipe, log=lambda *_: None)) == {"agg", f"{seeds[1]}/s1"}
    nb = nbformat.read(root / "notebooks" / "s1.ipynb", as_version=4)
    key = Pipeline("default", root=root, stages=stages).key("agg")
    nb.cells[1].source += "\n# edited"
    nbformat.write(nb, root / "notebooks" / "s1.ipynb")
    assert Pipeline("default", root=root, stages=stages).key("agg") != key


def test_seed_runs_stages_fill_a_free_slot_and_the_stage_over_them_waits_for_all(tmp_path, monkeypatch):
    """With two slots, a training-seed run's stage that waits for nothing of this preset's starts while this
    preset's first stage still runs (the slot it would leave idle), ready stages start in schedule order, and the
    stage over the seed runs starts only after every one of their stages is done."""
    from colalib.pipeline.stages import STUDY_SEEDS

    stages = {"s1": Stage("s1"), "s2": Stage("s2", ("s1",)), "agg": Stage("agg", ("s2",), seed_runs="s2")}
    root = _fake_repo(tmp_path / "repo", stages, preset="default")
    pipe = Pipeline("default", root=root, stages=stages)
    seeds = [f"default-seed{k}" for k in STUDY_SEEDS["default"]]
    got = [(p.preset.name, n, w) for p, n, w in runner.waits(runner.schedule(pipe))]
    assert got == [("default", "s1", set()), ("default", "s2", {("default", "s1")}),
                   *((s, n, set() if n == "s1" else {(s, "s1")}) for s in seeds for n in ("s1", "s2")),
                   ("default", "agg", {("default", "s2"), *((s, n) for s in seeds for n in ("s1", "s2"))})]
    monkeypatch.setenv("FAKE_SLEEP", "1.5")
    events = []
    times = runner.run(pipe, jobs=2, log=lambda line: events.append((time.monotonic(), line)))
    assert set(times) == {"s1", "s2", "agg"} | {f"{s}/{n}" for s in seeds for n in ("s1", "s2")}

    def at(run_stage, what):
        return next(t for t, line in events if line.startswith(f"[stages] {run_stage}: {what}"))

    started = [line.split()[1].rstrip(":") for _, line in events if line.endswith("running")]
    assert started[:2] == ["default/s1", f"{seeds[0]}/s1"]  # the first two ready ones, in schedule order
    assert at(f"{seeds[0]}/s1", "running") < at("default/s1", "done")  # the free slot did not wait
    assert at("default/agg", "running") > max(at(f"{s}/{n}", "done") for s in seeds for n in ("s1", "s2"))
    assert Pipeline("default", root=root, stages=stages).plan() == []
    # A stage one_run_at_a_time (stage 01's memory) never runs in two runs at once: the slot goes to another stage.
    stages["s1"] = Stage("s1", one_run_at_a_time=True)
    shutil.rmtree(root / "results")
    events.clear()
    runner.run(Pipeline("default", root=root, stages=stages), jobs=2,
               log=lambda line: events.append((time.monotonic(), line)))
    started = [line.split()[1].rstrip(":") for _, line in events if line.endswith("running")]
    assert started[:3] == ["default/s1", "default/s2", f"{seeds[0]}/s1"]  # the second slot waited
    spans = sorted((at(f"{r}/s1", "running"), at(f"{r}/s1", "done")) for r in ("default", *seeds))
    assert all(a_done <= b_start for (_, a_done), (b_start, _) in zip(spans, spans[1:]))  # one s1 at a time


def test_the_command_line_takes_stages_after_the_options(capsys):
    """``run|plan [--preset P] [--jobs N] [stages ...]``: stage names after the options, as the usage line shows
    them, are stages (argparse's plain parser refused them)."""
    assert runner.main(["plan", "--preset", "smoke", "--jobs", "1", "00_environment"]) == 0
    after = capsys.readouterr().out
    assert runner.main(["plan", "00_environment", "--preset", "smoke"]) == 0
    assert capsys.readouterr().out == after and "01_meta_training" not in after


def test_stage_killed_mid_run_leaves_nothing_trusted_then_reruns(tmp_path):
    """SIGTERM to the runner while a stage sleeps (``progress`` shows it in its last cell): no record, no
    manifest, no executed notebook, the kernel is gone; the next run finishes; a truncated output is then detected
    by its hash and recomputed."""
    root = _fake_repo(tmp_path)
    code = ("import sys; from pathlib import Path; from colalib.pipeline import runner; "
            "from colalib.pipeline.stages import Pipeline, Stage; "
            f"runner.run(Pipeline('smoke', root=Path({str(root)!r}), stages={{'s1': Stage('s1')}}))")
    env = {**os.environ, "FAKE_SLEEP": "120"}
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=root, env=env)
    deadline = time.time() + 90
    while not (root / "started_s1").exists():
        assert time.time() < deadline and proc.poll() is None, "the fake stage never started"
        time.sleep(0.2)
    assert runner.progress(_pipe(root))[0].startswith("smoke/s1: cell 3 of 3, written ")  # papermill's own file
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) != 0
    time.sleep(1.0)
    stage_dir = root / "results" / "smoke" / "s1"
    assert not (stage_dir / "manifest.json").exists() and not (stage_dir / "stage.json").exists()
    assert not (root / "results" / "smoke" / "notebooks" / "s1.ipynb").exists()
    pipe = _pipe(root)
    assert pipe.problems("s1") and pipe.plan(["s1"]) == ["s1"]
    os.environ.pop("FAKE_SLEEP", None)
    runner.run(pipe, ["s1"])
    assert pipe.problems("s1") == [] and pipe.plan(["s1"]) == []
    (stage_dir / "a.csv").write_text("x\n")  # truncated
    assert any("sha256" in p for p in pipe.problems("s1"))
    assert pipe.plan(["s1"]) == ["s1"]
    runner.run(pipe, ["s1"])
    assert pipe.problems("s1") == []


def test_a_stage_that_must_run_brings_back_missing_upstream_artifacts(tmp_path):
    root = _fake_repo(tmp_path)
    pipe = _pipe(root)
    runner.run(pipe)
    assert pipe.plan() == []  # a no-op rerun runs nothing
    assert pipe.missing_artifacts("s1") == ["s1/model.bin"]
    nb = nbformat.read(root / "notebooks" / "s2.ipynb", as_version=4)
    nb.cells[1].source += "\n# changed"
    nbformat.write(nb, root / "notebooks" / "s2.ipynb")
    # s1 is valid, but s2 needs its (unshipped) model; s3 then reruns on the new model too
    assert _pipe(root).plan() == ["s1", "s2", "s3"]
    (root / "results" / "smoke" / "s1" / "model.bin").write_bytes(b"w")
    assert _pipe(root).plan() == ["s2"]
    assert json.loads((root / "results" / "smoke" / "s1" / "stage.json").read_text())["key"] == pipe.key("s1")


def test_two_jobs_run_independent_stages_at_once_and_a_failure_lets_the_others_finish(tmp_path, monkeypatch):
    root = _fake_repo(tmp_path)
    monkeypatch.setenv("FAKE_SLEEP", "3")
    times = runner.run(_pipe(root), jobs=2)
    assert sorted(times) == ["s1", "s2", "s3"] and _pipe(root).plan() == []
    smoke = root / "results" / "smoke"
    # s2 and s3 both wait for s1 only: each started before the other had finished
    assert (root / "started_s3").stat().st_mtime < (smoke / "s2" / "manifest.json").stat().st_mtime
    assert (root / "started_s2").stat().st_mtime < (smoke / "s3" / "manifest.json").stat().st_mtime
    assert (root / "started_s2").stat().st_mtime >= (smoke / "s1" / "manifest.json").stat().st_mtime
    nb = nbformat.read(root / "notebooks" / "s2.ipynb", as_version=4)
    nb.cells[1].source += "\nraise RuntimeError('s2 breaks')"
    nbformat.write(nb, root / "notebooks" / "s2.ipynb")
    (smoke / "s3" / "a.csv").write_text("x\n")  # s3 must rerun too
    with pytest.raises(RuntimeError, match="stage s2 failed"):
        runner.run(_pipe(root), ["s2", "s3"], jobs=2)
    assert _pipe(root).problems("s2") and _pipe(root).problems("s3") == []
    with pytest.raises(ValueError, match="jobs must be >= 1, got 0"):
        runner.run(_pipe(root), jobs=0)


def test_unknown_stage_and_preset_name_the_choices(tmp_path):
    with pytest.raises(ValueError, match="unknown stage 'nope'"):
        _pipe(_fake_repo(tmp_path)).plan(["nope"])
    with pytest.raises(ValueError, match="unknown preset 'big'"):
        Pipeline("big")


def test_shipped_results_match_their_manifests():
    """Every shipped stage output (results/default, paper_figures) still has the sha256 its manifest records:
    a file edited or truncated after the run is caught here, not only by `make figures`."""
    pipe = Pipeline("default")
    checked = 0
    for name in STAGES:
        if not (pipe.stage_dir(name) / "stage.json").exists():
            continue
        assert pipe.output_problems(name) == [], name
        checked += 1
    if checked == 0:
        pytest.skip("no shipped stage records (results/default/*/stage.json)")


@pytest.mark.parametrize("preset, message", [
    ("tiny", "unknown preset 'tiny'; choose one of ['default', 'paper', 'smoke']"),
    ("paper", "no model 'theta_meta' for preset 'paper'; run `make figures PRESET=paper`"),
])
def test_a_stage_with_bad_input_stops_with_the_fix(tmp_path, preset, message):
    """A real stage notebook run with an unknown preset, or with its upstream results missing, stops in its first
    cells with a message that names the value and the fix (for a missing upstream: the make target)."""
    paper_dir = results.ROOT / "results" / "paper"
    existed = paper_dir.exists()
    out = tmp_path / "out.ipynb"
    proc = subprocess.run([*runner.PAPERMILL, "--no-progress-bar", "-k", "python3",
                           str(results.ROOT / "notebooks" / "05_k_tradeoff.ipynb"), str(out), "-p", "PRESET", preset],
                          capture_output=True, text=True, cwd=results.ROOT)
    if not existed and paper_dir.exists():  # the stage made its (empty) result folders before it stopped
        import shutil

        shutil.rmtree(paper_dir)
    assert proc.returncode != 0
    assert message in proc.stderr + out.read_text()


def test_compute_magic_runs_or_skips_and_errors_propagate():
    """%%compute runs its cell (a failing cell fails, a final expression is the cell's value) or, when shipped
    results are loaded, skips it."""
    from IPython.core.interactiveshell import InteractiveShell

    from colalib.pipeline.notebook import _register_compute_magic

    shell = InteractiveShell.instance()
    try:
        _register_compute_magic(False, "03_cola_vs_baselines")
        ok = shell.run_cell("%%compute\nx = 2\nx * 21")
        assert ok.success and ok.result == 42 and shell.user_ns["x"] == 2
        bad = shell.run_cell("%%compute\nraise ValueError('boom')")
        assert isinstance(bad.error_in_exec, ValueError)
        _register_compute_magic(True, "03_cola_vs_baselines")
        skipped = shell.run_cell("%%compute\ny = 1")
        assert skipped.success and "y" not in shell.user_ns
    finally:
        InteractiveShell.clear_instance()


def test_shipped_names_the_fix_when_results_cannot_be_loaded(tmp_path, monkeypatch):

    monkeypatch.setattr(results, "ROOT", tmp_path)
    (tmp_path / "notebooks").mkdir()
    (tmp_path / "notebooks" / "03_cola_vs_baselines.ipynb").write_text(json.dumps({"cells": []}))
    try:
        with pytest.raises(RuntimeError, match=r"RECOMPUTE = False.*never run.*make figures PRESET=smoke"):
            notebook.shipped("smoke", "03_cola_vs_baselines", recompute=False)
        assert notebook.shipped("smoke", "03_cola_vs_baselines") is False  # computes: nothing valid to load
        assert notebook.shipped("smoke", "03_cola_vs_baselines", recompute=True) is False
        with pytest.raises(ValueError, match="unknown stage 'nope'"):
            notebook.shipped("smoke", "nope")
    finally:
        results.set_read_only(False)


def test_read_only_mode_writes_nothing(tmp_path):
    results.set_read_only(True)
    try:
        results.write_csv(tmp_path / "a.csv", __import__("pandas").DataFrame({"x": [1]}))
        results.write_json(tmp_path / "m.json", {"a": 1})
    finally:
        results.set_read_only(False)
    assert list(tmp_path.iterdir()) == []
    results.write_json(tmp_path / "m.json", {"a": 1})
    assert (tmp_path / "m.json").exists()


def test_reuse_upstream_checks_seeds_and_cola_settings(tmp_path, monkeypatch):
    from colalib.pipeline.config import get_preset
    from colalib.pipeline.notebook import StageRun

    monkeypatch.setattr(results, "ROOT", tmp_path)
    up = tmp_path / "results" / "smoke" / "03_cola_vs_baselines"
    up.mkdir(parents=True)
    (up / "manifest.json").write_text(json.dumps({"seeds": [1, 2], "params": {"cola": {"K": 10, "max_kl": 0.05}},
                                                   "outputs": {}}))
    run = StageRun("04_filter_ablation", get_preset("smoke"), tmp_path, reuse=False)
    assert run.reuse_upstream("03_cola_vs_baselines", [1, 2], K=10, max_kl=0.05)["seeds"] == [1, 2]
    for seeds, cola in (([1, 3], {"K": 10}), ([1, 2], {"K": 5}), ([1, 2], {"max_kl": 0.2})):
        with pytest.raises(ValueError, match="rerun `make figures PRESET=smoke`"):
            run.reuse_upstream("03_cola_vs_baselines", seeds, **cola)


def test_editing_a_downstream_notebook_reruns_it_and_its_dependants_never_stage_01(tmp_path, smoke_run):
    """On the smoke results of this run (``make test`` makes them first), with the models present as a clone gets
    them shipped: editing notebook 05's code plans 05 and the report that reads it, and nothing upstream (no
    retraining)."""
    root = tmp_path / "clone"
    (root / "results").mkdir(parents=True)
    shutil.copytree(ROOT / "notebooks", root / "notebooks")
    (root / "colalib").symlink_to(ROOT / "colalib")
    shutil.copy(ROOT / "environment.lock", root / "environment.lock")
    shutil.copytree(ROOT / "results" / "smoke", root / "results" / "smoke", copy_function=os.link)
    assert Pipeline("smoke", root=root).plan() == []
    nb_path = root / "notebooks" / "05_k_tradeoff.ipynb"
    nb = nbformat.read(nb_path, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell('print("a reader edits the notebook")'))
    nbformat.write(nb, nb_path)
    assert Pipeline("smoke", root=root).plan() == ["05_k_tradeoff", "07_report", "08_seed_study"]


def test_the_shipped_models_are_what_the_downstream_notebooks_load():
    """Stage 01's artifacts (the models git ships for the default preset) are exactly the stage-01 models that the
    notebooks of stages 03-07 load, and .gitignore lets each of them (and stage 02's classifiers) into git."""
    import re

    from colalib.pipeline.stages import SHIPPED_MODELS

    loaded = set()
    for path in sorted((ROOT / "notebooks").glob("0[3-7]_*.py")):
        text = path.read_text()
        loaded |= set(re.findall(r'load_actor_critic\(preset, "(\w+)"\)', text))
        loaded |= set(re.findall(r'load_q\(preset, "(\w+)"\)', text))
    assert loaded == set(SHIPPED_MODELS)
    assert STAGES["01_meta_training"].artifacts == tuple(f"models/{m}.pt" for m in SHIPPED_MODELS)
    files = [f"results/default/{a}" for s in ("01_meta_training", "02_classifier") for a in STAGES[s].artifacts]
    ignored = subprocess.run(["git", "check-ignore", "--no-index", *files], cwd=ROOT, capture_output=True, text=True)
    assert ignored.stdout.split() == [], ignored.stdout
    # Stage 01's evaluation caches are let in too (stage 01 restarted on a new machine does not drive them again), and
    # so are the seed study's runs (default-seed1, -seed2). Its intermediate models (no later stage loads them), its
    # training checkpoints, other presets' models and anything else stay out.
    cache = [f"results/{run}/models/evaluations/{e}.0123456789abcdef.json"
             for run in ("default", "default-seed1", "default-seed2") for e in ("gate", "standing_car")]
    cache += [f"results/default-seed2/{a}" for s in ("01_meta_training", "02_classifier") for a in STAGES[s].artifacts]
    ignored = subprocess.run(["git", "check-ignore", "--no-index", *cache], cwd=ROOT, capture_output=True, text=True)
    assert ignored.stdout.split() == [], ignored.stdout
    intermediate = [f"results/{run}/models/{m}.pt" for run in ("default", "default-seed1", "default-seed2")
                    for m in ("dagger_student", "warmstart", "theta_c", "theta_r", "theta_c_clip", "theta_r_sign")]
    for out in (*intermediate, "results/default/models/theta_c.0123456789abcdef.ckpt",
                "results/default/models/other.pt", "results/default-seed3/models/theta_meta.pt",
                "results/default-seed1/models/warmstart.ckpt",
                "results/smoke/models/theta_meta.pt", "results/paper/models/theta_meta.pt",
                "results/smoke/models/evaluations/gate.0123456789abcdef.json",
                "results/default/models/evaluations/.gate.0123456789abcdef.json.k3j2x.tmp.json"):
        assert subprocess.run(["git", "check-ignore", "--no-index", out], cwd=ROOT,
                              capture_output=True).returncode == 0, out


def test_a_long_or_untimed_plan_needs_confirmation(tmp_path):
    """The prediction is each scheduled stage's last recorded seconds (``stage.json``), summed: under the limit it
    runs; over it, or with a stage never timed, the message names every stage with its prediction and the fix."""
    root = _fake_repo(tmp_path / "repo")
    pipe = _pipe(root)
    batches = runner.schedule(pipe)
    never = (None, "never timed here")
    assert runner.predicted(batches) == ({"smoke/s1": never, "smoke/s2": never, "smoke/s3": never}, 0)
    stop = runner.confirmation_needed(batches)
    assert "3 stages never timed here" in stop and "smoke/s2  (never timed here)" in stop and "CONFIRM=1" in stop
    for name, secs in (("s1", 600.0), ("s2", 900.0), ("s3", 300.0)):  # records of an earlier run (now stale)
        (root / "results" / "smoke" / name).mkdir(parents=True)
        (root / "results" / "smoke" / name / "stage.json").write_text(json.dumps({"seconds": secs, "key": "old"}))
    stages, total = runner.predicted(runner.schedule(_pipe(root)))
    assert stages == {f"smoke/{n}": (secs, "last record") for n, secs in (("s1", 600.0), ("s2", 900.0), ("s3", 300.0))}
    assert total == 1800.0
    assert runner.confirmation_needed(runner.schedule(_pipe(root)), max_minutes=30) is None  # exactly at the limit
    stop = runner.confirmation_needed(runner.schedule(_pipe(root)), max_minutes=29)
    assert stop.startswith("[stages] the plan (3 stages) would take long: predicted 0.5 h from the last records,")
    assert "  smoke/s2  (15.0 min, last record)" in stop


def test_make_figures_stops_before_a_long_plan_at_smoke(capsys, smoke_run):
    """At smoke with a lowered limit: `reproduce` (every stage again) prints the plan and exits 3 without running or
    deleting anything; with --confirm it would run (not run here: the plan is the whole smoke pipeline)."""
    models = ROOT / "results" / "smoke" / "models"
    before = sorted(p.name for p in models.iterdir())
    assert runner.main(["reproduce", "--preset", "smoke", "--confirm-minutes", "0.01"]) == 3
    out = capsys.readouterr().out
    assert "the plan (9 stages) would take long" in out and "smoke/01_meta_training  (" in out and "Nothing ran" in out
    assert sorted(p.name for p in models.iterdir()) == before
    assert all(not smoke_run.problems(s) for s in STAGES)
    assert runner.main(["run", "--preset", "smoke", "--confirm-minutes", "0.01"]) == 0  # valid: nothing planned


def test_plan_prints_each_stage_with_its_prediction_and_the_total(capsys, tmp_path, monkeypatch):
    root = _fake_repo(tmp_path / "repo")
    (root / "results" / "smoke" / "s1").mkdir(parents=True)
    (root / "results" / "smoke" / "s1" / "stage.json").write_text(json.dumps({"seconds": 90.0, "key": "old"}))
    monkeypatch.setattr(runner, "Pipeline", lambda preset: _pipe(root))
    assert runner.main(["plan", "--preset", "smoke"]) == 0
    assert capsys.readouterr().out.splitlines() == [
        "smoke/s1  (1.5 min, last record)", "smoke/s2  (never timed here)", "smoke/s3  (never timed here)",
        "predicted 0.0 h from the last records (+ 2 stages never timed here)"]


def test_progress_shows_the_running_cell_under_its_heading_and_what_it_printed_last(tmp_path):
    """``progress`` reads the partial notebooks of the run and of its training-seed runs: the running code cell
    (counted among code cells), the heading above it, the age of the file and the cell's last printed line (a tqdm
    bar's latest redraw); a notebook between cells says how many are done; a half-written file is skipped."""
    pipe = Pipeline("default", root=tmp_path, stages=FAKE_STAGES)
    nb = nbformat.v4.new_notebook()
    done, running, pending = (nbformat.v4.new_code_cell(src) for src in ("PRESET = 'default'", "x = 1", "y = 2"))
    done.metadata["papermill"], pending.metadata["papermill"] = {"status": "completed"}, {"status": "pending"}
    running.metadata["papermill"] = {"status": "running"}
    running.outputs = [nbformat.v4.new_output("stream", name="stderr", text="fit:   0%|\rfit:  50%| 5/10\r")]
    nb.cells = [nbformat.v4.new_markdown_cell("# Stage one"), done,
                nbformat.v4.new_markdown_cell("## Warm starts: DAgger\n\nThe students."), running, pending]
    part = runner._part(pipe, "s1")
    part.parent.mkdir(parents=True)
    nbformat.write(nb, part)
    os.utime(part, (1000.0, 1000.0))
    pending.metadata["papermill"], running.metadata["papermill"] = {"status": "completed"}, {"status": "completed"}
    seed_part = runner._part(Pipeline("default-seed1", root=tmp_path, stages=FAKE_STAGES), "s2")
    seed_part.parent.mkdir(parents=True)
    nbformat.write(nb, seed_part)
    os.utime(seed_part, (1000.0, 1000.0))
    runner._part(pipe, "s3").write_text('{"cells": [')  # caught mid-write
    assert runner.progress(pipe, now=1100.0) == [
        "default/s1: cell 2 of 3 (Warm starts: DAgger), written 100 s ago: fit:  50%| 5/10",
        "default-seed1/s2: between cells, 3 of 3 done, written 100 s ago"]
    assert runner.progress(Pipeline("smoke", root=tmp_path, stages=FAKE_STAGES)) == []
