"""The ``dodge`` command line (argparse; heavy imports inside subcommands).

Subcommands: ``info`` (clips and annotations), ``build`` (motion graph with
its grids), ``annotate`` (proposed dodge and attack ranges for unannotated
clips), ``demo`` (the quick start's main job: graph + random balls + dodges),
``score`` (resumable batch scoring of attack files, random balls or sweeps,
optionally on a Dask cluster), ``coverage`` (azimuth x height heatmap PNG +
JSON), ``doctor`` (OpenCL devices, numba, caches, back-end self-test),
``bench`` (benchmarks that print ratios measured in one run).
``main(argv) -> int`` is the entry point; it returns the exit status
(0 ok, 1 failure, 2 bad input, usage or a missing optional extra, 130
interrupted).  ``dodge --version``; ``--quiet`` and ``--json`` on the
commands scripts use (:func:`dodge.cliargs.add_output_args`): a command
stores its JSON object in ``args.result`` and :func:`main` prints it.
Warnings print as one line, ``dodge CMD: warning: ...``.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
import warnings
from pathlib import Path

from .cliargs import ExtraMissing, add_output_args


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
    add_output_args(p)


def cmd_info(args) -> int:
    import numpy as np

    from .motion.units import HEIGHT_RANGE, check_units
    ms = _load_set(args)
    clips = []
    for c in ms.clips:
        h = check_units(c, args.scale)
        acts = [a for a in ms.actions() if a.clip == c.name]
        print(f"{c.name}: {c.n_frames} frames @ {c.fps:g} fps, {c.duration:.2f} s, "
              f"{c.skeleton.n_joints} joints, standing height ~{h:.2f} m "
              f"(highest joint above the lowest, median over frames)")
        for a in acts:
            print(f"    {a.kind:<6s} {a.subtype:<10s} {a.start:7.2f}-{a.end:6.2f} s  "
                  f"joints {','.join(a.joints)}")
        clips.append(dict(name=c.name, frames=c.n_frames, fps=c.fps, seconds=c.duration,
                          joints=c.skeleton.n_joints, standing_height_m=round(h, 4),
                          height_ok=bool(HEIGHT_RANGE[0] <= h <= HEIGHT_RANGE[1]),
                          position_channels=c.translations is not None,
                          dodges=sum(a.kind == "dodge" for a in acts),
                          attacks=sum(a.kind == "attack" for a in acts)))
    if ms.clips:
        print(f"joints: {', '.join(ms.clips[0].skeleton.names)}")
    n_d = len(list(ms.actions("dodge")))
    n_a = len(list(ms.actions("attack")))
    print(f"total: {len(ms.clips)} clips, {ms.total_frames} frames, {ms.duration:.1f} s, "
          f"{n_d} dodges, {n_a} attacks")
    if n_d == 0:
        from .annotations import NO_DODGES
        print(f"note: {NO_DODGES}")
    args.result = dict(clips=clips, joints=list(ms.clips[0].skeleton.names) if ms.clips else [],
                       frames=int(ms.total_frames), seconds=float(np.round(ms.duration, 6)),
                       dodges=n_d, attacks=n_a)
    return 0


def cmd_build(args) -> int:
    from .graph.build import build_graph
    from .graph.config import GraphConfig
    from .search.grid import build_grids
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
    t1 = time.perf_counter()
    grid = dict(paths=0)
    if len(g.dodge_edges()):
        grid = build_grids(g, horizon=args.horizon)
        print(f"  {'grids':<22s} {time.perf_counter() - t1:8.2f} s  ({grid['paths']} dodge "
              f"paths, {grid['bytes_per_node'] / 1024:.1f} KiB per node)")
    else:
        print("  no grids: the graph keeps no dodge")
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
    dt = time.perf_counter() - t0
    print(f"total {dt:.2f} s")
    args.result = dict(s, out=args.out, seconds=dt, grid_paths=int(grid["paths"]),
                       grid_cells=int(len(g.arrays.get("grid_cells", ()))))
    return 0


def cmd_annotate(args) -> int:
    from .annotate import agreement, propose
    from .annotations import load_annotations
    from .motionset import load_motion_set
    if not args.files:
        raise ValueError("give the BVH files to annotate")
    ms = load_motion_set([Path(f) for f in args.files], scale=args.scale, fps=args.fps)
    ann = propose(ms.clips)
    for c in ms.clips:
        d, a = len(ann.select("dodge", c.name)), len(ann.select("attack", c.name))
        print(f"{c.name}: proposed {d} dodges, {a} attacks")
    result = dict(out=args.out, dodges=ann.n_dodges, attacks=ann.n_attacks)
    if args.out == "-" and args.json:
        result["annotations"] = ann.to_dict()       # one JSON object on stdout
    elif args.out == "-":
        out = getattr(args, "stdout", None) or sys.stdout    # the real one, even with --quiet
        json.dump(ann.to_dict(), out, indent=1)
        out.write("\n")
    else:
        out = Path(args.out)
        if out.exists() and not args.force:
            raise FileExistsError(f"{out} exists; pass --force to overwrite it")
        if not out.parent.is_dir():
            raise FileNotFoundError(f"the folder {str(out.parent)!r} does not exist")
        ann.to_json(out)
        print(f"wrote {out}: check every range by eye (start = the body begins to move away, "
              f"end = furthest away), then build with: dodge build FILES --scale {args.scale:g} "
              f"-a {out}")
    if args.compare:
        ref = load_annotations(args.compare, ms.clips)
        agr = agreement(ann, ref)
        for k, v in agr.items():
            print(f"against {args.compare}: {k}s: {100 * v['recall']:.0f}% of {v['reference']} "
                  f"annotated overlapped by a proposal, {100 * v['precision']:.0f}% of "
                  f"{v['proposed']} proposals overlap one; median end error "
                  f"{v['end_error_s'] * 1000:.0f} ms")
        result["agreement"] = agr
    args.result = result
    return 0


def cmd_bench(args) -> int:
    if args.what == "gpu":
        from .bench.gpu import main as m
    elif args.what == "kernels":
        from .bench.kernels import main as m
    elif args.what == "build":
        from .bench.build import main as m
    elif args.what == "table1":
        from .bench.table1 import main as m
    elif args.what == "reach":
        from .bench.reach import main as m
    else:
        from .bench.batch import main as m
    return int(m(args.rest) or 0)


def _version() -> str:
    """The installed distribution's version (importlib.metadata), else the package's."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("dodge")
    except PackageNotFoundError:
        from . import __version__
        return __version__


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dodge", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"dodge {_version()}")
    sub = p.add_subparsers(dest="cmd", required=True)
    pi = sub.add_parser("info", help="print clips, frame rates, joints and annotations")
    _add_set_args(pi)
    pi.set_defaults(func=cmd_info)
    pb = sub.add_parser("build", help="build a motion graph with its grids and save it")
    _add_set_args(pb)
    pb.add_argument("--out", "-o", default=None, help="graph file to write (.dodge)")
    pb.add_argument("--threshold", type=float, default=None, help="transition RMS threshold, m")
    pb.add_argument("--prune", choices=("largest", "most_dodges", "none"), default=None)
    pb.add_argument("--backend", default="numba", help="distance back end")
    pb.add_argument("--horizon", type=float, default=2.0,
                    help="seconds of the dodge paths the grids list (default %(default)s)")
    pb.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="compute the distance tiles on this Dask scheduler (tcp://host:8786)")
    pb.set_defaults(func=cmd_build)
    pa = sub.add_parser("annotate", help="propose dodge and attack ranges of unannotated BVH "
                        "files (dodge-annotations/1, to check by eye)")
    pa.add_argument("files", nargs="*", help="BVH files")
    pa.add_argument("--scale", type=float, default=1.0, help="length unit of the files in metres")
    pa.add_argument("--fps", type=float, default=None, help="resample every clip to this rate")
    pa.add_argument("--out", "-o", default="annotations.proposed.json",
                    help="file to write ('-': stdout; default %(default)s)")
    pa.add_argument("--force", action="store_true", help="overwrite --out")
    pa.add_argument("--compare", default=None, metavar="JSON",
                    help="report the agreement with these (hand-made) annotations")
    add_output_args(pa)
    pa.set_defaults(func=cmd_annotate)
    pbe = sub.add_parser("bench", help="benchmarks (ratios between back ends, one run)")
    pbe.add_argument("what", choices=("kernels", "build", "table1", "batch", "reach", "gpu"))
    pbe.add_argument("rest", nargs=argparse.REMAINDER)
    pbe.set_defaults(func=cmd_bench)
    # subcommands that live in their own modules (each exposes add_parser(sub))
    from . import coverage, demo, doctor, score
    for mod in (demo, score, coverage, doctor):
        mod.add_parser(sub)
    return p


def _warning_line(cmd):
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"dodge {cmd}: warning: {message}", file=sys.stderr)
    return show


def _run(args) -> int:
    """Run the command with ``--quiet``/``--json`` applied; print ``args.result``."""
    quiet, as_json = getattr(args, "quiet", False), getattr(args, "json", False)
    if quiet and hasattr(args, "no_progress"):
        args.no_progress = True
    args.result = None
    args.stdout = sys.stdout          # for output the user asked for on stdout ('-o -')
    if quiet:
        sink = open(os.devnull, "w")
    elif as_json:
        sink = sys.stderr
    else:
        sink = None
    with contextlib.redirect_stdout(sink) if sink is not None else contextlib.nullcontext():
        try:
            rc = int(args.func(args) or 0)
        finally:
            if quiet:
                sink.close()
    if as_json:
        print(json.dumps(dict(command=args.cmd, status=rc, **(args.result or {})),
                         default=_json_default, allow_nan=False))
    return rc


def _json_default(o):
    import numpy as np
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def main(argv=None) -> int:
    p = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = p.parse_args(argv)
    args.argv = argv
    from .errors import DodgeError
    old_show = warnings.showwarning
    warnings.showwarning = _warning_line(args.cmd)
    try:
        return _run(args)
    except ExtraMissing as e:
        print(f"dodge {args.cmd}: error: {e}", file=sys.stderr)
        return 2
    except (DodgeError, FileNotFoundError, FileExistsError, ValueError, KeyError) as e:
        print(f"dodge {args.cmd}: error: {e}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, SystemError) as exc:
        from .score import _is_interrupt        # Ctrl-C inside numba: a SystemError
        if not _is_interrupt(exc):
            raise
        print(f"dodge {args.cmd}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:          # `dodge ... | head`: the reader left; no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    finally:
        warnings.showwarning = old_show


if __name__ == "__main__":
    sys.exit(main())
