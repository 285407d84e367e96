"""The committed smoke reference: what a fresh smoke run must reproduce on any CPU, so that a changed number fails
`make test`.

    python tools/smoke_reference.py record [--replace]   # after a smoke run (`make reference` runs both)
    python tools/smoke_reference.py prepare              # what `make test` runs before nbval

``tests/reference/smoke.json`` holds one reference for every CPU kind: the smoke stages' input keys, the sha256 of
every smoke stage output (the manifests' ``outputs``; their ``timings`` hold wall times and are left out), the text
of every ``# NBVAL_CHECK_OUTPUT`` cell of every executed smoke notebook, and the CPU kinds it has been checked on
(``cpu_kinds``). ``compare`` checks a run against it: an output by its sha256, but those in ``BY_CONTENT``, which
differ between CPU kinds in the last bits of one float column and are compared by content with a stated tolerance
against a copy kept beside the reference (``tests/reference/smoke/``).

``record`` on a run of the reference's code (the same stage keys) adds this CPU kind to ``cpu_kinds`` when the run
agrees with the reference, and otherwise stops naming the outputs that do not (a kind that truly diverges: find
why, or record afresh with ``--replace``). On a run of other code (other keys: a change that moved the numbers) it
records a new reference from this run. Record only from a run of committed code, and commit the reference with the
change (say why in the commit).

``prepare`` writes ``results/smoke/nbval/NN_*.ipynb``: the notebooks the smoke run just executed (the current code,
with papermill's smoke parameters), their checked cells' outputs replaced by the recorded ones. nbval re-executes
them as a reader does in JupyterLab, loading the run's results (``RECOMPUTE = False``: a stage whose results are
not valid for this code fails, naming the fix), and compares, so a metric that moved fails. A last checked cell
(``results_digest``), appended here, shows that the loading run wrote nothing into ``results/smoke/``. The
computation itself runs once, in the smoke run before the tests (``make test``), and ``tests/test_regression.py``
compares its outputs with the reference (``compare``).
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
COPIES = "tests/reference/smoke"
"""Where the copies of the ``BY_CONTENT`` outputs live, by their path under ``results/smoke/``."""
CHECK = "# NBVAL_CHECK_OUTPUT"
FORMAT = 2
"""The reference's layout: one reference for every CPU kind (format 1 held one entry per kind)."""

BY_CONTENT = {f"results/smoke/{stage}/steps.parquet": {"belief": 1e-6}
              for stage in ("03_cola_vs_baselines", "04_filter_ablation")}
"""Outputs compared by content, with each float column named here compared to a relative tolerance and every other
column exactly. Measured: on an AVX-512 machine these two files differed from the AVX2 reference and the other 95
outputs did not; on an AVX2 machine, stages 03 and 04 rerun with ``ATEN_CPU_CAPABILITY=default`` change these two
files and nothing else, in the ``belief`` column alone (up to 7.4e-8 relative, 54 and 464 of 1194 and 967 rows): the
Bayesian filter's belief, computed from the classifier's float32 probabilities, whose last bit depends on torch's
vector kernels. Nothing downstream thresholds it into another decision there (every action, and stage 04's accuracy
tables, are bit-identical). 1e-6 is about 8 float32 ulps."""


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
    """The reference (empty when there is none). One of the per-kind format 1 raises, naming the fix."""
    if not path.exists():
        return {}
    ref = json.loads(path.read_text())
    if ref.get("format") != FORMAT:
        raise SystemExit(f"{path} is not a format-{FORMAT} reference (one for every CPU kind): record one with "
                         "`make reference` (tools/smoke_reference.py record --replace)")
    return ref


def content_differences(path: Path, copy: Path, tolerances: dict[str, float]) -> str | None:
    """How the table ``path`` differs from ``copy`` (None: it does not): the same columns, types and rows, every
    column equal but those in ``tolerances``, which are equal within their relative tolerance (NaN where NaN)."""
    import numpy as np
    import pandas as pd

    new, old = pd.read_parquet(path), pd.read_parquet(copy)
    if list(new.columns) != list(old.columns) or len(new) != len(old):
        return f"columns or rows differ ({list(new.columns)} x {len(new)} vs {list(old.columns)} x {len(old)})"
    for col in new.columns:
        a, b = new[col].to_numpy(), old[col].to_numpy()
        if new[col].dtype != old[col].dtype:
            return f"column {col!r} is {new[col].dtype}, the reference's {old[col].dtype}"
        if col in tolerances:
            close = np.isclose(a, b, rtol=tolerances[col], atol=0.0, equal_nan=True)
            if not close.all():
                i = int(np.flatnonzero(~close)[0])
                return (f"column {col!r} differs beyond rtol {tolerances[col]:g} at {int((~close).sum())} rows "
                        f"(first: row {i}, {a[i]!r} vs {b[i]!r})")
        elif not new[col].equals(old[col]):
            return f"column {col!r} differs (compared exactly)"
    return None


def _copy_of(rel: str, copies: Path) -> Path:
    """Where the reference's copy of the ``BY_CONTENT`` output ``rel`` (``results/smoke/...``) lives."""
    return copies / Path(rel).relative_to("results/smoke")


def compare(root: Path = ROOT, ref: dict | None = None, copies: Path | None = None) -> list[str]:
    """The smoke outputs of the run under ``root`` that the reference does not hold, each with how it differs, in
    path order (empty: the run reproduces it). An output of ``BY_CONTENT`` whose bytes differ is compared by content
    with its copy (``COPIES``)."""
    ref = load() if ref is None else ref
    copies = copies or ROOT / COPIES
    now, want = output_digests(root), ref["outputs"]
    out = []
    for rel in sorted(set(now) | set(want)):
        if rel not in now:
            out.append(f"{rel}: missing from this run")
        elif rel not in want:
            out.append(f"{rel}: not in the reference")
        elif now[rel] != want[rel]:
            if rel not in BY_CONTENT:
                out.append(f"{rel}: bytes differ (compared by sha256)")
            elif (why := content_differences(root / rel, _copy_of(rel, copies), BY_CONTENT[rel])) is not None:
                out.append(f"{rel}: {why}")
    return out


def _checked_cells(root: Path) -> dict[str, list[str]]:
    return {p.stem: check_outputs(nbformat.read(p, as_version=4)) for p in _executed(root)}


def record(root: Path = ROOT, path: Path = REFERENCE, replace: bool = False, copies: Path | None = None) -> dict:
    """Add this CPU kind to the reference of the same code when this run agrees with it; else (other code, no
    reference, or ``replace``) make a new reference from this run, its ``BY_CONTENT`` outputs copied to ``copies``.
    A run of the same code that disagrees raises, naming the outputs and checked cells that differ."""
    if not _executed(root):
        raise SystemExit("no executed smoke notebooks: run `make figures PRESET=smoke` first")
    sys.path.insert(0, str(root))
    from colalib.pipeline.results import git_commit, write_bytes

    copies = copies or ROOT / COPIES
    keys, kind, commit = stage_keys(root), cpu_kind(), git_commit()
    ref = {} if replace or not path.exists() else load(path)
    if ref.get("keys") == keys:
        cells = _checked_cells(root)
        differ = compare(root, ref, copies) + [f"{nb}.ipynb: checked cells differ" for nb in sorted(set(cells) | set(
            ref["check_outputs"])) if cells.get(nb) != ref["check_outputs"].get(nb)]
        if differ:
            raise SystemExit(f"this CPU kind's smoke run differs from the reference of the same code (checked on "
                             f"{len(ref['cpu_kinds'])} kinds) in {len(differ)} places:\n  " + "\n  ".join(differ) +
                             "\nFind which field differs and why (BY_CONTENT in tools/smoke_reference.py), or "
                             "record this run as the reference with --replace")
        ref["cpu_kinds"][kind] = {"commit": commit, "bytes_differ": sorted(
            r for r, h in output_digests(root).items() if h != ref["outputs"][r])}
    else:
        ref = {"format": FORMAT, "commit": commit, "keys": keys, "outputs": output_digests(root),
               "check_outputs": _checked_cells(root), "cpu_kinds": {kind: {"commit": commit, "bytes_differ": []}}}
        for rel in BY_CONTENT:
            target = _copy_of(rel, copies)
            target.parent.mkdir(parents=True, exist_ok=True)
            write_bytes(target, (root / rel).read_bytes())
    write_bytes(path, (json.dumps(ref, indent=1, sort_keys=True) + "\n").encode())  # atomic
    return ref


def prepare(root: Path = ROOT, path: Path = REFERENCE, log=print) -> list[Path]:
    entry = load(path) or None
    if entry is None:
        log(f"[smoke_reference] no reference at {path}: nbval compares the run with itself; `make reference` "
            "records one")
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
    p.add_argument("--replace", action="store_true", help="record this run as the reference, whatever it held")
    args = p.parse_args(argv)
    if args.command == "record":
        ref = record(replace=args.replace)
        print(f"{REFERENCE.relative_to(ROOT)}: {len(ref['outputs'])} outputs, {len(ref['check_outputs'])} notebooks, "
              f"checked on {len(ref['cpu_kinds'])} CPU kinds (this one: {cpu_kind()[:60]}...)")
    else:
        print(f"[smoke_reference] {len(prepare())} notebooks for nbval in results/smoke/nbval/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
