"""tools/cold_figures.py: the ledger that lets a cold run outlast a session, and what --adopt copies."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

RL_CKPT = "theta_c.0123456789abcdef.ckpt"
"""An RL checkpoint of a key the checkout resumes (``live_checkpoints``)."""
ROUNDS, OLD_ROUNDS = "dagger_student.aaaaaaaaaaaaaaaa.ckpt", "dagger_student.bbbbbbbbbbbbbbbb.ckpt"
"""A DAgger student's round folder of that key, and one of another key."""


def test_ledger_resumes_its_own_run_and_refuses_another_preset(tool, tmp_path):
    cold = tool("cold_figures")
    ledger = cold.open_ledger(tmp_path, "a" * 40, "default")
    assert ledger == {"commit": "a" * 40, "preset": "default", "setup_seconds": None, "segments": [],
                      "probe_before": None}
    (tmp_path / "cold_run.json").write_text(json.dumps(ledger))
    assert cold.open_ledger(tmp_path, "a" * 40, "default") == ledger  # the same run: resumed
    # A later commit gets the run's own ledger back (main resumes it only if no stage key changed: stage_keys).
    assert cold.open_ledger(tmp_path, "b" * 40, "default")["commit"] == "a" * 40
    with pytest.raises(SystemExit, match="at preset 'default'"):
        cold.open_ledger(tmp_path, "a" * 40, "smoke")
    fresh = tmp_path / "other"
    (fresh / "repo").mkdir(parents=True)
    with pytest.raises(SystemExit, match="without a ledger"):
        cold.open_ledger(fresh, "a" * 40, "default")


def test_segments_add_up_and_a_failing_one_is_recorded(tool, tmp_path, monkeypatch):
    cold = tool("cold_figures")
    monkeypatch.setattr(sys.modules[cold.run_segment.__module__], "LEDGER_EVERY", 0.05)
    path = tmp_path / "cold_run.json"
    ledger = cold.open_ledger(tmp_path, "a" * 40, "default")
    cold.run_segment([sys.executable, "-c", "import time; time.sleep(0.3)"], tmp_path, {}, ledger, path)
    on_disk = json.loads(path.read_text())
    assert on_disk["segments"][0]["finished"] is True and 0.3 <= on_disk["segments"][0]["seconds"] < 30
    assert 0 <= on_disk["segments"][0]["load_avg_1min_mean"] < 1000  # sampled at the ledger writes
    # The peak resident memory of the processes working in the folder: a child holding 300 MB for a while is seen.
    hold = "import time; b = bytearray(300 * 2**20); b[::4096] = b'x' * len(b[::4096]); time.sleep(0.6)"
    cold.run_segment([sys.executable, "-c", hold], tmp_path, {}, ledger, path)
    peak = json.loads(path.read_text())["segments"][1]["peak_rss_gib"]
    assert 300 / 1024 <= peak < 2, peak
    with pytest.raises(subprocess.CalledProcessError):
        cold.run_segment([sys.executable, "-c", "raise SystemExit(3)"], tmp_path, {}, ledger, path)
    on_disk = json.loads(path.read_text())
    assert [s["finished"] for s in on_disk["segments"]] == [True, True, False]


def test_adopt_copies_models_but_not_checkpoints_or_partial_notebooks(tool, tmp_path, monkeypatch):
    cold = tool("cold_figures")
    clone, here = tmp_path / "clone", tmp_path / "here"
    for folder in ("default", "default-seed1"):
        models = clone / "results" / folder / "models"
        models.mkdir(parents=True)
        (models / "theta_meta.pt").write_text(f"new {folder}")
        (models / RL_CKPT).write_text("checkpoint")
        (clone / "results" / folder / "01_meta_training").mkdir()
        (clone / "results" / folder / "01_meta_training" / "competence.csv").write_text("new")
        (clone / "results" / folder / "notebooks").mkdir()
        (clone / "results" / folder / "notebooks" / "00_environment.ipynb").write_text("executed")
        (clone / "results" / folder / "notebooks" / ".01_meta_training.ipynb.part.ipynb").write_text("in progress")
    (clone / "paper_figures").mkdir()
    (clone / "paper_figures" / "claims.md").write_text("new claims")
    (here / "results" / "default" / "01_meta_training").mkdir(parents=True)
    (here / "results" / "default" / "01_meta_training" / "stale.csv").write_text("old")
    monkeypatch.setattr(cold, "ROOT", here)
    cold.adopt(clone, ["default", "default-seed1", "default-seed2"], "default")
    for folder in ("default", "default-seed1"):
        assert (here / "results" / folder / "models" / "theta_meta.pt").read_text() == f"new {folder}"
        assert not (here / "results" / folder / "models" / RL_CKPT).exists()
        assert (here / "results" / folder / "01_meta_training" / "competence.csv").read_text() == "new"
        assert [f.name for f in (here / "results" / folder / "notebooks").iterdir()] == ["00_environment.ipynb"]
    assert not (here / "results" / "default" / "01_meta_training" / "stale.csv").exists()  # a stage is replaced
    assert not (here / "results" / "default-seed2").exists()  # a folder the run did not write is left alone
    assert (here / "paper_figures" / "claims.md").read_text() == "new claims"


def test_stage_keys_are_the_pipelines(tool):
    cold = tool("cold_figures")
    from colalib.pipeline.stages import STAGES, Pipeline

    root = Path(cold.ROOT)
    keys = cold.stage_keys(Path(sys.executable), root, "smoke")
    pipe = Pipeline("smoke", root=root)
    assert keys == {name: pipe.key(name) for name in STAGES}


def test_planned_is_the_runners_schedule(tool, smoke_run):  # smoke_run: the smoke results must not change meanwhile
    """What --edit records as planned: the schedule as <run>/<stage>, and an empty list (not the words of
    `make plan`'s "nothing to run") when nothing would run, as for smoke after `make test`'s smoke stages and for
    the shipped default results while they are valid."""
    from colalib.pipeline import runner
    from colalib.pipeline.stages import Pipeline

    cold = tool("cold_figures")
    root = Path(cold.ROOT)
    for preset in ("smoke", "default"):
        expected = [f"{p.preset.name}/{n}" for p, names in runner.schedule(Pipeline(preset, root=root))
                    for n in names]
        assert cold.planned(Path(sys.executable), root, preset) == expected, preset


def test_stage_records_tell_which_stages_a_run_wrote(tool, tmp_path):
    cold = tool("cold_figures")
    for folder, stage in (("default", "00_environment"), ("default", "05_k_tradeoff"), ("default-seed1", "07_report")):
        (tmp_path / "results" / folder / stage).mkdir(parents=True)
        (tmp_path / "results" / folder / stage / "stage.json").write_text('{"seconds": 1}')
    before = cold.stage_records(tmp_path, ["default", "default-seed1"])
    assert sorted(before) == ["default-seed1/07_report", "default/00_environment", "default/05_k_tradeoff"]
    (tmp_path / "results" / "default" / "05_k_tradeoff" / "stage.json").write_text('{"seconds": 2}')
    after = cold.stage_records(tmp_path, ["default", "default-seed1"])
    assert sorted(k for k in after if after[k] != before.get(k)) == ["default/05_k_tradeoff"]
    assert cold.stage_seconds(after, "default") == {"00_environment": 1, "05_k_tradeoff": 2}
    assert cold.stage_seconds(after, "default-seed1") == {"07_report": 1}


def test_edit_adds_one_code_cell_that_changes_the_stage_key_once(tool, tmp_path):
    """--edit's notebook edit: a valid notebook with one more code cell, so its stage reruns; applied twice (a run
    resumed), it is there once."""
    import nbformat

    from colalib.pipeline import results
    from colalib.pipeline.stages import Pipeline, Stage

    cold = tool("cold_figures")
    root = tmp_path / "repo"
    (root / "notebooks").mkdir(parents=True)
    (root / "colalib").mkdir()
    nb_path = root / "notebooks" / "05_k_tradeoff.ipynb"
    nb_path.write_bytes((results.ROOT / "notebooks" / "05_k_tradeoff.ipynb").read_bytes())
    stages = {"05_k_tradeoff": Stage("05_k_tradeoff")}
    key = Pipeline("smoke", root=root, stages=stages).key("05_k_tradeoff")
    cells = len(nbformat.read(nb_path, as_version=4).cells)
    assert cold.edit_notebook(nb_path) is True
    nb = nbformat.read(nb_path, as_version=4)
    nbformat.validate(nb)
    assert len(nb.cells) == cells + 1 and nb.cells[-1].source == sys.modules[cold.edit_notebook.__module__].EDIT_CELL
    assert Pipeline("smoke", root=root, stages=stages).key("05_k_tradeoff") != key
    text = nb_path.read_text()
    assert cold.edit_notebook(nb_path) is False and nb_path.read_text() == text


def test_edit_refuses_adopt_and_names_the_notebooks(tool):
    cold = tool("cold_figures")
    with pytest.raises(SystemExit, match="never adopted"):
        cold.main(["--edit", "05_k_tradeoff", "--adopt"])
    with pytest.raises(SystemExit, match=r"no notebooks/05_k\.ipynb; choose from \[.*'05_k_tradeoff'"):
        cold.main(["--edit", "05_k"])


def test_stages_run_counts_every_segment_of_the_run(tool, tmp_path):
    """stages_run compares the records after the run with those the ledger kept at its first segment, so a stage
    run in an earlier segment counts; a ledger from before they were kept gives None."""
    import hashlib

    cold = tool("cold_figures")
    before = {"default/05_k_tradeoff": "a", "default/01_meta_training": "m"}
    ledger = {"records_before": {k: hashlib.sha256(v.encode()).hexdigest() for k, v in before.items()}}
    after = {"default/05_k_tradeoff": "b", "default/01_meta_training": "m", "default-seed1/07_report": "new"}
    assert cold._stages_run(ledger, after) == ["default-seed1/07_report", "default/05_k_tradeoff"]
    assert cold._stages_run({}, after) is None


def test_advance_moves_a_clean_clone_to_the_commit_and_the_ledger_lists_both(tool, tmp_path):
    cold = tool("cold_figures")
    here, clone = tmp_path / "here", tmp_path / "clone"
    here.mkdir()

    def git(cwd, *args):
        return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=cwd, check=True,
                              capture_output=True, text=True).stdout.strip()

    git(here, "init", "-q")
    (here / "stage.py").write_text("x = 1\n")
    (here / "results").mkdir()
    (here / "results" / "out.csv").write_text("a\n")
    git(here, "add", ".")
    git(here, "commit", "-qm", "first")
    first = git(here, "rev-parse", "HEAD")
    git(tmp_path, "clone", "-q", str(here), str(clone))
    (here / "stage.py").write_text("x = 2\n")
    (here / "results" / "out.csv").write_text("a park's copy\n")  # the commit ships other versions of the outputs
    (here / "results" / "new.csv").write_text("a park's copy\n")
    (here / "results" / "parked.ckpt").write_text("carried\n")
    git(here, "add", ".")
    git(here, "commit", "-qm", "second")
    second = git(here, "rev-parse", "HEAD")
    ledger = {**cold.open_ledger(tmp_path / "w", first, "default"), "segments": [{"seconds": 5.0}] * 3}
    (clone / "results" / "out.csv").write_text("the run's output\n")  # outputs are no local change of code
    (clone / "results" / "new.csv").write_text("the run's output\n")  # untracked in the clone
    cold.advance(clone, ledger, second, here)
    assert (clone / "results" / "out.csv").read_text() == "the run's output\n"
    assert (clone / "results" / "new.csv").read_text() == "the run's output\n"
    assert not (clone / "results" / "parked.ckpt").exists()  # the outputs stay exactly as they were
    assert not (tmp_path / "advance-outputs").exists()
    assert git(clone, "rev-parse", "HEAD") == second and (clone / "stage.py").read_text() == "x = 2\n"
    assert ledger["commit"] == second
    assert ledger["commits"] == [{"commit": first, "from_segment": 0}, {"commit": second, "from_segment": 3}]
    (tmp_path / "advance-outputs").mkdir()  # an advance that did not finish is never run over
    with pytest.raises(SystemExit, match="did not finish"):
        cold.advance(clone, ledger, first, here)
    (clone / "stage.py").write_text("x = 3\n")  # an edited clone (--edit) never advances
    with pytest.raises(SystemExit, match="has local changes"):
        cold.advance(clone, ledger, first, here)


def _parked_run(cold, tmp_path, monkeypatch, keys):
    """A stopped run in ``tmp_path/work`` with one finished stage and a model file, and this checkout in
    ``tmp_path/here``."""
    work, here = tmp_path / "work", tmp_path / "here"
    work.mkdir()
    ledger = {**cold.open_ledger(work, "a" * 40, "default"), "setup_seconds": 9.0}
    stage = work / "repo" / "results" / "default" / "00_environment"
    stage.mkdir(parents=True)
    (stage / "stage.json").write_text('{"seconds": 1.0}')
    (work / "repo" / "results" / "default" / "models").mkdir()
    (work / "repo" / "results" / "default" / "models" / "warmstart.pt").write_text("weights")
    (work / "repo" / "results" / "default" / "models" / RL_CKPT).write_text("checkpoint")
    (work / "repo" / "paper_figures").mkdir()
    ledger["segments"].append({"seconds": 100.0, "finished": False})
    (work / "cold_run.json").write_text(json.dumps(ledger))
    here.mkdir()
    subprocess.run(["git", "init", "-q", str(here)], check=True)  # a checkout with the project's .gitignore
    shutil.copy(Path(__file__).resolve().parents[1] / ".gitignore", here / ".gitignore")
    monkeypatch.setattr(cold, "ROOT", here)
    monkeypatch.setattr(cold, "stage_keys", lambda python, root, preset: dict(keys))
    monkeypatch.setattr(cold, "run_folders", lambda python, clone, preset: ["default", "default-seed1"])
    monkeypatch.setattr(cold, "live_checkpoints", lambda python, clone, runs: {
        "default": {RL_CKPT[:-5], ROUNDS[:-5]}, "default-seed1": set()})
    return work, here


def test_park_carries_a_stopped_run_into_the_checkout_and_a_new_machine_goes_on_from_it(tool, tmp_path,
                                                                                          monkeypatch):
    cold = tool("cold_figures")
    work, here = _parked_run(cold, tmp_path, monkeypatch, {"00_environment": "k0", "01_meta_training": "k1"})
    cold.park(work, Path(sys.executable), "default")
    assert (here / "results/default/00_environment/stage.json").read_text() == '{"seconds": 1.0}'
    assert (here / "results/default/models/warmstart.pt").read_text() == "weights"
    assert not (here / f"results/default/models/{RL_CKPT}").exists()  # checkpoints are carried apart
    parked = cold.parked_ledger("default", None)
    assert parked["parks"] == [{"commit": "a" * 40, "after_segment": 1, "utc": parked["parks"][0]["utc"],
                                "stage_keys": {"00_environment": "k0", "01_meta_training": "k1"},
                                "carried": {"default": []}}]
    assert json.loads((work / "cold_run.json").read_text()) == parked  # the kept machine's ledger knows it too
    assert cold.parked_ledger("default", "05_k_tradeoff") is None  # an --edit run starts its own
    with pytest.raises(SystemExit, match="at preset 'default', not 'smoke'"):
        cold.parked_ledger("smoke", None)
    # On the new machine, HEAD (which holds the parked results) goes on with the same keys...
    cold.unpark(parked, tmp_path / "new", "b" * 40, {"00_environment": "k0", "01_meta_training": "k1"},
                advance_ok=False)
    assert parked["commit"] == "b" * 40 and parked["setup_seconds"] == 9.0
    assert parked["commits"] == [{"commit": "a" * 40, "from_segment": 0},
                                 {"commit": "b" * 40, "from_segment": 1, "unparked": True, "restored": []}]
    # ...and one that changed a stage's key needs --advance.
    with pytest.raises(SystemExit, match=r"changed the stage keys of \['01_meta_training'\]"):
        cold.unpark(cold.parked_ledger("default", None), tmp_path / "new", "c" * 40, {"00_environment": "k0",
                                                                    "01_meta_training": "new"}, advance_ok=False)
    cold.unpark(again := cold.parked_ledger("default", None), tmp_path / "new", "c" * 40,
                {"00_environment": "k0", "01_meta_training": "new"}, advance_ok=True)
    assert again["commit"] == "c" * 40


def test_park_carries_a_stage_01_in_progress_and_a_new_machine_restores_it(tool, tmp_path, monkeypatch):
    cold = tool("cold_figures")
    work, here = _parked_run(cold, tmp_path, monkeypatch, {})
    clone = work / "repo"
    # default's stage 01 is in progress: a warm start, a DAgger round folder and an RL checkpoint are on disk;
    # default-seed1's stage 01 finished in this run (its record is new since the run began).
    rounds = clone / f"results/default/models/{ROUNDS}"
    rounds.mkdir()
    (rounds / "round_0.npz").write_text("frames")
    (rounds / "student_0.pt").write_text("round 0's student")
    (rounds / "state.pt").write_text("state")
    stale = clone / f"results/default/models/{OLD_ROUNDS}"  # another key's rounds (an --advance's)
    stale.mkdir()
    (stale / "student_0.pt").write_text("another key's student")
    (clone / "results/default/models/.theta_r.pt.tmp1").write_text("half written")
    (clone / "results/default/models/evaluations").mkdir()
    (clone / "results/default/models/evaluations/gate.k.json").write_text("{}")
    (clone / "results/default/models/theta_meta.pt").write_text("shipped weights")
    seed1 = clone / "results/default-seed1"
    (seed1 / "01_meta_training").mkdir(parents=True)
    (seed1 / "01_meta_training/stage.json").write_text('{"seconds": 5.0}')
    (seed1 / "models").mkdir()
    (seed1 / "models/warmstart.pt").write_text("seed 1 weights")
    ledger = json.loads((work / "cold_run.json").read_text())
    ledger["records_before"] = {}
    (work / "cold_run.json").write_text(json.dumps(ledger))
    (here / cold.CARRIED / "default-seed2" / "models").mkdir(parents=True)  # an earlier park's, now stale
    monkeypatch.setattr(cold, "CARRY_FILE_MB", 1)
    (clone / "results/default/models/huge.pt").write_bytes(b"x" * 2**20)
    cold.park(work, Path(sys.executable), "default")
    carried = here / cold.CARRIED
    assert sorted(p.relative_to(carried).as_posix() for p in carried.rglob("*") if p.is_file()) == [
        f"default/models/{ROUNDS}/state.pt", f"default/models/{ROUNDS}/student_0.pt",
        f"default/models/{RL_CKPT}", "default/models/warmstart.pt"]
    assert not (carried / "default-seed2").exists() and not (carried / "default-seed1").exists()
    # Neither what git ships from models/ (the evaluations, theta_meta.pt: adopted), nor a file being written, nor
    # a DAgger round's frames, a file too big for git or another key's checkpoint; the last three are named.
    assert (here / "results/default/models/theta_meta.pt").read_text() == "shipped weights"
    assert cold.parked_ledger("default", None)["parks"][-1]["carried"] == {
        "default": [f"{ROUNDS}/round_0.npz", f"{OLD_ROUNDS}/student_0.pt", "huge.pt"]}
    # A new machine's fresh clone of HEAD holds the carried folder: restore puts its files back where they were.
    fresh = tmp_path / "fresh"
    shutil.copytree(here, fresh)
    parked = cold.parked_ledger("default", None)
    cold.unpark(parked, fresh, "b" * 40, {}, advance_ok=False)
    assert parked["commits"][-1]["restored"] == ["default"]
    assert (fresh / f"results/default/models/{RL_CKPT}").read_text() == "checkpoint"
    assert (fresh / "results/default/models/warmstart.pt").read_text() == "weights"
    assert (fresh / f"results/default/models/{ROUNDS}/student_0.pt").read_text() == "round 0's student"
    assert cold.restore(tmp_path / "empty") == []
    # The run's end adopts its results and removes what the parks left.
    cold.settle(clone, ["default", "default-seed1"], "default")
    assert not (here / cold.PARKED).exists() and not carried.exists()
    assert (here / "results/default-seed1/01_meta_training/stage.json").read_text() == '{"seconds": 5.0}'


def test_git_ships_the_carried_model_files(tmp_path):
    """``.gitignore`` keeps stage 01's intermediate files out of ``results/<run>/models/`` but not out of the park's
    ``results/parked/<run>/models/``."""
    root = Path(__file__).resolve().parents[1]
    paths = [f"results/parked/default/models/{RL_CKPT}", "results/parked/default/models/warmstart.pt",
             f"results/parked/default-seed1/models/{ROUNDS}/round_0.npz",
             "results/default/models/warmstart.pt"]
    out = subprocess.run(["git", "check-ignore", "--no-index", *paths], cwd=root, capture_output=True, text=True)
    assert out.stdout.split() == ["results/default/models/warmstart.pt"], out


def test_park_refuses_while_the_run_still_works_in_the_clone(tool, tmp_path, monkeypatch):
    cold = tool("cold_figures")
    work, here = _parked_run(cold, tmp_path, monkeypatch, {})
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], cwd=work / "repo")
    try:
        with pytest.raises(SystemExit, match="stop them first"):
            cold.park(work, Path(sys.executable), "default")
    finally:
        proc.kill()
        proc.wait()
    assert not (here / cold.PARKED).exists()


def test_stop_ends_every_process_working_in_the_clone_and_no_other(tool, tmp_path, monkeypatch):
    cold = tool("cold_figures")
    monkeypatch.setattr(sys.modules[cold.stop.__module__], "STOP_GRACE", 1.0)
    clone, elsewhere = tmp_path / "repo", tmp_path / "other"
    (clone / "results").mkdir(parents=True)
    elsewhere.mkdir()
    sleep = [sys.executable, "-c", "import time; time.sleep(60)"]
    deaf = [sys.executable, "-c", "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
            "print('ready', flush=True); time.sleep(60)"]
    inside = [subprocess.Popen(sleep, cwd=clone),
              subprocess.Popen(deaf, cwd=clone / "results", stdout=subprocess.PIPE, text=True)]
    outside = subprocess.Popen(sleep, cwd=elsewhere)
    try:
        assert inside[1].stdout.readline().strip() == "ready"  # its SIGTERM handler is set
        assert sorted(cold.clone_processes(clone)) == sorted(p.pid for p in inside)
        assert sorted(cold.stop(clone)) == sorted(p.pid for p in inside)
        assert [p.wait(timeout=10) for p in inside] == [-15, -9]  # the deaf one needed SIGKILL
        assert outside.poll() is None and cold.clone_processes(clone) == []
    finally:
        for p in (*inside, outside):
            p.kill()
            p.wait()


def test_stop_note_and_park_need_a_run_folder(tool, tmp_path):
    cold = tool("cold_figures")
    with pytest.raises(SystemExit, match="need the --workdir DIR of a run"):
        cold.main(["--park"])
    with pytest.raises(SystemExit, match="need the --workdir DIR of a run"):
        cold.main(["--stop", "--workdir", str(tmp_path)])
    with pytest.raises(SystemExit, match="need the --workdir DIR of a run"):
        cold.main(["--note", "text"])


def test_note_goes_into_the_stopped_runs_ledger_and_the_park_carries_it(tool, tmp_path, monkeypatch):
    cold = tool("cold_figures")
    work, here = _parked_run(cold, tmp_path, monkeypatch, {})
    cold.main(["--workdir", str(work), "--note", " seeds 1 and 2 ran 00 and 02 in a second runner ", "--park"])
    parked = cold.parked_ledger("default", None)
    assert parked["notes"] == [{"after_segment": 1, "text": "seeds 1 and 2 ran 00 and 02 in a second runner",
                                "utc": parked["notes"][0]["utc"]}]
    assert parked["parks"][0]["after_segment"] == 1
    with pytest.raises(SystemExit, match="--note needs a text"):
        cold.note(work, "  ")
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], cwd=work / "repo")
    try:
        with pytest.raises(SystemExit, match="stop them first"):
            cold.note(work, "too early")
    finally:
        proc.kill()
        proc.wait()
    assert len(json.loads((work / "cold_run.json").read_text())["notes"]) == 1
    with pytest.raises(SystemExit, match="use it with --note TEXT"):
        cold.main(["--workdir", str(work), "--halted"])
    cold.main(["--workdir", str(work), "--note", "stopped at a bar", "--halted"])
    last = json.loads((work / "cold_run.json").read_text())["notes"][-1]
    assert (last["text"], last["halted"]) == ("stopped at a bar", True)


def test_live_checkpoints_names_the_checkpoints_the_pipeline_would_resume(tool, smoke_run):
    """The clone-side code of ``coldrun.live_checkpoints`` (a string run by the clone's Python) names the DAgger
    students' round folders and the RL checkpoints ``colalib.learn.models`` writes, from the same key functions, and
    for a run whose stage 00 has not chosen its experts says None instead of choosing them (``paper``: never run
    here, minutes if it were)."""
    from colalib.learn import models, roles

    paper = smoke_run.root / "results/paper"
    made = not paper.exists()
    live = tool("coldrun").live_checkpoints(Path(sys.executable), smoke_run.root, ["smoke", "paper"])
    if made:  # the key functions make results/paper/models/ to look in
        shutil.rmtree(paper)
    preset = smoke_run.preset
    expected = {f"{models.warm_file(r, 'dagger_student')}.{models.student_key(preset, r)}" for r in roles.ROLE_WEATHERS}
    for name in roles.RL_MODELS:
        init = models.warmstart_key(preset, roles.warm_role(preset, name))
        _, key, stem = models._rl_plan(preset, name, "aligned", init)
        expected.add(f"{stem}.{key}")
    assert expected <= live["smoke"] and all(tool("cold_figures").CHECKPOINT.match(f"{n}.ckpt") for n in live["smoke"])
    assert live["paper"] is None
