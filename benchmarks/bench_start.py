"""``make bench-start``: how long the command line takes to start (issue 23, part 3).

Each command is a fresh process, run in turn with ``python -c "import numpy"`` (the floor every
numeric Python command pays) so that the machine's slow spells fall on both; the figure is the
median wall time of each, and its ratio to importing numpy in the same run. The commands:
``--version``, ``--help``, a trilinear point query on the SQLite store and on a Zarr archive
(written first from one of the default months, not timed). Bytecode is cached (in the run's
temporary folder), as it is for an installed package.

usage: python -m benchmarks.bench_start [--db PATH] [--repeats N] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from benchmarks.common import ROOT, count, run_main

PROG = "bench-start"
POINT = ["--lat", "20", "--lon", "120", "--depth", "10", "--method", "trilinear"]


def wall(argv: list[str], pycache: str) -> float:
    """Seconds from start to exit of ``argv`` (its output discarded; a failure refused), with
    its bytecode cached in ``pycache`` (compiled in the warm-up round, as an installed package's
    is at installation)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]),
               PYTHONPYCACHEPREFIX=pycache)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    t0 = time.perf_counter()
    proc = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{PROG}: {' '.join(argv)} failed: {proc.stderr.strip()}")
    return elapsed


def run(db: str, repeats: int, work: str) -> dict:
    """The medians (s) of every command and of importing numpy, in one interleaved run."""
    cli = [sys.executable, "-m", "ocean_current_core.apps.cli"]
    archive = os.path.join(work, "start.zarr")
    month = os.path.join(ROOT, "data", "cora_synthetic_2020-01.nc")
    pycache = os.path.join(work, "pycache")
    wall([*cli, "ingest", "--db", archive, month], pycache)
    commands = {
        "import numpy": [sys.executable, "-c", "import numpy"],
        "--version": [*cli, "--version"],
        "--help": [*cli, "--help"],
        "query on SQLite": [*cli, "query", "--db", db, *POINT],
        "query on an archive": [*cli, "query", "--db", archive, *POINT],
    }
    times: dict[str, list[float]] = {name: [] for name in commands}
    for _ in range(repeats + 1):  # the first round warms the page cache: not counted
        for name, argv in commands.items():
            times[name].append(wall(argv, pycache))
    medians = {name: statistics.median(t[1:]) for name, t in times.items()}
    numpy_s = medians["import numpy"]
    return {"repeats": repeats, "python": sys.version.split()[0],
            "commands": {name: {"median_s": s, "x_numpy": s / numpy_s}
                         for name, s in medians.items()}}


def main(argv: list[str] | None = None) -> int:
    """Run every command ``--repeats`` times in turn with importing numpy; print the medians."""
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--db", default=os.path.join(ROOT, "data", "default_cora_synthetic.db"),
                   help="SQLite store of the point query (default: the default dataset)")
    p.add_argument("--repeats", type=count, default=15,
                   help="timed runs of each command (default: 15, after one warm-up)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text "
                   "(default: text)")
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="ocean-current-start-") as work:
        r = run(a.db, a.repeats, work)
    if a.json:
        print(json.dumps(r, indent=1))
        return 0
    print(f"command start, median of {a.repeats} runs each, interleaved "
          f"(Python {r['python']})")
    for name, m in r["commands"].items():
        print(f"  {name:<22} {m['median_s']:6.3f} s  {m['x_numpy']:5.2f} x import numpy")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(PROG, main))
