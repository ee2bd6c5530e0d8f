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
    """Per-path copies of the per-query anchors (lead, edge, frame, placement, target)."""
    lead = np.array([q["lead"] for q in qs])[qidx]
    edge = np.array([q["edge"] for q in qs], np.int32)[qidx]
    f0 = np.array([q["f0"] for q in qs])[qidx]
    place = np.array([q["cur_place"] for q in qs]).reshape(-1, 4)[qidx]
    target = np.array([q["t_align"] for q in qs])[qidx]
    return lead, edge, f0, place, target


def evaluate_batch(engine, qs, table: PathTable, qidx: np.ndarray, exhaustive, out: BatchResult,
                   rows: np.ndarray):
    """Stages 3–5 for the candidates of queries ``rows`` (one launch per kernel).

    ``qs`` are the prepared queries of ``rows`` (same order), ``table`` their
    concatenated candidates and ``qidx`` the position in ``qs`` of each
    candidate.  Fills ``out[rows]``.
    """
    cfg = engine.config
    a = engine.graph.arrays
    nq = len(qs)
    out.candidates[rows] = np.bincount(qidx, minlength=nq)
    out.t_align[rows] = [q["t_align"] for q in qs]
    out.w_node[rows] = np.array([q["w_node"] for q in qs]).reshape(-1, 3)
    out.reason[rows] = NO_PATH
    if table.n_paths == 0:
        return
    col = 1 if cfg.align == "arrival" else 0
    lead, cur_edge, cur_f0, cur_place, target = query_arrays(qs, qidx)
    fl0 = a["edge_flags"][cur_edge]
    lead_up = np.where(fl0 & SPEEDUP_OK, lead, 0.0)
    lead_down = np.where(fl0 & SLOWDOWN_OK, lead, 0.0)
    is_dodge = table.dodge_edge >= 0
    off = np.where(is_dodge, engine._dodge_t[np.maximum(table.dodge_edge, 0), col], np.nan)
    p, code = TM.solve_p(lead, lead_up, lead_down, table.t_pre, table.s_up, table.s_down, off,
                         target, cfg.p_min, cfg.p_max, 0.5 / engine.fps)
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
    (seg_off, seg_edge, seg_t0, seg_f0, seg_rate, seg_place, dwin, dplace,
     end_t) = TM.build_timelines(table.offsets, table.edges, p, engine.dur, a["edge_flags"],
                                 engine._edge_end, engine.fps, cur_edge, cur_f0, lead, cur_place,
                                 engine._dodge_t, table.dodge_edge)
    evaluate_timelines(engine, qs, qidx, p, table.dodge_edge, seg_off, seg_edge, seg_t0, seg_f0,
                       seg_rate, seg_place, dwin, dplace, end_t, table.offsets, table.edges,
                       exhaustive, out, rows, prune=cfg.pruning and not exhaustive)


def evaluate_timelines(engine, qs, qidx, p, dodge_edge, seg_off, seg_edge, seg_t0, seg_f0,
                       seg_rate, seg_place, dwin, dplace, end_t, path_off, path_edges,
                       exhaustive, out: BatchResult, rows, entry_seg=None, entry_tau=None,
                       prune=None, alive=None):
    """Stages 4–5 and the choice for retimed candidates of queries ``rows``.

    Every candidate is a timeline (CSR segments as
    :func:`dodge.search.timing.build_timelines` gives them), ``dodge_edge``
    (-1: plain), ``dwin (n, 2)`` its retimed dodge range (query s),
    ``dplace (n, 4)`` the dodge edge's frame in the node frame, ``p``,
    ``path_off``/``path_edges`` the edges after the current one.  Reactive
    candidates also give ``entry_seg`` (index in their timeline of the first
    run-up segment, -1 none) and ``entry_tau`` (s).  Fills ``out[rows]``
    (after_pruning, evaluated, safe, reason and the chosen candidates).
    ``prune``: drop dodge candidates whose body-always region meets the
    attack (default: unless ``exhaustive``).  ``alive (n,) bool``: candidates
    still in the running (default all).
    """
    cfg = engine.config
    a = engine.graph.arrays
    nq = len(qs)
    col = 1 if cfg.align == "arrival" else 0
    n = len(p)
    is_dodge = dodge_edge >= 0
    # the attacks of the queries, CSR, in each query's node frame
    atts = [np.asarray(q["att"], np.float32) for q in qs]
    att_off = np.concatenate([[0], np.cumsum([len(x) for x in atts])]).astype(np.int32)
    att32 = np.ascontiguousarray(np.concatenate(atts), np.float32)
    # stage 4: pruning of dodge paths, one launch (without pruning, the same counts give Va
    # afterwards, for the safe dodge candidates only: the others are never chosen)
    do_prune = (not exhaustive) if prune is None else prune
    Va = np.ones(n)
    alive = np.ones(n, bool) if alive is None else np.array(alive, bool)

    def overlap(idx):
        pm = a["edge_mask"][dodge_edge[idx]].astype(np.int32)
        pl = np.ascontiguousarray(inv_placement(dplace[idx]), np.float32)
        if cfg.prune == "whole":
            win = np.tile(np.array([-np.inf, np.inf], np.float32), (idx.size, 1))
        else:
            win = np.ascontiguousarray(dwin[idx], np.float32)
        cnt = engine.backend.impl.pair_overlap(att32, att_off, engine._mask_body,
                                               engine._mask_avoid, qidx[idx].astype(np.int32),
                                               pm, pl, win, engine.tables)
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
    # stage 5: minimum distances of the survivors, one launch
    ii = np.nonzero(alive)[0]
    if ii.size == n:                          # every candidate: the timelines as they are
        sub_off = np.asarray(seg_off, np.int32)
        sel = slice(None)
    else:
        lens = seg_off[ii + 1] - seg_off[ii]
        sub_off = np.concatenate([[0], np.cumsum(lens)]).astype(np.int32)
        sel = np.repeat(seg_off[ii] - sub_off[:-1], lens) + np.arange(sub_off[-1])
    md, tmin, _, _ = engine.backend.impl.pair_min_distance(
        att32, att_off, engine._spheres, engine._frame_off, sub_off,
        np.ascontiguousarray(seg_edge[sel]), seg_t0[sel].astype(np.float32),
        seg_f0[sel].astype(np.float32), seg_rate[sel].astype(np.float32),
        np.ascontiguousarray(seg_place[sel], np.float32), qidx[ii].astype(np.int32),
        stop_below=cfg.clearance)             # a hit candidate needs no exact distance
    md = md.astype(np.float64)
    safe = md >= cfg.clearance
    if not do_prune:
        sd = ii[safe & is_dodge[ii]]
        if sd.size:
            overlap(sd)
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
                   engine.blend_s)
