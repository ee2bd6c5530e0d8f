"""The first run explains itself: one line while the numba kernels compile.

Every numba kernel of dodge is ``@njit(cache=True)``, so numba compiles it
once and keeps the machine code in its persistent cache: ``$NUMBA_CACHE_DIR``
when set, else ``__pycache__`` beside the sources, or numba's per-user cache
folder where the package is read-only (numba's rules, not ours).  A first
``Engine()`` on an empty cache takes a while (``docs/design-choices.md``,
"Region engine", has the figure); later processes load the
compiled code in well under a second.

What this module adds is the notice: :func:`compile_notice` prints
``dodge: compiling kernels, once: ~20 s`` on stderr before a warm-up, and
only when compiling is actually needed.  It knows that from a small *record*
written after a warm-up: the names of the kernels that the warm-up left in
numba's cache.  The next process checks that each of them still has a valid
cache index (numba's index is keyed by the source file's timestamp and size,
so an edited or upgraded kernel counts as uncompiled).  The record lives in
``$NUMBA_CACHE_DIR/dodge`` when that is set, else in the user cache folder
of :mod:`platformdirs` (``~/.cache/dodge`` without it); the folder is
:func:`record_dir`.
"""
from __future__ import annotations

import importlib
import json
import os
import sys
from pathlib import Path

__all__ = ["ENGINE_MODULES", "compile_notice", "needs_compile", "record_dir"]

#: Modules whose numba kernels ``Engine()`` compiles in its warm-up.
ENGINE_MODULES = ("dodge.search.paths", "dodge.search.timing", "dodge.search.grid",
                  "dodge.search.prepare", "dodge.backends.numba_be")

_ANNOUNCED: set = set()


def record_dir() -> Path:
    """Folder of the compile records (see the module docstring)."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return Path(env) / "dodge"
    try:
        import platformdirs
        return Path(platformdirs.user_cache_dir("dodge", appauthor=False))
    except ImportError:
        return Path.home() / ".cache" / "dodge"


def _record_path(key: str) -> Path:
    import platform

    import numba

    from . import __version__
    tag = f"{key}-dodge{__version__}-numba{numba.__version__}-py{sys.version_info[0]}" \
          f"{sys.version_info[1]}-{platform.machine()}"
    return record_dir() / f"compiled-{tag}.json"


def _dispatchers(modules) -> dict:
    """``{"module.name": dispatcher}`` of the cached, non-inlined numba kernels."""
    from numba.core.registry import CPUDispatcher
    out = {}
    for name in modules:
        mod = importlib.import_module(name)
        for attr, obj in vars(mod).items():
            if (isinstance(obj, CPUDispatcher) and hasattr(obj._cache, "_cache_file")
                    and obj.targetoptions.get("inline") != "always"):
                out[f"{name}.{attr}"] = obj
    return out


def _is_cached(d) -> bool:
    """True when numba's cache holds a valid index for dispatcher ``d``."""
    try:
        return bool(d._cache._cache_file._load_index())
    except Exception:          # an unreadable index means numba compiles again
        return False


def _jit_disabled() -> bool:
    from numba.core import config
    return bool(config.DISABLE_JIT)


def needs_compile(key: str = "engine", modules=ENGINE_MODULES) -> bool:
    """Whether a warm-up of ``modules`` would compile (no record, or a kernel of
    the record without a valid cache index)."""
    if _jit_disabled():
        return False
    path = _record_path(key)
    try:
        names = json.loads(path.read_text())["kernels"]
    except (OSError, ValueError, KeyError, TypeError):
        return True
    disp = _dispatchers(modules)
    return any(n not in disp or not _is_cached(disp[n]) for n in names)


def compile_notice(warm, key: str = "engine", modules=ENGINE_MODULES, seconds: int = 20,
                   stream=None):
    """Run ``warm()``; before it print one line when it will compile kernels.

    The line, ``dodge: compiling kernels, once: ~N s``, goes to ``stream``
    (default stderr) at most once per ``key`` and process.  After a warm-up
    that compiled, the record of cached kernels is written (best effort: a
    read-only cache folder only means the line shows again next time).
    Returns what ``warm()`` returns.
    """
    need = needs_compile(key, modules)
    if need and key not in _ANNOUNCED:
        _ANNOUNCED.add(key)
        print(f"dodge: compiling kernels, once: ~{seconds} s (cached for later runs)",
              file=stream or sys.stderr, flush=True)
    out = warm()
    if need and not _jit_disabled():
        names = sorted(n for n, d in _dispatchers(modules).items() if _is_cached(d))
        path = _record_path(key)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps({"kernels": names}))
            os.replace(tmp, path)
        except OSError:
            pass
    return out
