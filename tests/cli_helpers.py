"""The ``ocean-current`` command line run as a user runs it: a real process, this tree's code."""

from __future__ import annotations

import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = [sys.executable, "-m", "ocean_current_core.apps.cli"]


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """``ocean-current ARGS`` in a process of its own, importing this tree's code."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([*CLI, *args], capture_output=True, text=True, env=env,
                          timeout=timeout)


def one_line(proc: subprocess.CompletedProcess, pattern: str) -> None:
    """A refusal: exit 2 and one line on stderr (no traceback) that matches ``pattern``."""
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = [x for x in proc.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert re.search(pattern, lines[0]), lines[0]
