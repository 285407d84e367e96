"""Where results go, how they are written (atomically) and what provenance they carry.

Layout: ``results/<preset>/<stage>/...`` for data, ``paper_figures/`` for the figures and tables of the
``default`` and ``paper`` presets (``smoke`` figures go to ``results/smoke/figures`` so CI never overwrites
the shipped ones). Every write goes to a temporary file in the same folder and is renamed into place, so a
killed run never leaves a half-written file that a later stage would trust.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PAPER_FIGURES = ROOT / "paper_figures"
LOCK = ROOT / "environment.lock"


def results_dir(preset: str, stage: str | None = None) -> Path:
    """``results/<preset>[/<stage>]``, created if missing."""
    path = ROOT / "results" / preset / (stage or "")
    path.mkdir(parents=True, exist_ok=True)
    return path


def require(preset: str, stage: str, name: str = "manifest.json") -> Path:
    """``results/<preset>/<stage>/<name>`` of an upstream stage; missing, it names the make target to run.

    A stage's manifest is written last, so a manifest means the stage finished; the file itself must be listed
    in it with a matching sha256 (a truncated or edited file is not trusted).
    """
    stage_dir = ROOT / "results" / preset / stage
    path, manifest = stage_dir / name, stage_dir / "manifest.json"
    fix = f"run `make figures PRESET={preset}` (it runs stage {stage} first)"
    if not manifest.exists() or not path.exists():
        raise FileNotFoundError(f"missing upstream result {path.relative_to(ROOT)}; {fix}")
    if name != "manifest.json":
        recorded = json.loads(manifest.read_text())["outputs"].get(_rel(path))
        if recorded is not None and recorded != sha256(path):
            raise ValueError(f"upstream result {path.relative_to(ROOT)} does not match the sha256 in its manifest "
                             f"(truncated or edited); {fix.replace('run', 'rerun', 1)}")
    return path


def figure_dir(preset: str) -> Path:
    """``paper_figures/`` for the default and paper presets; ``results/<preset>/figures`` for every other (smoke,
    and the training-seed runs ``<preset>-seed<N>``, whose figures must not overwrite the shipped ones)."""
    path = PAPER_FIGURES if preset in ("default", "paper") else results_dir(preset, "figures")
    path.mkdir(parents=True, exist_ok=True)
    return path


_READ_ONLY = False


def set_read_only(flag: bool) -> None:
    """While set (a notebook showing shipped results), every write here goes to a scratch file and is dropped."""
    global _READ_ONLY
    _READ_ONLY = bool(flag)


@contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path next to ``path``; on success rename it onto ``path``, on error delete it.
    In read-only mode the temporary path is in a scratch directory and is deleted instead."""
    path = Path(path)
    if _READ_ONLY:
        with tempfile.TemporaryDirectory(prefix="cola-readonly-") as scratch:
            yield Path(scratch) / path.name
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files; results are ordinary files
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_bytes(path: str | Path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_json(path: str | Path, obj) -> Path:
    return write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n").encode())


def write_csv(path: str | Path, frame) -> Path:
    """Write a pandas DataFrame as CSV, atomically."""
    buf = io.StringIO()
    frame.to_csv(buf, index=False, float_format="%.6g")
    return write_bytes(path, buf.getvalue().encode())


def _jsonable(obj):
    try:
        import numpy as np

        if isinstance(obj, np.generic):
            return obj.item()
        if isinstance(obj, np.ndarray):
            return obj.tolist()
    except ImportError:
        pass
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def git_commit() -> str:
    """HEAD commit, with ``+dirty`` when tracked code differs from it; ``unknown`` outside git."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                                check=True).stdout.strip()
        # Regenerated outputs (results, figures, the README's generated blocks) do not make the code dirty.
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":!results", ":!paper_figures", ":!README.md"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
        return commit + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def locked_packages(lock: Path = LOCK) -> dict[str, str]:
    """name -> pinned version of every package in ``environment.lock``."""
    pins = {}
    for line in lock.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            pins[name] = version
    return pins


def package_versions(lock: Path = LOCK) -> dict:
    """The Python version, the sha256 of ``environment.lock``, and the installed version of every package it pins
    (None for one that is not installed; a version that differs from its pin shows the environment drifted)."""
    out = {"python": platform.python_version(), "environment.lock sha256": sha256(lock) if lock.exists() else None}
    for name in (locked_packages(lock) if lock.exists() else {}):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def provenance(preset, params: dict, seeds, wall_time_s: float, outputs=(), timings=()) -> dict:
    """The record every stage writes beside its results (``manifest.json``).

    ``outputs``: the stage's results, which the same code, preset and seed reproduce to the bit on one machine.
    ``timings``: files that hold measured wall times (a cost table), which no rerun reproduces; kept apart so a
    reproduction can be compared file by file. Both are listed with their sha256 (integrity checks cover both)."""
    return {
        "preset": preset.name if hasattr(preset, "name") else str(preset),
        "preset_fields": preset.to_dict() if hasattr(preset, "to_dict") else None,
        "params": params,
        "seeds": list(seeds),
        "git_commit": git_commit(),
        "packages": package_versions(),
        "platform": platform.platform(),
        "argv": sys.argv[:1],
        "wall_time_s": round(float(wall_time_s), 3),
        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "outputs": {_rel(p): sha256(p) for p in outputs},
        "timings": {_rel(p): sha256(p) for p in timings},
    }


def _rel(path) -> str:
    """Path relative to the repository when inside it (manifests stay valid in any clone)."""
    path = Path(path).resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def save_figure(fig, stem: str, preset: str) -> list[Path]:
    """Save ``fig`` as ``<figure_dir>/<stem>.pdf`` and ``.png`` with deterministic metadata."""
    pdf = figure_dir(preset) / f"{stem}.pdf"
    with atomic_path(pdf) as tmp:
        fig.savefig(tmp, format="pdf", metadata={"CreationDate": None, "Producer": None, "Creator": None},
                    dpi=150, bbox_inches="tight")
    return [pdf, save_png(fig, figure_dir(preset) / f"{stem}.png", dpi=150)]


def png_bytes(fig, dpi: int = 130) -> bytes:
    """``fig`` as PNG bytes with deterministic metadata (what ``save_png`` writes, and what a notebook shows)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None}, bbox_inches="tight")
    return buf.getvalue()


def save_png(fig, path: str | Path, dpi: int = 130) -> Path:
    """A stage's own diagnostic figure as PNG with deterministic metadata, atomically."""
    return write_bytes(path, png_bytes(fig, dpi))


def write_benchmark(name: str, measurements: dict, args) -> Path:
    """Write ``results/benchmarks/<name>.json`` (measurements + provenance) and print the measurements."""
    out = {**measurements, "provenance": provenance("bench", vars(args), [0], 0.0)}
    path = write_json(ROOT / "results" / "benchmarks" / f"{name}.json", out)
    print(json.dumps(measurements, indent=2))
    return path
