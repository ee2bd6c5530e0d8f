"""Benchmark of the Kovar frame distance matrix (the costly step of the graph build).

Why this module exists: DESIGN.md §6 measures the graph build as ratios
between back ends in one run, never in timed unit tests.  This times
:func:`dodge.graph.distance.frame_distance` over every ordered clip pair in
blocks (as :func:`dodge.graph.transitions.find_transitions` does) for each
back end, and the straightforward per-pair NumPy form
(:func:`dodge.graph.distance.pair_distance`) on a random sample of pairs,
and prints nanoseconds per window pair.

Run ``python -m dodge.bench.build_distance --bvh A.bvh B.bvh --scale 0.01``
(the boxing capture is in centimetres).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from ..graph.distance import BACKENDS, frame_distance, pair_distance

__all__ = ["bench_distance", "load_positions", "main"]


def bench_distance(positions_list, backends=("numpy", "numba"), K: int = 20,
                   block: int = 2048, naive_pairs: int = 5000, max_pairs: int | None = None,
                   seed: int = 0, verbose: bool = True) -> list:
    """Time the distance matrix per back end; returns one dict per row.

    Parameters
    ----------
    positions_list : list of (F_c, J, 3) float arrays, metres, world frame
    backends : names in :data:`dodge.graph.distance.BACKENDS`
    K : window length in frames
    block : block side in window starts
    naive_pairs : sample size of the per-pair NumPy baseline
    max_pairs : stop a back end after this many window pairs (None: all)

    Returns
    -------
    list of dict
        ``name``, ``pairs``, ``seconds``, ``ns_per_pair``, ``speedup_vs_naive``
        and ``max_abs_diff_m`` (against the first back end, on the blocks both
        computed).
    """
    clips = [np.asarray(p, np.float32) for p in positions_list]
    n_win = [p.shape[0] - K + 1 for p in clips]
    blocks = [(a, b, r0, c0) for a in range(len(clips)) for b in range(len(clips))
              for r0 in range(0, n_win[a], block) for c0 in range(0, n_win[b], block)]
    rows, ref = [], {}  # ref: the first back end's first two blocks, to compare against
    # warm up (numba compilation) on a tiny block
    for name in backends:
        frame_distance(clips[0], clips[0], K=K, backend=name, rows=(0, 2), cols=(0, 2))
    for name in backends:
        if name not in BACKENDS:
            raise ValueError(f"bench_distance: unknown backend {name!r}")
        pairs, secs, diff = 0, 0.0, 0.0
        for a, b, r0, c0 in blocks:
            r1, c1 = min(n_win[a], r0 + block), min(n_win[b], c0 + block)
            t = time.perf_counter()
            D = frame_distance(clips[a], clips[b], K=K, backend=name, rows=(r0, r1),
                               cols=(c0, c1))
            secs += time.perf_counter() - t
            pairs += D.size
            key = (a, b, r0, c0)
            if not rows and len(ref) < 2:
                ref[key] = D
            elif key in ref:
                diff = max(diff, float(np.abs(D - ref[key]).max()))
            if max_pairs is not None and pairs >= max_pairs:
                break
        rows.append({"name": name, "pairs": pairs, "seconds": secs,
                     "ns_per_pair": secs / pairs * 1e9,
                         "max_abs_diff_m": diff if rows else 0.0})
    rng = np.random.default_rng(seed)
    a = rng.integers(0, len(clips), naive_pairs)
    b = rng.integers(0, len(clips), naive_pairs)
    t = time.perf_counter()
    for ca in range(len(clips)):
        for cb in range(len(clips)):
            sel = (a == ca) & (b == cb)
            if sel.any():
                pair_distance(clips[ca], clips[cb], rng.integers(0, n_win[ca], sel.sum()),
                              rng.integers(0, n_win[cb], sel.sum()), K=K)
    secs = time.perf_counter() - t
    naive = {"name": "naive per-pair numpy", "pairs": naive_pairs, "seconds": secs,
                 "ns_per_pair": secs / naive_pairs * 1e9, "max_abs_diff_m": float("nan")}
    rows.append(naive)
    for r in rows:
        r["speedup_vs_naive"] = naive["ns_per_pair"] / r["ns_per_pair"]
    if verbose:
        total = sum(n_win) ** 2
        print(f"clips {len(clips)} ({sum(p.shape[0] for p in clips)} frames, "
              f"{clips[0].shape[1]} joints), K={K}, all window pairs {total:,}")
        print(f"{'back end':<24}{'pairs':>14}{'seconds':>10}{'ns/pair':>10}"
              f"{'x naive':>10}{'max |diff| m':>14}")
        for r in rows:
            print(f"{r['name']:<24}{r['pairs']:>14,}{r['seconds']:>10.3f}{r['ns_per_pair']:>10.1f}"
                  f"{r['speedup_vs_naive']:>10.1f}{r['max_abs_diff_m']:>14.2e}")
    return rows


def load_positions(path, scale: float) -> tuple:
    """``(positions (F, J, 3) float32 metres, fps)`` of a BVH file.

    Uses :func:`dodge.motion.bvh.load_bvh` and forward kinematics.
    """
    from ..motion.bvh import load_bvh
    clip = load_bvh(path, scale=scale)
    return clip.positions(), clip.fps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dodge.bench.build_distance",
                                 description="ns per window pair of the Kovar distance matrix")
    ap.add_argument("--bvh", nargs="+", required=True, help="BVH files (one skeleton)")
    ap.add_argument("--scale", type=float, default=0.01, help="file units to metres")
    ap.add_argument("--backends", nargs="+", default=["numba", "numpy"])
    ap.add_argument("--window-s", type=float, default=1.0 / 3.0)
    ap.add_argument("--block", type=int, default=2048)
    ap.add_argument("--naive-pairs", type=int, default=5000)
    ap.add_argument("--max-pairs", type=int, default=None,
                    help="stop each back end after this many pairs")
    args = ap.parse_args(argv)
    loaded = [load_positions(p, args.scale) for p in args.bvh]
    fps = loaded[0][1]
    K = max(1, int(round(args.window_s * fps)))  # noqa: RUF046 (numpy 1.x round gives a float)
    bench_distance([p for p, _ in loaded], args.backends, K=K, block=args.block,
                   naive_pairs=args.naive_pairs, max_pairs=args.max_pairs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
