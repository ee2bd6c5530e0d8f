"""Batched search equals the one-by-one search (issue 6), on every back end."""
from __future__ import annotations

import numpy as np
import pytest

from dodge.attacks import AttackBatch
from dodge.demo import random_queries
from dodge.search.batch import SOURCES
from dodge.search.engine import Engine

from .backend_util import need_backend

#: every back end; one that cannot run here skips in its test (fails under CI), never at
#: collection
BACKENDS = ["numpy", "numba", "opencl"]


@pytest.fixture(scope="module")
def batch_queries(boxing_graph):
    return random_queries(boxing_graph, 300, seed=21, distance=(4.0, 8.0), speed=(4.0, 9.0),
                          radius=0.06)


@pytest.mark.parametrize("backend", BACKENDS)
def test_batch_equals_single(boxing_graph, batch_queries, backend):
    states, balls = batch_queries
    n = 300 if backend != "numpy" else 60
    states, balls = states[:n], balls[:n]
    need_backend(backend)
    eng = Engine(boxing_graph, backend=backend)
    out = eng.dodge_batch(states, AttackBatch.from_attacks(balls))
    assert out.n == n
    for i, (st, b) in enumerate(zip(states, balls)):
        r = eng.dodge(st, b)
        assert r.found == bool(out.found[i]), i
        assert r.source == SOURCES[out.source[i]]
        if r.found:
            assert np.array_equal(r.path, out.path(i))
            assert r.V == out.V[i] and r.p == out.p[i]
            assert r.min_distance == out.min_distance[i]
        else:
            assert r.reason == out.reason_text(i)
    assert out.found.sum() > 0


def test_blocks_give_the_same_result(boxing_graph, batch_queries):
    """A batch run block by block (bounded memory) equals the batch run in one block."""
    from dodge.distributed import results_equal
    from dodge.search.state import State
    states, balls = batch_queries
    eng = Engine(boxing_graph, backend="numba")
    whole = eng.dodge_batch(states, balls, block=len(states))
    for blk in (1, 7, 128):
        parts = eng.dodge_batch(states, balls, block=blk)
        assert results_equal(parts, whole), blk
    assert eng.max_block >= 1024
    bad = list(states)
    bad[130] = State(10 ** 6, 0.0)
    with pytest.raises(ValueError, match=r"^query 130: State.edge"):
        eng.dodge_batch(bad, balls, block=128)
    # the index is an attribute too, for every block size and in the threads of blocks
    from dodge.errors import QueryError
    for blk in (7, 128, len(states)):
        with pytest.raises(QueryError) as info:
            eng.dodge_batch(bad, balls, block=blk)
        assert info.value.query == 130 and info.value.reason.startswith("State.edge")
    with pytest.raises(ValueError, match="block"):
        eng.dodge_batch(states, balls, block=0)


def test_attack_batch_validation_and_io(tmp_path):
    good = np.zeros((3, 4, 5), np.float32)
    good[..., 3] = 0.1
    good[..., 4] = np.arange(4) * 0.1
    b = AttackBatch(good, [4, 2, 1])
    assert [len(r) for r in b.rows()] == [4, 2, 1]
    b.save(tmp_path / "a.npz")
    b2 = AttackBatch.load(tmp_path / "a.npz")
    assert np.array_equal(b2.spheres, b.spheres) and np.array_equal(b2.counts, b.counts)
    bad = good.copy()
    bad[1, 1, 3] = -1
    with pytest.raises(ValueError, match=r"attacks\[1\]\[1\]\.r"):
        AttackBatch(bad, [4, 2, 1])
    bad = good.copy()
    bad[2, 0, 0] = np.nan
    with pytest.raises(ValueError, match=r"attacks\[2\]\[0\]\.x is not finite"):
        AttackBatch(bad, [4, 2, 1])
    bad[2, 0, 0] = 0
    bad[0, 2, 4] = 0.0
    with pytest.raises(ValueError, match=r"attacks\[0\]\[2\]\.t"):
        AttackBatch(bad)
    with pytest.raises(ValueError, match=r"counts\[1\]"):
        AttackBatch(good, [4, 0, 1])
    with pytest.raises(ValueError, match="shape"):
        AttackBatch(np.zeros((3, 5)))
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(ValueError, match="junk.npz"):
        AttackBatch.load(tmp_path / "junk.npz")


def test_states_as_arrays(boxing_graph, batch_queries):
    """``dodge_batch`` takes States (arrays) as they are: the same result as a list of
    State; bad arrays are refused naming the field and the row."""
    from dodge.distributed import results_equal
    from dodge.search.state import State, States
    states, balls = batch_queries
    eng = Engine(boxing_graph, backend="numba")
    sa = States.of(states[:40])
    assert len(sa) == 40 and sa[3] == states[3] and isinstance(sa[2:5], States)
    assert results_equal(eng.dodge_batch(sa, balls[:40]), eng.dodge_batch(states[:40], balls[:40]))
    assert States.of(dict(edge=sa.edge, time=sa.time, transform=sa.transform)).time is not None
    with pytest.raises(ValueError, match=r"States.time\[1\]"):
        States([0, 1], [0.0, -1.0], np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"transform\[0\]"):
        States([0], [0.0], [[np.nan, 0, 0]])
    with pytest.raises(ValueError, match="shape"):
        States([0, 1], [0.0], np.zeros((2, 3)))
    with pytest.raises(TypeError, match=r"states\[1\]"):
        States.of([State(0), (0, 0.0)])


def test_attack_batch_csr():
    """AttackBatch holds CSR arrays (data, offsets): from the padded form, from CSR, by
    slice and by take, with the same attacks and the same clear errors."""
    rng = np.random.default_rng(3)
    counts = np.array([3, 1, 4])
    pad = np.zeros((3, 4, 5), np.float32)
    for i, c in enumerate(counts):
        pad[i, :c, :3] = rng.normal(size=(c, 3))
        pad[i, :c, 3] = 0.1
        pad[i, :c, 4] = np.arange(c) * 0.1
    b = AttackBatch(pad, counts)
    assert b.data.shape == (8, 5) and list(b.offsets) == [0, 3, 4, 8]
    assert np.array_equal(b.spheres, pad) and list(b.counts) == [3, 1, 4]
    c = AttackBatch.from_csr(b.data, b.offsets)
    assert np.array_equal(c.spheres, pad)
    s = b[1:3]
    assert len(s) == 2 and list(s.counts) == [1, 4] and np.array_equal(s.data, b.data[3:])
    t = b.take([2, 0])
    assert list(t.counts) == [4, 3] and np.array_equal(t[1].spheres, b[0].spheres)
    bad = b.data.copy()
    bad[5, 4] = -1.0                         # attack 2, sphere 1: time goes back
    with pytest.raises(ValueError, match=r"attacks\[2\]\[1\]\.t .* before attacks\[2\]\[0\]"):
        AttackBatch.from_csr(bad, b.offsets)
    ok = b.data.copy()
    ok[3, 4] = 0.0                           # a new attack may start earlier than the last
    AttackBatch.from_csr(ok, b.offsets)
    with pytest.raises(ValueError, match="no sphere"):
        AttackBatch.from_csr(b.data, [0, 3, 3, 8])
    with pytest.raises(ValueError, match="end at 8"):
        AttackBatch.from_csr(b.data, [0, 3, 4, 7])
