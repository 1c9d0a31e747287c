#!/usr/bin/env python3
"""Generate the embedded default dataset (synthetic, CORA grid) and its database.

Run by ``make data`` (and so by ``make demo`` / ``make test``). Deterministic; downloads nothing.
Usage: python data/make_default_dataset.py [DIRECTORY]   (default: this folder)
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ocean_current_core.default_data import ensure_default_database  # noqa: E402

if __name__ == "__main__":
    target = sys.argv[1] if len(sys.argv) > 1 else os.path.dirname(os.path.abspath(__file__))
    print(ensure_default_database(target, progress=print))
