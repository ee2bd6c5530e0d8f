"""``Engine.dodge`` from 4 threads at once gives exactly the serial results, on every back end.

Issue 8 (reliability) and the paper's own future work (§7: search on another
thread while the game runs).  One engine is shared by four threads that
start together (a barrier) and run the same queries in different orders;
every field of every result (path, p, scores, distances, times, counts,
segments) must equal the serial run's bit for bit, and synthesis from the
threads must give the serial clips.  What is and is not thread-safe is
written up in ``docs/reliability.md``.

:func:`small_graph` (a synthetic-boxer graph with grids, about 1.5 s to
build) is shared with ``test_fuzz_attacks.py`` and ``test_backend_fallback.py``.
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache

import numpy as np
import pytest

from dodge.backends import get_backend
from dodge.errors import BackendUnavailable

THREADS = 4
BACKENDS = ["numpy", "numba", "opencl"]
#: queries per back end (the NumPy reference is slow)
N_QUERIES = {"numpy": 4, "numba": 40, "opencl": 40}


@lru_cache(maxsize=1)
def small_graph():
    """Synthetic boxer (2 clips of 30 s at 30 fps, 14 dodges) → motion graph with grids."""
    from dodge.datasets import synthetic_boxer
    from dodge.datasets.synthetic import SyntheticConfig
    from dodge.graph.build import build_graph
    from dodge.search.grid import build_grids
    ms = synthetic_boxer(seed=0, fps=30, config=SyntheticConfig(n_clips=2, clip_seconds=30.0))
    g = build_graph(ms, progress=False)
    build_grids(g)
    return g


@lru_cache(maxsize=1)
def small_queries(n: int = 40, seed: int = 11):
    """``n`` seeded (state, ball) pairs on :func:`small_graph` (about a third are dodged)."""
    from dodge.demo import random_queries
    return random_queries(small_graph(), n, seed=seed, distance=(5, 8), speed=(4, 7),
                          radius=0.06)


@lru_cache(maxsize=None)
def query_mix(n: int) -> tuple:
    """Indices of ``n`` queries of :func:`small_queries`, alternately dodged and not."""
    from dodge.search.engine import Engine
    eng = Engine(small_graph(), backend="numba")
    states, balls = small_queries()
    found = [eng.dodge(s, b).found for s, b in zip(states, balls)]
    yes = [k for k, f in enumerate(found) if f]
    no = [k for k, f in enumerate(found) if not f]
    mix = [k for pair in zip(yes, no) for k in pair] + yes[len(no):] + no[len(yes):]
    return tuple(mix[:n])


def backend_or_skip(name: str):
    """``get_backend(name)``, skipping when it cannot run here (failing under CI)."""
    try:
        return get_backend(name)
    except BackendUnavailable as exc:
        if os.environ.get("CI"):
            pytest.fail(f"in CI every back end must run: {exc}")
        pytest.skip(f"back end {name} unavailable here: {exc}")


def signature(r) -> tuple:
    """Every field of a DodgeResult except timings, NaN-safe and exact (floats as hex)."""
    def f(x):
        return float(x).hex()
    seg = tuple((k, np.asarray(v).tobytes()) for k, v in sorted(r.segments.items()))
    return (r.found, r.reason, r.kind, r.path.tobytes(), r.dodge_edge, f(r.p),
            r.scaled_edges.tobytes(), f(r.Va), f(r.Vd), f(r.Vt), f(r.V), f(r.min_distance),
            f(r.t_min), f(r.t_align), f(r.t_dodge), tuple(sorted(r.counts.items())), r.source,
            seg)


@pytest.fixture(scope="module", params=BACKENDS)
def engine(request):
    from dodge.search.engine import Engine
    backend_or_skip(request.param)
    return Engine(small_graph(), backend=request.param)


def _run_threads(work, n=THREADS):
    """Run ``work(i)`` on ``n`` threads released together; re-raise the first failure."""
    barrier = threading.Barrier(n)

    def go(i):
        barrier.wait(timeout=60)
        return work(i)

    with ThreadPoolExecutor(n) as ex:
        return [f.result(timeout=300) for f in [ex.submit(go, i) for i in range(n)]]


def test_four_threads_give_the_serial_results(engine):
    states, balls = small_queries()
    idx = query_mix(N_QUERIES[engine.backend.name])
    states, balls = [states[k] for k in idx], [balls[k] for k in idx]
    n = len(idx)
    serial = [signature(engine.dodge(s, b)) for s, b in zip(states, balls)]
    assert sum(s[0] for s in serial) >= 2, "the queries should include found dodges"

    def work(i):
        order = [(k + 3 * i) % n for k in range(n)]      # a different order per thread
        order = order[::-1] if i % 2 else order
        return {k: signature(engine.dodge(states[k], balls[k])) for k in order}

    for got in _run_threads(work):
        assert len(got) == n
        bad = [k for k in range(n) if got[k] != serial[k]]
        assert not bad, f"{engine.backend.name}: queries {bad} differ from the serial run"


def test_exhaustive_and_synthesis_from_threads(engine):
    states, balls = small_queries()
    found = [k for k in query_mix(N_QUERIES[engine.backend.name])
             if engine.dodge(states[k], balls[k]).found][:1 if engine.backend.name == "numpy"
                                                          else 3]
    assert found
    want = {}
    for k in found:
        r = engine.dodge(states[k], balls[k])
        want[k] = (signature(engine.dodge(states[k], balls[k], exhaustive=True)),
                   engine.synthesize(states[k], r).positions())

    def work(i):
        out = {}
        for k in found[i % len(found):] + found[:i % len(found)]:
            ex = signature(engine.dodge(states[k], balls[k], exhaustive=True))
            clip = engine.synthesize(states[k], engine.dodge(states[k], balls[k]))
            out[k] = (ex, clip.positions())
        return out

    for got in _run_threads(work):
        for k in found:
            assert got[k][0] == want[k][0], f"exhaustive query {k} differs"
            assert np.array_equal(got[k][1], want[k][1]), f"synthesised clip {k} differs"


def test_one_engine_per_thread_and_concurrent_get_backend():
    """Engines built concurrently on one graph (and get_backend racing) agree with serial."""
    from dodge.search.engine import Engine
    name = "numba"
    g = small_graph()
    states, balls = small_queries()
    ref = Engine(g, backend=name)
    want = [signature(ref.dodge(s, b)) for s, b in zip(states[:12], balls[:12])]

    def work(i):
        be = get_backend(name)
        eng = Engine(g, backend=name)
        return be, [signature(eng.dodge(s, b)) for s, b in zip(states[:12], balls[:12])]

    out = _run_threads(work)
    assert all(be is out[0][0] for be, _ in out), "get_backend must return one cached object"
    assert all(sig == want for _, sig in out)
