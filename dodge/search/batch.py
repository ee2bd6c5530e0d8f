"""Batched search: many (state, attack) queries through each stage at once (issue 6).

DESIGN.md §4 "Pruning": "all (attack, candidate) pairs of a query, or of a
whole batch of queries, in one launch".  :func:`evaluate_batch` runs stages
3–5 (retiming, ``pair_overlap`` pruning, ``pair_min_distance`` evaluation,
choice) on the candidates of any number of queries with one launch per
kernel; :meth:`Engine.dodge` is this function on a batch of one, so batch
and single results are identical by construction.

Results are struct-of-arrays (:class:`BatchResult`), the chosen paths CSR.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..graph.speed import SLOWDOWN_OK, SPEEDUP_OK
from . import timing as TM
from .paths import PathTable

# reason codes (BatchResult.reason)
FOUND, NO_PATH, NO_TIMING, ALL_PRUNED, ALL_HIT = 0, 1, 2, 3, 4
REASONS = {
    FOUND: "",
    NO_PATH: "no path from the next node within the horizon",
    NO_TIMING: "no candidate can be retimed to meet the attack (p outside its bounds or "
               "nothing to scale)",
    ALL_PRUNED: "every candidate's body-always region meets the attack",
    ALL_HIT: "every candidate comes closer than the clearance to the attack (hit)",
}
SOURCES = ("grid", "full", "exhaustive", "reactive")
KINDS = ("", "dodge", "evade")


def inv_placement(pl: np.ndarray) -> np.ndarray:
    """Inverse of placements ``(n, 4)`` (c, s, tx, tz) → float64 (n, 4)."""
    c, s, tx, tz = pl[:, 0], pl[:, 1], pl[:, 2], pl[:, 3]
    out = np.empty((len(pl), 4))
    out[:, 0] = c
    out[:, 1] = -s
    out[:, 2] = -(c * tx - s * tz)
    out[:, 3] = -(s * tx + c * tz)
    return out


@dataclass
class BatchResult:
    """Results of ``n`` queries, struct-of-arrays.

    Attributes (all ``(n,)`` unless noted)
    --------------------------------------
    found : bool; reason : int8 code (``REASONS``); kind : int8 (0 none, 1 dodge, 2 evade)
    p, Va, Vd, Vt, V, min_distance (m), t_min (s), t_align (s), t_dodge (s) : float64
    dodge_edge : int32 (-1 none); source : int8 index into ``SOURCES``
    dodge_window : (n, 2) float64 -- query seconds of the retimed dodge range (start, end)
    candidates, after_timing, after_pruning, evaluated, safe : int32 counts per stage
    safe_dodges : int32 -- safe candidates that are dodges (Va < 1), whatever was chosen
    grid_candidates : int32 (the grid's count when the full enumeration followed)
    path_offsets (n+1,), path_edges : int32 CSR of the chosen paths
    seg_* : CSR of the chosen timelines (for synthesis), ``seg_offsets (n+1,)``
    """

    n: int
    found: np.ndarray = None
    reason: np.ndarray = None
    kind: np.ndarray = None
    p: np.ndarray = None
    Va: np.ndarray = None
    Vd: np.ndarray = None
    Vt: np.ndarray = None
    V: np.ndarray = None
    min_distance: np.ndarray = None
    t_min: np.ndarray = None
    t_align: np.ndarray = None
    t_dodge: np.ndarray = None
    dodge_edge: np.ndarray = None
    source: np.ndarray = None
    candidates: np.ndarray = None
    after_timing: np.ndarray = None
    after_pruning: np.ndarray = None
    evaluated: np.ndarray = None
    safe: np.ndarray = None
    safe_dodges: np.ndarray = None
    grid_candidates: np.ndarray = None
    path_offsets: np.ndarray = None
    path_edges: np.ndarray = None
    seg: dict = field(default_factory=dict, repr=False)
    w_node: np.ndarray = None
    dodge_window: np.ndarray = None
    #: frames/s of the graph that made it (set by :meth:`Engine.dodge_batch`; NaN when merged
    #: or read from a file): ``result[i]`` needs it for the scaled edges
    fps: float = float("nan")

    @classmethod
    def empty(cls, n: int) -> "BatchResult":
        f = np.full
        return cls(n, found=np.zeros(n, bool), reason=f(n, NO_PATH, np.int8),
                   kind=np.zeros(n, np.int8), p=np.ones(n), Va=f(n, np.nan), Vd=f(n, np.nan),
                   Vt=f(n, np.nan), V=f(n, np.inf), min_distance=f(n, np.nan), t_min=f(n, np.nan),
                   t_align=f(n, np.nan), t_dodge=f(n, np.nan), dodge_edge=f(n, -1, np.int32),
                   source=np.zeros(n, np.int8), candidates=np.zeros(n, np.int32),
                   after_timing=np.zeros(n, np.int32), after_pruning=np.zeros(n, np.int32),
                   evaluated=np.zeros(n, np.int32), safe=np.zeros(n, np.int32),
                   safe_dodges=np.zeros(n, np.int32),
                   grid_candidates=np.zeros(n, np.int32), w_node=np.zeros((n, 3)),
                   dodge_window=f((n, 2), np.nan))

    def path(self, i: int) -> np.ndarray:
        return self.path_edges[self.path_offsets[i]:self.path_offsets[i + 1]]

    def reason_text(self, i: int) -> str:
        return REASONS[int(self.reason[i])]

    # ------------------------------------------------------------------ at a glance (issue 15)
    def __len__(self) -> int:
        return int(self.n)

    def __getitem__(self, i) -> "DodgeResult":  # noqa: F821
        """Row ``i`` as a :class:`~dodge.search.result.DodgeResult` (built from the arrays;
        see :meth:`row`)."""
        return self.row(i)

    def row(self, i: int, fps: float | None = None):
        """Row ``i`` as a DodgeResult, equal to ``Engine.result(self, i)``; ``fps`` (the
        graph's frames/s) is needed only when :attr:`fps` is unknown (a result read back)."""
        from .glance import batch_row
        return batch_row(self, i, fps)

    def to_pandas(self):
        """A ``pandas.DataFrame``, one row per query (columns: :func:`dodge.search.glance.
        batch_columns`: found, kind, V, Va, Vd, Vt, p, min_distance, t_align, t_dodge,
        dodge_start/end, source, reason, stage counts, path_edges)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("BatchResult.to_pandas needs pandas, which is not installed: "
                              "pip install pandas (or pip install 'dodge[notebooks]')") from None
        from .glance import batch_columns
        return pd.DataFrame(batch_columns(self))

    def __repr__(self) -> str:
        from .glance import batch_repr
        return batch_repr(self)

    def _repr_html_(self) -> str:
        from .glance import batch_html
        return batch_html(self)

    def summary(self) -> dict:
        n = max(self.n, 1)
        return dict(queries=self.n, found=int(self.found.sum()), dodges=int((self.kind == 1).sum()),
                    evasions=int((self.kind == 2).sum()), share_found=float(self.found.sum() / n),
                    grid=int((self.source == 0).sum()), full=int((self.source == 1).sum()),
                    reactive=int((self.source == 3).sum()))


def query_arrays(qs, qidx):
    """Per-path copies of the per-query anchors (lead, edge, frame, placement, target)
    of :class:`~dodge.search.prepare.Queries` ``qs``."""
    return (qs.lead[qidx], qs.edge[qidx].astype(np.int32), qs.f0[qidx], qs.cur_place[qidx],
            qs.t_align[qidx])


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
    out.t_align[rows] = qs.t_align
    out.w_node[rows] = qs.w_node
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
    att_off = qs.att_off.astype(np.int32)
    att32 = np.ascontiguousarray(qs.att, np.float32)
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
            sub_off, sel = seg_off, slice(None)
        else:
            lens = seg_off[idx + 1] - seg_off[idx]
            sub_off = np.concatenate([[0], np.cumsum(lens)]).astype(np.int32)
            sel = np.repeat(seg_off[idx] - sub_off[:-1], lens) + np.arange(sub_off[-1])
        d, t, _, _ = engine.backend.impl.pair_min_distance(
            att32, att_off, engine._spheres, engine._frame_off, sub_off, s_edge[sel],
            s_t0[sel], s_f0[sel], s_rate[sel], s_place[sel], q32[idx], stop_below=stop,
            caps=caps)
        return d.astype(np.float64), t

    bound = cfg.bound and cfg.wd > 0
    if bound:
        # safety of every survivor: only attack spheres that can come within the clearance
        md, tmin = distances(ii, np.full(ii.size, cfg.clearance))
    else:
        md, tmin = distances(ii)
    safe = md >= cfg.clearance
    if not do_prune:
        sd = ii[safe & is_dodge[ii]]
        if sd.size:
            overlap(sd)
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
    out.seg.setdefault("chosen", {})
    for row, k in zip(r, bk):
        s0, s1 = seg_off[k], seg_off[k + 1]
        rec = dict(
            path=path_edges[path_off[k]:path_off[k + 1]].copy(), edge=seg_edge[s0:s1].copy(),
            t0=seg_t0[s0:s1].copy(), f0=seg_f0[s0:s1].copy(), rate=seg_rate[s0:s1].copy(),
            place=seg_place[s0:s1].copy(), end_t=float(end_t[k]))
        if entry_seg is not None and entry_seg[k] >= 0:
            rec.update(entry_seg=int(entry_seg[k]), entry_t=float(entry_tau[k]),
                       blend_s=float(engine.blend_s))
        out.seg["chosen"][int(row)] = rec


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


_ROW_FIELDS = ("found", "reason", "kind", "p", "Va", "Vd", "Vt", "V", "min_distance", "t_min",
               "t_align", "t_dodge", "dodge_edge", "source", "w_node", "dodge_window")
_COUNT_FIELDS = ("candidates", "after_timing", "after_pruning", "evaluated", "safe",
                 "safe_dodges")


def merge_rows(out: BatchResult, rows, sub: BatchResult) -> None:
    """Fold ``sub`` (results of queries ``out[rows]`` by another search) into ``out``.

    Stage counts add up; a row takes ``sub``'s choice where ``sub`` found a
    safe path and ``out`` did not, or found one with a smaller V.
    """
    rows = np.asarray(rows, np.int64)
    for f in _COUNT_FIELDS:
        getattr(out, f)[rows] += getattr(sub, f)
    out.grid_candidates[rows] = sub.grid_candidates
    take = sub.found & (~out.found[rows] | (sub.V < out.V[rows]))
    lost = ~sub.found & ~out.found[rows]
    out.source[rows[~out.found[rows]]] = sub.source[~out.found[rows]]
    out.reason[rows[lost]] = np.maximum(out.reason[rows[lost]], sub.reason[lost])
    ch = out.seg.setdefault("chosen", {})
    sch = sub.seg.get("chosen", {})
    for j in np.nonzero(take)[0]:
        r = int(rows[j])
        for f in _ROW_FIELDS:
            getattr(out, f)[r] = getattr(sub, f)[j]
        ch[r] = sch[int(j)]


def finish(out: BatchResult) -> BatchResult:
    """Build the CSR of chosen paths from the per-row records."""
    ch = out.seg.get("chosen", {})
    paths = [ch[i]["path"] if i in ch else np.zeros(0, np.int32) for i in range(out.n)]
    out.path_offsets = np.concatenate([[0], np.cumsum([len(x) for x in paths])]).astype(np.int32)
    out.path_edges = (np.concatenate(paths) if paths else np.zeros(0)).astype(np.int32)
    return out
