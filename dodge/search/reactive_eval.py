"""Stages 2–5 for the reactive candidates of a batch (see :mod:`dodge.search.reactive`).

The candidates of all queries are enumerated in one numba call, those whose
entry blend meets the attack are dropped (counted as not retimable), and
the rest go through the same pruning, distance and choice as graph paths
(:func:`dodge.search.batch.evaluate_timelines`).
"""
from __future__ import annotations

import numpy as np

from .batch import NO_PATH, NO_TIMING, BatchResult, evaluate_timelines, merge_rows
from .reactive import enumerate_reactive


def evaluate_reactive(engine, qs, exhaustive, out: BatchResult, rows, shifts=None) -> None:
    """Reactive candidates of prepared queries ``qs`` (rows ``rows`` of ``out``).

    ``shifts``: the alignment shifts to try (default ``config.align_shifts``).
    """
    cfg = engine.config
    nq = len(qs)
    if nq == 0:
        return
    rx = engine._rx
    q_edge = np.fromiter((q["edge"] for q in qs), np.int64, nq)
    q_f0 = np.fromiter((q["f0"] for q in qs), np.float64, nq)
    q_place = np.array([q["cur_place"] for q in qs], np.float64).reshape(nq, 4)
    q_target = np.fromiter((q["t_align"] for q in qs), np.float64, nq)
    atts = [q["att"] for q in qs]
    att_off = np.concatenate([[0], np.cumsum([len(x) for x in atts])]).astype(np.int64)
    att = np.ascontiguousarray(np.concatenate(atts), np.float64)
    per = 0 if exhaustive else int(cfg.per_dodge)
    (cq, dedge, p, tau, blend_ok, seg_off, seg_edge, seg_t0, seg_f0, seg_rate, seg_place, dwin,
     dplace, end_t, path_off, path_edges, entry_seg) = enumerate_reactive(
        q_edge, q_f0, q_place, q_target, att, att_off, rx["fo"], rx["edge_end"], rx["edge_next"],
        rx["runup_flags"], rx["frame_root"], rx["entry_k"], rx["entry_place"],
        rx["entry_dodge_edge"], rx["runup_off"], rx["runup_edge"], rx["runup_frame"],
        rx["runup_k"], rx["runup_place"], rx["chain_off"], rx["chain_edge"], rx["dodge_t"],
        engine.fps, cfg.horizon, cfg.p_min, cfg.p_max, 0.5 / engine.fps, cfg.align == "arrival",
        per, engine.blend_s, engine._reach, cfg.clearance, engine._top,
        np.asarray(cfg.align_shifts if shifts is None else shifts, np.float64))
    out.candidates[rows] += np.bincount(cq, minlength=nq).astype(np.int32)
    out.t_align[rows] = q_target
    out.w_node[rows] = np.array([q["w_node"] for q in qs]).reshape(-1, 3)
    out.reason[rows] = NO_PATH
    keep = np.nonzero(blend_ok)[0]
    out.after_timing[rows] += np.bincount(cq[keep], minlength=nq).astype(np.int32)
    has = np.bincount(cq, minlength=nq) > 0
    out.reason[rows[has]] = NO_TIMING
    if keep.size == 0:
        return
    evaluate_timelines(engine, qs, cq, p, dedge, seg_off, seg_edge, seg_t0, seg_f0, seg_rate,
                       seg_place, dwin, dplace, end_t, path_off, path_edges, exhaustive, out,
                       rows, entry_seg=entry_seg, entry_tau=tau,
                       prune=cfg.prune_entries and not exhaustive, alive=blend_ok)


def search_reactive(engine, qs, exhaustive, out: BatchResult) -> None:
    """The reactive search of a block: every alignment shift at once when ``exhaustive``;
    else the unshifted alignment first, and the other shifts only for the queries it
    leaves without a safe dodge candidate (the better of the two kept, by V).  Whether
    the second round runs depends on safety and Va only, never on the weights."""
    n = len(qs)
    rows = np.arange(n)
    shifts = tuple(engine.config.align_shifts)
    if exhaustive or len(shifts) < 2:
        evaluate_reactive(engine, qs, exhaustive, out, rows)
        return
    evaluate_reactive(engine, qs, False, out, rows, shifts[:1])
    todo = np.nonzero(out.safe_dodges == 0)[0]
    if todo.size:
        sub = BatchResult.empty(todo.size)
        evaluate_reactive(engine, [qs[i] for i in todo], False, sub, np.arange(todo.size),
                          shifts[1:])
        merge_rows(out, todo, sub)
