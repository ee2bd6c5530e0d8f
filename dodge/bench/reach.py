"""``dodge bench reach``: does the character react in time? (issue 11; a benchmark, not a test)

On the real boxing graph (box-1 + box-2 and their mirrors, default build),
in one run:

* the earliest reachable dodge peak from random moments of the default
  policy (the seeded random walk of :class:`dodge.Player`), through the
  reactive entries and through the graph's nodes (the paper's search), with
  retiming at ``p_max`` wherever the flags allow;
* seeded balls from every direction aimed at the head, chest or hips of the
  pose at query time, 2.5–6 m away at 5–14 m/s: of the balls that would hit
  the body as it stands (an exact capsule check, :func:`dodge.check.capsule_clearance`,
  independent of the engine's spheres), the share avoided (a path found and
  its synthesised motion clear of the ball under the same capsule check),
  split into dodges and evasions and by arrival time, the default search
  against ``exhaustive=True``, and hits (must be zero);
* motion quality of the synthesised dodges: the largest per-frame joint
  displacement against the source clips' largest at the same rate, and
  foot sliding (horizontal foot speed while within 3 cm of the ground)
  against the source clips' median;
* milliseconds per single query and batch throughput.
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from .. import transform2d as T2
from ..graph.speed import SPEEDUP_OK

ARRIVAL_BINS = (0.0, 0.3, 0.45, 0.6, 0.9, np.inf)


def boxing_graph(mocap: Path, rebuild=False):
    from ..demo import graph_for
    from ..motionset import load_motion_set
    box = mocap / "cmu-boxing"
    files = [box / "box-1.bvh", box / "box-2.bvh"]

    def factory():
        return load_motion_set(files, annotations=box / "annotations.json", scale=0.01,
                               mirror=True, retarget_to="box-1")
    return graph_for(factory, dict(bench="boxing-1-2-mirrored"), rebuild=rebuild)


def default_moments(engine, n, seed):
    """``n`` states of the default policy at random moments (seeded random walk)."""
    from ..player import Player
    rng = np.random.default_rng(seed)
    pl = Player(engine, seed=seed)
    out = []
    for _ in range(n):
        pl.step(float(rng.uniform(0.05, 1.5)))
        out.append(pl.state)
    return out


def earliest_reactive(engine, state, horizon=2.0):
    """Seconds from ``state`` to the earliest dodge peak reachable through an entry."""
    g = engine.graph
    a = g.arrays
    fps = engine.fps
    fo = a["frame_offsets"]
    de = a["entry_dodge_edge"]
    s_loc = np.floor(engine._dodge_t[de, 0] * fps + 0.5)
    peak = engine._dodge_t[de, 1] - s_loc / fps
    pmax = engine.config.p_max
    e, f = state.edge, int(np.ceil(state.time * fps - 1e-9))
    tau = (f - state.time * fps) / fps
    best = np.inf
    while tau <= horizon and tau < best:
        nf = fo[e + 1] - fo[e]
        if f >= nf:
            e, f = int(a["edge_next"][e]), f - nf
            if e < 0:
                break
            continue
        k = a["entry_k"][fo[e] + f]
        ok = np.nonzero(k >= 0)[0]
        if ok.size:
            r = a["runup_offsets"][ok] + k[ok]
            fl = a["runup_flags"][r]
            p = np.where(fl & SPEEDUP_OK, pmax, 1.0)
            t = tau + a["runup_k"][r] / (fps * p) + peak[ok]
            best = min(best, float(t.min()))
        f += 1
        tau += 1.0 / fps
    return best


def earliest_graph(engine, state, horizon=2.0):
    """Seconds to the earliest dodge peak through the graph's nodes (the paper's paths)."""
    from ..search.paths import enumerate_paths
    g = engine.graph
    a = g.arrays
    pmax = engine.config.p_max
    lead = float(engine.dur[state.edge] - state.time)
    if a["edge_flags"][state.edge] & SPEEDUP_OK:
        lead /= pmax
    node = int(a["edge_dst"][state.edge])
    tab = enumerate_paths(a, engine.fps, node, horizon, plain=False, dodge=True,
                          max_paths=20000)
    d = tab.dodge_edge >= 0
    if not d.any():
        return np.inf
    t = (lead + tab.t_pre[d] - tab.s_up[d] + tab.s_up[d] / pmax
         + engine._dodge_t[tab.dodge_edge[d], 1])
    return float(t.min())


def _static_clip(engine, state):
    """A one-frame clip of the pose at ``state`` (world frame), held."""
    from ..motion import quat as Q
    from ..motion.skeleton import Clip
    g = engine.graph
    a = g.arrays
    o = a["frame_offsets"][state.edge]
    f = min(int(round(state.time * engine.fps)), int(g.edge_nframes[state.edge]) - 1)
    root = T2.apply_points(np.asarray(state.transform), a["frame_root"][o + f][None])
    rot = np.array(a["frame_rot"][o + f][None], np.float64)
    rot[:, 0] = Q.multiply(T2.yaw_quat(state.transform[2]), rot[:, 0])
    return Clip("still", engine.fps, g.skeleton, root.astype(np.float32),
                rot.astype(np.float32))


def make_balls(engine, states, seed, distance=(2.5, 6.0), speed=(5.0, 14.0), radius=0.1):
    """Balls from every direction at the head, chest or hips of each state's pose."""
    from ..attacks import random_balls
    g = engine.graph
    sk = g.skeleton
    pos = g.local_positions()
    low = [n.lower() for n in sk.names]
    head = next(j for j, nm in enumerate(low) if "head" in nm)
    chest = next((j for j, nm in enumerate(low) if nm in ("spine1", "chest2", "chest",
                                                          "upperback", "thorax")), 0)
    hips = 0
    rng = np.random.default_rng(seed)
    tg = []
    for st in states:
        o = g.arrays["frame_offsets"][st.edge]
        f = min(int(round(st.time * engine.fps)), int(g.edge_nframes[st.edge]) - 1)
        j = (head, chest, hips)[rng.integers(3)]
        tg.append(T2.apply_points(np.asarray(st.transform), pos[o + f, j]))
    return random_balls(len(states), seed=seed + 7, targets=np.array(tg), distance=distance,
                        speed=speed, radius=radius, height=(0.8, 2.0))


def motion_metrics(clip, foot_idx, contact=0.03):
    """``(largest per-frame joint displacement m, foot-slide speeds m/s in contact)``."""
    pos = clip.positions()
    if len(pos) < 2:
        return 0.0, np.zeros(0)
    step = np.linalg.norm(np.diff(pos, axis=0), axis=-1)
    feet = pos[:, foot_idx]                                 # (T, F, 3)
    v = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1) * clip.fps
    low = np.maximum(feet[1:, :, 1], feet[:-1, :, 1]) < contact   # near the ground (y = 0)
    return float(step.max()), v[low]


def _source_quality(mocap, fps, foot_names):
    from ..motionset import load_motion_set
    box = mocap / "cmu-boxing"
    ms = load_motion_set([box / "box-1.bvh", box / "box-2.bvh"], scale=0.01, fps=fps)
    big, slide = 0.0, []
    for c in ms.clips:
        idx = [c.skeleton.index(n) for n in foot_names if c.skeleton.has(n)]
        b, s = motion_metrics(c, idx)
        big = max(big, b)
        slide.append(s)
    return big, np.concatenate(slide)


def run(args) -> int:
    from ..check import capsule_clearance
    from ..search.engine import Engine
    mocap = Path(args.mocap or os.environ.get("DODGE_MOCAP") or "../shared/mocap")
    if not (mocap / "cmu-boxing" / "box-1.bvh").is_file():
        print(f"bench reach: no CMU boxing data under {mocap} (set DODGE_MOCAP)")
        return 2
    g = boxing_graph(mocap, rebuild=args.rebuild)
    eng = Engine(g, backend=args.backend)
    print(f"graph: {g.summary()['edges']} edges, {len(g.arrays['entry_dodge_edge'])} dodges "
          f"with entries; back end {eng.backend.describe()}")
    n = args.n
    states = default_moments(eng, n, args.seed)
    # 1. earliest reachable dodge peak
    t0 = time.perf_counter()
    er = np.array([earliest_reactive(eng, s) for s in states])
    eg = np.array([earliest_graph(eng, s) for s in states[:args.n_graph]])
    print(f"\nearliest reachable dodge peak from {n} default-policy moments "
          f"({time.perf_counter() - t0:.1f} s)")
    for name, v in (("reactive entries", er), ("graph nodes (paper)", eg)):
        fin = v[np.isfinite(v)]
        print(f"  {name:<20s} median {np.median(v):.3f} s  p10 {np.percentile(v, 10):.3f}  "
              f"p90 {np.percentile(v, 90):.3f}  (none within 2 s: {np.sum(~np.isfinite(v))}, "
              f"n={len(v)}, reachable {len(fin)})")
    # 2. balls
    balls = make_balls(eng, states, args.seed)
    threat = np.array([capsule_clearance(_static_clip(eng, s), b)[0] < 0
                       for s, b in zip(states, balls)])
    print(f"\n{n} balls, 2.5-6 m, 5-14 m/s, at head/chest/hips: {threat.sum()} would hit the "
          "standing body")
    eng.dodge(states[0], balls[0])
    rows = {}
    for label, ex in (("default", False), ("exhaustive", True)):
        if ex and args.no_exhaustive:
            continue
        ms, kinds, avoided, hits, arr = [], [], [], 0, []
        for s, b in zip(states, balls):
            t = time.perf_counter()
            r = eng.dodge(s, b, exhaustive=ex)
            ms.append((time.perf_counter() - t) * 1e3)
            arr.append(r.t_align)
            ok = False
            if r.found:
                clip = eng.synthesize(s, r)
                d, _ = capsule_clearance(clip, b)
                if d < 0:
                    hits += 1
                else:
                    ok = True
            avoided.append(ok)
            kinds.append(r.kind if ok else "")
        rows[label] = dict(ms=np.array(ms), kind=np.array(kinds), avoided=np.array(avoided),
                           hits=hits, arrival=np.array(arr))
    print(f"{'search':<11s} {'avoided':>8s} {'dodged':>7s} {'evaded':>7s} {'hits':>5s} "
          f"{'ms median':>9s} {'ms p90':>7s}   (shares of the threatening balls)")
    for label, r in rows.items():
        av = r["avoided"][threat]
        k = r["kind"][threat]
        nt = max(int(threat.sum()), 1)
        print(f"{label:<11s} {av.sum() / nt:8.1%} {np.sum(k == 'dodge') / nt:7.1%} "
              f"{np.sum(k == 'evade') / nt:7.1%} {r['hits']:5d} {np.median(r['ms']):9.2f} "
              f"{np.percentile(r['ms'], 90):7.2f}")
    if "exhaustive" in rows:
        d, e = rows["default"]["avoided"][threat], rows["exhaustive"]["avoided"][threat]
        print(f"default finds {d.sum()} of the exhaustive search's {e.sum()} avoided "
              f"({d.sum() / max(e.sum(), 1):.1%}; both: {np.sum(d & e)})")
    r = rows["default"]
    arr = r["arrival"]
    print("\nby arrival time (default search, threatening balls)")
    for lo, hi in zip(ARRIVAL_BINS[:-1], ARRIVAL_BINS[1:]):
        m = threat & (arr >= lo) & (arr < hi)
        if m.sum():
            print(f"  {lo:4.2f}-{hi:4.2f} s  n={m.sum():4d}  avoided {r['avoided'][m].mean():6.1%}"
                  f"  dodged {np.mean(r['kind'][m] == 'dodge'):6.1%}")
    # 3. motion quality of the synthesised dodges
    foot_names = ("LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase")
    sk = g.skeleton
    fi = [sk.index(nm) for nm in foot_names if sk.has(nm)]
    big_src, slide_src = _source_quality(mocap, g.fps, foot_names)
    big, slide, blend = 0.0, [], []
    for s, b in zip(states[:args.n_quality], balls[:args.n_quality]):
        res = eng.dodge(s, b)
        if res.found and res.kind == "dodge":
            clip = eng.synthesize(s, res)
            bg, sl = motion_metrics(clip, fi)
            big = max(big, bg)
            slide.append(sl)
            if np.isfinite(res.entry_t):      # the same measure inside the entry blend only
                t0 = res.entry_t
                f0, f1 = int(np.ceil(t0 * clip.fps)), int(np.floor((t0 + eng.blend_s)
                                                                   * clip.fps))
                if f1 > f0:
                    blend.append(motion_metrics(clip.slice(f0, f1 + 1), fi)[1])
    slide = np.concatenate(slide) if slide else np.zeros(0)
    blend = np.concatenate(blend) if blend else np.zeros(0)
    print("\nmotion quality of synthesised dodges (source: box-1, box-2 at the graph's rate)")
    print(f"  largest per-frame joint displacement {big * 100:.1f} cm vs source "
          f"{big_src * 100:.1f} cm: {big / big_src:.2f}x (target <= 1.5x)")
    if slide.size:
        print(f"  foot sliding in contact: median {np.median(slide):.3f} m/s vs source "
              f"{np.median(slide_src):.3f} m/s: {np.median(slide) / np.median(slide_src):.2f}x "
              "(target <= 1.5x)")
    if blend.size:
        print(f"  of which inside the entry blends: median {np.median(blend):.3f} m/s "
              f"({np.median(blend) / np.median(slide_src):.1f}x the source's median)")
    # 4. single-query latency, each query's best of 3 (other processes on a shared
    # machine only ever add time), then batches
    best = np.full(n, np.inf)
    for _ in range(3):
        for i, (s, b) in enumerate(zip(states, balls)):
            t = time.perf_counter()
            eng.dodge(s, b)
            best[i] = min(best[i], (time.perf_counter() - t) * 1e3)
    print(f"\nsingle query, best of 3 per query: median {np.median(best):.2f} ms, "
          f"p90 {np.percentile(best, 90):.2f} ms (target: median <= 1 ms)")
    t = time.perf_counter()
    out = eng.dodge_batch(states, balls)
    dt = time.perf_counter() - t
    print(f"\nbatch of {n}: {n / dt:,.0f} attacks/s ({out.summary()})")
    return 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("-n", type=int, default=1000, help="moments and balls (default 1000)")
    p.add_argument("--n-graph", type=int, default=200,
                   help="moments for the paper's earliest-peak comparison (default 200)")
    p.add_argument("--n-quality", type=int, default=300, help="dodges measured for quality")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backend", default="numba")
    p.add_argument("--mocap", default=None, help="folder holding cmu-boxing/ (default "
                   "$DODGE_MOCAP or ../shared/mocap)")
    p.add_argument("--no-exhaustive", action="store_true")
    p.add_argument("--rebuild", action="store_true")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="dodge bench reach", description=__doc__.split("\n")[0])
    add_arguments(p)
    return run(p.parse_args(argv))
