"""``dodge bench build``: graph build time on the real boxing data (DESIGN.md §6).

DESIGN.md §6: "graph build time against minutes of mocap", as ratios between
back ends measured in one run.  For box-1 + box-2 and for all three clips
(box-3 retargeted onto box-1), each with and without mirroring, it prints
the seconds of every build stage, and the frame distance matrix as
nanoseconds per window pair for each distance back end.  It also times a
30 s random walk.  The anchors it is compared with (fairmotion's build, a
straightforward NumPy per-pair distance) are in ``docs/large-builds.md``,
"Figures".
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from ..cliargs import names_list



def _mocap(arg):
    for c in (arg, os.environ.get("DODGE_MOCAP"),
              Path(__file__).resolve().parents[2].parent / "shared" / "mocap"):
        if c and (Path(c) / "cmu-boxing" / "box-1.bvh").is_file():
            return Path(c)
    raise FileNotFoundError("bench build: no mocap folder (pass --mocap or set DODGE_MOCAP)")


def main(argv=None) -> int:
    from ..graph.build import build_graph
    from ..graph.config import GraphConfig
    from ..graph.distance import available_backends
    from ..motionset import load_motion_set
    from ..search.grid import build_grids
    from .build_distance import bench_distance

    ap = argparse.ArgumentParser(prog="dodge bench build", description=__doc__.splitlines()[0])
    ap.add_argument("--mocap", default=None, help="the shared mocap folder")
    ap.add_argument("--backends", nargs="+", default=None,
                    help="distance back ends, space-separated (commas accepted)")
    ap.add_argument("--quick", action="store_true", help="only box-1 + box-2 without mirroring")
    ap.add_argument("--large", action="store_true",
                    help="about an hour of motion (dodge/bench/large.py); see --minutes")
    ap.add_argument("--minutes", type=float, default=60.0, help="--large: minutes of motion")
    ap.add_argument("--fps", type=float, default=60.0, help="--large: frame rate")
    ap.add_argument("--workers", type=int, default=2,
                    help="--large: LocalCluster worker processes (0: skip the cluster run)")
    ap.add_argument("--coarse-fps", type=float, nargs="*", default=[30.0],
                    help="--large: coarse-to-fine rates to compare with the native scan")
    ap.add_argument("--coarse-seed-n", type=int, nargs="*", default=[0],
                    help="--large: seed neighbourhoods of the coarse minima, coarse frames "
                         "(0: the default rule, the native span; smaller: more seeds, higher "
                         "recall); each is run at every --coarse-fps")
    ap.add_argument("--cmu16", action="store_true",
                    help="--large: also the distance table and scan on CMU subject 16")
    ap.add_argument("--max-pairs", type=int, default=0,
                    help="--large: stop each back end's distance table after this many pairs")
    ap.add_argument("--memory-frames", type=int, default=0,
                    help="--large: also measure peak memory of the tile scan at this many frames")
    ap.add_argument("--memory-tiles", type=int, default=3,
                    help="--large: tiles run for --memory-frames")
    args = ap.parse_args(argv)
    if args.large:
        from .large import main_large
        args.mocap_dir = _mocap(args.mocap)
        return main_large(args)
    box = _mocap(args.mocap) / "cmu-boxing"
    ann = box / "annotations.json"
    sets = [("box-1+2", ["box-1", "box-2"], False), ("box-1+2 mirrored", ["box-1", "box-2"], True),
            ("box-1+2+3", ["box-1", "box-2", "box-3"], False),
            ("box-1+2+3 mirrored", ["box-1", "box-2", "box-3"], True)]
    if args.quick:
        sets = sets[:1]
    avail = available_backends()
    backends = (names_list(args.backends or [])
                or [b for b in ("numba", "opencl", "numpy") if b in avail])
    print(f"{'set':<20s} {'frames':>7s} {'pairs':>11s} {'stage':<24s} {'seconds':>8s}")
    for label, names, mirror in sets:
        ms = load_motion_set([box / f"{n}.bvh" for n in names], annotations=ann, scale=0.01,
                             mirror=mirror, retarget_to="box-1")
        t0 = time.perf_counter()
        g = build_graph(ms, GraphConfig())
        t1 = time.perf_counter()
        st = build_grids(g)
        t2 = time.perf_counter()
        frames = ms.total_frames
        K = g.meta["window_frames"]
        n_win = [c.n_frames - K + 1 for c in ms.clips]
        pairs = sum(a * b for a in n_win for b in n_win)
        for stage, sec in g.meta["stage_seconds"].items():
            print(f"{label:<20s} {frames:7d} {pairs:11,d} {stage:<24s} {sec:8.2f}")
        print(f"{label:<20s} {frames:7d} {pairs:11,d} {'grids':<24s} {t2 - t1:8.2f}")
        print(f"{label:<20s} {frames:7d} {pairs:11,d} {'TOTAL build + grids':<24s} {t2 - t0:8.2f}"
              f"   ({frames / (t2 - t0):,.0f} frames/s; fairmotion: {4435 / 1168:.1f} frames/s)")
        s = g.summary()
        print(f"{'':<20s} transitions {s['transitions']}, nodes {s['nodes']}, edges {s['edges']}, "
              f"dodges kept {s['dodges_kept']}/{s['dodges_kept'] + s['dodges_lost']}, attacks kept "
              f"{s['attacks_kept']}/{s['attacks_kept'] + s['attacks_lost']}, grid "
              f"{st['bytes_per_node'] / 1024:.1f} KiB/node")
    # distance back ends on the largest set, and the per-pair NumPy baseline
    pos = [c.positions() for c in ms.clips]
    print(f"\nframe distance matrix on {label} ({pairs:,d} window pairs):")
    rows = bench_distance(pos, backends, K=K, naive_pairs=3000,
                          max_pairs=None if "numpy" not in backends else None, verbose=False)
    base = next((r for r in rows if r["name"].startswith("naive")), None)
    for r in rows:
        ratio = (base["ns_per_pair"] / r["ns_per_pair"]) if base else float("nan")
        print(f"  {r['name']:<22s} {r['ns_per_pair']:9.1f} ns/pair   {ratio:8.1f}x vs per-pair "
              f"NumPy (anchor 590 ns/pair: {590 / r['ns_per_pair']:.1f}x)")
    # the tiled frame-library scan that find_transitions runs (issue 14)
    from .large import _distance_rows
    _distance_rows(label, pos, ms.fps, [b for b in backends if b != "numpy"], 0, 0.10)
    # walks
    g.random_walk(1.0, seed=0)
    t = time.perf_counter()
    clip = g.random_walk(30.0, seed=1)
    dt = time.perf_counter() - t
    print(f"\n30 s random walk: {dt * 1e3:.1f} ms for {clip.duration:.1f} s "
          f"(fairmotion: 44.6 s; {44.6 / dt:,.0f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
