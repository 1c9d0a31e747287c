"""Download, once and outside any network namespace, the wheels that the package's
``install_requires`` need (at the versions requirements.txt pins, and their own dependencies)
into a wheelhouse, so that the wheel-install test (tests/install/test_wheel_install.py) installs
the built wheel into a fresh venv with ``--no-index --find-links WHEELHOUSE``: the resolver still
reads the wheel's own requirements, and nothing reaches the network while the tests run (they run
in a private network namespace, scripts/isolated.sh).

Usage: python scripts/wheelhouse.py WHEELHOUSE
"""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def install_requires() -> list[str]:
    """The names of setup.py's INSTALL_REQUIRES, read without running setup()."""
    tree = ast.parse(open(os.path.join(ROOT, "setup.py")).read())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "INSTALL_REQUIRES" for t in node.targets):
            return [re.split(r"[<>=!~ ;\[]", ast.literal_eval(e))[0]
                    for e in node.value.elts]  # type: ignore[attr-defined]
    raise SystemExit("wheelhouse: setup.py has no INSTALL_REQUIRES list")


def main() -> int:
    if len(sys.argv) != 2:
        raise SystemExit("usage: python scripts/wheelhouse.py WHEELHOUSE")
    pins = {}
    for line in open(os.path.join(ROOT, "requirements.txt")):
        m = re.match(r"^([A-Za-z0-9_.-]+)==(\S+)", line.strip())
        if m:
            pins[m.group(1).lower()] = line.strip()
    wanted = install_requires()
    missing = [n for n in wanted if n.lower() not in pins]
    if missing:
        raise SystemExit(f"wheelhouse: requirements.txt pins no version of {', '.join(missing)}")
    return subprocess.call([sys.executable, "-m", "pip", "download", "--quiet",
                            "--disable-pip-version-check", "--only-binary=:all:", "-d",
                            sys.argv[1], *(pins[n.lower()] for n in wanted)])


if __name__ == "__main__":
    sys.exit(main())
