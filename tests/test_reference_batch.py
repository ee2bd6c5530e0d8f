"""The recorded reference batch (issue 13): today's engine gives the results recorded
before the batch refactor (``tests/make_reference_batch.py``) for the same graph and
queries.

Discrete fields (found, reason, kind, chosen dodge edge and path, source, stage counts,
timeline edges) must be equal; float fields equal within 1e-9 m or s (relative 1e-9),
because the graph is rebuilt from the BVH files on the machine that runs the test, and
numpy's trigonometry may round differently on another CPU.  On the recording machine
they are bit-identical.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dodge.attacks import AttackBatch
from dodge.distributed import pack
from dodge.score import states_from_arrays
from dodge.search.engine import Engine

REF = Path(__file__).resolve().parent / "data" / "reference_batch.npz"


@pytest.fixture(scope="module")
def reference(boxing_graph):
    with np.load(REF) as z:
        d = {k: z[k] for k in z.files}
    states = states_from_arrays(d["q_edge"], d["q_time"], d["q_transform"])
    batch = AttackBatch(d["q_spheres"], d["q_counts"])
    want = {k[4:]: v for k, v in d.items() if k.startswith("res_")}
    return states, batch, want


def _compare(got: dict, want: dict):
    assert sorted(got) == sorted(want)
    for k in sorted(want):
        a, b = np.asarray(got[k]), np.asarray(want[k])
        assert a.shape == b.shape, k
        if b.dtype.kind == "f":
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9, equal_nan=True, err_msg=k)
        else:
            assert a.dtype == b.dtype and np.array_equal(a, b), k


@pytest.mark.parametrize("size", [600, 97])
def test_reference_batch_matches(boxing_graph, reference, size):
    """The whole batch at once and in blocks of 97 (uneven blocks, merged)."""
    from dodge.distributed import merge
    states, batch, want = reference
    eng = Engine(boxing_graph, backend="numba")
    parts = [eng.dodge_batch(states[a:a + size],
                             AttackBatch(batch.spheres[a:a + size], batch.counts[a:a + size]))
             for a in range(0, len(states), size)]
    got = parts[0] if len(parts) == 1 else merge(parts)
    _compare(pack(got), want)


def test_reference_single_queries(boxing_graph, reference):
    """A sample of single ``engine.dodge`` calls gives the recorded rows."""
    states, batch, want = reference
    eng = Engine(boxing_graph, backend="numba")
    for i in range(0, len(states), 37):
        r = eng.dodge(states[i], batch.spheres[i, :batch.counts[i]])
        assert r.found == bool(want["found"][i])
        if r.found:
            assert r.V == pytest.approx(float(want["V"][i]), rel=1e-9, abs=1e-9)
            assert r.kind == ("", "dodge", "evade")[int(want["kind"][i])]
            o = want["path_offsets"]
            assert list(r.path) == list(want["path_edges"][o[i]:o[i + 1]])


def test_reference_with_distance_bounds(boxing_graph, reference, monkeypatch):
    """The bounded distance stage (``bound=True``) and every safe candidate's exact
    distance (the default) give the same results, also when every block is bounded."""
    import dodge.search.batch as B
    from dodge.search.config import SearchConfig
    states, batch, want = reference
    cfg = SearchConfig(bound=True)
    got = Engine(boxing_graph, backend="numba", config=cfg).dodge_batch(states, batch)
    _compare(pack(got), want)
    monkeypatch.setattr(B, "BOUND_MIN", 1)
    eng = Engine(boxing_graph, backend="numba", config=cfg)
    for i in range(0, 60, 6):                              # single queries, bounded
        one = eng.dodge_batch(states[i:i + 1], AttackBatch(batch.spheres[i:i + 1],
                                                           batch.counts[i:i + 1]))
        assert bool(one.found[0]) == bool(want["found"][i])
        if one.found[0]:
            assert float(one.V[0]) == pytest.approx(float(want["V"][i]), rel=1e-9, abs=1e-9)
