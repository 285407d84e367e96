"""Measure a cold `make figures` the way a researcher meets it: a fresh clone of HEAD, no venv, no stale models.

    python3 tools/cold_figures.py [--preset default] [--workdir DIR] [--adopt] [--keep]

Clones the repository's HEAD, runs `make setup` and `make figures PRESET=<preset>` there, and writes
``results/benchmarks/make_figures_cold.json`` here (``--record``: another name, e.g. ``make_figures_noop.json``
for the run of a clone whose shipped results are valid, which should run nothing): total wall seconds, setup
seconds, each stage's seconds (from the clone's ``stage.json`` records) for the preset and every training-seed run
its stage 08 pools, which stages the last segment ran, the commit, the machine, and the rate of a fixed
single-thread workload before and after the run (``coldrun.PROBE``: how fast the machine was that day).

A default run that retrains stage 01 outlasts a session (hours at three training seeds). With ``--workdir DIR`` the
clone lives in ``DIR/repo`` and the run's ledger in ``DIR/cold_run.json``; started again with the same DIR after
the run was stopped (a session's end kills it), it continues in that clone where the pipeline left off (finished
stages are valid and skipped, RL runs resume from their checkpoints), and the ledger adds up the wall time of every
segment (written every ``coldrun.LEDGER_EVERY`` seconds, so a killed segment loses at most that much). Commits made
meanwhile are fine if they change no stage key (docs, tools, tests, docstrings: ``stage_keys``); otherwise it refuses,
unless ``--advance``: then it moves the clone to HEAD (``advance``: the ledger lists each commit with the segment it
starts at) and goes on there, as `make figures` does for a researcher who pulls new code: every stage whose key changed
reruns, and every model file whose key did not (its configuration, parents and code) is reused from the clone's
cache (``colalib.learn.modelfile.model_key``), so a commit that changes only a later stage retrains nothing.
Without ``--workdir`` the clone is a temporary folder, removed at the end unless ``--keep``.

A machine is not kept between sessions for sure (nothing outside the repository survives a new one), so a run that
outlasts several sessions is carried in the repository itself. ``--stop`` ends every process working in the clone
(its ``make figures``; the segment is recorded as unfinished), and ``--park`` then copies the clone's results into
this checkout, as ``--adopt`` does (the finished stages' records and outputs; of the model files, git ships only
those ``.gitignore`` names, the ones later stages load, and stage 01's evaluation caches), with the ledger as
``PARKED``, and the unshipped model files of a run whose stage 01 is in progress (students, warm starts, RL runs
and checkpoints, a DAgger student's rounds without their frames) under ``CARRIED``; commit them. Started on a
machine without DIR, the run goes on from the parked ledger in a fresh clone of HEAD, which holds the parked
results: the carried files go back into their folders, the pipeline skips every stage the results make valid and
reuses every model file whose key still matches (an RL run goes on from its last checkpoint, a DAgger student from
its last round, recording the earlier rounds' episodes again). The resume's setup is recorded apart
(``resume_setup_seconds``, not a researcher's cost), its commit in ``commits`` (``unparked``), and a HEAD whose stage
keys differ from those at the park needs ``--advance``. The run's end with ``--adopt`` removes
``PARKED`` and ``CARRIED``. ``--note TEXT`` (after ``--stop``) adds to the ledger what its records cannot say
(``note``; with ``--halted``: the run stopped on purpose and waits for a code change); the README prints it.

With ``--edit NAME`` (a stage notebook, e.g. ``05_k_tradeoff``) it first adds a code cell that computes nothing
to ``notebooks/NAME.ipynb`` in the clone (once; ``edit_notebook``), records what ``make plan`` then says would run
(``planned``), and after the run which stages it ran (``stages_run``, over all segments): the check that an edit of
one notebook reruns that stage and its dependants only, never stage 01. An edited clone's results are never adopted.

With ``--adopt`` it then copies the clone's results (``results/<preset>/`` and each training-seed run's folder,
models included, training checkpoints and partial notebooks not; for default and paper also ``paper_figures/``) into
this checkout, so the shipped results are exactly those of the measured run (``.gitignore`` decides which model
files git ships).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from coldrun import (  # noqa: E402
    _digests,
    _git,
    _setup,
    _speed_probe,
    _stages_run,
    _utc_now,
    _write_json,
    advance,
    clone_processes,
    edit_notebook,
    live_checkpoints,
    planned,
    run_folders,
    run_segment,
    stage_keys,
    stage_records,
    stage_seconds,
    stop,
    unshipped,
)

ROOT = Path(__file__).resolve().parent.parent
PARKED = Path("results/benchmarks/cold_run.json")
"""Where ``--park`` leaves the ledger of a stopped run in this checkout (committed beside the results it copies), and
where a run started without its workdir looks for one to go on from."""
CARRIED = Path("results/parked")
"""Where ``--park`` leaves the model files of a stage 01 in progress (``carry``); the run's end removes it."""
CHECKPOINT = re.compile(r"^([A-Za-z_]+\.[0-9a-f]{16})\.")
"""A training checkpoint's name (``colalib.learn.models``): ``<stem>.<key>.ckpt`` (a file, or a DAgger round folder)."""
CARRY_FILE_MB = 50
"""The largest file ``carry`` commits (RL checkpoints, students: < 20 MB; git hosts refuse files over 100 MB)."""


def open_ledger(work: Path, commit: str, preset: str) -> dict:
    """The ledger of the run in ``work`` (a new one, of ``commit``, for an empty folder). A ledger of another preset,
    or a clone without a ledger, raises, naming the fix; one of another commit is returned as it is (``main``
    resumes it only if that commit's stages have the keys of this checkout's, ``stage_keys``)."""
    path = work / "cold_run.json"
    if path.exists():
        ledger = json.loads(path.read_text())
        if ledger["preset"] != preset:
            raise SystemExit(f"{work} holds a cold run at preset {ledger['preset']!r}, not {preset!r}: pass a new "
                             f"--workdir, or delete {work}")
        return ledger
    if (work / "repo").exists():
        raise SystemExit(f"{work / 'repo'} exists without a ledger: pass a new --workdir, or delete {work}")
    return {"commit": commit, "preset": preset, "setup_seconds": None, "segments": [], "probe_before": None}


def parked_ledger(preset: str, edit: str | None) -> dict | None:
    """The ledger that ``park`` left in this checkout (``PARKED``), when it is of ``preset`` and the run is no
    ``--edit`` run; None when there is none. One of another preset raises, naming the fix."""
    path = ROOT / PARKED
    if not path.exists() or edit is not None:
        return None
    ledger = json.loads(path.read_text())
    if ledger["preset"] != preset:
        raise SystemExit(f"{PARKED} holds a parked cold run at preset {ledger['preset']!r}, not {preset!r}: finish "
                         f"it with --preset {ledger['preset']}, or git rm {PARKED}")
    return ledger


def unpark(ledger: dict, clone: Path, commit: str, keys_now: dict[str, str], advance_ok: bool) -> None:
    """Continue a parked run at ``commit`` in ``clone`` (a fresh clone of HEAD, which holds the parked results):
    refuse when HEAD's stage keys ``keys_now`` differ from those at the park and ``advance_ok`` is False; else put
    the carried model files back (``restore``) and record the commit in ``commits`` with the segment it starts at
    and the folders restored."""
    at_park = ledger["parks"][-1]["stage_keys"]
    if keys_now != at_park and not advance_ok:
        changed = sorted(k for k in set(at_park) | set(keys_now) if at_park.get(k) != keys_now.get(k))
        raise SystemExit(f"HEAD {commit[:12]} changed the stage keys of {changed} since the run was parked at "
                         f"{ledger['parks'][-1]['commit'][:12]}: pass --advance to rerun what changed")
    ledger.setdefault("commits", [{"commit": ledger["commit"], "from_segment": 0}])
    ledger["commits"].append({"commit": commit, "from_segment": len(ledger["segments"]), "unparked": True,
                              "restored": restore(clone)})
    ledger["commit"] = commit


def _stopped_ledger(work: Path) -> dict:
    """The ledger of the run in ``work``, for ``park`` and ``note`` to change: refuses while a process still works in
    its clone (the segment's script rewrites the ledger, and a park would copy results still being written)."""
    clone = work / "repo"
    if clone_processes(clone):
        raise SystemExit(f"processes still work in {clone}: stop them first (--stop)")
    return json.loads((work / "cold_run.json").read_text())


def park(work: Path, python: Path, preset: str) -> None:
    """Copy the stopped run's results into this checkout (``adopt``) and its ledger to ``PARKED``, with the commit
    and stage keys at the park (``parks``). Refuses while a process still works in the clone (``--stop``)."""
    clone = work / "repo"
    ledger = _stopped_ledger(work)
    ledger.setdefault("parks", []).append({
        "commit": ledger["commit"], "after_segment": len(ledger["segments"]),
        "utc": _utc_now(), "stage_keys": stage_keys(python, clone, preset)})
    folders = run_folders(python, clone, preset)
    adopt(clone, folders, preset)
    live = live_checkpoints(python, clone, folders)
    ledger["parks"][-1]["carried"] = carry(clone, folders, ledger, live)  # folder: what stayed behind
    (ROOT / PARKED).parent.mkdir(parents=True, exist_ok=True)
    _write_json(ROOT / PARKED, ledger)
    _write_json(work / "cold_run.json", ledger)
    print(f"parked the run of {work} in {PARKED} and results/: commit them")


def carry(clone: Path, folders: list[str], ledger: dict, live: dict[str, set[str]]) -> dict[str, list[str]]:
    """Copy into ``CARRIED`` (replacing an earlier park's) the model files ``.gitignore`` keeps out of git (``adopt``
    took the rest) of every run whose stage 01 is in progress (record unchanged since the run began), for a new
    machine to go on from (``restore``): students, warm starts, RL runs and checkpoints, a DAgger student's rounds
    (``colalib.learn.dagger_rounds`` records their frames again). Not a file being written, a round's frames
    (``*.npz``, ~0.9 GB at default), a file over ``CARRY_FILE_MB``, nor a checkpoint ``<stem>.<key>.*`` whose
    prefix is not in the run's ``live`` (``live_checkpoints``; None: keep all). Returns, per run, what stayed."""
    shutil.rmtree(ROOT / CARRIED, ignore_errors=True)
    ran = set(_stages_run(ledger, stage_records(clone, folders)) or ())
    carried = {}
    for folder in folders:
        models = clone / "results" / folder / "models"
        if f"{folder}/01_meta_training" in ran or not models.is_dir():
            continue
        files = [p.relative_to(models) for p in sorted(models.rglob("*"))
                 if p.is_file() and not any(part.startswith(".") for part in p.relative_to(models).parts)]
        carried[folder] = []
        for rel in unshipped(ROOT, f"results/{folder}/models", files):
            m = CHECKPOINT.match(rel.parts[0])
            stale = m is not None and live[folder] is not None and m[1] not in live[folder]
            if stale or rel.suffix == ".npz" or (models / rel).stat().st_size >= CARRY_FILE_MB * 2**20:
                carried[folder].append(rel.as_posix())
                continue
            (ROOT / CARRIED / folder / "models" / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(models / rel, ROOT / CARRIED / folder / "models" / rel)
    return carried


def restore(clone: Path) -> list[str]:
    """Copy the carried model files (``carry``) in a fresh clone of HEAD into its result folders, where the pipeline
    reuses each whose key still matches. Returns the folders restored."""
    restored = []
    for models in sorted((clone / CARRIED).glob("*/models")):
        shutil.copytree(models, clone / "results" / models.parent.name / "models", dirs_exist_ok=True)
        restored.append(models.parent.name)
    return restored


def settle(clone: Path, folders: list[str], preset: str) -> None:
    """The run is over: adopt its results and remove what its parks left here (``PARKED``, ``CARRIED``)."""
    adopt(clone, folders, preset)
    (ROOT / PARKED).unlink(missing_ok=True)
    shutil.rmtree(ROOT / CARRIED, ignore_errors=True)


def note(work: Path, text: str, halted: bool = False) -> None:
    """Add ``text`` to the ledger of the stopped run in ``work`` (``notes``, with the number of segments it follows):
    what the run's records cannot say themselves, e.g. stages a second runner ran in the same clone. ``halted``: the
    run was stopped on purpose (e.g. at a bar its models did not meet) and waits for a code change; the README's
    headline then says so. Numbers belong in the files the text points at, not in it. The README's record of the
    run prints the notes. Refuses while a process still works in the clone (its script rewrites the ledger)."""
    if not text.strip():
        raise SystemExit("--note needs a text, e.g. --note 'segment 2: ...'")
    ledger = _stopped_ledger(work)
    ledger.setdefault("notes", []).append({"after_segment": len(ledger["segments"]), "text": text.strip(),
                                           "utc": _utc_now(), **({"halted": True} if halted else {})})
    _write_json(work / "cold_run.json", ledger)


def adopt(clone: Path, folders: list[str], preset: str) -> None:
    """Copy the clone's result folders (models without training checkpoints, notebooks without the partial one of
    a stage in progress) and, for default and paper, its ``paper_figures/`` into this checkout."""
    for folder in folders:
        src, dst = clone / "results" / folder, ROOT / "results" / folder
        if not src.exists():
            continue
        dst.mkdir(parents=True, exist_ok=True)
        for item in src.iterdir():
            target = dst / item.name
            if target.exists():
                shutil.rmtree(target) if target.is_dir() else target.unlink()
            if item.is_dir():
                shutil.copytree(item, target, ignore=shutil.ignore_patterns("*.ckpt", ".*.tmp*", "*.part.ipynb"))
            else:
                shutil.copy2(item, target)
    if preset in ("default", "paper"):  # results.figure_dir: the others keep theirs in results/<preset>/
        shutil.copytree(clone / "paper_figures", ROOT / "paper_figures", dirs_exist_ok=True)
    print(f"adopted results/{{{','.join(folders)}}}/ (and paper_figures/ for default and paper) from {clone}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="default")
    p.add_argument("--workdir", type=Path, default=None,
                   help="keep the clone and the ledger here and resume a stopped run there")
    p.add_argument("--adopt", action="store_true", help="copy the clone's results into this checkout")
    p.add_argument("--keep", action="store_true", help="keep a temporary clone (its path is printed)")
    p.add_argument("--jobs", type=int, default=2, help="stages at a time (make figures JOBS=...)")
    p.add_argument("--advance", action="store_true",
                   help="when HEAD changed what the clone's stages compute, move the clone to HEAD and go on (the "
                        "stages that changed rerun; unchanged models are reused)")
    p.add_argument("--edit", metavar="NAME", default=None,
                   help="edit notebooks/NAME.ipynb in the clone first (a code cell that computes nothing) and record "
                        "which stages reran; never with --adopt")
    p.add_argument("--record", default=None,
                   help="file under results/benchmarks/ to write (default make_figures_cold.json, with --edit NAME "
                        "make_figures_edit_NAME.json; make_figures_noop.json: the run of a clone whose shipped results "
                        "are valid, which should run nothing)")
    p.add_argument("--stop", action="store_true",
                   help="end every process working in DIR's clone (the running segment is recorded as unfinished)")
    p.add_argument("--note", metavar="TEXT", default=None,
                   help="add TEXT to a stopped run's ledger (after --stop, before --park): what its records cannot "
                        "say, e.g. stages a second runner ran in the clone; the README's record prints it")
    p.add_argument("--halted", action="store_true",
                   help="with --note: the run was stopped on purpose (e.g. at a bar its models did not meet) and "
                        "waits for a code change; the README's headline says so")
    p.add_argument("--park", action="store_true",
                   help="copy a stopped run's results and ledger into this checkout (commit them), so that the run "
                        "goes on from them on another machine")
    args = p.parse_args(argv)
    if args.halted and args.note is None:
        raise SystemExit("--halted marks a note: use it with --note TEXT")
    if args.stop or args.park or args.note is not None:
        if args.workdir is None or not (args.workdir / "cold_run.json").exists():
            raise SystemExit("--stop, --note and --park need the --workdir DIR of a run (DIR/cold_run.json)")
        work = args.workdir.resolve()
        if args.stop:
            print(f"stopped {len(stop(work / 'repo'))} processes in {work / 'repo'}")
        if args.note is not None:
            note(work, args.note, args.halted)
        if args.park:
            park(work, work / "repo" / ".venv" / "bin" / "python", args.preset)
        return 0
    if args.record is None:
        args.record = f"make_figures_edit_{args.edit}.json" if args.edit else "make_figures_cold.json"
    if args.edit is not None:
        if args.adopt:
            raise SystemExit("--edit makes results of an edited notebook: they are never adopted; drop --adopt")
        if not (ROOT / "notebooks" / f"{args.edit}.ipynb").is_file():
            stems = sorted(f.stem for f in (ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
            raise SystemExit(f"--edit {args.edit!r}: no notebooks/{args.edit}.ipynb; choose from {stems}")
    commit = _git(ROOT, "rev-parse", "HEAD")
    work = args.workdir.resolve() if args.workdir else Path(tempfile.mkdtemp(prefix="cola-cold-"))
    work.mkdir(parents=True, exist_ok=True)
    clone, ledger_path = work / "repo", work / "cold_run.json"
    ledger = open_ledger(work, commit, args.preset)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("VIRTUAL_ENV", "PYTHONPATH"))}
    python = clone / ".venv" / "bin" / "python"
    if not clone.exists():
        subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
        parked = parked_ledger(args.preset, args.edit)
        if parked is not None:  # go on with the run parked in this checkout, on this new machine
            parked.setdefault("resume_setup_seconds", []).append(_setup(clone, env))
            unpark(parked, clone, commit, stage_keys(python, clone, args.preset), args.advance)
            ledger = parked
        _write_json(ledger_path, ledger)
    if _git(clone, "rev-parse", "HEAD") != ledger["commit"]:
        raise SystemExit(f"{clone} is not at its ledger's commit {ledger['commit'][:12]}: delete {work}")
    if ledger["setup_seconds"] is None:
        ledger["setup_seconds"] = _setup(clone, env)
        _write_json(ledger_path, ledger)
    if ledger["commit"] != commit and stage_keys(python, clone, args.preset) != stage_keys(python, ROOT, args.preset):
        if not args.advance:
            raise SystemExit(f"{work} holds a cold run of {ledger['commit'][:12]}, and HEAD {commit[:12]} changed "
                             f"what its stages compute: pass --advance to move the clone to HEAD and rerun what "
                             f"changed, or a new --workdir, or delete {work}")
        advance(clone, ledger, commit, ROOT)
        # a changed environment.lock reinstalls; else nothing to do
        ledger["setup_seconds"] = round(ledger["setup_seconds"] + _setup(clone, env), 1)
        _write_json(ledger_path, ledger)
    if ledger["probe_before"] is None:
        ledger["probe_before"] = _speed_probe(python, clone)
        _write_json(ledger_path, ledger)
    folders = run_folders(python, clone, args.preset)
    if ledger.get("edit") != args.edit and ledger["segments"]:
        raise SystemExit(f"{work} holds a run with --edit {ledger.get('edit')!r}, not {args.edit!r}: pass a new "
                         f"--workdir, or delete {work}")
    if not ledger["segments"]:  # the run's first segment: what it starts from
        ledger["edit"] = args.edit
        if args.edit is not None:
            edit_notebook(clone / "notebooks" / f"{args.edit}.ipynb")
        ledger["records_before"] = _digests(stage_records(clone, folders))
        ledger["planned"] = planned(python, clone, args.preset)
        _write_json(ledger_path, ledger)
    before = stage_records(clone, folders)
    run_segment(["make", "figures", f"PRESET={args.preset}", f"JOBS={args.jobs}", "CONFIRM=1"], clone, env, ledger,
                ledger_path)
    probe_after = _speed_probe(python, clone)  # the probes' seconds are not the researcher's
    total_s = ledger["setup_seconds"] + sum(s["seconds"] for s in ledger["segments"])
    after = stage_records(clone, folders)
    out = {"preset": args.preset, "commit": ledger["commit"], "commits": ledger.get("commits"),
           "total_seconds": round(total_s, 1),
           "setup_seconds": ledger["setup_seconds"], "stage_seconds": stage_seconds(after, args.preset),
           "seed_run_stage_seconds": {f: stage_seconds(after, f) for f in folders[1:]},
           "stages_run_last_segment": sorted(k for k in after if after[k] != before.get(k)),
           "edit": ledger.get("edit"), "planned": ledger.get("planned"), "stages_run": _stages_run(ledger, after),
           "segments": ledger["segments"], "parks": ledger.get("parks"),
           "resume_setup_seconds": ledger.get("resume_setup_seconds"), "notes": ledger.get("notes"),
           "jobs": args.jobs, "cpus": os.cpu_count(),
           "speed_probe_conv_per_s": {"before": ledger["probe_before"], "after": probe_after},
           "platform": platform.platform(), "finished_utc": _utc_now()}
    bench = ROOT / "results" / "benchmarks"
    bench.mkdir(parents=True, exist_ok=True)
    _write_json(bench / args.record, out)
    print(json.dumps(out, indent=2))
    if args.adopt:
        settle(clone, folders, args.preset)
    if args.keep or args.workdir:
        print(f"clone kept at {clone}")
    else:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
