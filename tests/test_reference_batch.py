"""The recorded reference batch (issue 13): today's engine gives the results recorded
before the batch refactor (``tests/make_reference_batch.py``) for the same graph and
queries.

The graph is rebuilt from the BVH files on the machine that runs the test.  When it is
bit-identical to the recorded build (``graph_sha``), discrete fields (found, reason, kind,
chosen dodge edge and path, source, stage counts, timeline edges) must be equal and float
fields equal within 1e-9 (on the recording machine they are bit-identical).  On a CPU whose
BLAS or SIMD trigonometry rounds differently the graph's floats differ in their last bits,
which may flip a near-tie here and there: then at least 98 % of the queries must match
that way, and the test says how many did.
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
    from tests.make_reference_batch import graph_sha
    same = "graph_sha" in d and str(d["graph_sha"]) == graph_sha(boxing_graph)
    return states, batch, want, same


_ROW_KEYS = ("found", "reason", "kind", "dodge_edge", "source", "candidates", "after_timing",
             "after_pruning", "evaluated", "safe", "safe_dodges")
_ROW_FLOATS = ("p", "Va", "Vd", "Vt", "V", "min_distance", "t_min", "t_align", "t_dodge")


def _compare(got: dict, want: dict, same_graph: bool = True):
    assert sorted(got) == sorted(want)
    if not same_graph:                       # another CPU's rounding: row by row, 98 %
        n = len(want["found"])
        ok = np.ones(n, bool)
        for k in _ROW_KEYS:
            ok &= np.asarray(got[k]) == np.asarray(want[k])
        for k in _ROW_FLOATS:
            a, b = np.asarray(got[k], np.float64), np.asarray(want[k], np.float64)
            ok &= np.isclose(a, b, rtol=1e-6, atol=1e-6, equal_nan=True)
        go, wo = np.asarray(got["path_offsets"]), np.asarray(want["path_offsets"])
        for i in np.nonzero(ok)[0]:
            ok[i] = np.array_equal(got["path_edges"][go[i]:go[i + 1]],
                                   want["path_edges"][wo[i]:wo[i + 1]])
        assert ok.mean() >= 0.98, f"only {ok.sum()} of {n} queries match the reference"
        return
    for k in sorted(want):
        a, b = np.asarray(got[k]), np.asarray(want[k])
        assert a.shape == b.shape, k
        if b.dtype.kind == "f":
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9, equal_nan=True, err_msg=k)
        else:
            assert a.dtype == b.dtype and np.array_equal(a, b), k


def test_reference_graph_is_the_recorded_build_here(boxing_graph, reference):
    """Where the rebuilt graph differs from the recorded one, say so (the comparisons then
    run row by row); on the recording machine kind it is the same build."""
    if not reference[3]:
        import warnings
        warnings.warn("the rebuilt boxing graph is not bit-identical to the recorded one "
                      "(another CPU's rounding): the reference batch is compared row by row",
                      stacklevel=2)


@pytest.mark.parametrize("size", [600, 97])
def test_reference_batch_matches(boxing_graph, reference, size):
    """The whole batch at once and in blocks of 97 (uneven blocks, merged)."""
    from dodge.distributed import merge
    states, batch, want, same = reference
    eng = Engine(boxing_graph, backend="numba")
    parts = [eng.dodge_batch(states[a:a + size],
                             AttackBatch(batch.spheres[a:a + size], batch.counts[a:a + size]))
             for a in range(0, len(states), size)]
    got = parts[0] if len(parts) == 1 else merge(parts)
    _compare(pack(got), want, same)


def test_reference_single_queries(boxing_graph, reference):
    """A sample of single ``engine.dodge`` calls gives the recorded rows."""
    states, batch, want, same = reference
    eng = Engine(boxing_graph, backend="numba")
    if not same:                 # another CPU's build: single queries against today's batch
        want = pack(eng.dodge_batch(states, batch))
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
    states, batch, want, same = reference
    cfg = SearchConfig(bound=True)
    got = Engine(boxing_graph, backend="numba", config=cfg).dodge_batch(states, batch)
    _compare(pack(got), want, same)
    monkeypatch.setattr(B, "BOUND_MIN", 1)
    eng = Engine(boxing_graph, backend="numba", config=cfg)
    if not same:                 # another CPU's build: against today's unbounded batch
        want = pack(Engine(boxing_graph, backend="numba").dodge_batch(states, batch))
    for i in range(0, 60, 6):                              # single queries, bounded
        one = eng.dodge_batch(states[i:i + 1], AttackBatch(batch.spheres[i:i + 1],
                                                           batch.counts[i:i + 1]))
        assert bool(one.found[0]) == bool(want["found"][i])
        if one.found[0]:
            assert float(one.V[0]) == pytest.approx(float(want["V"][i]), rel=1e-9, abs=1e-9)


def test_row_by_row_mode_tolerates_near_ties_only(reference):
    """The comparison used on another CPU's build passes a few flipped rows (near-ties)
    and fails a real change."""
    want = reference[2]
    got = {k: np.array(v, copy=True) for k, v in want.items()}
    got["kind"][:5] = 3 - np.clip(got["kind"][:5], 1, 2)       # 5 of 600 rows differ
    _compare(got, want, same_graph=False)
    got["V"][:40] += 0.01                                       # 40 rows: a real change
    with pytest.raises(AssertionError, match="queries match"):
        _compare(got, want, same_graph=False)
