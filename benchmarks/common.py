"""What several benchmarks share: the checkout's root, and (from the library's commands, so
that a benchmark refuses as ``ocean-current`` does) the count type of their command lines and
one way to run a ``main`` so that a refusal is one line and an exit status."""

from __future__ import annotations

import os

from ocean_current_core.apps.status import count, run_main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = os.path.join(ROOT, "scripts")

__all__ = ["ROOT", "SCRIPTS", "count", "run_main"]
