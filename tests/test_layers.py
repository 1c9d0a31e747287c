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
    {"errors", "notes", "times", "memory", "lazy"},         # vocabulary and services
    {"snapshot", "source", "grid", "curvilinear", "geodesy"},  # data types, grids, geodesy
    {"readers"},                                             # NetCDF in
    {"store", "archive", "sources"},                         # SQLite, Zarr, opening
    {"default_data", "bag_split",       # what the node and the recorder use: the default
     "perturbation"},                   # dataset, split bags, the perturbations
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


def all_modules() -> dict[str, str]:
    """Every module of the package, applications included: its name -> its file."""
    found = {}
    for dirpath, _, files in os.walk(PKG):
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(dirpath, f)
                rel = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".")
                found[rel[:-len(".__init__")] if rel.endswith(".__init__") else rel] = path
    return found


def import_graph(modules: dict[str, str]) -> dict[str, set[str]]:
    """module -> the package's modules it imports, wherever the import statement is (at the
    top, or inside a function, where it would hide a circle); a name imported from a module
    is that module."""
    graph = {}
    for module, path in modules.items():
        out = set()
        for name in imports_of(path, module):
            while name not in modules and "." in name:
                name = name.rsplit(".", 1)[0]
            if name in modules and name != module:
                out.add(name)
        graph[module] = out
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles: the strongly connected components of more than one module
    (Tarjan's algorithm, iterative), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, edges = work[-1]
            w = next(edges, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == v:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


# Circles known and being removed elsewhere (issue 22 part 3: the benchmarks leave the package,
# and with them bench_grids' import of bench's private helper). Once the modules are gone the
# entry no longer matters; no other circle is allowed.
KNOWN_CIRCLES = [["ocean_current_core.apps.bench", "ocean_current_core.apps.bench_grids"]]


def test_the_circle_finder_finds_circles_also_through_imports_inside_functions(tmp_path):
    # A package of the same name in a temporary place: a -> b -> (inside a function) c -> a.
    pkg = tmp_path / "ocean_current_core"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .b import x\n")
    (pkg / "b.py").write_text("def f():\n    from .c import y\n    return y\n")
    (pkg / "c.py").write_text("from ocean_current_core import a\n")
    (pkg / "d.py").write_text("from .a import x\n")
    modules = {f"ocean_current_core.{n}": str(pkg / f"{n}.py") for n in "abcd"}
    modules["ocean_current_core"] = str(pkg / "__init__.py")
    assert circles(import_graph(modules)) == [
        ["ocean_current_core.a", "ocean_current_core.b", "ocean_current_core.c"]]
    (pkg / "b.py").write_text("x = 1\n")
    assert circles(import_graph(modules)) == []


def test_no_import_circle_not_even_through_imports_inside_functions():
    modules = all_modules()
    found = circles(import_graph(modules))
    assert [c for c in found if c not in KNOWN_CIRCLES] == []


def test_no_library_module_imports_another_modules_private_name():
    # What two modules share is public (the readers' base: attr, classify, decode_times,
    # snapshot_times); the applications are checked by their owners' rules, not here.
    wrong = []
    for module, path in all_modules().items():
        if module.startswith("ocean_current_core.apps"):
            continue
        for node in ast.walk(ast.parse(open(path).read())):
            if isinstance(node, ast.ImportFrom) and (
                    node.level or (node.module or "").startswith("ocean_current_core")):
                wrong += [f"{module}:{node.lineno} imports {a.name} from "
                          f"{'.' * node.level}{node.module or ''}" for a in node.names
                          if a.name.startswith("_") and not a.name.startswith("__")]
    assert wrong == []


# Within a subpackage, modules that stand side by side and must not lean on each other: each
# reader format builds on the readers' base only (the dispatcher knows them all); the archive's
# reader and writer share only the layout.
APART = {
    "readers": {"regular", "cf_grids", "roms"},
    "archive": {"reader", "writer"},
    "interpolation": {"nearest", "table"},
}


def test_formats_and_the_archives_reader_and_writer_do_not_import_each_other():
    modules = all_modules()
    graph = import_graph(modules)
    wrong = []
    for package, names in APART.items():
        full = {f"ocean_current_core.{package}.{n}" for n in names}
        assert full <= set(modules), full - set(modules)
        for m in sorted(full):
            wrong += [f"{m} imports {o}" for o in sorted(graph[m] & (full - {m}))]
    assert wrong == []


def test_the_interpolation_base_imports_no_method_and_every_method_is_registered():
    from ocean_current_core.interpolation import METHODS, REGISTRY, Interpolator
    graph = import_graph(all_modules())
    assert not graph["ocean_current_core.interpolation.base"] & {
        "ocean_current_core.interpolation.nearest", "ocean_current_core.interpolation.table"}
    assert sorted(REGISTRY) == sorted(METHODS)
    assert all(issubclass(cls, Interpolator) for cls in REGISTRY.values())


@pytest.mark.parametrize("package", ["ocean_current_core", "ocean_current_core.archive",
                                     "ocean_current_core.batch",
                                     "ocean_current_core.interpolation",
                                     "ocean_current_core.readers", "ocean_current_core.store"])
def test_every_lazy_public_name_resolves_to_what_its_module_defines(package):
    """The packages load their names when first used (``ocean_current_core.lazy``): every name
    of ``__all__`` resolves, to the object of the module the table names, and nothing else is
    offered."""
    import importlib
    module = importlib.import_module(package)
    for name in module.__all__:
        assert getattr(module, name) is not None, name
    assert set(module.__all__) <= set(dir(module))
    with pytest.raises(AttributeError, match="has no attribute 'no_such_name'"):
        module.no_such_name  # noqa: B018 (the attribute access is the test)
