"""The committed smoke reference: what a fresh smoke run must reproduce, so that a changed number fails `make test`.

    python tools/smoke_reference.py record    # after a smoke run (`make test` or `make figures PRESET=smoke`)
    python tools/smoke_reference.py prepare   # what `make test` runs before nbval

``record`` writes ``tests/reference/smoke.json``: for this CPU kind (below), the sha256 of every smoke stage output
(the manifests' ``outputs``; their ``timings`` hold wall times and are left out), the text of every
``# NBVAL_CHECK_OUTPUT`` cell of every executed smoke notebook, and the smoke stages' input keys; it drops the
entries of other CPU kinds recorded with other keys (other code), which would otherwise fail there. Record it
only from a run of committed code, and commit it with the change that moved the numbers (say why in the commit).

``prepare`` writes ``results/smoke/nbval/NN_*.ipynb``: the notebooks the smoke run just executed (the current code,
with papermill's smoke parameters), their checked cells' outputs replaced by the recorded ones. nbval re-executes
them as a reader does in JupyterLab, loading the run's results (``RECOMPUTE = False``: a stage whose results are
not valid for this code fails, naming the fix), and compares, so a metric that moved fails: the numbers the stage
run computed, as the notebook shows them. A last checked cell (``results_digest``), appended here, shows that the
loading run wrote nothing into ``results/smoke/``. The computation itself runs once, in the smoke run before the
tests (``make test``), and ``tests/test_regression.py`` compares its outputs' sha256 with the reference's; a second
computing run would only repeat it (determinism has its own tests).

The CPU kind: numpy's and torch's float results differ in the last bit between CPUs (vector units), and a smoke
training run amplifies that, so a reference holds for the CPU kind it was recorded on (model name, torch's CPU
capability, numpy's dispatched features). On a kind with no recorded reference ``prepare`` falls back to the
current run's own outputs (nbval then checks that execution is repeatable) and says so; ``record`` adds one.
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
from pathlib import Path

import nbformat

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = ROOT / "tests" / "reference" / "smoke.json"
CHECK = "# NBVAL_CHECK_OUTPUT"


def cpu_kind() -> str:
    """Model name, torch's CPU capability and numpy's dispatched CPU features of this machine."""
    import torch
    from numpy._core._multiarray_umath import __cpu_features__

    model = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                  if line.startswith("model name")), "unknown") if Path("/proc/cpuinfo").exists() else "unknown"
    features = ",".join(sorted(k for k, v in __cpu_features__.items() if v))
    return f"{model} | torch {torch.backends.cpu.get_cpu_capability()} | numpy {features}"


def _executed(root: Path) -> list[Path]:
    return sorted((root / "results" / "smoke" / "notebooks").glob("[0-9][0-9]_*.ipynb"))


def check_outputs(nb) -> list[str]:
    """Stream text of each ``# NBVAL_CHECK_OUTPUT`` cell, in order."""
    return ["".join(o.get("text", "") for o in c.outputs if o.output_type == "stream")
            for c in nb.cells if c.cell_type == "code" and c.source.startswith(CHECK)]


def output_digests(root: Path) -> dict[str, str]:
    """sha256 of every output listed in the smoke manifests (not their timings), by path."""
    out = {}
    for manifest in sorted((root / "results" / "smoke").glob("*/manifest.json")):
        out.update(json.loads(manifest.read_text())["outputs"])
    return dict(sorted(out.items()))


def results_digest(smoke_dir) -> str:
    """sha256 (16 hex digits) over the path and bytes of every file under ``results/smoke/`` but the model cache and
    nbval's own notebooks: what a notebook that loads the results must leave as it is."""
    import hashlib  # imports inside: ``prepare`` copies this function's source into nbval's last cell
    from pathlib import Path

    smoke_dir, h = Path(smoke_dir), hashlib.sha256()
    for path in sorted(smoke_dir.rglob("*")):
        if path.is_file() and path.relative_to(smoke_dir).parts[0] not in ("models", "nbval"):
            h.update(str(path.relative_to(smoke_dir)).encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]


def _load_mode(nb, name: str) -> None:
    """Set papermill's injected ``RECOMPUTE = True`` to ``False``: the notebook loads the smoke run's results."""
    cell = next((c for c in nb.cells if "injected-parameters" in c.metadata.get("tags", [])), None)
    if cell is None or "RECOMPUTE = True" not in cell.source:
        raise SystemExit(f"{name} has no papermill cell injecting RECOMPUTE = True: run the smoke stages with "
                         "`make figures PRESET=smoke` (the runner injects it) before `prepare`")
    cell.source = cell.source.replace("RECOMPUTE = True", "RECOMPUTE = False")


def _digest_cell(smoke_dir: Path, expected: str):
    source = (f"{CHECK}\n# Appended by tools/smoke_reference.py prepare: loading the results wrote nothing into them.\n"
              f"{inspect.getsource(results_digest)}\n\nprint('results/smoke digest', "
              f"results_digest({str(smoke_dir)!r}))\n")
    cell = nbformat.v4.new_code_cell(source, execution_count=1)  # nbval compares only cells that ran
    cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text=f"results/smoke digest {expected}\n")]
    return cell


def stage_keys(root: Path) -> dict[str, str]:
    """The input key of every smoke stage that ran (its ``stage.json``): which code the outputs come from."""
    return {f.parent.name: json.loads(f.read_text())["key"]
            for f in sorted((root / "results" / "smoke").glob("*/stage.json"))}


def load(path: Path = REFERENCE) -> dict:
    return json.loads(path.read_text()) if path.exists() else {}


def record(root: Path = ROOT, path: Path = REFERENCE) -> dict:
    notebooks = _executed(root)
    if len(notebooks) == 0:
        raise SystemExit("no executed smoke notebooks: run `make figures PRESET=smoke` first")
    sys.path.insert(0, str(root))
    from colalib.pipeline.results import git_commit, write_bytes

    entry = {"commit": git_commit(), "keys": stage_keys(root), "outputs": output_digests(root),
             "check_outputs": {p.stem: check_outputs(nbformat.read(p, as_version=4)) for p in notebooks}}
    # Another CPU kind's entry recorded for other code cannot be known to hold for this code (the numbers may have
    # moved with it): it goes, and that kind compares a run with itself until it records again.
    refs = {kind: ref for kind, ref in load(path).items() if ref.get("keys") == entry["keys"]}
    refs[cpu_kind()] = entry
    write_bytes(path, (json.dumps(refs, indent=1, sort_keys=True) + "\n").encode())  # atomic
    return entry


def prepare(root: Path = ROOT, path: Path = REFERENCE, log=print) -> list[Path]:
    entry = load(path).get(cpu_kind())
    if entry is None:
        log(f"[smoke_reference] no reference recorded for this CPU kind ({cpu_kind()[:60]}...): nbval compares "
            "the run with itself; `python tools/smoke_reference.py record` adds one")
    smoke_dir = root / "results" / "smoke"
    out_dir = smoke_dir / "nbval"
    out_dir.mkdir(parents=True, exist_ok=True)
    digest, written = results_digest(smoke_dir), []
    for executed in _executed(root):
        nb = nbformat.read(executed, as_version=4)
        _load_mode(nb, executed.name)
        if entry is not None:
            expected = entry["check_outputs"].get(executed.stem)
            cells = [c for c in nb.cells if c.cell_type == "code" and c.source.startswith(CHECK)]
            if expected is None or len(expected) != len(cells):
                raise SystemExit(f"{executed.name} has {len(cells)} checked cells, the reference "
                                 f"{'none' if expected is None else len(expected)}: the notebook changed; record a "
                                 "new reference (`python tools/smoke_reference.py record`) with the change")
            for cell, text in zip(cells, expected):
                cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text=text)] if text else []
        nb.cells.append(_digest_cell(smoke_dir, digest))
        target = out_dir / executed.name
        nbformat.write(nb, target)
        written.append(target)
    return written


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("command", choices=("record", "prepare"))
    args = p.parse_args(argv)
    if args.command == "record":
        entry = record()
        print(f"recorded {len(entry['outputs'])} outputs and {len(entry['check_outputs'])} notebooks "
              f"for this CPU kind into {REFERENCE.relative_to(ROOT)}")
    else:
        print(f"[smoke_reference] {len(prepare())} notebooks for nbval in results/smoke/nbval/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
