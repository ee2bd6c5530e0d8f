"""Where the OpenCL kernel sources live.

The sources are kept at the top of the repository in ``kernels/`` (the
user's layout).  A wheel carries them inside the package as
``dodge/kernels`` (see ``pyproject.toml``); an editable install finds them
next to the package.  :func:`kernel_dir` hides the difference.
"""
from __future__ import annotations

import os
from pathlib import Path

_PKG = Path(__file__).resolve().parent


def kernel_dir() -> Path:
    """Return the folder holding the ``*.cl`` kernel sources.

    Order: ``$DODGE_KERNEL_DIR``, ``dodge/kernels`` (installed wheel),
    ``../kernels`` (source tree / editable install).
    """
    env = os.environ.get("DODGE_KERNEL_DIR")
    candidates = [Path(env)] if env else []
    candidates += [_PKG / "kernels", _PKG.parent / "kernels"]
    for c in candidates:
        if c.is_dir() and any(c.glob("*.cl")):
            return c
    raise FileNotFoundError(
        "dodge: cannot find the OpenCL kernel sources; looked in "
        + ", ".join(str(c) for c in candidates)
    )


def kernel_source(name: str) -> str:
    """Return the text of ``kernels/<name>`` (e.g. ``"raster.cl"``)."""
    path = kernel_dir() / name
    if not path.is_file():
        raise FileNotFoundError(f"dodge: kernel source {path} does not exist")
    return path.read_text(encoding="utf-8")
