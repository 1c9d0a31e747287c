"""The library's layers point one way (issue 9): no ROS, no application and no higher layer is
imported from below; every library module imports on its own."""

from __future__ import annotations

import ast
import os
import pkgutil
import subprocess
import sys

import pytest

import ocean_current_core

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.join(ROOT, "ocean_current_core")

# Lowest first. A module may import from its own layer and those below, never above.
LAYERS = [
    {"errors", "notes", "times", "memory"},                 # vocabulary and services
    {"snapshot", "source", "grid", "curvilinear", "geodesy"},  # data types, grids, geodesy
    {"readers"},                                             # NetCDF in
    {"store", "archive", "sources"},                         # SQLite, Zarr, opening
    {"default_data", "bag_split"},      # what the node and the recorder use: the default
                                        # dataset, split bags
    {"interpolation"},                                       # the methods
    {"field", "tiles", "prefetch", "layered", "entry"},      # the field, time, tiles, open
    {"floatsim"},                                            # the float's dynamics
    {"batch"},                                               # batch and ensembles (dask)
    {"apps"},                                                # the applications
]
RANK = {name: k for k, names in enumerate(LAYERS) for name in names}


def library_modules() -> list[str]:
    return [m.name for m in pkgutil.walk_packages(ocean_current_core.__path__,
                                                  "ocean_current_core.")
            if not m.name.startswith("ocean_current_core.apps")]


def top(module: str) -> str:
    return module.split(".")[1] if module.count(".") else ""


def imports_of(path: str, module: str) -> set[str]:
    """Absolute names of the ocean_current_core modules a file imports."""
    tree = ast.parse(open(path).read())
    package = module if path.endswith("__init__.py") else module.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.startswith("ocean_current_core"):
                if node.module is None or name == "ocean_current_core":
                    found |= {f"{name}.{a.name}" for a in node.names}
                else:
                    found.add(name)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("ocean_current_core")}
    return found


def test_every_module_is_in_a_layer():
    tops = {top(m) for m in library_modules() + ["ocean_current_core.apps"]}
    assert tops - {""} <= set(RANK), tops - set(RANK)


def test_no_import_runs_from_a_lower_layer_to_a_higher_one():
    wrong = []
    for dirpath, _, files in os.walk(PKG):
        for f in files:
            if not f.endswith(".py"):
                continue
            path = os.path.join(dirpath, f)
            rel = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".")
            module = rel[:-len(".__init__")] if rel.endswith(".__init__") else rel
            here = top(module)
            if not here:
                continue  # the package's own __init__: the public API, above all layers
            for name in imports_of(path, module):
                there = top(name)
                if there == "__version__":
                    continue  # an attribute of the package, not a module
                if there and RANK[there] > RANK[here]:
                    wrong.append(f"{module} imports {name} ({here} is below {there})")
    assert wrong == []


@pytest.mark.slow
def test_importing_the_library_loads_no_ros_and_no_application():
    code = ("import importlib, sys\n"
            f"for m in {library_modules()!r}:\n"
            "    importlib.import_module(m)\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', "
            "'ocean_current_ros', 'ocean_current_msgs') or "
            "m.startswith('ocean_current_core.apps'))\n"
            "print(bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_the_ros_package_imports_the_library_but_no_application():
    # The node and the recorder use the default dataset and split bag writing from the library
    # (issue 22): an application (``ocean_current_core.apps``) is never beneath them.
    wrong = []
    ros = os.path.join(ROOT, "ocean_current_ros")
    for f in sorted(os.listdir(ros)):
        if f.endswith(".py"):
            module = "ocean_current_ros." + f[:-3]
            wrong += [f"{module} imports {name}" for name in
                      imports_of(os.path.join(ros, f), module)
                      if name.startswith("ocean_current_core.apps")]
    assert wrong == []


def test_the_store_does_not_know_the_field():
    # The field reads through the source protocol; the store is one source among others.
    for dirpath, _, files in os.walk(os.path.join(PKG, "store")):
        for f in files:
            text = open(os.path.join(dirpath, f)).read()
            assert "field" not in {top(n) for n in imports_of(
                os.path.join(dirpath, f), "ocean_current_core.store." + f[:-3])}, f
            assert "interpolation" not in text.split("\"\"\"", 2)[-1], f


def test_no_class_is_over_about_200_lines_without_a_reason():
    long = []
    for dirpath, _, files in [w for top_dir in (PKG, os.path.join(ROOT, "ocean_current_ros"))
                              for w in os.walk(top_dir)]:
        for f in files:
            if not f.endswith(".py"):
                continue
            tree = ast.parse(open(os.path.join(dirpath, f)).read())
            for node in ast.walk(tree):
                if isinstance(node, ast.ClassDef):
                    n = node.end_lineno - node.lineno + 1
                    doc = ast.get_docstring(node) or ""
                    if n > 220 and "longer than" not in doc:
                        long.append(f"{f}:{node.name} {n} lines")
    assert long == []


def test_every_public_function_and_class_of_the_library_has_a_docstring():
    missing = []
    for dirpath, _, files in os.walk(PKG):
        if os.sep + "apps" in dirpath:
            continue
        for f in files:
            if not f.endswith(".py"):
                continue
            path = os.path.join(dirpath, f)
            tree = ast.parse(open(path).read())

            def visit(node, prefix="", f=f):
                for n in ast.iter_child_nodes(node):
                    if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and \
                            not n.name.startswith("_"):
                        if not ast.get_docstring(n):
                            missing.append(f"{f}:{n.lineno} {prefix}{n.name}")
                        if isinstance(n, ast.ClassDef):
                            visit(n, n.name + ".")
            visit(tree)
    assert missing == []
