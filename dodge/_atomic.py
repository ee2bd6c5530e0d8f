"""Atomic file writes: a temporary file beside the target, fsync, then ``os.replace``.

Every file dodge writes (graphs, BVH, annotations, attack and result files,
HTML, PNG, JSON) goes through here, so an interrupted write (an exception, a
kill, a full disk) never leaves a half-written file under the target name:
the old file, if any, stays as it was.  The new file gets the permission
bits of the file it replaces, else the usual ``0o666 & ~umask`` (a plain
``tempfile.mkstemp`` file would be private, ``0o600``).  After a SIGKILL the
temporary file (``NAME.XXXX.tmp...`` beside the target) may remain; it is
never read and may be deleted.
"""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_open", "atomic_write"]


def _umask() -> int:
    old = os.umask(0o022)
    os.umask(old)
    return old


_UMASK = _umask()   # read once at import: changing the umask is not thread-safe


def _mode_for(path: Path) -> int:
    try:
        return os.stat(path).st_mode & 0o777
    except OSError:
        return 0o666 & ~_UMASK


def _temp_beside(path: Path, suffix: str) -> tuple[int, str]:
    path.parent.mkdir(parents=True, exist_ok=True)
    return tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp" + suffix, dir=path.parent)


def _finish(tmp: str, path: Path) -> None:
    os.chmod(tmp, _mode_for(path))
    os.replace(tmp, path)


def _discard(tmp: str) -> None:
    try:
        os.unlink(tmp)
    except OSError:
        pass


def atomic_write(path, write, fsync: bool = True) -> Path:
    """Call ``write(tmp_path)`` (a str ending in the target's suffix), then rename it to ``path``.

    For writers that want a file name (``np.savez``, ``fig.savefig``).  Returns the path.
    """
    path = Path(path)
    fd, tmp = _temp_beside(path, path.suffix)
    os.close(fd)
    try:
        write(tmp)
        if fsync:
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
        _finish(tmp, path)
    except BaseException:
        _discard(tmp)
        raise
    return path


@contextmanager
def atomic_open(path, mode: str = "w", encoding: str | None = "utf-8", newline=None):
    """``with atomic_open(path) as f: f.write(...)``: the file appears whole or not at all."""
    path = Path(path)
    fd, tmp = _temp_beside(path, "")
    try:
        kw = {} if "b" in mode else dict(encoding=encoding, newline=newline)
        with os.fdopen(fd, mode, **kw) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        _finish(tmp, path)
    except BaseException:
        _discard(tmp)
        raise
