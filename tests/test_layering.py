"""Layers that only point down (issue 13).

Every module of ``dodge`` belongs to a layer; a module may import modules of
its own layer or of lower ones, never of a higher one, counting
function-local imports too (a lazy import that goes up is still a circle:
it only moves the failure from import time to call time).

Layers, bottom to top:

0. foundation modules anyone may import: ``dodge.errors``, ``dodge._atomic``,
   ``dodge._paths``, ``dodge._csr``, ``dodge._rss``, ``dodge.transform2d``,
   ``dodge.kernel_cache``, and the package root ``dodge`` itself for
   ``__version__`` (its public names are lazy and resolved to their modules
   below);
1. ``dodge.motion`` (skeletons, BVH, ops, annotations);
2. ``dodge.geometry`` (body spheres, slab masks);
3. ``dodge.backends`` (the one registry of data-parallel kernels);
4. ``dodge.graph``;
5. ``dodge.search``, and ``dodge.attacks`` (the search's query type, which
   ``dodge.search.engine`` imports; it imports only lower layers);
6. everything else (attacks sets' users, motionset, score, distributed, demo,
   cli, viz, bench, doctor, ...).

The walk is over the source text (``ast``), so it sees imports inside
functions, ``if`` blocks and ``try`` blocks alike; relative imports are
resolved against the importing module, and ``from pkg import name`` counts
the submodule ``pkg.name`` when there is one.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "dodge"

#: Modules outside the package rule (the sub-package decides the rest).
MODULE_LAYER = {
    "dodge": 0,
    "dodge.errors": 0,
    "dodge._atomic": 0,
    "dodge._paths": 0,
    "dodge._csr": 0,
    "dodge._rss": 0,
    "dodge.transform2d": 0,
    "dodge.kernel_cache": 0,
    "dodge.attacks": 5,
}
#: Sub-packages of dodge and their layers.
PACKAGE_LAYER = {"motion": 1, "geometry": 2, "backends": 3, "graph": 4, "search": 5}
TOP = 6

#: Upward imports tolerated for now, as ``(importer, target)`` (no line number, so
#: an unrelated edit of the importer does not break the entry).  Each entry is work
#: in progress on another branch and is removed when it lands.
#: upward imports tolerated for now, as (importer, target) pairs (none: result merging
#: moved into dodge/search/results.py, so dodge/search no longer imports dodge.distributed)
ALLOWED_TEMPORARILY: set = set()


def layer(mod: str) -> int:
    if mod in MODULE_LAYER:
        return MODULE_LAYER[mod]
    parts = mod.split(".")
    if len(parts) >= 2 and parts[1] in PACKAGE_LAYER:
        return PACKAGE_LAYER[parts[1]]
    return TOP


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def is_module(mod: str) -> bool:
    p = ROOT / Path(*mod.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def root_exports() -> dict:
    """``dodge._EXPORTS`` read from the source: public name → module (lazy in ``dodge``)."""
    tree = ast.parse((PKG / "__init__.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "_EXPORTS"
                                                 for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError("dodge/__init__.py has no _EXPORTS")


EXPORTS = root_exports()


def imported_modules(mod: str, is_pkg: bool, node) -> list:
    """The dodge modules that import statement ``node`` in module ``mod`` loads."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "dodge"]
    if node.level:
        base = mod.split(".") if is_pkg else mod.split(".")[:-1]
        if node.level > 1:
            base = base[:len(base) - (node.level - 1)]
        src = ".".join(base + ([node.module] if node.module else []))
    else:
        src = node.module or ""
    if src.split(".")[0] != "dodge":
        return []
    out = []
    for a in node.names:
        sub = f"{src}.{a.name}"
        if is_module(sub):
            out.append(sub)                        # from pkg import submodule
        elif src == "dodge" and a.name in EXPORTS:
            out.append(EXPORTS[a.name])            # from dodge import Engine -> its module
        else:
            out.append(src)
    return out


def upward_imports() -> list:
    found = []
    for path in sorted(PKG.rglob("*.py")):
        mod = module_name(path)
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            for target in imported_modules(mod, path.name == "__init__.py", node):
                if layer(target) > layer(mod):
                    found.append((mod, node.lineno, target))
    return sorted(set(found))


def test_no_module_imports_a_higher_layer():
    up = upward_imports()
    bad = [(m, ln, t) for m, ln, t in up if (m, t) not in ALLOWED_TEMPORARILY]
    assert not bad, "upward imports:\n" + "\n".join(
        f"{m}:{ln} imports {t} (layer {layer(t)} above layer {layer(m)})" for m, ln, t in bad)


def test_allowed_entries_are_still_needed():
    """An entry of ALLOWED_TEMPORARILY that no longer matches must be removed."""
    stale = ALLOWED_TEMPORARILY - {(m, t) for m, _, t in upward_imports()}
    assert not stale, f"remove these from ALLOWED_TEMPORARILY: {sorted(stale)}"


def test_renamed_modules_are_gone_and_relative_imports_resolve():
    mods = {module_name(p) for p in PKG.rglob("*.py")}
    assert "dodge.geometry.masks" in mods and "dodge.engine" not in mods
    assert "dodge.attack" not in mods                       # merged into dodge.attacks
    # the walk resolves relative and function-local imports
    assert ("dodge.backends.numba_be", "dodge.geometry.masks") in {
        (m, t) for m, _, t in _all_imports()}


def _all_imports():
    for path in sorted(PKG.rglob("*.py")):
        mod = module_name(path)
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for t in imported_modules(mod, path.name == "__init__.py", node):
                    yield mod, node.lineno, t


def test_the_walk_catches_an_upward_local_import():
    src = "def f():\n    from ..score import x\n"
    node = ast.parse(src).body[0].body[0]
    targets = imported_modules("dodge.graph.build", False, node)
    assert targets == ["dodge.score"] and layer("dodge.score") > layer("dodge.graph.build")


def test_import_dodge_is_cheap():
    """``import dodge`` works in a fresh interpreter and loads neither pyopencl nor numba
    (the public names are lazy)."""
    code = ("import sys, dodge; print(dodge.__version__); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('pyopencl', 'numba', 'dask', 'matplotlib')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    version, heavy = out.stdout.strip().splitlines()
    assert version and heavy == "[]", heavy
