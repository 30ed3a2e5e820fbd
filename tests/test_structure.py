"""The code's structure, held by its own imports: the engine never imports bpy, no import
cycles (between modules or between packages), no private name taken from another module,
function-local imports only for heavy optional libraries, panels that only draw."""

from __future__ import annotations

import ast
import os

import pytest

from helpers.env import ROOT

#: libraries an engine function may import where it needs them (heavy, optional on a path)
LOCAL_OK = {"cv2", "tifffile", "xatlas", "pycolmap", "OpenEXR", "numba", "llvmlite",
            "embreex", "msvcrt", "fcntl", "numpy", "bpy", "bpy_extras", "mathutils", "gpu",
            "blf", "addon_utils"}
TREES = ("addon", "operators", "panels")


def _modules():
    out = {}
    for tree in TREES:
        for d, _, fs in os.walk(os.path.join(ROOT, tree)):
            if "__pycache__" in d:
                continue
            for f in fs:
                if f.endswith(".py"):
                    p = os.path.join(d, f)
                    name = os.path.relpath(p, ROOT)[:-3].replace(os.sep, ".")
                    out[name[:-9] if name.endswith(".__init__") else name] = p
    return out


MODULES = _modules()


def _package(name: str) -> str:
    return name if MODULES[name].endswith("__init__.py") else name.rsplit(".", 1)[0]


def _imports(name: str):
    """(target module, imported names, line, inside a function) of each relative import, and
    (root, line, inside a function) of each absolute one."""
    tree = ast.parse(open(MODULES[name], encoding="utf-8").read())
    funcs = [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
    inner = {id(s) for f in funcs for s in ast.walk(f)}
    rel, absolute = [], []
    pkg = _package(name).split(".")
    for node in ast.walk(tree):
        local = id(node) in inner
        if isinstance(node, ast.ImportFrom) and node.level:
            base = pkg[:len(pkg) - (node.level - 1)]
            target = ".".join(base + ([node.module] if node.module else []))
            for a in node.names:
                t = target if node.module else f"{target}.{a.name}"
                rel.append((t if t in MODULES else target, a.name, node.lineno, local))
        elif isinstance(node, ast.ImportFrom):
            absolute.append((node.module.split(".")[0], node.lineno, local))
        elif isinstance(node, ast.Import):
            absolute += [(a.name.split(".")[0], node.lineno, local) for a in node.names]
    return rel, absolute


def test_the_engine_never_imports_bpy():
    for name in MODULES:
        if name.startswith("addon"):
            roots = {r for r, _, _ in _imports(name)[1]}
            assert not roots & {"bpy", "bpy_extras", "mathutils", "gpu", "blf"}, name


def _cycles(edges):
    """The strongly connected components with more than one node (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in list(edges):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles_between_modules_or_packages():
    mods, pkgs = {}, {}
    for name in MODULES:
        for target, _, _, _ in _imports(name)[0]:
            if target in MODULES and target != name:
                mods.setdefault(name, set()).add(target)
                a, b = ".".join(name.split(".")[:2]), ".".join(target.split(".")[:2])
                if a != b and name.startswith("addon") and target.startswith("addon"):
                    pkgs.setdefault(a, set()).add(b)
    assert _cycles(mods) == []
    assert _cycles(pkgs) == []


def test_no_private_names_across_modules():
    found = []
    for name in MODULES:
        for target, imported, line, _ in _imports(name)[0]:
            if imported.startswith("_") and not imported.startswith("__") and target != name:
                found.append(f"{name}:{line} takes {imported} from {target}")
    assert found == []


def _python_files(*trees):
    for tree in trees:
        for d, _, fs in os.walk(os.path.join(ROOT, tree)):
            if "__pycache__" not in d:
                yield from (os.path.join(d, f) for f in fs if f.endswith(".py"))


def test_no_private_attributes_of_imported_modules():
    """Nor through an attribute: no ``module._name`` of an imported module in the shipped
    code, the batch scripts, the benchmarks or the test helpers (a helper needed elsewhere
    gets a public name). ``os._exit`` (the standard way out of a process) is the one allowed."""
    found = []
    for path in _python_files(*TREES, "scripts", "bench", os.path.join("tests", "helpers")):
        tree = ast.parse(open(path, encoding="utf-8").read())
        imported = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                imported |= {(a.asname or a.name).split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                imported |= {a.asname or a.name for a in node.names}
        found += [f"{os.path.relpath(path, ROOT)}:{n.lineno} {n.value.id}.{n.attr}"
                  for n in ast.walk(tree)
                  if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
                  and n.value.id in imported and n.attr.startswith("_")
                  and not n.attr.startswith("__") and (n.value.id, n.attr) != ("os", "_exit")]
    assert found == []


def test_function_local_imports_only_for_heavy_optional_libraries():
    found = []
    for name in MODULES:
        if not name.startswith("addon"):
            continue
        rel, absolute = _imports(name)
        found += [f"{name}:{line} {t}" for t, _, line, local in rel if local]
        found += [f"{name}:{line} {r}" for r, line, local in absolute
                  if local and r not in LOCAL_OK]
    assert found == []


@pytest.mark.parametrize("name", sorted(n for n in MODULES if n.startswith("panels.")))
def test_panels_only_draw(name):
    """A panel module defines Panels and UILists (and draw helpers): the settings they draw
    are PropertyGroups in operators.properties, what changes the scene is in operators."""
    tree = ast.parse(open(MODULES[name], encoding="utf-8").read())
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            bases = {getattr(b, "attr", getattr(b, "id", "")) for b in node.bases}
            assert bases <= {"Panel", "UIList"}, (name, node.name, bases)


def test_tests_share_helpers_only_through_the_helpers_package():
    """No test module imports another test module (or conftest): what tests share lives in
    tests/helpers, and the helpers import no test module."""
    found = []
    tests = os.path.join(ROOT, "tests")
    for d, _, fs in os.walk(tests):
        if "__pycache__" in d or "web" in os.path.relpath(d, tests).split(os.sep):
            continue
        for f in fs:
            if not f.endswith(".py"):
                continue
            path = os.path.join(d, f)
            for node in ast.walk(ast.parse(open(path, encoding="utf-8").read())):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                    [node.module or ""] if isinstance(node, ast.ImportFrom) else []
                found += [f"{os.path.relpath(path, ROOT)}:{node.lineno} imports {n}"
                          for n in names if n.split(".")[0].startswith(("test_", "conftest"))]
    assert found == []
