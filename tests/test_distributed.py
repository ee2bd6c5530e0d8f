"""Dask back end (issue 6): a LocalCluster with 2 worker processes gives the local results."""
from __future__ import annotations

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from dodge.attacks import AttackBatch
from dodge.demo import random_queries
from dodge.distributed import ClusterRunner, dodge_batch, results_equal, warm_up, worker_stats
from dodge.errors import GraphFileError
from dodge.score import output_paths, score
from dodge.search.engine import Engine


@pytest.fixture(scope="module")
def graph_file(boxing_graph, tmp_path_factory):
    p = tmp_path_factory.mktemp("dgraph") / "boxing.dodge"
    boxing_graph.save(p)
    return p


@pytest.fixture(scope="module")
def client():
    """One module-scoped cluster: 2 worker processes with one thread each (startup is slow)."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def batch(boxing_graph):
    states, balls = random_queries(boxing_graph, 120, seed=31, distance=(4.0, 8.0),
                                   speed=(4.0, 9.0), radius=0.06)
    return states, AttackBatch.from_attacks(balls)


@pytest.fixture(scope="module")
def engine(boxing_graph):
    return Engine(boxing_graph, backend="numba")


@pytest.fixture(scope="module")
def local(engine, batch):
    states, attacks = batch
    return engine.dodge_batch(states, attacks)


def test_cluster_equals_local(client, graph_file, batch, local):
    states, attacks = batch
    names = warm_up(client, graph_file, "numba")
    assert len(names) == 2 and set(names.values()) == {"numba"}
    before = sum(s["chunks"] for s in client.run(worker_stats).values())
    r = dodge_batch(client, graph_file, states, attacks, chunk_size=17, backend="numba")
    assert r.n == len(states)
    assert results_equal(r, local)
    assert r.found.sum() > 0
    for i in np.nonzero(r.found)[0][:5]:
        assert np.array_equal(r.path(i), local.path(i))
    stats = client.run(worker_stats)
    assert sum(s["chunks"] for s in stats.values()) - before == 8          # ceil(120 / 17)
    for s in stats.values():
        assert s["engines"] == 1                    # the graph is loaded once per worker
        assert s["numba_threads"] == 1


def test_cluster_takes_lists_of_attacks(client, graph_file, batch, engine):
    states, attacks = batch
    r = dodge_batch(client, graph_file, states[:30], [attacks[i] for i in range(30)],
                    chunk_size=100, backend="numba")
    assert results_equal(r, engine.dodge_batch(states[:30], _head(attacks, 30)))


def _head(batch, n):
    return AttackBatch(batch.spheres[:n], batch.counts[:n])


def test_score_on_the_cluster_equals_local(client, graph_file, boxing_graph, batch, local,
                                           engine, tmp_path):
    states, attacks = batch
    runner = ClusterRunner(client, graph_file, backend="numba")
    r = score(runner, states, attacks, tmp_path / "c", chunk_size=25, progress=False,
              graph=boxing_graph)
    assert results_equal(r, local)
    npz, csv_path, cdir = output_paths(tmp_path / "c")
    assert npz.is_file() and csv_path.is_file() and not cdir.exists()
    # the manifest does not depend on where the chunks ran: a local rerun finds it done
    again = score(engine, states, attacks, tmp_path / "c", chunk_size=25, progress=False)
    assert results_equal(again, local)


def test_score_command_with_scheduler_equals_local(client, graph_file, tmp_path):
    """``dodge score --scheduler ADDRESS`` on an existing cluster writes the local results."""
    from dodge.cli import main
    from dodge.score import load_results
    common = ["score", "--graph", str(graph_file), "--random", "40", "--distance", "4", "8",
              "--speed", "4", "9", "--radius", "0.06", "--chunk-size", "10", "--no-progress",
              "--backend", "numba"]
    assert main(common + ["--scheduler", client.scheduler.address,
                          "--out", str(tmp_path / "cl")]) == 0
    assert main(common + ["--out", str(tmp_path / "lo")]) == 0
    a, _ = load_results(output_paths(tmp_path / "cl")[0])
    b, _ = load_results(output_paths(tmp_path / "lo")[0])
    assert a.n == 40 and results_equal(a, b)
    assert (output_paths(tmp_path / "cl")[1].read_text()
            == output_paths(tmp_path / "lo")[1].read_text())
    assert main(["score", "--random", "5", "--scheduler", client.scheduler.address,
                 "--out", str(tmp_path / "x")]) == 2          # needs --graph: a clear error


def test_worker_errors_reach_the_client(client, tmp_path, batch):
    states, attacks = batch
    with pytest.raises(GraphFileError, match="no such graph file"):
        dodge_batch(client, tmp_path / "missing.dodge", states[:3], _head(attacks, 3))
    with pytest.raises(ValueError, match="3 states but 2 attacks"):
        dodge_batch(client, tmp_path / "missing.dodge", states[:3], [attacks[0], attacks[1]])
    with pytest.raises(ValueError, match="chunk_size"):
        dodge_batch(client, tmp_path / "missing.dodge", states[:3], _head(attacks, 3),
                    chunk_size=0)
