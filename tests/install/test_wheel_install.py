"""A package that installs what it imports (issue 22, part 4): the wheel, installed WITH its
dependencies into a fresh venv (no requirements.txt, no editable install, nothing of this tree
on the path), ingests the default dataset's NetCDF into SQLite and into a Zarr archive, queries
both, reads the archive over a loopback HTTP server, and refuses an optional part that is not
installed in one line naming the extra. One venv for the whole module (pip's cache is used; the
package registry is the only network)."""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from cli_helpers import ROOT
from http_helpers import serving
from packaging.requirements import Requirement

pytestmark = pytest.mark.slow  # builds a wheel and installs it into a venv of its own

NC = os.path.join(ROOT, "data", "cora_synthetic_2020-01.nc")
QUERY = ("query", "--time", "2020-01", "--lat", "30.2", "--lon", "131.3", "--depth", "55",
         "--json")
# What setup.py installs: the packages and the files its data_files name.
SOURCES = ("setup.py", "setup.cfg", "pyproject.toml", "package.xml", "resource", "config",
           "data/make_default_dataset.py", "ocean_current_core", "ocean_current_ros")
PIP = ("--disable-pip-version-check", "--quiet")
WHEELHOUSE = os.path.join(os.path.dirname(os.path.dirname(sys.executable)), "wheelhouse")
# Imports of the installed packages that pip does not install: ROS (rosdep / apt), and the
# project's own messages (built by colcon or scripts/build_interfaces.sh).
ROS = {"rclpy", "rcl_interfaces", "geometry_msgs", "std_msgs", "builtin_interfaces",
       "diagnostic_msgs", "ocean_current_msgs"}


def _clean_env() -> dict:
    """The environment without this tree: no PYTHONPATH, nothing of the shared venv first."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if not p.startswith(os.path.dirname(sys.executable)))
    return env


class Venv:
    """A fresh venv with the wheel installed; runs its console scripts outside this tree."""

    def __init__(self, path: Path, work: Path) -> None:
        self.bin = path / "bin"
        self.work = work
        self.env = _clean_env()

    def run(self, *args: object, timeout: float = 300) -> subprocess.CompletedProcess:
        cmd = [str(args[0]) if os.sep in str(args[0]) else str(self.bin / str(args[0])),
               *map(str, args[1:])]
        return subprocess.run(cmd, capture_output=True, text=True, cwd=self.work,
                              env=self.env, timeout=timeout)

    def ocean_current(self, *args: object) -> subprocess.CompletedProcess:
        return self.run("ocean-current", *args)


@pytest.fixture(scope="module")
def venv(tmp_path_factory) -> Venv:
    assert os.path.exists(NC), f"{NC} is missing: `make data` generates it"
    base = tmp_path_factory.mktemp("wheel")
    # A copy of what the wheel is built from, so that the build writes nothing into the tree.
    src = base / "src"
    for name in SOURCES:
        (src / name).parent.mkdir(parents=True, exist_ok=True)
        if os.path.isdir(os.path.join(ROOT, name)):
            shutil.copytree(os.path.join(ROOT, name), src / name,
                            ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(os.path.join(ROOT, name), src / name)
    wheels = base / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", *PIP, "--no-deps",
                            "--no-build-isolation", "-w", str(wheels), str(src)],
                           capture_output=True, text=True, timeout=600, cwd=base)
    assert build.returncode == 0, build.stdout + build.stderr
    (wheel,) = wheels.glob("ocean_current-*.whl")
    env = _clean_env()
    made = subprocess.run([sys.executable, "-m", "venv", str(base / "venv")],
                          capture_output=True, text=True, timeout=300, env=env)
    assert made.returncode == 0, made.stderr
    # --no-compile: no .pyc for a venv used once (compiling scipy, matplotlib and pyarrow is
    # most of an install's time)
    # Its dependencies from the wheelhouse `make venv` downloads (scripts/wheelhouse.py): the
    # tests run in a network namespace of their own, without the package index.
    assert os.path.isdir(WHEELHOUSE), f"{WHEELHOUSE} is missing: `make venv` downloads it"
    install = subprocess.run([str(base / "venv" / "bin" / "python"), "-m", "pip", "install",
                              *PIP, "--no-compile", "--no-index", "--find-links", WHEELHOUSE,
                              str(wheel)], capture_output=True,
                             text=True, timeout=1200, env=env, cwd=base)
    assert install.returncode == 0, install.stdout + install.stderr
    work = base / "work"
    work.mkdir()
    return Venv(base / "venv", work)


def _installed(venv: Venv, code: str) -> object:
    p = venv.run("python", "-c", code)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def test_the_wheel_installs_the_library_and_not_the_benchmarks(venv):
    where = _installed(venv, "import json, ocean_current_core as c; print(json.dumps(c.__file__))")
    assert "site-packages" in where and not where.startswith(ROOT)
    site = Path(where).parent.parent
    assert not (site / "benchmarks").exists()
    assert not list((site / "ocean_current_core" / "apps").glob("bench*.py"))
    assert not list((site / "ocean_current_ros").glob("bench*.py"))
    check = venv.run("python", "-m", "pip", "check", *PIP)
    assert check.returncode == 0, check.stdout + check.stderr


def test_every_import_of_the_installed_packages_is_a_requirement(venv):
    """Read from the installed files' imports (at the top and inside functions): every module
    outside the standard library and ROS comes from a distribution that the package requires
    (or that one of its extras does)."""
    site = Path(_installed(venv, "import json, ocean_current_core as c; "
                                 "print(json.dumps(c.__file__))")).parent.parent
    tops = set()
    for pkg in ("ocean_current_core", "ocean_current_ros"):
        for path in (site / pkg).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    tops |= {a.name.split(".")[0] for a in node.names}
                elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                    tops.add(node.module.split(".")[0])
    tops -= set(sys.stdlib_module_names) | ROS | {"ocean_current_core", "ocean_current_ros"}
    info = _installed(venv, "import json, importlib.metadata as m; print(json.dumps("
                            "[m.requires('ocean_current'), m.packages_distributions()]))")
    requires, dists = info
    required = {Requirement(r).name.lower() for r in requires}
    extras = {Requirement(r).name.lower() for r in requires if "extra ==" in r}
    missing = {}
    for top in sorted(tops):
        names = {d.lower() for d in dists.get(top, [])}
        if top in ("dask", "distributed"):  # the [dask] extra: not installed here
            assert top in extras, top
            continue
        if not names & required:
            missing[top] = sorted(names) or "not installed"
    assert missing == {}


def test_requirements_txt_pins_versions_the_ranges_allow(venv):
    requires = _installed(venv, "import json, importlib.metadata as m; "
                                "print(json.dumps(m.requires('ocean_current')))")
    pins = {}
    for line in open(os.path.join(ROOT, "requirements.txt")):
        m = re.match(r"^([A-Za-z0-9_.-]+)==(\S+)", line.strip())
        if m:
            pins[m.group(1).lower()] = m.group(2)
    for text in requires:
        req = Requirement(text)
        assert req.name.lower() in pins, f"{req.name} is not pinned in requirements.txt"
        assert req.specifier.contains(pins[req.name.lower()], prereleases=True), \
            f"requirements.txt pins {req.name}=={pins[req.name.lower()]}, outside {req}"


# The install_requires with a rosdep key (rosdistro's rosdep/python.yaml), as package.xml must
# list them for the colcon path; None: no key there (the README says to pip install those).
ROSDEP = {"numpy": "python3-numpy", "scipy": "python3-scipy", "netcdf4": "python3-netcdf4",
          "cftime": None, "pyproj": "python3-pyproj", "zarr": None, "numcodecs": None, "fsspec": None,
          "aiohttp": "python3-aiohttp", "pyyaml": "python3-yaml", "rosbags": None,
          "matplotlib": "python3-matplotlib", "pyarrow": None, "threadpoolctl": None}


def test_package_xml_lists_the_requirements_that_rosdep_has(venv):
    import xml.etree.ElementTree as ET
    requires = _installed(venv, "import json, importlib.metadata as m; "
                                "print(json.dumps(m.requires('ocean_current')))")
    names = {Requirement(r).name.lower() for r in requires if "extra ==" not in r}
    assert names == set(ROSDEP)
    depends = {e.text for e in ET.parse(os.path.join(ROOT, "package.xml")).getroot()
               if e.tag == "exec_depend"}
    keyed = {key for key in ROSDEP.values() if key}
    assert keyed <= depends, keyed - depends
    assert {d for d in depends if d.startswith("python3-")} == keyed


def test_the_installed_command_ingests_queries_and_reads_over_http(venv, default_db_path):
    db, arc = venv.work / "c.db", venv.work / "c.zarr"
    for store in (db, arc):
        r = venv.ocean_current("ingest", "--quiet", "--db", store, NC)
        assert r.returncode == 0, r.stderr
        assert "1 snapshot(s)" in r.stdout, r.stdout
    answers = []
    for store in (db, arc):
        q = venv.ocean_current(QUERY[0], "--db", store, *QUERY[1:])
        assert q.returncode == 0, q.stderr
        answers.append(json.loads(q.stdout))
    with serving(str(venv.work)) as url:
        q = venv.ocean_current(QUERY[0], "--db", f"{url}/c.zarr", *QUERY[1:])
        assert q.returncode == 0, q.stderr
        answers.append(json.loads(q.stdout))
    # this tree's command on the default database: the same answer
    mine = subprocess.run([sys.executable, "-m", "ocean_current_core.apps.cli", QUERY[0], "--db",
                           default_db_path, *QUERY[1:]], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert mine.returncode == 0, mine.stderr
    answers.append(json.loads(mine.stdout))
    for a in answers:
        a.pop("source")
    assert answers[0] == answers[1] == answers[2] == answers[3]


def test_an_optional_part_not_installed_is_refused_naming_its_extra(venv):
    points = venv.work / "points.csv"
    points.write_text("lat,lon,depth\n30.2,131.3,55\n")
    db = venv.work / "extra.db"
    assert venv.ocean_current("ingest", "--quiet", "--db", db, NC).returncode == 0
    out = venv.work / "out.csv"
    for option in (("--workers", "2"), ("--scheduler", "tcp://127.0.0.1:1")):
        r = venv.ocean_current("batch", "--db", db, "--time", "2020-01", "--points", points,
                               "--out", out, "--quiet", *option)
        lines = [x for x in r.stderr.splitlines() if x.strip()]
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert f"{option[0]} runs the tasks on dask.distributed, which is not installed: " \
               "pip install 'ocean_current[dask]'" in lines[0]
        assert not out.exists()
