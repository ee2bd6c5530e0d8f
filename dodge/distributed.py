"""Batched search on a Dask cluster: split, run on the workers, merge (issue 6).

DESIGN.md §1 (batch jobs that score millions of attacks) and STYLE.md habit 7:
the distributed layer is thin.  :func:`dodge_batch` cuts the queries into
chunks, runs :meth:`dodge.Engine.dodge_batch` (the single-machine function)
on each chunk on a ``dask.distributed`` worker and concatenates the
chunks in order, so the result equals the local one.

Each worker process loads the graph file once and keeps its own
:class:`~dodge.Engine` (with its OpenCL context or numba kernels) in a
module-level cache, created lazily on the first chunk and never pickled;
only file paths, small arrays and the packed results travel.  The worker
limits numba to one thread and PoCL to one compute thread, so one Dask
worker process with one thread uses one core (start workers with
``--nthreads 1``; see ``docs/batch.md``).

Results travel as :func:`~dodge.search.results.pack` dicts of arrays (the
same layout as the ``dodge-results/1`` file of :mod:`dodge.score`);
:func:`merge` is :meth:`BatchResult.concat`.  Dask is imported only inside
the functions that need a client.
"""
from __future__ import annotations

import os
import threading

import numpy as np

# the results' wire format lives with the results; re-exported here for compatibility
from .search.results import (ENTRY_FIELDS, PACKED_KEYS, RESULT_FIELDS,  # noqa: F401
                             SEG_FIELDS, BatchResult, pack, results_equal, unpack)

__all__ = ["ClusterRunner", "dodge_batch", "merge", "pack", "results_equal", "unpack", "warm_up"]


def merge(results) -> BatchResult:
    """Concatenate :class:`BatchResult` s (or packed dicts) in order; rows renumbered
    (:meth:`BatchResult.concat`, kept here for compatibility)."""
    return BatchResult.concat(list(results))


# --------------------------------------------------------------------------- worker side
_ENGINES: dict = {}
_LOCK = threading.Lock()
_STATS = {"chunks": 0, "queries": 0}


def _one_thread() -> None:
    """One numba thread and one PoCL compute thread in this process."""
    os.environ.setdefault("POCL_MAX_PTHREAD_COUNT", "1")      # PoCL < 5
    os.environ.setdefault("POCL_CPU_MAX_CU_NUM", "1")         # PoCL >= 5
    try:
        import numba
        numba.set_num_threads(1)
    except (ImportError, ValueError):
        pass


def worker_engine(graph_path, backend="numba", config=None):
    """This process's :class:`Engine` for ``graph_path`` (loaded on first use, then kept)."""
    from .search.config import SearchConfig
    config = config if config is not None else SearchConfig()
    key = (os.path.abspath(os.fspath(graph_path)), backend, repr(config))
    with _LOCK:
        eng = _ENGINES.get(key)
        if eng is None:
            _one_thread()
            from .graph.io import load_graph
            from .search.engine import Engine
            eng = Engine(load_graph(graph_path), backend=backend, config=config)
            eng._batch_lock = threading.Lock()
            _ENGINES[key] = eng
    return eng


def _run_chunk(graph_path, backend, config, exhaustive, edge, time, transform, spheres, counts):
    from .attacks import AttackBatch
    from .search.state import States
    eng = worker_engine(graph_path, backend, config)
    states = States(edge, time, transform)      # the arrays as they came, no State objects
    with eng._batch_lock:            # a worker with several threads runs chunks one by one
        r = eng.dodge_batch(states, AttackBatch(spheres, counts), exhaustive=exhaustive)
        _STATS["chunks"] += 1
        _STATS["queries"] += r.n
    return pack(r)


def worker_stats() -> dict:
    """This process's engines and the chunks / queries it has run (``client.run(worker_stats)``)."""
    import numba
    return dict(engines=len(_ENGINES), numba_threads=numba.get_num_threads(), **_STATS)


def _warm(graph_path, backend, config):
    eng = worker_engine(graph_path, backend, config)
    return eng.backend.name


# --------------------------------------------------------------------------- client side
def _inputs(states, attacks):
    """``(state arrays, AttackBatch)``: states as a sequence of State or already as the
    arrays of :func:`dodge.score.states_arrays` (then kept as they are)."""
    from .attacks import AttackBatch
    from .score import states_arrays
    ab = attacks if isinstance(attacks, AttackBatch) else AttackBatch.from_attacks(attacks)
    if isinstance(states, dict):
        sa = dict(edge=np.asarray(states["edge"], np.int32).reshape(-1),
                  time=np.asarray(states["time"], np.float64).reshape(-1),
                  transform=np.asarray(states["transform"], np.float64).reshape(-1, 3))
    else:
        sa = states_arrays(list(states))
    if len(sa["edge"]) != len(ab):
        raise ValueError(f"dodge_batch: {len(sa['edge'])} states but {len(ab)} attacks")
    return sa, ab


class ClusterRunner:
    """Runs chunks of queries on a Dask ``client``'s workers (used by :func:`dodge.score.score`).

    Parameters
    ----------
    client : distributed.Client
    graph_path : str -- a graph file every worker can read (a shared filesystem)
    backend : str -- the back end the workers use; config : SearchConfig or None
    own_client : bool -- :meth:`close` closes ``client`` (it was opened for this runner)
    in_flight : int or None -- chunks submitted and not yet collected (default twice the
        workers, at least 2): a chunk's queries are made only when it is submitted, so
        memory on the client does not grow with the number of chunks

    What travels is arrays only: per chunk the states' ``edge, time, transform`` and the
    attacks' ``spheres, counts`` out, the :func:`pack` dict of its results back.
    """

    def __init__(self, client, graph_path, backend="numba", config=None, exhaustive=False,
                 own_client=False, in_flight=None):
        from .search.config import SearchConfig
        self.client = client
        self.own_client = own_client
        self.graph_path = os.fspath(graph_path)
        self.backend_name = backend
        self.config = config if config is not None else SearchConfig()
        self.exhaustive = exhaustive
        self.in_flight = in_flight

    def close(self) -> None:
        """Close the client if this runner opened it (``dodge score --scheduler``)."""
        if self.own_client:
            self.client.close()

    def run_chunks(self, states, attacks, chunks):
        """Yield ``(i, BatchResult)`` for each ``chunks[i] = (start, stop)`` as they finish."""
        from .score import ArrayQueries
        sa, ab = _inputs(states, attacks)
        for i, r, _ in self.run_queries(ArrayQueries(sa, ab), chunks):
            yield i, r

    def run_queries(self, queries, chunks):
        """Yield ``(i, BatchResult, (state arrays, columns))`` for each ``chunks[i]`` as they
        finish; ``queries`` is a query source (:class:`dodge.score.ArrayQueries`,
        :class:`dodge.score.RandomQueries`): a chunk is made when it is submitted."""
        import uuid

        from distributed import as_completed
        tok = uuid.uuid4().hex
        window = self.in_flight
        if window is None:
            window = max(2, 2 * len(self.client.scheduler_info().get("workers", {})))
        todo = iter(enumerate(chunks))
        futs = {}

        def submit(ac):
            for i, (a, b) in todo:
                sa, ab, cols = queries.chunk(a, b)
                f = self.client.submit(_run_chunk, self.graph_path, self.backend_name,
                                       self.config, self.exhaustive, sa["edge"], sa["time"],
                                       sa["transform"], ab.spheres, ab.counts,
                                       key=f"dodge-chunk-{tok}-{a}-{b}", pure=False)
                futs[f] = (i, sa, cols)
                ac.add(f)
                return

        ac = as_completed()
        try:
            for _ in range(int(window)):
                submit(ac)
            for f in ac:
                i, sa, cols = futs.pop(f)
                d = f.result()
                f.release()
                submit(ac)
                yield i, unpack(d), (sa, cols)
        finally:
            for f in futs:
                f.cancel()


def warm_up(client, graph_path, backend="numba", config=None) -> dict:
    """Load the graph and build the engine on every worker now; worker → back end name."""
    return client.run(_warm, os.fspath(graph_path), backend, config)


def dodge_batch(client, graph_path, states, attacks, chunk_size=1000, backend="numba",
                config=None, exhaustive=False) -> BatchResult:
    """:meth:`dodge.Engine.dodge_batch` on a Dask cluster; the same :class:`BatchResult`.

    Parameters
    ----------
    client : distributed.Client -- connected to the cluster
    graph_path : str -- graph file (``MotionGraph.save``) readable by every worker
    states : sequence of State (n), or their arrays (dict ``edge, time, transform``, as
        :func:`dodge.score.states_arrays` gives them)
    attacks : sequence of Attack / (K, 5) arrays, or an AttackBatch (n)
    chunk_size : int -- queries per task
    backend : str -- region-kernel back end on the workers; config : SearchConfig

    The chunks travel as arrays (states' edge/time/transform, the attacks' spheres and
    counts) and come back as packed results, joined with :meth:`BatchResult.concat`.
    See also :meth:`dodge.Engine.dodge_batch` (one machine) and
    :func:`dodge.score.score` (resumable, writes files).
    """
    from .score import ArrayQueries
    if int(chunk_size) < 1:
        raise ValueError(f"dodge_batch: chunk_size must be >= 1, got {chunk_size}")
    sa, ab = _inputs(states, attacks)
    n = len(ab)
    chunks = [(a, min(a + int(chunk_size), n)) for a in range(0, n, int(chunk_size))]
    runner = ClusterRunner(client, graph_path, backend, config, exhaustive)
    done = {i: r for i, r, _ in runner.run_queries(ArrayQueries(sa, ab), chunks)}
    return BatchResult.concat([done[i] for i in range(len(chunks))])
