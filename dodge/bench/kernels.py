"""Benchmark of the region-engine kernels on every back end (``dodge bench kernels``).

Why this module exists: DESIGN.md §6 measures speed as ratios between back
ends in one run, never by timed unit tests.  This builds realistic inputs
(2000 candidate masks of 7 slabs rasterised from body-like sphere sets,
attacks of ~20 spheres of r = 0.1 m within 1 m of the origin, time windows
covering half the attack, paths of 1–3 segments over 30-frame edges of 20
body spheres), times each kernel on each available back end and prints
pairs/s, the ratio to NumPy and, for ``pair_overlap``, the mask bytes per
second next to a memory-bandwidth probe measured in the same run (a large
NumPy copy: bytes read + written per second).

Two byte rates are given for ``pair_overlap``: *dense* = the candidate mask
bytes a word-by-word AND would read (2 masks × n_slabs × W × 4 per pair),
and *read* = the bytes the kernels actually read (they skip words where the
attack mask is zero; estimated from the attack masks of a sample of pairs).
The issue's goal: the best CPU back end ≥ 20× NumPy and ≥ 30 % of the probe.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from ..backends import get_backend
from ..cliargs import names_list
from ..geometry.masks import MaskConfig, placement
from ..errors import BackendUnavailable

__all__ = ["bandwidth_probe", "main", "make_inputs", "run_kernel_bench"]

F32 = np.float32

#: a rough standing body: (x, y, z, r) in metres, edge-local frame.
_BODY = np.array(
    [(0, 1.62, 0, 0.11), (0, 1.40, 0, 0.14), (0, 1.15, 0, 0.14), (0, 0.95, 0, 0.13),
     (-0.2, 1.35, 0, 0.06), (-0.3, 1.15, 0.05, 0.06), (-0.3, 0.95, 0.15, 0.05),
     (0.2, 1.35, 0, 0.06), (0.3, 1.15, 0.05, 0.06), (0.3, 0.95, 0.15, 0.05),
     (-0.1, 0.75, 0, 0.08), (-0.1, 0.5, 0.02, 0.08), (-0.1, 0.3, 0, 0.06), (-0.1, 0.08, 0, 0.06),
     (-0.1, 0.03, 0.1, 0.05), (0.1, 0.75, 0, 0.08), (0.1, 0.5, 0.02, 0.08), (0.1, 0.3, 0, 0.06),
     (0.1, 0.08, 0, 0.06), (0.1, 0.03, 0.1, 0.05)], dtype=F32)


def _bodies(rng, n):
    """``n`` jittered bodies → spheres ``(n*20, 4)`` float32 and CSR offsets ``(n+1,)``."""
    B = len(_BODY)
    s = np.tile(_BODY, (n, 1))
    s[:, [0, 2]] += rng.normal(0, 0.08, (n * B, 2)).astype(F32)
    s[:, 1] += rng.normal(0, 0.04, n * B).astype(F32)
    return s.astype(F32), (np.arange(n + 1) * B).astype(np.int32)


def make_inputs(n_pairs=10000, n_masks=2000, n_attacks=500, att_len=20, seed=0, cfg=None):
    """Realistic, seeded inputs for the three kernels (see module docstring).

    Returns a dict with keys ``cfg``, ``rasterise`` (args tuple), ``pair_overlap``
    (args tuple, without cfg) and ``pair_min_distance`` (args tuple).
    """
    cfg = MaskConfig() if cfg is None else cfg
    rng = np.random.default_rng(seed)
    setup = get_backend("numba")
    # candidate masks: body-always = a body, avoid = another pose minus nothing (dense enough)
    sph, off = _bodies(rng, n_masks)
    body = setup.rasterise(sph, off, placement(np.zeros(n_masks), 0, 0), cfg)
    sph2, _ = _bodies(rng, n_masks)
    avoid = setup.rasterise(sph2, off, placement(rng.normal(0, 0.1, n_masks), 0, 0), cfg)
    avoid &= ~body
    # attacks: att_len spheres along a straight strike within 1 m of the origin, t over 0.5 s
    start = rng.uniform(-1, 1, (n_attacks, 3)) * [0.7, 0, 0.7] + [0, 1.2, 0]
    end = rng.uniform(-1, 1, (n_attacks, 3)) * [0.3, 0.3, 0.3] + [0, 1.2, 0]
    u = np.linspace(0, 1, att_len)
    pts = start[:, None, :] + (end - start)[:, None, :] * u[None, :, None]
    att = np.empty((n_attacks, att_len, 5), F32)
    att[..., :3] = pts
    att[..., 3] = 0.1
    att[..., 4] = u * 0.5
    att = att.reshape(-1, 5)
    att_off = (np.arange(n_attacks + 1) * att_len).astype(np.int32)
    pa = rng.integers(0, n_attacks, n_pairs).astype(np.int32)
    pm = rng.integers(0, n_masks, n_pairs).astype(np.int32)
    pp = placement(rng.normal(0, 0.1, n_pairs), rng.normal(0, 0.1, n_pairs),
                   rng.uniform(-np.pi, np.pi, n_pairs))
    t0 = rng.uniform(0, 0.25, n_pairs)
    pw = np.stack([t0, t0 + 0.25], 1).astype(F32)  # half of the 0.5 s attack
    # paths for pair_min_distance: edges of 30 frames of a body, 1–3 segments per pair
    E, nf = 200, 30
    es = np.repeat(_bodies(rng, E)[0].reshape(E, 1, -1, 4), nf, axis=1)
    es[..., 0] += np.linspace(0, 0.3, nf, dtype=F32)[None, :, None]
    es = es.reshape(E * nf, len(_BODY), 4)
    e_off = (np.arange(E + 1) * nf).astype(np.int32)
    nseg = rng.integers(1, 4, n_pairs)
    s_off = np.concatenate([[0], np.cumsum(nseg)]).astype(np.int32)
    NS = int(s_off[-1])
    seg_edge = rng.integers(0, E, NS).astype(np.int32)
    seg_t0 = np.concatenate([np.sort(rng.uniform(0, 0.5, k)) for k in nseg]).astype(F32)
    seg_t0[s_off[:-1]] = 0
    seg_f0 = rng.uniform(0, 10, NS).astype(F32)
    seg_rate = (120 * rng.uniform(0.5, 2, NS)).astype(F32)
    seg_pl = placement(rng.normal(0, 0.3, NS), rng.normal(0, 0.3, NS) + 0.8,
                       rng.uniform(-np.pi, np.pi, NS))
    rast_s, rast_off = _bodies(rng, n_pairs)
    rast_pl = placement(rng.normal(0, 0.2, n_pairs), rng.normal(0, 0.2, n_pairs),
                        rng.uniform(-np.pi, np.pi, n_pairs))
    return {
        "cfg": cfg,
        "rasterise": (rast_s, rast_off, rast_pl),
        "pair_overlap": (att, att_off, body, avoid, pa, pm, pp, pw),
        "pair_min_distance": (att, att_off, es, e_off, s_off, seg_edge, seg_t0, seg_f0,
                              seg_rate, seg_pl, pa),
    }


def _subset(kernel, args, n):
    """The first ``n`` pairs (sets) of a kernel's argument tuple."""
    if kernel == "rasterise":
        s, off, pl = args
        return s[:off[n]], off[:n + 1], pl[:n]
    if kernel == "pair_overlap":
        att, att_off, body, avoid, pa, pm, pp, pw = args
        return att, att_off, body, avoid, pa[:n], pm[:n], pp[:n], pw[:n]
    att, att_off, es, e_off, s_off, se, t0, f0, rate, sp, pa = args
    k = s_off[n]
    return att, att_off, es, e_off, s_off[:n + 1], se[:k], t0[:k], f0[:k], rate[:k], sp[:k], pa[:n]


def bandwidth_probe(nbytes=256 << 20, repeat=3) -> float:
    """Memory bandwidth of a large NumPy copy: (bytes read + written) / s, best of ``repeat``."""
    src = np.ones(nbytes // 8, np.float64)
    dst = np.empty_like(src)
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        np.copyto(dst, src)
        best = min(best, time.perf_counter() - t)
    return 2 * src.nbytes / best


def _touched_words(inputs, n=500):
    """Mean number of non-zero attack words per pair (words the kernels read per mask)."""
    att, att_off, _, _, pa, _, pp, pw = inputs["pair_overlap"]
    n = min(n, len(pa))
    sets, offs = [], [0]
    for p in range(n):
        s = att[att_off[pa[p]]:att_off[pa[p] + 1]]
        s = s[(s[:, 4] >= pw[p, 0]) & (s[:, 4] <= pw[p, 1]), :4]
        sets.append(s)
        offs.append(offs[-1] + len(s))
    m = get_backend("numba").rasterise(np.concatenate(sets), np.array(offs, np.int32), pp[:n],
                                       inputs["cfg"])
    return float((m != 0).sum()) / max(n, 1)


def _time(fn, repeat, warm=True):
    """Best seconds of ``repeat`` calls of ``fn`` (after one warm-up call when ``warm``)."""
    if warm:
        fn()  # warm-up: compile / build / first-touch
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def run_kernel_bench(n_pairs=10000, backends=("numpy", "numba", "opencl"), repeat=3,
                     numpy_pairs=200, seed=0, opencl_options=None, kernels=None) -> list:
    """Time every kernel on every available back end; returns one dict per (kernel, back end).

    Row keys: ``kernel``, ``backend``, ``device``, ``pairs``, ``seconds``,
    ``pairs_per_s``, ``x_numpy`` (ratio to NumPy's pairs/s), and for
    ``pair_overlap`` also ``dense_bytes_per_s``, ``read_bytes_per_s``,
    ``probe_bytes_per_s`` and ``frac_probe`` (dense / probe).  A back end
    that cannot run gives a row with ``error``.  NumPy runs on the first
    ``numpy_pairs`` pairs only (it is the slow specification).
    """
    inputs = make_inputs(n_pairs=n_pairs, seed=seed)
    cfg = inputs["cfg"]
    kernels = kernels or ("rasterise", "pair_overlap", "pair_min_distance")
    probe = bandwidth_probe()
    touched = _touched_words(inputs) if "pair_overlap" in kernels else 0.0
    rows, numpy_rate, bes = [], {}, []
    for name in backends:
        try:
            opts = (opencl_options or {}) if name == "opencl" else {}
            bes.append((name, get_backend(name, **opts)))
        except BackendUnavailable as exc:
            rows.append({"kernel": "*", "backend": name, "error": str(exc)})
    for k in kernels:
        calls = []
        for name, be in bes:
            n = min(n_pairs, numpy_pairs) if name == "numpy" else n_pairs
            args = _subset(k, inputs[k], n)
            fn = getattr(be, k)
            extra = () if k == "pair_min_distance" else (cfg,)
            calls.append((name, be, n, lambda fn=fn, a=args + extra: fn(*a)))
        # the back ends take turns (warm-up, then repeat rounds of one call each), so a
        # change of the machine's load during the run hits every back end alike
        best = {name: _time(call, 0) for name, _, _, call in calls}
        for _ in range(repeat):
            for name, _, _, call in calls:
                if name != "numpy" or best[name] == np.inf:
                    best[name] = min(best[name], _time(call, 1, warm=False))
        for name, be, n, _ in calls:
            sec = best[name]
            row = {"kernel": k, "backend": name, "device": be.describe(), "pairs": n,
                   "seconds": sec, "pairs_per_s": n / sec}
            if name == "numpy":
                numpy_rate[k] = row["pairs_per_s"]
            if k == "pair_overlap":
                row["dense_bytes_per_s"] = row["pairs_per_s"] * 2 * cfg.mask_bytes
                row["read_bytes_per_s"] = row["pairs_per_s"] * 2 * 4 * touched
                row["probe_bytes_per_s"] = probe
                row["frac_probe"] = row["dense_bytes_per_s"] / probe
            rows.append(row)
    for r in rows:
        if r.get("kernel") in numpy_rate:
            r["x_numpy"] = r["pairs_per_s"] / numpy_rate[r["kernel"]]
    return rows


def format_table(rows) -> str:
    """The rows of :func:`run_kernel_bench` as a text table."""
    head = f"{'kernel':<18} {'backend':<8} {'pairs':>7} {'pairs/s':>11} {'x numpy':>8}  " \
           f"{'dense GB/s':>10} {'read GB/s':>9} {'probe GB/s':>10} {'dense/probe':>11}"
    out = [head, "-" * len(head)]
    for r in rows:
        if "error" in r:
            out.append(f"{r['kernel']:<18} {r['backend']:<8} unavailable: {r['error']}")
            continue
        line = (f"{r['kernel']:<18} {r['backend']:<8} {r['pairs']:>7} {r['pairs_per_s']:>11.0f} "
                f"{r.get('x_numpy', float('nan')):>8.1f}")
        if "dense_bytes_per_s" in r:
            line += (f"  {r['dense_bytes_per_s'] / 1e9:>10.2f} {r['read_bytes_per_s'] / 1e9:>9.2f}"
                     f" {r['probe_bytes_per_s'] / 1e9:>10.2f} {r['frac_probe']:>10.0%}")
        out.append(line)
    devices = sorted({f"{r['backend']}: {r['device']}" for r in rows if "device" in r})
    rate = {(r["kernel"], r["backend"]): r["pairs_per_s"] for r in rows if "error" not in r}
    ratios = [f"{k} {rate[k, 'opencl'] / rate[k, 'numba']:.2f}x"
              for k in dict.fromkeys(r["kernel"] for r in rows if "error" not in r)
              if (k, "opencl") in rate and (k, "numba") in rate]
    tail = ["opencl / numba (same run, turns taken): " + ", ".join(ratios)] if ratios else []
    return "\n".join(out + [""] + devices + tail)


def main(argv=None) -> int:
    """``dodge bench kernels [--pairs N] [--backends A B] [--repeat R] [--work-group-size W]``."""
    ap = argparse.ArgumentParser(prog="dodge bench kernels", description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", type=int, default=10000, help="pairs (sets) per kernel call")
    ap.add_argument("--backends", nargs="+", default=["numpy", "numba", "opencl"],
                    help="back end names, space-separated (commas still accepted)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs (best is kept)")
    ap.add_argument("--numpy-pairs", type=int, default=200, help="pairs for the NumPy run")
    ap.add_argument("--work-group-size", type=int, default=None, help="OpenCL work-group size")
    ap.add_argument("--device", default=None, help="OpenCL device (index or name substring)")
    ap.add_argument("--kernels", default=None, help="comma-separated subset of the kernels")
    a = ap.parse_args(argv)
    ocl = {k: v for k, v in (("work_group_size", a.work_group_size), ("device", a.device))
           if v is not None}
    rows = run_kernel_bench(a.pairs, tuple(names_list(a.backends)), a.repeat, a.numpy_pairs,
                            opencl_options=ocl,
                            kernels=tuple(a.kernels.split(",")) if a.kernels else None)
    print(format_table(rows))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
