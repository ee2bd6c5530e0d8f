"""Batched search: many (state, attack) queries through each stage at once (issue 6).

DESIGN.md §4 "Pruning": "all (attack, candidate) pairs of a query, or of a
whole batch of queries, in one launch".  :func:`evaluate_batch` runs stages
3–5 (retiming, ``pair_overlap`` pruning, ``pair_min_distance`` evaluation,
choice) on the candidates of any number of queries with one launch per
kernel; :meth:`Engine.dodge` is this function on a batch of one, so batch
and single results are identical by construction.

Results are struct-of-arrays (:class:`~dodge.search.results.BatchResult`), the chosen
paths and timelines CSR.
"""
from __future__ import annotations

import numpy as np

from .._csr import gather
from ..graph.speed import SLOWDOWN_OK, SPEEDUP_OK
from . import timing as TM
from .paths import PathTable
# the results live in .results; these names stay importable from here
from .results import (ALL_HIT, ALL_PRUNED, FOUND, KINDS, NO_PATH, NO_TIMING,  # noqa: F401
                      REASONS, SOURCES, BatchResult, merge_rows)


def inv_placement(pl: np.ndarray) -> np.ndarray:
    """Inverse of placements ``(n, 4)`` (c, s, tx, tz) → float64 (n, 4)."""
    c, s, tx, tz = pl[:, 0], pl[:, 1], pl[:, 2], pl[:, 3]
    out = np.empty((len(pl), 4))
    out[:, 0] = c
    out[:, 1] = -s
    out[:, 2] = -(c * tx - s * tz)
    out[:, 3] = -(s * tx + c * tz)
    return out


def query_arrays(qs, qidx):
    """Per-path copies of the per-query anchors (lead, edge, frame, placement, target)
    of :class:`~dodge.search.prepare.Queries` ``qs``."""
    return (qs.lead[qidx], qs.edge[qidx].astype(np.int32), qs.f0[qidx], qs.cur_place[qidx],
            qs.t_align[qidx])


def evaluate_batch(sd, qs, table: PathTable, qidx: np.ndarray, exhaustive, out: BatchResult,
                   rows: np.ndarray):
    """Stages 3–5 for the candidates of queries ``rows`` (one launch per kernel).

    ``qs`` are the prepared queries of ``rows`` (same order), ``table`` their
    concatenated candidates and ``qidx`` the position in ``qs`` of each
    candidate.  Fills ``out[rows]``.
    """
    cfg = sd.config
    nq = len(qs)
    out.candidates[rows] = np.bincount(qidx, minlength=nq)
    out.t_align[rows] = qs.t_align
    out.w_node[rows] = qs.w_node
    out.reason[rows] = NO_PATH
    if table.n_paths == 0:
        return
    col = 1 if cfg.align == "arrival" else 0
    lead, cur_edge, cur_f0, cur_place, target = query_arrays(qs, qidx)
    fl0 = sd.edge_flags[cur_edge]
    lead_up = np.where(fl0 & SPEEDUP_OK, lead, 0.0)
    lead_down = np.where(fl0 & SLOWDOWN_OK, lead, 0.0)
    is_dodge = table.dodge_edge >= 0
    off = np.where(is_dodge, sd.dodge_t[np.maximum(table.dodge_edge, 0), col], np.nan)
    p, code = TM.solve_p(lead, lead_up, lead_down, table.t_pre, table.s_up, table.s_down, off,
                         target, cfg.p_min, cfg.p_max, 0.5 / sd.fps)
    keep = code == 0
    out.after_timing[rows] = np.bincount(qidx[keep], minlength=nq)
    has = out.candidates[rows] > 0
    out.reason[rows[has]] = NO_TIMING
    if not keep.any():
        return
    ki = np.nonzero(keep)[0]
    table = table.take(ki)
    qidx, p = qidx[ki], p[ki]
    lead, cur_edge, cur_f0, cur_place = lead[ki], cur_edge[ki], cur_f0[ki], cur_place[ki]
    is_dodge = table.dodge_edge >= 0
    tl = TM.Timelines(*TM.build_timelines(
        table.offsets, table.edges, p, sd.dur, sd.edge_flags, sd.edge_end, sd.fps,
        cur_edge, cur_f0, lead, cur_place, sd.dodge_t, table.dodge_edge))
    evaluate_timelines(sd, qs, qidx, p, table.dodge_edge, tl, table.offsets, table.edges,
                       exhaustive, out, rows, prune=cfg.pruning and not exhaustive)


def evaluate_timelines(sd, qs, qidx, p, dodge_edge, tl: TM.Timelines, path_off, path_edges,
                       exhaustive, out: BatchResult, rows, entry_seg=None, entry_tau=None,
                       prune=None, alive=None):
    """Stages 4–5 and the choice for retimed candidates of queries ``rows``.

    Every candidate is a timeline (:class:`~dodge.search.timing.Timelines`,
    with its retimed dodge range and the dodge edge's placement), ``dodge_edge``
    (-1: plain), ``p``, ``path_off``/``path_edges`` the edges after the
    current one.  Reactive
    candidates also give ``entry_seg`` (index in their timeline of the first
    run-up segment, -1 none) and ``entry_tau`` (s).  Fills ``out[rows]``
    (after_pruning, evaluated, safe, reason and the chosen candidates).
    ``prune``: drop dodge candidates whose body-always region meets the
    attack (default: unless ``exhaustive``).  ``alive (n,) bool``: candidates
    still in the running (default all).
    """
    cfg = sd.config
    nq = len(qs)
    col = 1 if cfg.align == "arrival" else 0
    n = len(p)
    is_dodge = dodge_edge >= 0
    seg_off, seg_edge, seg_t0, seg_f0, seg_rate, seg_place, dwin, dplace, end_t = tl
    # the attacks of the queries, CSR, in each query's node frame
    att_off = qs.att_off.astype(np.int32)
    att32 = np.ascontiguousarray(qs.att, np.float32)
    # stage 4: pruning of dodge paths, one launch (without pruning, the same counts give Va
    # afterwards, for the safe dodge candidates only: the others are never chosen)
    do_prune = (not exhaustive) if prune is None else prune
    Va = np.ones(n)
    alive = np.ones(n, bool) if alive is None else np.array(alive, bool)

    def overlap(idx):
        pm = sd.edge_mask[dodge_edge[idx]].astype(np.int32)
        pl = np.ascontiguousarray(inv_placement(dplace[idx]), np.float32)
        if cfg.prune == "whole":
            win = np.tile(np.array([-np.inf, np.inf], np.float32), (idx.size, 1))
        else:
            win = np.ascontiguousarray(dwin[idx], np.float32)
        cnt = sd.backend.impl.pair_overlap(att32, att_off, sd.mask_body,
                                               sd.mask_avoid, qidx[idx].astype(np.int32),
                                               pm, pl, win, sd.tables)
        avoid = cnt["avoid"].sum(axis=1)
        attk = cnt["attack"].sum(axis=1)
        Va[idx] = np.where(attk > 0, 1.0 - avoid / np.maximum(attk, 1), 1.0)
        return cnt["body"].sum(axis=1)

    di = np.nonzero(is_dodge & alive)[0]
    if di.size and do_prune:
        body = overlap(di)
        alive[di[body > 0]] = False
    out.after_pruning[rows] = np.bincount(qidx[alive], minlength=nq)
    had = out.after_timing[rows] > 0
    out.reason[rows[had]] = ALL_PRUNED
    if not alive.any():
        return
    # stage 5: minimum distances of the survivors
    ii = np.nonzero(alive)[0]
    seg_off = np.asarray(seg_off, np.int32)
    # the kernels' dtypes, converted once for every launch below
    s_edge = np.ascontiguousarray(seg_edge, np.int32)
    s_t0, s_f0, s_rate = (np.asarray(x, np.float32) for x in (seg_t0, seg_f0, seg_rate))
    s_place = np.ascontiguousarray(seg_place, np.float32)
    q32 = qidx.astype(np.int32)

    def distances(idx, caps=None, stop=cfg.clearance):
        """pair_min_distance of candidates ``idx`` (one launch); a hit candidate needs
        no exact distance (``stop``), nor one beyond its ``caps``."""
        if idx.size == n:                     # every candidate: the timelines as they are
            sub_off, segs = seg_off, (s_edge, s_t0, s_f0, s_rate, s_place)
        else:                                 # np.take: ten times [sel] on (NS, 4)
            sel, sub_off = gather(seg_off, idx)
            sub_off = sub_off.astype(np.int32)
            segs = tuple(np.take(x, sel, axis=0) for x in (s_edge, s_t0, s_f0, s_rate, s_place))
        d, t, _, _ = sd.backend.impl.pair_min_distance(
            att32, att_off, sd.spheres, sd.frame_off, sub_off, *segs, q32[idx],
            stop_below=stop, caps=caps)
        return d.astype(np.float64), t

    # a few candidates (a single game-loop query) are faster in one launch
    bound = cfg.bound and cfg.wd > 0 and ii.size >= BOUND_MIN
    if bound:
        # safety of every survivor: only attack spheres that can come within the clearance
        md, tmin = distances(ii, np.full(ii.size, cfg.clearance))
    else:
        md, tmin = distances(ii)
    safe = md >= cfg.clearance
    if not do_prune:
        sdi = ii[safe & is_dodge[ii]]
        if sdi.size:
            overlap(sdi)
    if bound and safe.any():
        _bound_distances(cfg, md, tmin, safe, Va[ii], (1.0 - p[ii]) ** 2, qidx[ii],
                         lambda j, caps: distances(ii[j], caps))
    Vt = (1.0 - p[ii]) ** 2
    V = cfg.wa * Va[ii] + cfg.wd * md + cfg.wt * Vt
    qi = qidx[ii]
    out.evaluated[rows] = np.bincount(qi, minlength=nq)
    out.safe[rows] = np.bincount(qi[safe], minlength=nq)
    sdod = safe & is_dodge[ii] & (Va[ii] < 1.0)
    out.safe_dodges[rows] = np.bincount(qi[sdod], minlength=nq)
    had = out.after_pruning[rows] > 0
    out.reason[rows[had]] = ALL_HIT
    if not safe.any():
        return
    # choice: per query the safe candidate with the smallest V (ties: first)
    cand = np.nonzero(safe)[0]
    order = cand[np.lexsort((np.arange(cand.size), V[cand], qi[cand]))]
    first = np.ones(order.size, bool)
    first[1:] = qi[order][1:] != qi[order][:-1]
    best = order[first]                       # index into ii
    bq = qi[best]
    r = rows[bq]
    bk = ii[best]                             # index into table
    out.found[r] = True
    out.reason[r] = FOUND
    # a dodge only when the attack passes through the avoid region (Va < 1)
    out.kind[r] = np.where((dodge_edge[bk] >= 0) & (Va[bk] < 1.0), 1, 2)
    out.p[r] = p[bk]
    out.Va[r] = Va[bk]
    out.Vd[r] = md[best]
    out.Vt[r] = Vt[best]
    out.V[r] = V[best]
    out.min_distance[r] = md[best]
    out.t_min[r] = tmin[best]
    out.dodge_edge[r] = dodge_edge[bk]
    out.t_dodge[r] = np.where(dodge_edge[bk] >= 0, dwin[bk, col], np.nan)
    out.dodge_window[r] = dwin[bk]
    # chosen paths and timelines
    segs = dict(edge=seg_edge, t0=seg_t0, f0=seg_f0, rate=seg_rate, place=seg_place)
    out.set_chosen(r, bk, path_off, path_edges, seg_off, segs, end_t, entry_seg, entry_tau,
                   sd.blend_s)


#: candidates from which the distance stage bounds its work (below: one exact launch)
BOUND_MIN = 256


def _bound_distances(cfg, md, tmin, safe, Va, Vt, qi, dist) -> None:
    """Branch and bound of the exact distances of safe candidates, in place.

    ``md``/``tmin`` come from the safety test (exact up to the clearance,
    ``+inf`` beyond it).  The lower bound of a safe candidate's V is ``wa·Va +
    wt·Vt + wd·d0`` with ``d0`` its distance if known, else the clearance.  Per
    query the candidate of the smallest bound gets its exact distance (one
    launch for all queries); that gives the query's V to beat, ``V*``.  Every
    other safe candidate whose bound does not exceed ``V*`` is evaluated up to
    the distance at which it would tie ``V*`` (its cap, with a margin for
    rounding; one launch); beyond it, it cannot be chosen and keeps ``+inf``.
    So the choice (the smallest V, ties: the first) and the chosen distance
    are those of exact distances for every candidate.  ``dist(j, caps)`` gives
    ``(md, tmin)`` of candidates ``j`` (indices into these arrays).
    """
    known = np.isfinite(md)                   # hits (-inf) and exact ones up to the clearance
    lb = cfg.wa * Va + cfg.wt * Vt + cfg.wd * np.where(known, md, cfg.clearance)
    cand = np.nonzero(safe)[0]
    order = cand[np.lexsort((cand, lb[cand], qi[cand]))]
    first = np.ones(order.size, bool)
    first[1:] = qi[order][1:] != qi[order][:-1]
    lead = order[first]
    todo = lead[~known[lead]]
    if todo.size:
        md[todo], tmin[todo] = dist(todo, None)
    vstar = np.full(int(qi.max()) + 1, np.inf)
    vstar[qi[lead]] = cfg.wa * Va[lead] + cfg.wd * md[lead] + cfg.wt * Vt[lead]
    rest = order[~first]
    rest = rest[~known[rest] & (lb[rest] <= vstar[qi[rest]])]
    if rest.size:
        caps = (vstar[qi[rest]] - cfg.wa * Va[rest] - cfg.wt * Vt[rest]) / cfg.wd
        md[rest], tmin[rest] = dist(rest, caps * (1.0 + 1e-9) + 1e-9)

