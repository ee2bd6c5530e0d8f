"""``dodge bench build --large``: the graph build on about an hour of motion (issue 14).

Why it exists: DESIGN.md §6 measures "graph build time against minutes of
mocap", and studios build from hours.  The project has a few minutes of real
capture, so this assembles a large library from what it has, on one skeleton
(a motion graph needs one): the three CMU boxing clips (box-3 put on box-1's
bones), their mirrored copies, each played at 0.9x and 1.1x speed (resampled),
then seeded synthetic takes (:mod:`dodge.datasets.synthetic`, put on box-1's
bones) until ``--minutes`` of motion at ``--fps``.  The 31-joint CMU sets
(subject 16, 76_03, 77_09) have another skeleton; the distance table also
runs on CMU subject 16 (the issue's reference set) when asked.

It prints, in one run: ns per window pair per distance back end (the tiled
library scan, and the clip-pair scan it replaced), seconds per build stage,
peak memory (the process's peak resident set, reset before each measured
step through ``/proc/self/clear_refs``), the transition scan on a
2-process LocalCluster against the local one (same transitions?), and
coarse to fine against the native scan (share found, speed-up).  "full"
columns divide by every window pair of the matrix (what a user's build
covers; the tiles compute only those on and above the diagonal, plus
halos); the CPU column is this process's CPU time, which a shared machine
inflates less than the wall clock.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from .._rss import reset_peak, rss_gib

__all__ = ["assemble", "main_large", "peak_rss_reset", "peak_rss_gib"]


def peak_rss_reset() -> bool:
    """Reset the kernel's peak-RSS counter of this process (Linux); False elsewhere."""
    return reset_peak()


def peak_rss_gib() -> float:
    """Peak resident set size (VmHWM) in GiB since the last reset; NaN where unknown."""
    return rss_gib()[1]


def assemble(mocap: Path, minutes: float, fps: float = 60.0):
    """The large motion set (module docstring) of about ``minutes`` minutes at ``fps``."""
    from ..annotations import load_annotations
    from ..datasets.synthetic import synthetic_boxer_clips
    from ..motion.ops import resample, retarget
    from ..motion.skeleton import Clip
    from ..motionset import MotionSet, load_motion_set

    box = mocap / "cmu-boxing"
    real = load_motion_set([box / f"box-{k}.bvh" for k in (1, 2, 3)],
                           annotations=box / "annotations.json", scale=0.01, mirror=True,
                           retarget_to="box-1", fps=fps)
    sk = real.skeleton
    clips = list(real.clips)
    doc = {"format": "dodge-annotations/1", "clips": {}}
    for name in real.names:  # keep the real annotations (times in seconds)
        doc["clips"][name] = {"dodges": [], "attacks": []}
    for a in real.actions():
        key = "dodges" if a.kind == "dodge" else "attacks"
        entry = {"start": float(a.start), "end": float(a.end), "joints": list(a.joints),
                 "kind": a.subtype or ("duck" if a.kind == "dodge" else "punch")}
        doc["clips"][a.clip][key].append(entry)
    for speed in (0.9, 1.1):  # played slower / faster: resampled, then read at fps
        for c in real.clips:
            r = resample(c, fps / speed)
            clips.append(Clip(f"{c.name}@{speed:g}x", fps, sk, r.root_pos, r.rotations))
    target = int(minutes * 60 * fps)
    seed = 0
    while sum(c.n_frames for c in clips) < target:
        syn, sdoc = synthetic_boxer_clips(seed=seed, fps=fps)
        for c in syn:
            name = f"s{seed}-{c.name}"
            clips.append(Clip(name, fps, sk, *(lambda r: (r.root_pos, r.rotations))(
                retarget(c, sk))))
            doc["clips"][name] = sdoc["clips"][c.name]
        seed += 1
    # cut to the target length (whole clips, the last one shortened)
    out, total = [], 0
    for c in clips:
        if total >= target:
            break
        n = min(c.n_frames, target - total)
        if n < c.n_frames:
            c = Clip(c.name, fps, sk, c.root_pos[:n], c.rotations[:n])
            if c.name in doc["clips"]:  # actions that still fit the shortened clip
                doc["clips"][c.name] = {k: [e for e in v if e["end"] < (n - 1) / fps]
                                        for k, v in doc["clips"][c.name].items()
                                        if isinstance(v, list)}
        out.append(c)
        total += n
    names = {c.name for c in out}
    doc["clips"] = {k: v for k, v in doc["clips"].items() if k in names}
    ann = load_annotations(doc, clips={c.name: c for c in out}, name="bench --large")
    return MotionSet.from_clips(out, ann)


def _cmu16(mocap: Path):
    from ..motion.bvh import load_bvh
    files = sorted((mocap / "cmu-16-walk").glob("*.bvh"))
    clips = [load_bvh(f) for f in files]
    return [c.positions() for c in clips], clips[0].fps


def _distance_rows(label, positions, fps, backends, max_pairs, threshold):
    """ns per window pair: tiled library scan per back end, and the clip-pair scan."""
    from ..graph.library import FrameLibrary, tile_minima, tiles
    from ..graph.transitions import TransitionConfig, _setup
    cfg = TransitionConfig(threshold=threshold, neighbourhood=max(1, int(round(0.5 * fps))))
    clips, J, K, n, wj, wk, ok = _setup(positions, fps, cfg)
    lib = FrameLibrary(clips, K, np.ones(J), wk, ok)
    full = lib.window_pairs()
    tl = tiles(lib.G, cfg.block)
    print(f"\n[{label}] {lib.n_frames:,d} frames, {len(clips)} clips, K={K}, "
          f"{lib.joints.size} of {J} joints after merging coincident ones, "
          f"{full:,d} window pairs, {len(tl)} tiles of {cfg.block}")
    print(f"  {'back end':<28s}{'tiles':>7s}{'computed':>15s}{'s':>9s}"
          f"{'ns/pair':>10s}{'ns/pair (full)':>16s}{'CPU ns/pair (full)':>20s}")
    for b in backends:
        tile_minima(lib, (0, min(lib.G, 50), 0, min(lib.G, 50)), n, threshold, b)  # warm up
        secs = secs_d = cpu_d = 0.0
        done = comp = covered = 0
        cpu0 = time.process_time()
        for t in tl:
            r0, r1, c0, c1 = t
            t0 = time.perf_counter()
            _, _, _, st = tile_minima(lib, t, n, threshold, b)
            secs += time.perf_counter() - t0
            secs_d += st["seconds_distance"]
            cpu_d += st["cpu_seconds_distance"]
            comp += st["pairs_evaluated"]
            covered += (r1 - r0) * (c1 - c0) * (1 if r0 == c0 else 2)
            done += 1
            if max_pairs and comp >= max_pairs and done < len(tl):
                break
        cpu = time.process_time() - cpu0  # all threads of this process (1 with 1 thread)
        part = f"{done}/{len(tl)}"
        print(f"  {b + ' distance':<28s}{part:>7s}{comp:>15,d}{secs_d:9.2f}"
              f"{secs_d / comp * 1e9:10.2f}{secs_d / covered * 1e9:16.2f}"
              f"{cpu_d / covered * 1e9:20.2f}")
        print(f"  {b + ' distance + minima':<28s}{part:>7s}{comp:>15,d}{secs:9.2f}"
              f"{secs / comp * 1e9:10.2f}{secs / covered * 1e9:16.2f}"
              f"{cpu / covered * 1e9:20.2f}")
    return lib, cfg


def main_large(args) -> int:
    """Run the large benchmark (``dodge bench build --large``)."""
    from ..graph.build import build_graph
    from ..graph.coarse import find_transitions_coarse
    from ..graph.config import GraphConfig
    from ..graph.distance import available_backends
    from ..graph.transitions import (
        TransitionConfig,
        find_transitions,
        find_transitions_pairwise,
    )

    mocap = args.mocap_dir
    threads = os.environ.get("NUMBA_NUM_THREADS", "(numba default)")
    print(f"dodge bench build --large: {args.minutes:g} min at {args.fps:g} fps "
          f"(numba threads {threads}, OPENBLAS_NUM_THREADS "
          f"{os.environ.get('OPENBLAS_NUM_THREADS', '(default)')})")
    avail = available_backends()
    backends = args.backends or [b for b in ("numba", "opencl") if b in avail]
    t = time.perf_counter()
    ms = assemble(mocap, args.minutes, args.fps)
    print(f"assembled {len(ms.clips)} clips, {ms.total_frames:,d} frames "
          f"({ms.total_frames / args.fps / 60:.1f} min), {len(ms.actions('dodge'))} dodges, "
          f"{len(ms.actions('attack'))} attacks in {time.perf_counter() - t:.1f} s")
    # 1. distance per back end: CMU-16 (issue reference) and the large set
    if args.cmu16:
        pos16, fps16 = _cmu16(mocap)
        _distance_rows("CMU subject 16", pos16, fps16, backends, args.max_pairs, 0.10)
        t = time.perf_counter()
        cfg16 = TransitionConfig(threshold=0.10, neighbourhood=int(round(0.5 * fps16)))
        old = find_transitions_pairwise(pos16, fps16, cfg16)
        t_old = time.perf_counter() - t
        t = time.perf_counter()
        new = find_transitions(pos16, fps16, cfg16)
        t_new = time.perf_counter() - t
        print(f"  transitions, clip-pair scan (before): {t_old:.2f} s "
              f"({t_old / new.stats['pairs_core'] * 1e9:.1f} ns/pair); tiled: {t_new:.2f} s "
              f"({t_new / new.stats['pairs_core'] * 1e9:.1f} ns/pair); {t_old / t_new:.1f}x; "
              f"same transitions: {old.as_tuples() == new.as_tuples()} ({len(new)}); distance "
              f"alone {old.stats['seconds_distance'] / new.stats['pairs_core'] * 1e9:.1f} -> "
              f"{new.stats['seconds_distance'] / new.stats['pairs_core'] * 1e9:.1f} ns/pair")
    positions = [c.positions() for c in ms.clips]
    _distance_rows("large set", positions, args.fps, backends, args.max_pairs, 0.10)
    # 2. the whole build, stage by stage, with peak memory
    peak_rss_reset()
    base = peak_rss_gib()
    t = time.perf_counter()
    g = build_graph(ms, GraphConfig())
    total = time.perf_counter() - t
    # build_graph resets the counter at each stage (its per-stage peaks): the
    # whole build's peak is the largest of them
    peak = max(peak_rss_gib(), g.meta.get("peak_rss_gib", float("nan")))
    print(f"\nbuild_graph on the large set ({ms.total_frames:,d} frames): {total:.1f} s, "
          f"peak RSS {peak:.2f} GiB (at the start {base:.2f} GiB)")
    peaks = g.meta.get("stage_peak_rss_gib", {})
    for stage, sec in g.meta["stage_seconds"].items():
        print(f"  {stage:<26s}{sec:9.2f} s   peak RSS {peaks.get(stage, float('nan')):6.2f} GiB")
    s = g.summary()
    print(f"  transitions {s['transitions']} (found {s['transitions_found']}), nodes "
          f"{s['nodes']}, edges {s['edges']}, dodges kept {s['dodges_kept']}")
    _graph_memory(g, ms.total_frames, peak, base)
    # 3. LocalCluster against local (the transition scan, the part that is distributed)
    K = GraphConfig().window_frames(args.fps)
    tcfg = TransitionConfig(threshold=0.10, neighbourhood=int(round(0.5 * args.fps)))
    peak_rss_reset()
    base = peak_rss_gib()
    t = time.perf_counter()
    local = find_transitions(positions, args.fps, tcfg)
    t_local = time.perf_counter() - t
    print(f"\ntransition scan alone (find_transitions, local): {t_local:.2f} s, "
          f"{len(local)} transitions, peak RSS {peak_rss_gib():.2f} GiB (before {base:.2f} GiB)")
    if args.workers > 0:
        from dask.distributed import Client, LocalCluster
        with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            find_transitions([p[:200] for p in positions[:2]], args.fps, tcfg,
                             scheduler=client)  # warm up: numba compiles (or loads) there
            t = time.perf_counter()
            remote = find_transitions(positions, args.fps, tcfg, scheduler=client)
            t_remote = time.perf_counter() - t
        same = remote.as_tuples() == local.as_tuples() and np.array_equal(remote.dist,
                                                                          local.dist)
        print(f"transition scan: local {t_local:.2f} s, LocalCluster({args.workers} processes "
              f"x 1 thread, after a warm-up) {t_remote:.2f} s ({t_local / t_remote:.2f}x), "
              f"identical: {same}")
    # 4. coarse to fine (the large set; CMU subject 16 at 120 fps too with --cmu16)
    sets = [("large set", positions, args.fps, tcfg, local, t_local)]
    if args.cmu16:
        cfg16 = TransitionConfig(threshold=0.10, neighbourhood=int(round(0.5 * fps16)))
        t = time.perf_counter()
        nat16 = find_transitions(pos16, fps16, cfg16)
        sets.append(("CMU subject 16", pos16, fps16, cfg16, nat16, time.perf_counter() - t))
    for label, pos_, fps_, cfg_, nat, t_nat in sets:
        for cf in args.coarse_fps:
            for sn in getattr(args, "coarse_seed_n", None) or [0]:
                kw = {"seed_neighbourhood": int(sn)} if sn else {}
                t = time.perf_counter()
                co = find_transitions_coarse(pos_, fps_, cfg_, cf, **kw)
                t_co = time.perf_counter() - t
                a, b = set(nat.as_tuples()), set(co.as_tuples())
                print(f"[{label}] coarse to fine at {cf:g} fps (step "
                      f"{co.stats['coarse_step']}, seed neighbourhood "
                      f"{sn if sn else 'default'}): {t_co:.2f} s vs native {t_nat:.2f} s "
                      f"({t_nat / t_co:.2f}x); finds {len(a & b)}/{len(a)} "
                      f"= {100 * len(a & b) / max(1, len(a)):.1f}% of the native transitions; "
                      f"{len(b - a)} of its {len(b)} are not native ones")
    del K
    # 5. memory of the tile scan at a given frame count (tiles of a repeated library)
    if args.memory_frames:
        _memory_at(positions, args.fps, args.memory_frames, args.memory_tiles)
    return 0


def _graph_memory(g, frames, peak, base, target=500_000):
    """What the built graph holds, by what it grows with, and a linear extrapolation."""
    a = g.arrays
    TF = int(a["frame_offsets"][-1])
    D = int(len(a.get("entry_dodge_edge", ())))
    by = {"graph frames": 0, "graph frames x dodges": 0, "other": 0}
    for v in a.values():
        if v.ndim >= 2 and v.shape[0] == TF and D and v.shape[1] == D:
            by["graph frames x dodges"] += v.nbytes
        elif v.ndim >= 1 and v.shape[0] in (TF, TF + 1):
            by["graph frames"] += v.nbytes
        else:
            by["other"] += v.nbytes
    tot = sum(by.values())
    print(f"  graph arrays {tot / 2 ** 30:.3f} GiB: {TF:,d} graph frames ({TF / frames:.2f} per "
          f"input frame: each transition keeps its blended window), {D} enterable dodges; "
          + ", ".join(f"{k} {v / 2 ** 20:.0f} MiB" for k, v in by.items()))
    per = by["graph frames"] / max(1, TF)
    per_d = by["graph frames x dodges"] / max(1, TF * max(D, 1))
    scale = target / frames
    g_gib = tot / 2 ** 30
    fixed = g_gib * scale                      # graph frames grow like the input, dodges fixed
    grown = (by["graph frames"] + by["other"] + by["graph frames x dodges"] * scale) \
        * scale / 2 ** 30                      # ... and the dodge count grows like it too
    print(f"  {per:.0f} B per graph frame + {per_d:.0f} B per (graph frame, dodge); the build "
          f"peaks {peak - base:.2f} GiB above its start, {peak - g_gib:.2f} GiB above the "
          f"graph it returns")
    print(f"  extrapolated to {target:,d} input frames ({scale:.1f}x), graph frames growing "
          f"like the input: graph {fixed:.2f} GiB with {D} dodges (peak about "
          f"{fixed + peak - g_gib:.2f} GiB if the rest stays as now), {grown:.2f} GiB if "
          f"the dodges grow like the input too (the (frames, dodges) tables: frames x dodges)")


def _memory_at(positions, fps, frames, n_tiles):
    """Peak RSS of the library + ``n_tiles`` tiles for ``frames`` frames (repeated motion)."""
    from ..graph.library import FrameLibrary, tile_minima, tiles
    from ..graph.transitions import TransitionConfig, _setup
    reps = []
    total = 0
    while total < frames:
        for p in positions:
            if total >= frames:
                break
            q = p[: frames - total]
            reps.append(q)
            total += q.shape[0]
    peak_rss_reset()
    base = peak_rss_gib()
    cfg = TransitionConfig(threshold=0.10, neighbourhood=int(round(0.5 * fps)))
    t = time.perf_counter()
    clips, J, K, n, wj, wk, ok = _setup(reps, fps, cfg)
    lib = FrameLibrary(clips, K, np.ones(J), wk, ok)
    t_lib = time.perf_counter() - t
    tl = tiles(lib.G, cfg.block)
    rng = np.random.default_rng(0)
    pick = [tl[k] for k in rng.choice(len(tl), min(n_tiles, len(tl)), replace=False)]
    t = time.perf_counter()
    pairs = 0
    for tile in pick:
        pairs += tile_minima(lib, tile, n, cfg.threshold)[3]["pairs_evaluated"]
    dt = time.perf_counter() - t
    peak = peak_rss_gib()
    est = dt / len(pick) * len(tl)
    print(f"\nmemory at {frames:,d} frames ({len(reps)} clips; input positions "
          f"{sum(p.nbytes for p in reps) / 2 ** 30:.2f} GiB held by the caller): library "
          f"{t_lib:.1f} s, {len(pick)} of {len(tl):,d} tiles in {dt:.1f} s; peak RSS "
          f"{peak:.2f} GiB (before {base:.2f} GiB); the whole scan would take about "
          f"{est / 3600:.1f} h on this many cores ({dt / pairs * 1e9:.1f} ns per computed pair)")
