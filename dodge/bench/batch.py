"""``dodge bench batch``: attacks scored per second in batches (DESIGN.md §6).

In one run, on the real boxing graph (box-1 + box-2 mirrored, retargeted
onto box-1; or ``--graph FILE``) with seeded balls aimed at the head or chest
of the character idling (5–8 m away, 4–7 m/s, radius 6 cm, like
``tests/test_batch.py``): for each back end, attacks per second of
:meth:`Engine.dodge_batch` at batch sizes 1, 10, 100, 1,000 and 10,000 next
to a Python loop over :meth:`Engine.dodge`; the sizes up to ``--n-small``
run over the same first ``--n-small`` queries (so they compare like with
like), larger sizes over the first ``size`` queries; each under the default
settings (reactive entries), the graph search that was the default before
them (the grid, then every path when all the grid's candidates fail) and
the paper's grid settings (every path only when the grid has none).  Then the
throughput of
:func:`dodge.distributed.dodge_batch` on a ``LocalCluster`` with 1 and 2
worker processes (one thread each), cluster start and worker warm-up
excluded, and a check that its result equals the local one, on the same
``--cluster-n`` attacks (default 100,000) as a local run, with a line that
compares the 2-worker cluster with it.  ``--profile``
adds the stage times of one 1,000-query batch and a cProfile of it.
Issue 6's goal: 10,000 attacks/s with the grid on a 2-core machine and at
least 20× the loop.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time

from ..cliargs import names_list


def _graph(args):
    from ..demo import graph_for
    from ..graph.io import load_graph
    if args.graph:
        return load_graph(args.graph), args.graph
    from ..motionset import load_motion_set
    from .build import _mocap
    box = _mocap(args.mocap) / "cmu-boxing"
    files = [box / "box-1.bvh", box / "box-2.bvh"]

    def factory():
        return load_motion_set(files, annotations=box / "annotations.json", scale=0.01,
                               mirror=True, retarget_to="box-1")
    key = dict(files=[str(f.resolve()) for f in files], ann="annotations.json", scale=0.01,
               mirror=True, bench="batch")
    return graph_for(factory, key, progress=False), None


def _rate(engine, states, attacks, size, n):
    """(attacks per second, share safe) of batches of ``size`` over the first ``n`` queries."""
    from ..attacks import AttackBatch
    ab = AttackBatch.from_attacks(attacks[:n])
    found = 0
    t0 = time.perf_counter()
    for a in range(0, n, size):
        b = min(a + size, n)
        found += int(engine.dodge_batch(states[a:b], ab[a:b]).found.sum())
    return n / (time.perf_counter() - t0), found / n


def _loop(engine, states, attacks, n):
    t0 = time.perf_counter()
    for st, b in zip(states[:n], attacks[:n]):
        engine.dodge(st, b)
    return n / (time.perf_counter() - t0)


def _profile(engine, states, attacks, n):
    import cProfile
    import io
    import pstats
    ms = {}
    t0 = time.perf_counter()
    out = engine.dodge_batch(states[:n], attacks[:n], _ms=ms)
    dt = time.perf_counter() - t0
    print(f"\nstages of one batch of {n} ({engine.backend.name}): total {dt * 1e3:.0f} ms = "
          + ", ".join(f"{k} {v:.0f} ms" for k, v in ms.items())
          + f"; candidates {int(out.candidates.sum())} (grid {int(out.grid_candidates.sum())} "
          f"before fallback), evaluated {int(out.evaluated.sum())}; sources: "
          f"grid {int((out.source == 0).sum())}, full {int((out.source == 1).sum())}")
    pr = cProfile.Profile()
    pr.enable()
    engine.dodge_batch(states[:n], attacks[:n])
    pr.disable()
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(12)
    print("\n".join(ln for ln in s.getvalue().splitlines() if ln.strip())[:4000])


def _cluster(path, states, attacks, workers, n, chunk, backend, local):
    """Throughput of :func:`dodge.distributed.dodge_batch` on LocalClusters of ``workers``
    processes for the ``n`` queries ``states`` (arrays) and ``attacks`` (an AttackBatch);
    rows ``(workers, attacks/s, equals local)``."""
    from dask.distributed import Client, LocalCluster

    from ..distributed import dodge_batch, results_equal, warm_up
    rows = []
    for w in workers:
        with LocalCluster(n_workers=w, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cl, Client(cl) as client:
            warm_up(client, path, backend)
            t0 = time.perf_counter()
            r = dodge_batch(client, path, states, attacks, chunk_size=chunk, backend=backend)
            dt = time.perf_counter() - t0
            same = results_equal(r, local)
            rows.append((w, n / dt, same))
            print(f"LocalCluster {w} worker(s) x 1 thread, {backend}: {n} attacks in {dt:.2f} s = "
                  f"{n / dt:,.0f} attacks/s (chunks of {chunk}); equals local: {same}", flush=True)
    return rows


_AGAINST = r"""
import json, sys, argparse
from dodge.bench.batch import _graph, _rate
from dodge.demo import random_queries
from dodge.search.engine import Engine
a = json.loads(sys.argv[1])
g, _ = _graph(argparse.Namespace(graph=a["graph"], mocap=a["mocap"]))
n_all = max(a["sizes"] + [a["n_small"]])
states, balls = random_queries(g, n_all, seed=a["seed"], distance=(5.0, 8.0),
                               speed=(4.0, 7.0), radius=0.06)
eng = Engine(g, backend="numba")
_rate(eng, states, balls, 300, 300)
out = {}
for size in a["sizes"]:
    n = max(size, a["n_small"])
    out[size] = _rate(eng, states, balls, size, n)[0]
print("RESULT " + json.dumps(out))
"""


def _against(rev, args):
    """``{size: attacks/s}`` of the code at git revision ``rev`` (default settings, numba),
    run in a subprocess on its own copy of the tree (``git archive``), same queries."""
    import json
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    with tempfile.TemporaryDirectory(prefix="dodge-against-") as tmp:
        try:
            arch = subprocess.run(["git", "-C", str(root), "archive", rev], check=True,
                                  capture_output=True).stdout
        except (OSError, subprocess.CalledProcessError) as e:
            err = getattr(e, "stderr", b"") or b""
            raise SystemExit(f"dodge bench batch: --against {rev}: cannot read that revision "
                             f"from {root} ({err.decode().strip() or e})") from None
        subprocess.run(["tar", "-x", "-C", tmp], input=arch, check=True)
        env = dict(os.environ, PYTHONPATH=tmp)
        from .build import _mocap
        mocap = None if args.graph else str(_mocap(args.mocap).resolve())
        a = dict(graph=args.graph, mocap=mocap, sizes=list(args.sizes),
                 n_small=args.n_small, seed=args.seed)
        r = subprocess.run([sys.executable, "-c", _AGAINST, json.dumps(a)], cwd=tmp, env=env,
                           capture_output=True, text=True)
        line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
        if r.returncode or not line:
            raise SystemExit(f"dodge bench batch: --against {rev} failed:\n{r.stderr[-2000:]}")
        return {int(k): v for k, v in json.loads(line[0][7:]).items()}


def main(argv=None) -> int:
    from ..backends import available_backends
    from ..demo import random_queries
    from ..search.engine import Engine

    ap = argparse.ArgumentParser(prog="dodge bench batch", description=__doc__.splitlines()[0])
    ap.add_argument("--graph", default=None, help="graph file (default: the real boxing graph)")
    ap.add_argument("--mocap", default=None, help="the shared mocap folder")
    ap.add_argument("--backends", nargs="+", default=None,
                    help="back end names, space-separated (commas accepted)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 100, 1000, 10000])
    ap.add_argument("--n-small", type=int, default=1000,
                    help="queries that every size up to this one runs over (default 1000)")
    ap.add_argument("--loop", type=int, default=300, help="queries of the Python loop (300)")
    ap.add_argument("--numpy-max", type=int, default=1000,
                    help="largest batch for the (slow, reference) numpy back end")
    ap.add_argument("--numpy-n", type=int, default=200,
                    help="queries that the numpy sizes and loop run over (default 200)")
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 2],
                    help="LocalCluster sizes (none: skip)")
    ap.add_argument("--cluster-n", type=int, default=100000,
                    help="attacks of the local and the cluster runs (default 100000; "
                         "e.g. 4000 for a quick check)")
    ap.add_argument("--chunk-size", type=int, default=500, help="queries per cluster task")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--profile", action="store_true", help="stage times and cProfile of 1,000")
    ap.add_argument("--against", default=None, metavar="REV",
                    help="also run the code of git revision REV (default settings, numba, "
                         "its own copy of the tree in a subprocess, the same queries) and "
                         "print its rates beside today's")
    ap.add_argument("--configs", nargs="+", default=["default", "previous", "graph", "grid"],
                    choices=["default", "previous", "graph", "grid"],
                    help="search settings: 'default' (reactive entries), 'previous' (the "
                         "default search in one thread of blocks, as it ran before), "
                         "'graph' (the search through nodes: grid, full enumeration when all "
                         "of the grid's candidates fail) and 'grid' (the paper's: full "
                         "enumeration only when the grid has none)")
    args = ap.parse_args(argv)

    g, path = _graph(args)
    n_all = max(max(args.sizes), args.n_small, args.loop, args.cluster_n if args.workers else 0)
    t0 = time.perf_counter()
    states, balls = random_queries(g, n_all, seed=args.seed, distance=(5.0, 8.0),
                                   speed=(4.0, 7.0), radius=0.06)
    print(f"graph: {g.n_nodes} nodes, {g.n_edges} edges; {n_all} queries made in "
          f"{time.perf_counter() - t0:.1f} s; {os.cpu_count()} CPUs")
    avail = available_backends()
    backends = (names_list(args.backends or [])
                or [b for b in ("numba", "opencl", "numpy") if avail.get(b) == ""])
    from ..search.config import SearchConfig
    # default: the reactive search; graph: the search through nodes as it was the default
    # before reactive entries; grid: the paper's grid settings
    # previous: the default search run as it ran before the batch work of issue 13: one
    # thread of blocks with the parallel kernels (the kernels and the enumeration are
    # today's, so the ratio shows what the threads of blocks add; docs/batch.md has the
    # figures of the code before)
    configs = {"default": SearchConfig(), "previous": SearchConfig(),
               "graph": SearchConfig(entries=False),
               "grid": SearchConfig(fallback="on_empty", entries=False)}
    print(f"\n{'settings':<8s} {'back end':<8s} {'batch size':>10s} {'queries':>8s} "
          f"{'attacks/s':>10s} {'x loop':>7s}  safe")
    best = {}
    for cname in args.configs:
        # the back ends take turns at every batch size, so a change of the machine's load
        # during the run hits them alike (their ratio is what the run measures)
        engines, loops = {}, {}
        for be in backends:
            eng = Engine(g, backend=be, config=configs[cname])
            if cname == "previous":
                eng.thread_min = 1 << 62
            small = args.numpy_n if be == "numpy" else args.n_small
            nloop = min(args.loop, small)
            engines[be], loops[be] = eng, _loop(eng, states, balls, nloop)
            print(f"{cname:<8s} {be:<8s} {'loop':>10s} {nloop:8d} {loops[be]:10,.0f} "
                  f"{1.0:7.1f}", flush=True)
        for size in args.sizes:
            for be in backends:
                if be == "numpy" and size > args.numpy_max:
                    print(f"{cname:<8s} {be:<8s} {size:10,d}  skipped (--numpy-max "
                          f"{args.numpy_max})")
                    continue
                n = max(size, args.numpy_n if be == "numpy" else args.n_small)
                rate, safe = _rate(engines[be], states, balls, size, n)
                best[cname, be] = max(best.get((cname, be), 0.0), rate)
                print(f"{cname:<8s} {be:<8s} {size:10,d} {n:8d} {rate:10,.0f} "
                      f"{rate / loops[be]:7.1f}  {safe:.1%}", flush=True)
        if args.profile:
            _profile(engines[backends[0]], states, balls, min(1000, n_all))
    if args.workers:
        be = "numba" if "numba" in backends else backends[0]
        n = args.cluster_n
        eng = Engine(g, backend=be)
        from ..attacks import AttackBatch
        from ..score import states_arrays
        # the cluster runs get the queries as arrays (states as edge/time/transform,
        # attacks as spheres + counts), as they travel
        sa, ab = states_arrays(states[:n]), AttackBatch.from_attacks(balls[:n])
        t0 = time.perf_counter()
        local = eng.dodge_batch(states[:n], ab)
        local_rate = n / (time.perf_counter() - t0)
        print(f"\nlocal, one process, {be}: {n} attacks at {local_rate:,.0f} attacks/s")
        tmp = None
        if path is None:
            fd, tmp = tempfile.mkstemp(suffix=".dodge")
            os.close(fd)
            g.save(tmp)
            path = tmp
        try:
            rows = _cluster(path, sa, ab, args.workers, n, args.chunk_size, be, local)
            w, rate, same = max(rows, key=lambda r: (r[0] == 2, r[0]))
            print(f"LocalCluster {w} workers vs local, the same {n:,d} attacks: "
                  f"{rate:,.0f} vs {local_rate:,.0f} attacks/s = {rate / local_rate:.2f}x "
                  f"(equal results: {same})", flush=True)
        finally:
            if tmp:
                os.unlink(tmp)
    if args.against:
        print(f"\nrunning revision {args.against} (its own tree, a subprocess) ...", flush=True)
        old = _against(args.against, args)
        for size, rate in old.items():
            print(f"{'rev ' + args.against[:10]:<17s} {size:10,d} {max(size, args.n_small):8d} "
                  f"{rate:10,.0f}", flush=True)
        if "numba" in backends and ("default", "numba") in best:
            print(f"default now / revision {args.against[:10]}, numba: "
                  f"{best['default', 'numba'] / max(old.values()):.2f} (best batch, same run)")
    for be in backends:
        if ("default", be) in best and ("previous", be) in best:
            print(f"\ndefault / previous path, {be}: "
                  f"{best['default', be] / best['previous', be]:.2f} (best batch, same run)")
    for cname in args.configs:
        if (cname, "opencl") in best and (cname, "numba") in best:
            print(f"\n{cname} settings: opencl / numba = "
                  f"{best[cname, 'opencl'] / best[cname, 'numba']:.2f} (best batch, same run)")
    print()
    for (cname, be), rate in best.items():
        print(f"best batch throughput, {cname} settings, {be}: {rate:,.0f} attacks/s")
    print("(goal: >= 50,000 attacks/s for batches of 10,000 with the default "
          "settings on numba, >= 20x the loop)")
    return 0
