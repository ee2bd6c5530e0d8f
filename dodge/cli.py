"""The ``dodge`` command line (argparse; heavy imports inside subcommands).

Subcommands: ``info`` (clips and annotations), ``build`` (motion graph),
``demo`` (the quick start's main job: graph + random balls + dodges),
``score`` (resumable batch scoring of attack files, random balls or sweeps,
optionally on a Dask cluster), ``coverage`` (azimuth x height heatmap PNG +
JSON), ``doctor`` (OpenCL devices, numba, caches, back-end self-test),
``bench`` (benchmarks that print ratios measured in one run).
``main(argv) -> int`` is the entry point; it returns the exit status
(0 ok, 1 failure, 2 bad input or usage).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def _load_set(args):
    """A MotionSet from ``--synthetic`` or BVH files + ``--annotations``."""
    if getattr(args, "synthetic", False) or not getattr(args, "files", None):
        from .datasets import synthetic_boxer
        return synthetic_boxer(seed=getattr(args, "seed", 0))
    from .motionset import load_motion_set
    return load_motion_set([Path(f) for f in args.files], annotations=args.annotations,
                           scale=args.scale, fps=args.fps, mirror=args.mirror,
                           retarget_to=args.retarget_to)


def _add_set_args(p, files_name="files"):
    p.add_argument(files_name, nargs="*", help="BVH files (none: the embedded synthetic set)")
    p.add_argument("--synthetic", action="store_true", help="use the embedded synthetic boxer")
    p.add_argument("--annotations", "-a", action="append", default=None,
                   help="annotation JSON (dodge-annotations/1); may repeat")
    p.add_argument("--scale", type=float, default=1.0,
                   help="length unit of the files in metres (CMU boxing: 0.01, CMU 76/77: 0.05644)")
    p.add_argument("--fps", type=float, default=None, help="resample every clip to this rate")
    p.add_argument("--mirror", action="store_true", help="add left/right mirrored copies")
    p.add_argument("--retarget-to", default=None,
                   help="retarget every clip onto this clip's skeleton ('first' or a clip name)")
    p.add_argument("--seed", type=int, default=0, help="seed of the synthetic set")


def cmd_info(args) -> int:
    import numpy as np
    ms = _load_set(args)
    for c in ms.clips:
        pos = c.positions()
        head = pos[:, :, 1].max(axis=1)
        print(f"{c.name}: {c.n_frames} frames @ {c.fps:g} fps, {c.duration:.2f} s, "
              f"{c.skeleton.n_joints} joints, standing height ~{np.median(head):.2f} m "
              f"(max joint height, median over frames)")
        acts = [a for a in ms.actions() if a.clip == c.name]
        for a in acts:
            print(f"    {a.kind:<6s} {a.subtype:<10s} {a.start:7.2f}-{a.end:6.2f} s  "
                  f"joints {','.join(a.joints)}")
    if ms.clips:
        print(f"joints: {', '.join(ms.clips[0].skeleton.names)}")
    n_d = len(list(ms.actions("dodge")))
    n_a = len(list(ms.actions("attack")))
    print(f"total: {len(ms.clips)} clips, {ms.total_frames} frames, {ms.duration:.1f} s, "
          f"{n_d} dodges, {n_a} attacks")
    return 0


def cmd_build(args) -> int:
    from .graph.build import build_graph
    from .graph.config import GraphConfig
    ms = _load_set(args)
    kw = {}
    if args.threshold is not None:
        kw["threshold"] = args.threshold
    if args.prune:
        kw["prune"] = args.prune
    cfg = GraphConfig(distance_backend=args.backend, **kw)
    t0 = time.perf_counter()
    print(f"building a motion graph from {len(ms.clips)} clips ({ms.total_frames} frames)")
    g = build_graph(ms, cfg, progress=True, scheduler=args.scheduler)
    s = g.summary()
    print(f"frames {s['frames']}  transitions {s['transitions']} (found {s['transitions_found']})"
          f"  nodes {s['nodes']}  edges {s['edges']}")
    scc = s.get("scc") or {}
    if scc.get("components"):
        print(f"SCC: kept {scc['kept_seconds']:.1f} s of {scc['total_edge_seconds']:.1f} s of "
              f"edges ({100 * scc['kept_share']:.0f}%), {scc['components']} components")
    print(f"dodges kept {s['dodges_kept']} lost {s['dodges_lost']}; "
          f"attacks kept {s['attacks_kept']} lost {s['attacks_lost']}")
    for a in g.lost_actions():
        print(f"    lost {a['kind']} {a['clip']} {a['start']:.2f}-{a['end']:.2f} s: {a['reason']}")
    if args.out:
        g.save(args.out)
        print(f"wrote {args.out}")
    print(f"total {time.perf_counter() - t0:.2f} s")
    return 0


def cmd_bench(args) -> int:
    if args.what == "kernels":
        from .bench.kernels import main as m
    elif args.what == "build":
        from .bench.build import main as m
    elif args.what == "table1":
        from .bench.table1 import main as m
    else:
        from .bench.batch import main as m
    return int(m(args.rest) or 0)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dodge", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    pi = sub.add_parser("info", help="print clips, frame rates, joints and annotations")
    _add_set_args(pi)
    pi.set_defaults(func=cmd_info)
    pb = sub.add_parser("build", help="build a motion graph and save it")
    _add_set_args(pb)
    pb.add_argument("--out", "-o", default=None, help="graph file to write (.dodge)")
    pb.add_argument("--threshold", type=float, default=None, help="transition RMS threshold, m")
    pb.add_argument("--prune", choices=("largest", "most_dodges", "none"), default=None)
    pb.add_argument("--backend", default="numba", help="distance back end")
    pb.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="compute the distance tiles on this Dask scheduler (tcp://host:8786)")
    pb.set_defaults(func=cmd_build)
    pbe = sub.add_parser("bench", help="benchmarks (ratios between back ends, one run)")
    pbe.add_argument("what", choices=("kernels", "build", "table1", "batch"))
    pbe.add_argument("rest", nargs=argparse.REMAINDER)
    pbe.set_defaults(func=cmd_bench)
    # subcommands that live in their own modules (each exposes add_parser(sub))
    from . import coverage, demo, doctor, score
    for mod in (demo, score, coverage, doctor):
        mod.add_parser(sub)
    return p


def main(argv=None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    from .errors import DodgeError
    try:
        return int(args.func(args) or 0)
    except (DodgeError, FileNotFoundError, ValueError, KeyError) as e:
        print(f"dodge {args.cmd}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:          # `dodge ... | head`: the reader left; no traceback
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
