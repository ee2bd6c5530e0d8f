"""``dodge bench table1``: the paper's Table 1 on the real boxing data, on its axes.

{grid candidates present, absent} × {pruning on, pruning off: every
candidate to the exact distance} × back end: milliseconds per query
(median), candidates before and after pruning, and the share of queries
answered by the grid, measured in one run, for the graph search (the
paper's, through nodes) with the paper's settings (``align="start"``,
whole-attack pruning, the full enumeration only when the grid has no
candidate) and with the defaults, plus the reactive search for comparison.
The paper's figures (Pentium 4 with a GeForce FX5700) are printed beside:
14 / 18 ms with candidates in the grid, 225 / 496 ms without (pruning on /
off); about 5 → 3 and 100 → 70 candidates before → after pruning; the grid
used in about 90 % of queries.

Attacks: seeded balls (5–8 m away, 4–7 m/s, radius 6 cm) aimed at the head
or chest of the character idling in the graph, cropped to the part within
1.5 m of the target (the paper's attack regions are near the defender).
"""
from __future__ import annotations

import argparse

import numpy as np


def _run(engine, states, balls):
    rows = {"grid": [], "full": [], "reactive": []}
    for st, b in zip(states, balls):
        r = engine.dodge(st, b)
        src = r.source if r.source in rows else "full"
        c = r.counts
        rows[src].append((r.stage_ms["total"], c.get("candidates", 0), c.get("after_timing", 0),
                          c.get("after_pruning", 0), r.found))
    return rows


def main(argv=None) -> int:
    from ..backends import available_backends
    from ..demo import random_queries
    from ..graph.build import build_graph
    from ..motionset import load_motion_set
    from ..search.config import SearchConfig
    from ..search.engine import Engine
    from ..search.grid import build_grids
    from .build import _mocap

    ap = argparse.ArgumentParser(prog="dodge bench table1", description=__doc__.splitlines()[0])
    ap.add_argument("--mocap", default=None)
    ap.add_argument("-n", type=int, default=100, help="queries per configuration (default 100)")
    ap.add_argument("--numpy-n", type=int, default=50, help="queries for the numpy back end")
    ap.add_argument("--backends", nargs="+", default=None)
    args = ap.parse_args(argv)
    box = _mocap(args.mocap) / "cmu-boxing"
    ms = load_motion_set([box / "box-1.bvh", box / "box-2.bvh"],
                         annotations=box / "annotations.json",
                         scale=0.01, mirror=True, retarget_to="box-1")
    g = build_graph(ms)
    build_grids(g)
    states, balls = random_queries(g, args.n, seed=7, distance=(5.0, 8.0), speed=(4.0, 7.0),
                                   radius=0.06)
    # crop each ball to 1.5 m around where it was aimed (its last sphere is 0.5 m past it)
    cropped = []
    for b in balls:
        tgt = b.spheres[-1, :3] - 0.5 * (b.spheres[-1, :3] - b.spheres[0, :3]) / np.linalg.norm(
            b.spheres[-1, :3] - b.spheres[0, :3])
        cropped.append(b.crop(tgt, 1.5))
    avail = available_backends()
    backends = args.backends or [b for b in ("opencl", "numba", "numpy") if avail.get(b) == ""]
    paper = dict(align="start", prune="whole", fallback="on_empty", entries=False)
    graph = dict(entries=False)
    settings = [("paper", SearchConfig(**paper)),
                ("paper, no prune", SearchConfig(pruning=False, **paper)),
                ("graph default", SearchConfig(**graph)),
                ("graph, no prune", SearchConfig(pruning=False, **graph)),
                ("reactive", SearchConfig())]
    print(f"Table 1 on box-1+2 mirrored ({g.n_nodes} nodes, {g.n_edges} edges); "
          f"{args.n} queries ({args.numpy_n} for numpy)")
    print(f"{'settings':<17s} {'backend':<7s} {'source':<10s} {'queries':>7s} {'ms median':>9s} "
          f"{'ms p95':>7s} {'cands':>6s} {'timed':>6s} {'pruned':>6s} {'safe':>5s} "
          f"{'grid share':>10s}")
    for sname, cfg in settings:
        for be in backends:
            eng = Engine(g, backend=be, config=cfg)
            n = args.numpy_n if be == "numpy" else args.n
            rows = _run(eng, states[:n], cropped[:n])
            share = len(rows["grid"]) / max(n, 1)
            for src, label in (("grid", "in grid"), ("full", "not found"),
                               ("reactive", "reactive")):
                r = np.array(rows[src], dtype=float).reshape(-1, 5)
                if not len(r):
                    continue
                print(f"{sname:<17s} {be:<7s} {label:<10s} {len(r):7d} {np.median(r[:, 0]):9.2f} "
                      f"{np.percentile(r[:, 0], 95):7.2f} {r[:, 1].mean():6.1f} "
                      f"{r[:, 2].mean():6.1f} "
                      f"{r[:, 3].mean():6.1f} {int(r[:, 4].sum()):5d} {share:10.0%}")
    print("paper (Pentium 4 + GeForce FX5700): in grid 14 ms (no pruning 18 ms), 5 -> 3 "
          "candidates; not found 225 ms (no pruning 496 ms), 100 -> 70 candidates; "
          "grid used in about 90% of queries")
    print("cands: candidates; timed: after retiming (p in bounds); pruned: after slab-mask "
          "pruning; safe: queries with a collision-free path")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
