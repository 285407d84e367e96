"""Measure a cold `make figures` the way a researcher meets it: a fresh clone of HEAD, no venv, no models.

    python3 tools/cold_figures.py [--preset default] [--adopt]

Clones the repository's HEAD into a temporary folder, runs `make figures PRESET=<preset>` there (setup
included), and writes ``results/benchmarks/make_figures_cold.json`` here: total wall seconds, setup seconds, each
stage's seconds (from the clone's ``stage.json`` records), the commit and the machine, and the rate of a fixed
single-thread workload before and after the run (``PROBE``: how fast the machine was that day). With ``--adopt`` it then
copies the clone's results (``results/<preset>/`` without models, and for default also ``paper_figures/``) into
this checkout, so the shipped results are exactly those of the measured run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="default")
    p.add_argument("--adopt", action="store_true", help="copy the clone's results into this checkout")
    p.add_argument("--keep", action="store_true", help="keep the clone (its path is printed)")
    p.add_argument("--jobs", type=int, default=2, help="stages at a time (make figures JOBS=...)")
    args = p.parse_args(argv)
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                            check=True).stdout.strip()
    work = Path(tempfile.mkdtemp(prefix="cola-cold-"))
    clone = work / "repo"
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("VIRTUAL_ENV", "PYTHONPATH"))}
    start = time.perf_counter()
    subprocess.run(["make", "setup"], cwd=clone, env=env, check=True)
    setup_s = time.perf_counter() - start
    probe_before = _speed_probe(clone / ".venv" / "bin" / "python", clone)
    start_figures = time.perf_counter()
    subprocess.run(["make", "figures", f"PRESET={args.preset}", f"JOBS={args.jobs}"], cwd=clone, env=env,
                   check=True)
    total_s = setup_s + time.perf_counter() - start_figures  # the probe's seconds are not the researcher's
    probe_after = _speed_probe(clone / ".venv" / "bin" / "python", clone)
    stages = {}
    for record in sorted((clone / "results" / args.preset).glob("*/stage.json")):
        stages[record.parent.name] = round(json.loads(record.read_text())["seconds"], 1)
    out = {"preset": args.preset, "commit": commit, "total_seconds": round(total_s, 1),
           "setup_seconds": round(setup_s, 1), "stage_seconds": stages, "jobs": args.jobs, "cpus": os.cpu_count(),
           "speed_probe_conv_per_s": {"before": probe_before, "after": probe_after},
           "platform": platform.platform(), "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    bench = ROOT / "results" / "benchmarks"
    bench.mkdir(parents=True, exist_ok=True)
    tmp = bench / ".make_figures_cold.json.tmp"
    tmp.write_text(json.dumps(out, indent=2) + "\n")
    os.replace(tmp, bench / "make_figures_cold.json")
    print(json.dumps(out, indent=2))
    if args.adopt:
        src = clone / "results" / args.preset
        dst = ROOT / "results" / args.preset
        for item in src.iterdir():
            if item.name == "models":
                continue
            target = dst / item.name
            if target.exists():
                shutil.rmtree(target) if target.is_dir() else target.unlink()
            shutil.copytree(item, target) if item.is_dir() else shutil.copy2(item, target)
        if args.preset in ("default", "paper"):  # results.figure_dir: the others keep theirs in results/<preset>/
            shutil.copytree(clone / "paper_figures", ROOT / "paper_figures", dirs_exist_ok=True)
        print(f"adopted results/{args.preset}/ (and paper_figures/ for default and paper) from {clone}")
    if args.keep:
        print(f"clone kept at {clone}")
    else:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
