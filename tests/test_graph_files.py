"""Graph files and attack files copied between machines: clear errors, atomic writes.

Issue 8 (reliability) §3.  A graph file (``.dodge``, a zip of ``.npy``
arrays plus a JSON header with a SHA-256 per array, :mod:`dodge.graph.io`)
may arrive truncated, with flipped bytes, from another format version or
from a dodge whose arrays differ; each must give
:class:`dodge.errors.GraphFileError` naming the file, and nothing else.  A
flipped byte in a part that no reader uses (zip timestamps, padding) may
load, but then every array must be the one that was saved (the checksums
guarantee it).  Writes are atomic: a process killed with SIGKILL in the
middle of :meth:`MotionGraph.save` leaves the old file intact and loadable.
The same sweeps run over attack files (``AttackBatch.save`` ``.npz``).
Counts go to ``$DODGE_FUZZ_TALLY`` (see ``tests/test_fuzz_bvh.py``).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from dodge.attacks import AttackBatch, random_balls
from dodge.errors import GraphFileError
from dodge.graph.io import load_graph
from tests.test_fuzz_bvh import Tally, time_limit
from tests.test_threads import small_graph

TALLY = Tally("graph and attack files")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module", autouse=True)
def _dump_tally():
    yield
    TALLY.dump()


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """(path, bytes, graph) of the small synthetic graph saved once."""
    g = small_graph()
    p = tmp_path_factory.mktemp("graph-files") / "g.dodge"
    g.save(p)
    return p, p.read_bytes(), g


def _same_arrays(a, b) -> bool:
    return set(a.arrays) == set(b.arrays) and all(
        np.array_equal(v, b.arrays[k], equal_nan=v.dtype.kind == "f") for k, v in a.arrays.items())


def _load_damaged(path: Path, data: bytes, kind: str, original) -> str:
    """Write ``data`` to ``path``, load it; only GraphFileError naming it or an intact graph."""
    path.write_bytes(data)
    with time_limit(10.0, f"{kind} {path.name}"):
        try:
            g = load_graph(path)
        except GraphFileError as e:
            assert str(path) in str(e), f"{kind}: the error does not name the file: {e}"
            TALLY.add(kind, "GraphFileError")
            return "error"
    assert _same_arrays(g, original), f"{kind}: a damaged file loaded different arrays"
    TALLY.add(kind, "loaded intact (unused bytes)")
    return "intact"


def test_every_truncation_is_a_clear_error(saved, tmp_path):
    p, data, g = saved
    cuts = sorted(set(np.linspace(0, len(data) - 1, 60).astype(int).tolist() + [0, 1, 21, 22]))
    out = [_load_damaged(tmp_path / "t.dodge", data[:n], "graph: truncated", g) for n in cuts]
    assert out.count("error") == len(cuts)


def test_flipped_bytes_are_caught_or_harmless(saved, tmp_path):
    p, data, g = saved
    rng = np.random.default_rng(0)
    # spread over the file, plus the first and last kilobyte (headers, central directory)
    pos = np.unique(np.concatenate([np.linspace(0, len(data) - 1, 120).astype(int),
                                    rng.integers(0, 1024, 20),
                                    rng.integers(len(data) - 1024, len(data), 20)]))
    out = []
    for i, k in enumerate(pos):
        d = bytearray(data)
        d[k] ^= 1 << (i % 8)
        out.append(_load_damaged(tmp_path / "f.dodge", bytes(d), "graph: one flipped bit", g))
    # nearly every flip lands in array data or a header that is checked
    assert out.count("error") >= 0.9 * len(out), out.count("intact")


def _rewrite(src: Path, dst: Path, header_edit=None, drop=()):
    """Copy the zip ``src`` to ``dst`` with the header edited and some members dropped."""
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w") as zo:
        for info in zi.infolist():
            name = info.filename
            if name.removesuffix(".npy") in drop:
                continue
            body = zi.read(name)
            if name.endswith(".json") and header_edit:
                h = json.loads(body)
                header_edit(h)
                body = json.dumps(h).encode()
            zo.writestr(name, body)


def test_other_versions_and_incompatible_writers(saved, tmp_path):
    p, _, g = saved
    cases = {
        "version 2": (lambda h: h.update(version=2), (), "version 2"),
        "version as text": (lambda h: h.update(version="1"), (), "version '1'"),
        "other format": (lambda h: h.update(format="fairmotion"), (), "format is 'fairmotion'"),
        "array missing from header and file": (
            lambda h: h["arrays"].pop("edge_src"), ("edge_src",), "incompatible dodge"),
        "array listed but absent": (None, ("edge_cost",), "edge_cost' is missing"),
        "array of another dtype": (
            lambda h: h["arrays"]["edge_src"].update(dtype="float64"), (), "checksum"),
        "no arrays table": (lambda h: h.pop("arrays"), (), "arrays"),
        "skeleton missing": (lambda h: h.pop("skeleton"), (), "inconsistent"),
    }
    for kind, (edit, drop, msg) in cases.items():
        q = tmp_path / f"{kind.replace(' ', '_')}.dodge"
        _rewrite(p, q, edit, drop)
        with pytest.raises(GraphFileError, match=msg) as info:
            load_graph(q)
        assert str(q) in str(info.value), kind
        TALLY.add("graph: other version or writer", "GraphFileError")
    # the rewriting itself keeps a loadable file
    _rewrite(p, tmp_path / "same.dodge")
    assert _same_arrays(load_graph(tmp_path / "same.dodge"), g)


_KILLER = r"""
import sys, time
import numpy as np
from dodge.graph.io import load_graph
g = load_graph(sys.argv[1])
real = np.lib.format.write_array
calls = [0]
def slow(*a, **k):
    calls[0] += 1
    real(*a, **k)
    if calls[0] == 3:             # some arrays are in the temporary file: stop here
        print("writing", flush=True)
        time.sleep(60)
np.lib.format.write_array = slow
g.meta["generation"] = "new"
g.save(sys.argv[1])
print("finished", flush=True)
"""


def test_killed_while_saving_leaves_the_old_file(saved, tmp_path):
    p, data, g = saved
    target = tmp_path / "kept.dodge"
    target.write_bytes(data)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", _KILLER, str(target)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        line = proc.stdout.readline().decode()
        assert line.strip() == "writing", proc.stderr.read().decode()[-2000:]
        temps = [f for f in tmp_path.iterdir() if f.name.startswith("kept.dodge.")]
        assert temps, "save should write a temporary file beside the target"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    assert target.read_bytes() == data, "the old file was touched"
    g2 = load_graph(target)
    assert _same_arrays(g2, g) and "generation" not in g2.meta
    TALLY.add("graph: SIGKILL during save", "old file intact")


# ----------------------------------------------------------------------------- attack files

@pytest.fixture(scope="module")
def attack_file(tmp_path_factory):
    b = AttackBatch.from_attacks(random_balls(30, seed=3))
    p = tmp_path_factory.mktemp("attack-files") / "a.npz"
    b.save(p)
    return p, p.read_bytes(), b


def _load_attacks(path: Path, data: bytes, kind: str, original) -> str:
    path.write_bytes(data)
    with time_limit(10.0, f"{kind} {path.name}"):
        try:
            b = AttackBatch.load(path)
        except ValueError as e:
            assert str(path) in str(e), f"{kind}: the error does not name the file: {e}"
            TALLY.add(kind, "ValueError")
            return "error"
    # np.savez keeps CRCs, so a damaged file that loads must hold the same data
    assert np.array_equal(b.spheres, original.spheres) and np.array_equal(b.counts,
                                                                            original.counts)
    TALLY.add(kind, "loaded intact (unused bytes)")
    return "intact"


def test_attack_file_truncations_and_flips(attack_file, tmp_path):
    p, data, b = attack_file
    q = tmp_path / "d.npz"
    for n in np.linspace(0, len(data) - 1, 50).astype(int):
        assert _load_attacks(q, data[:n], "attacks: truncated", b) == "error"
    out = []
    for i, k in enumerate(np.linspace(0, len(data) - 1, 100).astype(int)):
        d = bytearray(data)
        d[k] ^= 1 << (i % 8)
        out.append(_load_attacks(q, bytes(d), "attacks: one flipped bit", b))
    assert out.count("error") >= 0.8 * len(out)


def test_attack_file_bad_contents(attack_file, tmp_path):
    _, _, b = attack_file
    s, c = b.spheres, b.counts
    nan = s.copy()
    nan[4, 0, 2] = np.nan
    neg = s.copy()
    neg[7, 0, 3] = -0.1
    back = s.copy()
    back[2, 1, 4] = back[2, 0, 4] - 1.0
    cases = {
        "no format": (dict(spheres=s, counts=c), "not a dodge attack file"),
        "other format": (dict(spheres=s, counts=c, format=np.array("x")), "not a dodge attack"),
        "no counts": (dict(spheres=s, format=np.array("dodge-attacks/1")), "'counts'"),
        "object array": (dict(spheres=np.array([None, 1], dtype=object), counts=c,
                              format=np.array("dodge-attacks/1")), "cannot read"),
        "2-D spheres": (dict(spheres=s[:, 0], counts=c, format=np.array("dodge-attacks/1")),
                        "shape"),
        "text spheres": (dict(spheres=s.astype(str), counts=c,
                              format=np.array("dodge-attacks/1")), "dtype"),
        "NaN": (dict(spheres=nan, counts=c, format=np.array("dodge-attacks/1")),
                r"\[4\]\[0\]\.z is not finite"),
        "negative radius": (dict(spheres=neg, counts=c, format=np.array("dodge-attacks/1")),
                            r"\[7\]\[0\]\.r must be > 0"),
        "times backwards": (dict(spheres=back, counts=c, format=np.array("dodge-attacks/1")),
                            r"\[2\]\[1\]\.t = -1(\.0)? is before .*\[2\]\[0\]\.t"),
        "count too large": (dict(spheres=s, counts=np.where(np.arange(len(c)) == 5, 99, c),
                                 format=np.array("dodge-attacks/1")), r"counts\[5\] = 99"),
        "float counts": (dict(spheres=s, counts=c.astype(float) + 0.5,
                              format=np.array("dodge-attacks/1")), "counts"),
    }
    for kind, (fields, msg) in cases.items():
        q = tmp_path / f"{kind.replace(' ', '_')}.npz"
        np.savez(q, **fields)
        with time_limit(10.0, kind):
            with pytest.raises(ValueError, match=msg) as info:
                AttackBatch.load(q)
        assert str(q) in str(info.value), (kind, str(info.value))
        TALLY.add("attacks: bad contents", "ValueError")
    with pytest.raises(FileNotFoundError, match="missing.npz"):
        AttackBatch.load(tmp_path / "missing.npz")


def test_written_files_follow_the_umask_and_keep_modes(saved, tmp_path):
    """Atomic writes must not leave private (0o600) temp-file modes on the outputs."""
    _, _, g = saved
    old = os.umask(0o022)
    try:
        p = tmp_path / "m.dodge"
        g.save(p)
        assert p.stat().st_mode & 0o777 == 0o644
        os.chmod(p, 0o640)
        g.save(p)                                   # replacing keeps the file's mode
        assert p.stat().st_mode & 0o777 == 0o640
        b = AttackBatch.from_attacks(random_balls(3, seed=1))
        b.save(tmp_path / "a.npz")
        assert (tmp_path / "a.npz").stat().st_mode & 0o777 == 0o644
    finally:
        os.umask(old)
    assert not [f for f in tmp_path.iterdir() if ".tmp" in f.name], "temporary files left"
