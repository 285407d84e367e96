"""The clone a timed cold run works in (``tools/cold_figures.py``): its processes (find, stop), its segments (run,
with the ledger written as it goes), the stage keys and schedule its pipeline sees, which stages a segment ran, and
the machine-speed probe that makes cold times of different days comparable.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

LEDGER_EVERY = 30.0
"""Seconds between two writes of the running segment's wall time to the ledger."""


STOP_GRACE = 15.0
"""Seconds ``stop`` waits after SIGTERM before it sends SIGKILL to what is left."""


PROBE = """
import time, torch
torch.set_num_threads(1)
torch.manual_seed(0)
conv = torch.nn.Conv2d(6, 32, 8, stride=4)
x = torch.rand(32, 6, 84, 84)
n, t0 = 0, time.perf_counter()
with torch.no_grad():
    while time.perf_counter() - t0 < 10.0:
        conv(x)
        n += 1
print(n / (time.perf_counter() - t0))
"""
"""A fixed single-thread workload (the actor's first convolution on a batch of 32): its rate before and after
the run says how fast this machine was, so cold times measured on different days can be compared."""


def _speed_probe(python: Path, cwd: Path) -> float:
    out = subprocess.run([str(python), "-c", PROBE], cwd=cwd, capture_output=True, text=True, check=True)
    return round(float(out.stdout.strip()), 1)


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def _git(cwd: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()


def unshipped(root: Path, folder: str, files: list[Path]) -> list[Path]:
    """Those of ``files`` (relative to ``folder`` of the checkout ``root``) that its ``.gitignore`` keeps out of
    git."""
    paths = [f"{folder}/{f.as_posix()}" for f in files]
    out = subprocess.run(["git", "check-ignore", "--no-index", "--stdin"], cwd=root, input="\n".join(paths),
                         capture_output=True, text=True)
    if out.returncode not in (0, 1):  # 1: none is ignored
        raise SystemExit(f"git check-ignore failed in {root} (not a git checkout?): {out.stderr.strip()}")
    ignored = set(out.stdout.splitlines())
    return [f for f, path in zip(files, paths) if path in ignored]


def _utc_now() -> str:
    """Now, as the ledger and the record write it: ``2026-12-21T20:20:40Z``."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _setup(clone: Path, env: dict) -> float:
    """`make setup` in the clone; its wall seconds."""
    start = time.perf_counter()
    subprocess.run(["make", "setup"], cwd=clone, env=env, check=True)
    return round(time.perf_counter() - start, 1)


def clone_processes(clone: Path) -> list[int]:
    """Pids of the processes whose working directory is inside ``clone`` (the run's make, pipeline, papermill,
    kernels and their workers: a kernel's joblib workers sit in a process group of their own, so stopping by
    group misses them)."""
    pids, root = [], str(clone.resolve())
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            cwd = os.readlink(proc / "cwd")
        except OSError:  # gone meanwhile, or not ours to read
            continue
        if cwd == root or cwd.startswith(root + os.sep):
            pids.append(int(proc.name))
    return pids


def tree_rss_gib(pids: list[int]) -> float:
    """The summed resident memory (VmRSS) of ``pids``, GiB: an upper bound of what they hold (pages shared between
    them, e.g. torch's libraries in every worker, count once per process)."""
    kib = 0
    for pid in pids:
        try:
            status = Path(f"/proc/{pid}/status").read_text()
        except OSError:  # gone meanwhile
            continue
        kib += next((int(line.split()[1]) for line in status.splitlines() if line.startswith("VmRSS:")), 0)
    return kib / 2**20


def stop(clone: Path) -> list[int]:
    """End every process working in ``clone``: SIGTERM, then SIGKILL to those left after ``STOP_GRACE`` seconds.
    The script running the segment sees its `make figures` fail and records the segment as unfinished. Returns the
    pids it signalled."""
    pids = clone_processes(clone)
    for pid in pids:
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + STOP_GRACE
    while clone_processes(clone) and time.monotonic() < deadline:
        time.sleep(0.5)
    for pid in clone_processes(clone):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return pids


EDIT_CELL = "# tools/cold_figures.py --edit: a code edit that changes no result\n_cold_figures_edit = None"
"""The code cell ``edit_notebook`` appends: it changes the notebook's code (so its stage key) and nothing it
computes."""


def edit_notebook(path: Path) -> bool:
    """Append ``EDIT_CELL`` to the notebook at ``path`` unless it is there already; True when it was added."""
    nb = json.loads(path.read_text())
    if any(c["cell_type"] == "code" and "".join(c["source"]) == EDIT_CELL for c in nb["cells"]):
        return False
    cell = {"cell_type": "code", "execution_count": None, "metadata": {}, "outputs": [], "source": EDIT_CELL}
    if nb.get("nbformat_minor", 0) >= 5 and nb["nbformat"] == 4:
        cell["id"] = "cold-figures-edit"
    nb["cells"].append(cell)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(nb, indent=1) + "\n")
    os.replace(tmp, path)
    return True


def stage_keys(python: Path, root: Path, preset: str) -> dict[str, str]:
    """Every stage's key (``colalib.pipeline.stages.Pipeline.key``: the code it runs, the preset, the upstream and
    training-seed runs' keys) for the checkout at ``root``, computed by ``python`` (a venv with the project)."""
    code = ("import json, sys; from pathlib import Path; from colalib.pipeline.stages import STAGES, Pipeline; "
            "p = Pipeline(sys.argv[1], root=Path(sys.argv[2])); print(json.dumps({n: p.key(n) for n in STAGES}))")
    out = subprocess.run([str(python), "-c", code, preset, str(root)], cwd=root, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout)


LIVE_CHECKPOINTS = """
import json, sys
from pathlib import Path
from colalib.learn import models, roles
from colalib.learn.objective import OBJECTIVES
from colalib.pipeline.stages import Pipeline
from colalib.sim import experts


def refuse(*args, **kwargs):  # a key needs stage 00's experts; never choose them here (minutes at default)
    raise LookupError


experts.choose_experts = refuse
out = {}
for run in sys.argv[2:]:
    preset = Pipeline(run, root=Path(sys.argv[1])).preset
    try:
        live = [f"{models.warm_file(r, 'dagger_student')}.{models.student_key(preset, r)}"
                for r in roles.ROLE_WEATHERS]
    except LookupError:  # no current experts.json: stage 00 has not run, so no checkpoint either
        out[run] = None
        continue
    for name in roles.RL_MODELS:  # stage 00's choice may start theta_r from the mode-agnostic warm start
        for role in {roles.warm_role(preset, name), "agnostic"}:
            init = models.warmstart_key(preset, role)
            for objective in OBJECTIVES if preset.trainer == "a2c" else ("aligned",):
                _, key, stem = models._rl_plan(preset, name, objective, init)
                live.append(f"{stem}.{key}")
    out[run] = live
print(json.dumps(out))
"""


def live_checkpoints(python: Path, root: Path, runs: list[str]) -> dict[str, set[str] | None]:
    """Per run, the ``<stem>.<key>`` prefixes of the training checkpoints the checkout at ``root`` would resume
    (``colalib.learn.models``: every role's DAgger student, every RL model and objective from either warm start it
    may have), computed by ``python`` without training or choosing anything: one of another key (what an
    ``--advance`` leaves behind) is never read again. None for a run without stage 00's current choice of experts
    (the keys hold it)."""
    out = subprocess.run([str(python), "-c", LIVE_CHECKPOINTS, str(root), *runs], cwd=root, capture_output=True,
                         text=True, check=True)
    return {run: None if live is None else set(live) for run, live in json.loads(out.stdout).items()}


def planned(python: Path, root: Path, preset: str) -> list[str]:
    """What `make figures` would run in the checkout at ``root``, as ``<run>/<stage>`` in its order
    (``colalib.pipeline.runner.planned``, what `make plan` prints; empty when nothing would), computed by
    ``python``."""
    code = ("import json, sys; from pathlib import Path; from colalib.pipeline.runner import planned; "
            "from colalib.pipeline.stages import Pipeline; "
            "print(json.dumps(planned(Pipeline(sys.argv[1], root=Path(sys.argv[2])))))")
    out = subprocess.run([str(python), "-c", code, preset, str(root)], cwd=root, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout)


OUTPUTS = ("results", "paper_figures", "README.md")
"""What a run writes in its clone (``colalib.pipeline.results.git_commit`` does not count them as code)."""


def advance(clone: Path, ledger: dict, commit: str, source: Path) -> None:
    """Move the clone to ``commit`` of the repository ``source``, and record it in the ledger: ``commits`` lists every
    commit the run ran, each with the index of the first segment run at it. The run's own outputs (``OUTPUTS``) stay
    exactly as they are, also where ``commit`` ships other versions of them (a park's): they wait beside the clone
    while git checks the code out. A change to anything else (an ``--edit`` run's notebook) refuses."""
    if _git(clone, "status", "--porcelain", "--untracked-files=no", "--", ".", *(f":!{p}" for p in OUTPUTS)):
        raise SystemExit(f"{clone} has local changes (an --edit run?): it cannot advance; pass a new --workdir")
    aside = clone.parent / "advance-outputs"
    if aside.exists():
        raise SystemExit(f"{aside} holds the outputs of an advance that did not finish: move its entries back into "
                         f"{clone} (replacing those there), delete it, and advance again")
    subprocess.run(["git", "fetch", "--quiet", str(source), commit], cwd=clone, check=True)
    aside.mkdir()
    kept = [name for name in OUTPUTS if (clone / name).exists()]
    for name in kept:
        os.replace(clone / name, aside / name)
    try:
        subprocess.run(["git", "checkout", "--quiet", "--force", "--detach", commit], cwd=clone, check=True)
    finally:
        for name in kept:
            if (clone / name).is_dir():
                shutil.rmtree(clone / name)
            (clone / name).unlink(missing_ok=True)
            os.replace(aside / name, clone / name)
        aside.rmdir()
    ledger.setdefault("commits", [{"commit": ledger["commit"], "from_segment": 0}])
    ledger["commits"].append({"commit": commit, "from_segment": len(ledger["segments"])})
    ledger["commit"] = commit


def run_folders(python: Path, clone: Path, preset: str) -> list[str]:
    """``results/`` folders the run writes: the preset's and its training-seed runs' (``STUDY_SEEDS``, read by the
    clone's own Python: this script runs without the project's packages)."""
    code = ("import json; from colalib.pipeline.stages import STUDY_SEEDS; "
            f"print(json.dumps(list(STUDY_SEEDS.get({preset!r}, ()))))")
    seeds = json.loads(subprocess.run([str(python), "-c", code], cwd=clone, capture_output=True, text=True,
                                      check=True).stdout)
    return [preset, *(f"{preset}-seed{s}" for s in seeds)]


def run_segment(cmd: list[str], cwd: Path, env: dict, ledger: dict, ledger_path: Path) -> None:
    """Run ``cmd`` (`make figures`) as a new segment of the ledger, writing its elapsed wall time every
    ``LEDGER_EVERY`` seconds and when it ends, with the mean of the 1-minute load average sampled at those writes
    (above the run's own share, e.g. > ``cpus`` + 0.5, other work shared the machine and the segment's seconds are
    not a clean measurement) and the peak, over those samples, of the summed resident memory of the processes
    working in ``cwd`` (``tree_rss_gib``; when it was seen: which stages shared the machine then). A failing command
    raises after its segment is recorded."""
    segment = {"started_utc": _utc_now(), "seconds": 0.0, "finished": False,
               "load_avg_1min_mean": None, "peak_rss_gib": None, "peak_rss_utc": None}
    ledger["segments"].append(segment)
    start, loads = time.perf_counter(), []
    proc = subprocess.Popen(cmd, cwd=cwd, env=env)
    while True:
        try:
            rc = proc.wait(timeout=LEDGER_EVERY)
        except subprocess.TimeoutExpired:
            segment["seconds"] = round(time.perf_counter() - start, 1)
            loads.append(os.getloadavg()[0])
            segment["load_avg_1min_mean"] = round(sum(loads) / len(loads), 2)
            rss = round(tree_rss_gib(clone_processes(cwd)), 2)
            if rss > (segment["peak_rss_gib"] or 0.0):
                segment["peak_rss_gib"], segment["peak_rss_utc"] = rss, _utc_now()
            _write_json(ledger_path, ledger)
            continue
        segment["seconds"] = round(time.perf_counter() - start, 1)
        segment["finished"] = rc == 0
        _write_json(ledger_path, ledger)
        if rc != 0:
            raise subprocess.CalledProcessError(rc, cmd)
        return


def stage_records(clone: Path, folders: list[str]) -> dict[str, str]:
    """The text of every stage record (``stage.json``) under the folders, by ``<folder>/<stage>``: the records that
    differ after the run are the stages it ran."""
    return {f"{folder}/{r.parent.name}": r.read_text()
            for folder in folders for r in sorted((clone / "results" / folder).glob("*/stage.json"))}


def stage_seconds(records: dict[str, str], folder: str) -> dict[str, float]:
    """Each stage's wall seconds in one result folder, from ``stage_records``."""
    return {key.split("/", 1)[1]: round(json.loads(text)["seconds"], 1)
            for key, text in records.items() if key.split("/", 1)[0] == folder}


def _digests(records: dict[str, str]) -> dict[str, str]:
    """sha256 of each stage record's text (what the ledger keeps of ``stage_records``)."""
    return {k: hashlib.sha256(v.encode()).hexdigest() for k, v in records.items()}


def _stages_run(ledger: dict, after: dict[str, str]) -> list[str] | None:
    """Stages whose records changed since the run's first segment (None for a ledger from before they were kept)."""
    before = ledger.get("records_before")
    if before is None:
        return None
    return sorted(k for k, v in _digests(after).items() if v != before.get(k))
