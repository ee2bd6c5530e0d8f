"""Stages 2–5 for the reactive candidates of a batch (see :mod:`dodge.search.reactive`).

The candidates of all queries are enumerated in one numba call (two, in two
threads, for large batches: the same arrays in the same order), those whose
entry blend meets the attack are dropped (counted as not retimable), and
the rest go through the same pruning, distance and choice as graph paths
(:func:`dodge.search.batch.evaluate_timelines`).
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numba as nb
import numpy as np

from ..backends.numba_be import in_serial_thread
from .batch import NO_PATH, NO_TIMING, BatchResult, evaluate_timelines, merge_rows
from .reactive import enumerate_reactive
from .timing import Timelines


def evaluate_reactive(sd, qs, exhaustive, out: BatchResult, rows, shifts=None) -> None:
    """Reactive candidates of prepared queries ``qs`` (rows ``rows`` of ``out``).

    ``shifts``: the alignment shifts to try (default ``config.align_shifts``).
    """
    cfg = sd.config
    nq = len(qs)
    if nq == 0:
        return
    rx = sd.reactive
    q_edge, q_f0, q_target = qs.edge, qs.f0, qs.t_align
    q_place = np.ascontiguousarray(qs.cur_place, np.float64)
    att_off = qs.att_off
    att = np.ascontiguousarray(qs.att, np.float64)
    per = 0 if exhaustive else int(cfg.per_dodge)
    sh = np.asarray(cfg.align_shifts if shifts is None else shifts, np.float64)

    def enum(lo, hi):
        a0, a1 = att_off[lo], att_off[hi]
        return enumerate_reactive(
            q_edge[lo:hi], q_f0[lo:hi], q_place[lo:hi], q_target[lo:hi], att[a0:a1],
            att_off[lo:hi + 1] - a0, rx.fo, rx.edge_end, rx.edge_next,
            rx.runup_flags, rx.frame_root, rx.ek_off, rx.ek_d, rx.ek_k,
            rx.entry_place,
            rx.entry_dodge_edge, rx.runup_off, rx.runup_edge, rx.runup_frame,
            rx.runup_k, rx.runup_place, rx.chain_off, rx.chain_edge, rx.dodge_t,
            sd.fps, cfg.horizon, cfg.p_min, cfg.p_max, 0.5 / sd.fps,
            cfg.align == "arrival", per, rx.blend_s, rx.reach, cfg.clearance,
            rx.top, sh)

    if nq >= PARALLEL_MIN and nb.get_num_threads() > 1 and not in_serial_thread():
        # the enumeration is serial numba without the GIL: two halves in two threads,
        # concatenated in query order (the same arrays as one call)
        mid = nq // 2
        with ThreadPoolExecutor(2) as ex:
            parts = list(ex.map(lambda r: enum(*r), ((0, mid), (mid, nq))))
        parts[1] = (parts[1][0] + mid,) + tuple(parts[1][1:])
        rc = ReactiveCandidates.of(_concat(parts))
    else:
        rc = ReactiveCandidates.of(enum(0, nq))
    cq, p, blend_ok = rc.query, rc.p, rc.blend_ok
    out.candidates[rows] += np.bincount(cq, minlength=nq).astype(np.int32)
    out.t_align[rows] = q_target
    out.w_node[rows] = qs.w_node
    out.reason[rows] = NO_PATH
    keep = np.nonzero(blend_ok)[0]
    out.after_timing[rows] += np.bincount(cq[keep], minlength=nq).astype(np.int32)
    has = np.bincount(cq, minlength=nq) > 0
    out.reason[rows[has]] = NO_TIMING
    if keep.size == 0:
        return
    evaluate_timelines(sd, qs, cq, p, rc.dodge_edge, rc.timelines, rc.path_off,
                       rc.path_edges, exhaustive, out, rows, entry_seg=rc.entry_seg,
                       entry_tau=rc.tau, prune=cfg.prune_entries and not exhaustive,
                       alive=blend_ok)


class ReactiveCandidates(NamedTuple):
    """The reactive candidates of a batch (:func:`~dodge.search.reactive.enumerate_reactive`).

    query : (n,) int64 -- the query (position in the batch) of each candidate
    dodge_edge : (n,) int32 -- its dodge edge (-1: the plain continuation)
    p : (n,) float64 -- the run-up's retiming
    tau : (n,) float64 s -- the entry time (NaN: plain)
    blend_ok : (n,) bool -- no attack sphere meets the entry blend
    timelines : :class:`~dodge.search.timing.Timelines`
    path_off, path_edges : int32 CSR -- the edges after the current one
    entry_seg : (n,) int64 -- index in its timeline of the first run-up segment (-1: plain)
    """

    query: np.ndarray
    dodge_edge: np.ndarray
    p: np.ndarray
    tau: np.ndarray
    blend_ok: np.ndarray
    timelines: Timelines
    path_off: np.ndarray
    path_edges: np.ndarray
    entry_seg: np.ndarray

    @classmethod
    def of(cls, raw: tuple) -> "ReactiveCandidates":
        """From the enumerator's flat tuple (the numba function returns one)."""
        return cls(raw[0], raw[1], raw[2], raw[3], raw[4], Timelines(*raw[5:14]), raw[14],
                   raw[15], raw[16])


#: batches of at least this many queries enumerate their candidates in two threads
PARALLEL_MIN = 256


def _concat(parts):
    """Concatenate :func:`enumerate_reactive` outputs of consecutive query ranges."""
    a, b = parts
    out = []
    for k in range(len(a)):
        if k in (5, 14):                      # CSR offsets: shift the second part's
            out.append(np.concatenate([a[k], b[k][1:] + a[k][-1]]).astype(a[k].dtype))
        else:
            out.append(np.concatenate([a[k], b[k]]))
    return tuple(out)


def search_reactive(sd, qs, exhaustive, out: BatchResult) -> None:
    """The reactive search of a block: every alignment shift at once when ``exhaustive``;
    else the unshifted alignment first, and the other shifts only for the queries it
    leaves without a safe dodge candidate (the better of the two kept, by V).  Whether
    the second round runs depends on safety and Va only, never on the weights."""
    n = len(qs)
    rows = np.arange(n)
    shifts = tuple(sd.config.align_shifts)
    if exhaustive or len(shifts) < 2:
        evaluate_reactive(sd, qs, exhaustive, out, rows)
        return
    evaluate_reactive(sd, qs, False, out, rows, shifts[:1])
    todo = np.nonzero(out.safe_dodges == 0)[0]
    if todo.size:
        sub = BatchResult.empty(todo.size)
        evaluate_reactive(sd, qs.take(todo), False, sub, np.arange(todo.size),
                          shifts[1:])
        merge_rows(out, todo, sub)
