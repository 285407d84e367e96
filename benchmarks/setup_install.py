"""Installing environment.lock into a new venv with uv (what `make setup` does) against pip (its fallback).

Both install the same lock into new venvs in a temporary folder, one after the other in this run; uv starts from an
empty cache (``UV_CACHE_DIR`` in that folder), as on a new machine, and gets pip's find-links as the Makefile passes
them. Reports the seconds of each, their ratio, and whether the two venvs hold the same files (sha256 of every
installed file but ``.pyc`` and the installers' own records). Needs the uv that ``make setup`` put in the venv.
Writes results/benchmarks/setup_install.json.

    .venv/bin/python benchmarks/setup_install.py
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from colalib.pipeline import results

SKIP = {"RECORD", "INSTALLER", "REQUESTED", "direct_url.json", "uv_cache.json"}


def find_links() -> list[str]:
    """pip's find-links (its configuration, else PIP_FIND_LINKS), as the Makefile hands them to uv."""
    got = subprocess.run([sys.executable, "-m", "pip", "config", "get", "global.find-links"], capture_output=True,
                         text=True)
    links = got.stdout.split() if got.returncode == 0 else os.environ.get("PIP_FIND_LINKS", "").split()
    return [arg for link in links for arg in ("--find-links", link)]


def installed_files(venv: Path) -> dict[str, str]:
    site = next((venv / "lib").glob("python3*/site-packages"))
    return {str(p.relative_to(site)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(site.rglob("*"))
            if p.is_file() and p.suffix != ".pyc" and p.name not in SKIP}


def timed(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lock", default=str(results.LOCK))
    args = ap.parse_args(argv)
    uv = Path(sys.executable).parent / "uv"
    if not uv.exists():
        raise SystemExit(f"no uv at {uv}: run `make setup` first (it installs uv into the venv)")
    with tempfile.TemporaryDirectory(prefix="cola-setup-bench-") as tmp:
        tmp = Path(tmp)
        env = {**os.environ, "UV_CACHE_DIR": str(tmp / "uv-cache"), "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
        for name in ("uv", "pip"):
            subprocess.run([sys.executable, "-m", "venv", str(tmp / name)], check=True)
        t_uv = timed([str(uv), "pip", "install", "--quiet", "--python", str(tmp / "uv" / "bin" / "python"),
                      "--compile-bytecode", *find_links(), "-r", args.lock], env)
        t_pip = timed([str(tmp / "pip" / "bin" / "python"), "-m", "pip", "install", "--quiet", "-r", args.lock], env)
        a, b = installed_files(tmp / "uv"), installed_files(tmp / "pip")
    out = {"uv_seconds": round(t_uv, 1), "pip_seconds": round(t_pip, 1), "pip_over_uv": round(t_pip / t_uv, 2),
           "installed_files": len(a), "identical_files": a == b,
           "differing_files": sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))[:20]}
    results.write_benchmark("setup_install", out, args)
    return out


if __name__ == "__main__":
    main()
