"""``dodge bench gpu``: OpenCL against numba, kernels and batches, in one run.

Why this module exists (issue 12): on a machine with a GPU and its OpenCL
driver (e.g. NVIDIA's ICD), one command must show whether OpenCL is worth
choosing there.  It prints the OpenCL device that dodge chooses (the first
that passes the probe, GPUs first; ``--device`` or ``$DODGE_OPENCL_DEVICE``
to name another) and says plainly when it is not a GPU, then, in the same
process: the three region-engine kernels on numba and OpenCL
(:func:`dodge.bench.kernels.run_kernel_bench`, the inputs of ``dodge bench
kernels``) and :meth:`Engine.dodge_batch` throughput on the real boxing
graph (the queries of ``dodge bench batch``; ``--graph FILE`` for another),
each with the OpenCL / numba ratio.  Results are checked to be identical
(the batch's found / safe counts) so a fast wrong answer cannot pass.
"""
from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

__all__ = ["device_line", "main"]


def device_line(device=None) -> tuple:
    """``(line, is_gpu)``: the OpenCL device dodge would use here, in words."""
    from ..backends import _opencl_runtime as R
    from ..errors import BackendUnavailable
    try:
        cl = R.import_cl()
        dev = R.pick_device(device)
    except BackendUnavailable as exc:
        return f"no usable OpenCL device: {exc}", False
    gpu = bool(dev.type & (cl.device_type.GPU | cl.device_type.ACCELERATOR))
    kind = cl.device_type.to_string(dev.type)
    line = (f"OpenCL device: {dev.name.strip()} [{kind}] on {dev.platform.name.strip()} "
            f"({dev.platform.version.strip()}), {dev.max_compute_units} compute units")
    if not gpu:
        line += ("\nNO GPU: no OpenCL GPU passes the probe here, so the figures below are "
                 "OpenCL on this CPU, not a GPU")
    return line, gpu


def _kernels(args, ocl) -> list:
    from .kernels import run_kernel_bench
    rows = run_kernel_bench(args.pairs, ("numba", "opencl"), args.repeat, seed=args.seed,
                            opencl_options=ocl)
    out = []
    by = {(r["kernel"], r["backend"]): r for r in rows if "error" not in r}
    for r in rows:
        if "error" in r:
            print(f"  {r['backend']}: unavailable: {r['error']}")
    for k in ("rasterise", "pair_overlap", "pair_min_distance"):
        nb, oc = by.get((k, "numba")), by.get((k, "opencl"))
        if nb and oc:
            ratio = oc["pairs_per_s"] / nb["pairs_per_s"]
            out.append((k, ratio))
            print(f"  {k:<18s} numba {nb['pairs_per_s']:>11,.0f}  opencl "
                  f"{oc['pairs_per_s']:>11,.0f} pairs/s   opencl/numba {ratio:5.2f}x")
    return out


def _batch(args, ocl) -> list:
    from ..attacks import AttackBatch
    from ..demo import random_queries
    from ..search.engine import Engine
    from .batch import _graph
    g, _ = _graph(SimpleNamespace(graph=args.graph, mocap=args.mocap))
    n = args.queries
    states, balls = random_queries(g, n, seed=11, distance=(5.0, 8.0), speed=(4.0, 7.0),
                                   radius=0.06)
    ab = AttackBatch.from_attacks(balls)
    res, out = {}, []
    for name in ("numba", "opencl"):
        eng = Engine(g, backend=name, **(ocl if name == "opencl" else {}))
        eng.dodge_batch(states[:min(n, 100)], AttackBatch.from_attacks(balls[:min(n, 100)]))
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            r = eng.dodge_batch(states, ab)
            best = min(best, time.perf_counter() - t0)
        res[name] = (n / best, int(r.found.sum()), int(r.safe.sum()))
        print(f"  {name:<7s} {n:,d} queries in batches of {eng.max_block:,d}: "
              f"{n / best:>9,.0f} attacks/s ({res[name][1]} dodged)", flush=True)
    ratio = res["opencl"][0] / res["numba"][0]
    same = res["opencl"][1:] == res["numba"][1:]
    print(f"  batch opencl/numba {ratio:5.2f}x; same results: {same}")
    out.append(("batch", ratio))
    if not same:
        raise SystemExit("bench gpu: OpenCL and numba disagree on the batch (found/safe counts)")
    return out


def main(argv=None) -> int:
    """``dodge bench gpu [--device D] [--pairs N] [--queries Q] [--graph FILE]``."""
    ap = argparse.ArgumentParser(prog="dodge bench gpu", description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None, help="OpenCL device (index or name substring)")
    ap.add_argument("--work-group-size", type=int, default=None, help="OpenCL work-group size")
    ap.add_argument("--pairs", type=int, default=10000, help="pairs per kernel call (10000)")
    ap.add_argument("--queries", type=int, default=2000, help="queries of the batch run (2000)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs (best is kept)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--graph", default=None, help="graph file (default: the real boxing graph)")
    ap.add_argument("--mocap", default=None, help="the shared mocap folder")
    a = ap.parse_args(argv)
    line, _gpu = device_line(a.device)
    print(line, flush=True)
    if line.startswith("no usable OpenCL device"):
        return 1
    ocl = {k: v for k, v in (("device", a.device), ("work_group_size", a.work_group_size))
           if v is not None}
    print("\nkernels (the inputs of dodge bench kernels)")
    ratios = _kernels(a, ocl)
    print("\nbatch (the queries of dodge bench batch, default settings)")
    ratios += _batch(a, ocl)
    print("\nopencl / numba: " + ", ".join(f"{k} {r:.2f}x" for k, r in ratios))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
