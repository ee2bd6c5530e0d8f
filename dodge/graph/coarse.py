"""Coarse-to-fine transitions: scan at a low frame rate, refine at the native one.

Why it exists: issue 14 (hours of motion capture).  The Kovar window-pair
matrix (DESIGN.md §4 "Motion graph") costs the same per window pair at any
frame rate (its frame products do not depend on ``K``), so scanning it at
``fps / s`` costs about ``1 / s^2`` of the native scan.  Motion at 120 fps
is smooth over a few frames, so its local minima show at 30 fps too.

The rule (``GraphConfig.coarse_fps``, off by default)
----------------------------------------------------
1. Every clip is taken at every ``s``-th frame, ``s = round(fps /
   coarse_fps)``; :func:`dodge.graph.transitions.find_transitions` finds the
   local minima there with the window ``K' = round(window_s fps / s)``, the
   neighbourhood ``round(n / s)`` (at least 1), a threshold raised by
   ``slack`` (coarse windows sample the motion at other phases) and no
   exclusions (a seed is only a place to look).
2. Each coarse minimum ``(a, i', b, j')`` seeds a native box of ``±radius``
   window starts around ``(i' s, j' s)`` (default ``4 s``: a coarse minimum
   lies up to a few coarse frames from the native one); the native
   distances are computed on that box plus a halo of ``s`` and its native
   local minima are found with the native exclusions and threshold, each
   neighbourhood tested within the computed box (all boxes in one numba
   call, ``_distance_numba.box_minima``; box by box with
   :func:`dodge.graph.library.tile_minima` for other weights or back ends).
3. The refined minima are merged: one kept per ``±n`` neighbourhood of one
   clip pair (the smallest; ties all kept), as the native rule would.

It is an approximation: a native minimum whose coarse image is not a
coarse minimum is missed, and a refined one may have a smaller native value
just outside its box.  ``dodge bench build --large`` reports the share of
the native transitions it finds and the speed-up.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from numba import njit

from .library import FrameLibrary, tile_minima
from .transitions import (
    TransitionConfig,
    Transitions,
    _assemble,
    _found_from_global,
    _new_stats,
    _setup,
    find_transitions,
)

__all__ = ["find_transitions_coarse"]


def find_transitions_coarse(positions_list, fps: float, config: TransitionConfig | None = None,
                            coarse_fps: float = 30.0, *, slack: float = 1.25,
                            radius: int | None = None, seed_neighbourhood: int | None = None,
                            scheduler=None) -> Transitions:
    """Transitions by the coarse-to-fine rule of the module docstring.

    Parameters
    ----------
    positions_list, fps, config
        As :func:`dodge.graph.transitions.find_transitions`.
    coarse_fps : float
        Frame rate of the coarse scan (> 0); ``s = max(1, round(fps /
        coarse_fps))``; ``s = 1`` is the native scan.
    slack : float
        Coarse threshold = ``slack * config.threshold``.
    radius : int, optional
        Half side of each native box, window starts (default ``4 s``).
    seed_neighbourhood : int, optional
        Neighbourhood of the coarse minima (coarse frames; default ``round(n /
        s)``, the same span as the native one); smaller gives more seeds.
    scheduler : optional
        Dask scheduler of the coarse scan (as ``find_transitions``).

    Returns
    -------
    Transitions
        ``stats`` adds ``coarse_step``, ``seeds``, ``seconds_coarse``,
        ``seconds_refine`` and ``pairs_refined``.
    """
    cfg = TransitionConfig() if config is None else config
    if not (np.isfinite(coarse_fps) and coarse_fps > 0):
        raise ValueError(f"coarse_fps must be a frame rate > 0, got {coarse_fps!r}")
    s = max(1, int(round(fps / coarse_fps)))  # noqa: RUF046
    if s == 1:
        tr = find_transitions(positions_list, fps, cfg, scheduler=scheduler)
        tr.stats.update(coarse_step=1, seeds=0, seconds_coarse=0.0, seconds_refine=0.0,
                        pairs_refined=0)
        return tr
    t_all = time.perf_counter()
    clips, J, K, n, wj, wk, ok = _setup(positions_list, fps, cfg)
    R = 4 * s if radius is None else int(radius)
    st = _new_stats()
    # 1. coarse scan
    ns = max(1, int(round(n / s))) if seed_neighbourhood is None else int(seed_neighbourhood)
    ccfg = replace(cfg, threshold=cfg.threshold * slack, neighbourhood=ns, exclude=None)
    t = time.perf_counter()
    ctr = find_transitions([c[::s] for c in clips], fps / s, ccfg, scheduler=scheduler)
    st["seconds_coarse"] = time.perf_counter() - t
    # 2. native boxes around the seeds
    t = time.perf_counter()
    lib = FrameLibrary(clips, K, np.ones(J) if wj is None else wj, wk, ok)
    st["pairs_core"] = lib.window_pairs()
    ca, cb = ctr.clip_a.astype(np.int64), ctr.clip_b.astype(np.int64)
    has = (np.diff(lib.start)[ca] >= K) & (np.diff(lib.start)[cb] >= K)  # native windows
    ca, cb, ci, cj = ca[has], cb[has], ctr.i[has].astype(np.int64), ctr.j[has].astype(np.int64)
    gi = lib.start[ca] + np.minimum(ci * s, np.diff(lib.start)[ca] - K)
    gj = lib.start[cb] + np.minimum(cj * s, np.diff(lib.start)[cb] - K)
    boxes = np.stack([np.maximum(gi - R, lib.lo[gi]), np.minimum(gi + R, lib.hi[gi]) + 1,
                      np.maximum(gj - R, lib.lo[gj]), np.minimum(gj + R, lib.hi[gj]) + 1],
                     axis=1).astype(np.int64).reshape(-1, 4)
    parts = _refine(lib, boxes, s, n, cfg)
    st["seeds"] = int(gi.size)
    st["coarse_step"] = s
    for part in parts:
        st["pairs_evaluated"] += part[3]["pairs_evaluated"]
    st["pairs_refined"] = st["pairs_evaluated"]
    st["pairs_evaluated"] += ctr.stats["pairs_evaluated"]
    # 3. merge: unique, then the smallest per ±n neighbourhood of one clip pair
    if parts:
        P = np.concatenate([p[0] for p in parts])
        Q = np.concatenate([p[1] for p in parts])
        Dv = np.concatenate([p[2] for p in parts])
        key, first = np.unique(P * lib.G + Q, return_index=True)
        P, Q, Dv = P[first], Q[first], Dv[first]
        keep = _suppress(P, Q, Dv, lib.clip[P].astype(np.int64), lib.clip[Q].astype(np.int64), n)
        merged = [(P[keep], Q[keep], Dv[keep], {"pairs_evaluated": 0, "candidates": 0,
                                                 "seconds_distance": 0.0,
                                                 "seconds_minima": 0.0})]
    else:
        merged = []
    found = _found_from_global(lib, merged, st)
    st["seconds_refine"] = time.perf_counter() - t
    t = time.perf_counter()
    out = _assemble(found, clips, K, wj, wk)
    st["seconds_align"] = time.perf_counter() - t
    st["kept"] = len(out[0])
    st["blocks"] = ctr.stats["blocks"] + len(parts)
    st["seconds_total"] = time.perf_counter() - t_all
    return Transitions(*out, K=K, stats=st)


_CAP = 16  # native minima kept per box by the numba refinement (more: that box again)


def _refine(lib, boxes, h, n, cfg):
    """Native minima of each box with halo ``h``: all boxes in one numba call
    (uniform window weights; ``box_minima``), else box by box with
    :func:`~dodge.graph.library.tile_minima` (any back end and weights)."""
    empty = {"pairs_evaluated": 0, "candidates": 0, "seconds_distance": 0.0,
             "seconds_minima": 0.0}
    if boxes.shape[0] == 0:
        return []
    if not np.all(lib.wk == lib.wk[0]) or cfg.backend == "numpy":
        return [tile_minima(lib, tuple(int(v) for v in b), n, cfg.threshold, cfg.backend,
                            halo=h, mirror=False) for b in boxes]
    from ..backends import _distance_numba as nb
    B = boxes.shape[0]
    oi, oj = np.empty((B, _CAP), np.int64), np.empty((B, _CAP), np.int64)
    od, cnt = np.empty((B, _CAP), np.float32), np.zeros(B, np.int64)
    nb.box_minima(lib.x, lib.y, lib.z, lib.wj, float(lib.wk[0]), lib.mx, lib.mz, lib.cn,
                  lib.ok, lib.clip, lib.lo, lib.hi, lib.K, lib.inv_w, boxes, int(h), int(n),
                  np.float32(cfg.threshold), _CAP, oi, oj, od, cnt)
    rows = np.arange(_CAP)[None, :] < np.minimum(cnt, _CAP)[:, None]
    G = lib.G
    ext = (np.minimum(boxes[:, 1] + h, G) - np.maximum(boxes[:, 0] - h, 0)) * (
        np.minimum(boxes[:, 3] + h, G) - np.maximum(boxes[:, 2] - h, 0))
    st = dict(empty, pairs_evaluated=int(ext.sum()))
    parts = [(oi[rows], oj[rows], od[rows], st)]
    for b in np.flatnonzero(cnt > _CAP):  # rare: a box with many minima
        parts.append(tile_minima(lib, tuple(int(v) for v in boxes[b]), n, cfg.threshold,
                                 cfg.backend, halo=h, mirror=False))
    return parts


@njit(cache=True)
def _suppress(P, Q, D, ca, cb, n):  # pragma: no cover - compiled
    """``keep (M,)`` bool: no other entry of the same clip pair within ``±n`` of
    both coordinates has a smaller ``D``.  ``P`` is sorted (``np.unique``)."""
    M = P.shape[0]
    keep = np.ones(M, np.bool_)
    lo = 0
    for a in range(M):
        while P[lo] < P[a] - n:
            lo += 1
        b = lo
        while b < M and P[b] <= P[a] + n:
            if (b != a and D[b] < D[a] and abs(Q[b] - Q[a]) <= n and ca[b] == ca[a]
                    and cb[b] == cb[a]):
                keep[a] = False
                break
            b += 1
    return keep
