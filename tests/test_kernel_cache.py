"""The first-run notice of :mod:`dodge.kernel_cache` (issue 15): one line when the
numba kernels compile, none when numba's persistent cache already holds them."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

KERNEL = textwrap.dedent("""
    import numba

    @numba.njit(cache=True)
    def twice(x):
        return 2 * x
""")

RUN = textwrap.dedent("""
    import sys
    sys.path.insert(0, sys.argv[1])
    from dodge.kernel_cache import compile_notice
    import tinykernel
    print(compile_notice(lambda: tinykernel.twice(21), key="test", modules=("tinykernel",),
                         seconds=1))
""")


def _run(tmp_path, env):
    p = subprocess.run([sys.executable, "-c", RUN, str(tmp_path)], env=env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "42"
    return p.stderr


def test_line_only_when_compiling(tmp_path):
    (tmp_path / "tinykernel.py").write_text(KERNEL)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("NUMBA_DISABLE_JIT", None)
    first = _run(tmp_path, env)
    assert first.count("compiling kernels, once: ~1 s") == 1
    assert (tmp_path / "cache" / "dodge").is_dir()
    assert "compiling" not in _run(tmp_path, env)           # a second process: cached
    # an edited kernel is compiled again, and says so
    (tmp_path / "tinykernel.py").write_text(KERNEL + "\n\ndef other():\n    return 1\n")
    assert "compiling kernels" in _run(tmp_path, env)
    assert "compiling" not in _run(tmp_path, env)
    # an emptied numba cache too
    import shutil
    for d in (tmp_path / "cache").iterdir():
        if d.name != "dodge":
            shutil.rmtree(d)
    assert "compiling kernels" in _run(tmp_path, env)
