"""``dodge demo``: the quick start's main job (DESIGN.md §6 "Measures that matter").

Builds (or loads a cached) graph from the embedded synthetic boxer, or from
``--bvh FILES --annotations A.json``, throws N seeded random balls at the
character idling in the graph (origin 3–5 m away at 1–2 m height, aimed at
the head or chest as it stands, 6–12 m/s), and prints the share dodged,
hits among returned dodges under an exact capsule check, milliseconds per
query by candidate source and candidates per stage.  Writes the last dodge
as BVH and as a self-contained HTML animation.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np


def cache_dir() -> Path:
    d = os.environ.get("DODGE_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "dodge")
    return Path(d)


def graph_for(motion_set_factory, key: dict, rebuild=False, progress=True, graph_config=None):
    """Load the cached graph for ``key`` or build (with grids) and cache it."""
    from . import __version__
    from .graph.build import build_graph
    from .graph.io import load_graph
    from .search.grid import build_grids
    from .errors import GraphFileError
    from dataclasses import asdict
    from .graph.config import GraphConfig
    cfg = asdict(graph_config or GraphConfig())
    text = json.dumps(dict(key, version=__version__, config=cfg), sort_keys=True, default=list)
    h = hashlib.sha256(text.encode()).hexdigest()[:16]
    path = cache_dir() / f"graph-{h}.dodge"
    if path.exists() and not rebuild:
        try:
            g = load_graph(path)
            print(f"loaded cached graph {path}")
            return g
        except GraphFileError as e:
            print(f"cached graph unusable ({e}); rebuilding")
    ms = motion_set_factory()
    t0 = time.perf_counter()
    g = build_graph(ms, graph_config, progress=progress)
    t1 = time.perf_counter()
    st = build_grids(g)
    print(f"  {'grids':<22s} {time.perf_counter() - t1:8.2f} s  ({st['paths']} dodge paths, "
          f"{st['bytes_per_node'] / 1024:.1f} KiB per node)")
    print(f"built graph in {time.perf_counter() - t0:.1f} s")
    try:
        g.save(path)
    except OSError as e:
        print(f"(could not cache the graph: {e})")
    return g


def random_queries(graph, n, seed, **ball_kw):
    """``n`` seeded (state, ball) pairs: the character idling, balls at head or chest.

    ``ball_kw`` goes to :func:`dodge.attacks.random_balls` (distance, height,
    speed, radius ranges).
    """
    from .attacks import random_balls
    from .search.state import State
    a = graph.arrays
    rng = np.random.default_rng(seed)
    calm = np.nonzero((a["edge_dodge"] < 0) & (a["edge_attack"] < 0))[0]
    pos = graph.local_positions()
    sk = graph.skeleton
    head = next(j for j, nm in enumerate(sk.names) if "head" in nm.lower())
    chest = next((j for j, nm in enumerate(sk.names) if nm.lower() in ("spine1", "chest2", "chest",
                                                                        "upperback", "thorax")), 0)
    states, targets = [], []
    for _ in range(n):
        e = int(calm[rng.integers(calm.size)])
        nf = a["frame_offsets"][e + 1] - a["frame_offsets"][e]
        f = int(rng.integers(nf))
        st = State(e, f / graph.fps, (0.0, 0.0, 0.0))
        j = head if rng.random() < 0.5 else chest
        targets.append(pos[a["frame_offsets"][e] + f, j])
        states.append(st)
    balls = random_balls(n, seed=seed + 1, targets=np.array(targets), **ball_kw)
    return states, balls


def run_demo(args) -> int:
    from .search.engine import Engine
    from .viz.html import write_animation
    out = Path(args.out)
    args.bvh = args.files or getattr(args, "files_old", None)
    if args.bvh:
        _require_dodges(args)
    out.mkdir(parents=True, exist_ok=True)
    if args.bvh:
        from .motionset import load_motion_set
        key = dict(files=[str(Path(f).resolve()) for f in args.bvh], ann=args.annotations,
                   scale=args.scale, mirror=args.mirror)

        def factory():
            return load_motion_set(args.bvh, annotations=args.annotations, scale=args.scale,
                                   mirror=args.mirror, retarget_to="first")
    else:
        from .datasets import synthetic_boxer
        key = dict(synthetic=args.seed)

        def factory():
            return synthetic_boxer(seed=args.seed)
    g = graph_for(factory, key, rebuild=args.rebuild)
    s = g.summary()
    print(f"graph: {s['nodes']} nodes, {s['edges']} edges, {s['transitions']} transitions, "
          f"{s['dodges_kept']} dodges kept ({s['dodges_lost']} lost)")
    eng = Engine(g, backend=args.backend)
    print(f"back end: {eng.backend.describe()}")
    # warm-up (numba compilation, OpenCL build) outside the timings
    st0, b0 = random_queries(g, 1, args.seed)
    eng.dodge(st0[0], b0[0])
    sets = [("balls", dict(distance=tuple(args.distance), speed=tuple(args.speed),
                           radius=args.radius))]
    if not args.no_slow:
        sets.append(("slower balls", dict(distance=(5.0, 8.0), speed=(4.0, 7.0), radius=0.06)))
    hits_total = 0
    last = None
    for label, kw in sets:
        states, balls = random_queries(g, args.n, args.seed, **kw)
        rep = score_queries(eng, states, balls)
        hits_total += rep["hits"]
        last = rep["last"] or last
        print_report(label, kw, rep, len(balls))
    if last is not None:
        st, ball, r, clip = last
        clip.to_bvh(out / "last_dodge.bvh")
        write_animation(out / "last_dodge.html", clip, ball, title="dodge demo", result=r,
                        graph=g)
        print(f"\nwrote {out / 'last_dodge.bvh'} and {out / 'last_dodge.html'}")
    args.result = dict(graph=s, hits=int(hits_total), n=int(args.n), out=str(out))
    return 0 if hits_total == 0 else 1


def _require_dodges(args) -> None:
    """ValueError saying how to annotate when the files' annotations hold no dodge."""
    from .annotations import NO_DODGES, load_annotations
    stems = {Path(f).stem for f in args.bvh}
    for a in args.annotations or ():
        if any(d.clip in stems for d in load_annotations(a).dodges):
            return
    raise ValueError(NO_DODGES.replace("these clips", "the given files"))


def score_queries(eng, states, balls) -> dict:
    """Run the queries; count safe paths, dodges, exact-check hits, times and stage counts."""
    from .check import capsule_clearance
    found = dodges = evasions = hits = 0
    ms, stage, last = {}, {}, None
    for st, ball in zip(states, balls):
        r = eng.dodge(st, ball)
        ms.setdefault(r.source or "none", []).append(r.stage_ms["total"])
        for k, v in r.counts.items():
            stage.setdefault(k, []).append(float(v))
        if not r.found:
            continue
        found += 1
        clip = eng.synthesize(st, r)
        d, _ = capsule_clearance(clip, ball)
        if d < 0:
            hits += 1
            continue
        if r.kind == "dodge":
            dodges += 1
            last = (st, ball, r, clip)
        else:
            evasions += 1
    ex = [eng.dodge(st, ball, exhaustive=True) for st, ball in zip(states, balls)]
    arrival = np.array([eng.prepare(st, b)["t_align"] for st, b in zip(states, balls)])
    return dict(found=found, dodges=dodges, evasions=evasions, avoided=dodges + evasions,
                hits=int(hits), ms=ms, stage=stage, last=last,
                ex_found=sum(r.found for r in ex), ex_dodges=sum(r.kind == "dodge" for r in ex),
                arrival=arrival)


def print_report(label, kw, rep, n) -> None:
    arr = rep["arrival"]
    print(f"\n{n} {label} ({kw['distance'][0]:g}-{kw['distance'][1]:g} m away, "
          f"{kw['speed'][0]:g}-{kw['speed'][1]:g} m/s, radius {kw['radius']:g} m; arrival "
          f"{np.percentile(arr, 10):.2f}-{np.percentile(arr, 90):.2f} s, 10th-90th percentile)")
    print(f"  avoided {rep['avoided']} ({100 * rep['avoided'] / n:.1f}%): dodged "
          f"{rep['dodges']} ({100 * rep['dodges'] / n:.1f}%), evaded {rep['evasions']} "
          f"({100 * rep['evasions'] / n:.1f}%)  [dodged: the ball passes where the body "
          "moved away from; evaded: it misses otherwise]")
    print(f"  hits among returned paths (exact capsule check): {rep['hits']}")
    print(f"  exhaustive search over every path within the horizon: safe {rep['ex_found']}, "
          f"dodges {rep['ex_dodges']} (the default search finds "
          f"{100 * rep['found'] / max(rep['ex_found'], 1):.0f}% of what is possible)")
    for src, v in rep["ms"].items():
        if v:
            print(f"  {src:<5s} {len(v):4d} queries  median {np.median(v):7.2f} ms  "
                  f"p95 {np.percentile(v, 95):7.2f} ms")
    print("  mean candidates per stage: " + ", ".join(
        f"{k} {np.mean(v):.1f}" for k, v in rep["stage"].items() if k != "truncated"))


def add_parser(sub):
    from .cliargs import DeprecatedAlias, add_output_args
    p = sub.add_parser("demo", help="graph + random balls + dodges (the quick start's main job)")
    p.add_argument("files", nargs="*", help="BVH files (default: the synthetic boxer)")
    p.add_argument("--bvh", nargs="+", dest="files_old", action=DeprecatedAlias,
                   new="the files as arguments (dodge demo FILES)", default=None)
    p.add_argument("--annotations", "-a", action="append", default=None,
                   help="annotation JSON (dodge-annotations/1) for the files; may repeat")
    p.add_argument("--scale", type=float, default=1.0, help="length unit of the files, metres")
    p.add_argument("--mirror", action="store_true", help="add mirrored copies of the clips")
    p.add_argument("--random", type=int, default=200, dest="n", metavar="N",
                   help="number of random balls (default 200)")
    p.add_argument("-n", type=int, dest="n", action=DeprecatedAlias, new="--random N")
    add_output_args(p)
    p.add_argument("--distance", type=float, nargs=2, default=(3.0, 5.0), metavar=("MIN", "MAX"),
                   help="ball origin distance range, m (default 3 5)")
    p.add_argument("--speed", type=float, nargs=2, default=(6.0, 12.0), metavar=("MIN", "MAX"),
                   help="ball speed range, m/s (default 6 12)")
    p.add_argument("--radius", type=float, default=0.1, help="ball radius, m (default 0.1)")
    p.add_argument("--no-slow", action="store_true",
                   help="skip the second set of slower balls (5-8 m, 4-7 m/s, radius 6 cm)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backend", default="auto", help="numpy, numba, opencl or auto")
    p.add_argument("--out", "-o", default="dodge-demo", help="output folder (default ./dodge-demo)")
    p.add_argument("--rebuild", action="store_true", help="ignore the cached graph")
    p.set_defaults(func=run_demo)
