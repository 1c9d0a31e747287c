"""The code stays ruff clean (the rules in pyproject.toml)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # every test here starts processes

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_ruff_clean():
    ruff = os.path.join(os.path.dirname(sys.executable), "ruff")
    # --no-cache: nothing written into the tree (ruff's cache is .ruff_cache/ there)
    p = subprocess.run([ruff, "check", "--no-cache", "--output-format", "concise",
                        "ocean_current_core", "ocean_current_ros", "tests", "data", "scripts",
                        "benchmarks"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
