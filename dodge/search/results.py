"""Search results as one struct of arrays: :class:`BatchResult` (issue 13).

One entry per query for every scalar, and the chosen paths and timelines as
CSR arrays over the rows (a row without a result has an empty range).  The
operations on results live here, with the results: :meth:`BatchResult.concat`
(blocks of one batch, Dask partitions), :func:`merge_rows` (fold a second
search of some rows into a first), :func:`pack` / :func:`unpack` (the flat
dict of arrays of the ``dodge-results/1`` file and of the Dask wire) and
:func:`results_equal`.  Nothing here imports above :mod:`dodge.search`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ALL_HIT", "ALL_PRUNED", "BatchResult", "FOUND", "KINDS", "NO_PATH", "NO_TIMING",
           "PACKED_KEYS", "REASONS", "SOURCES", "merge_rows", "pack", "results_equal", "unpack"]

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

#: the per-row fields a row's choice sets (copied together by :func:`merge_rows`)
_ROW_FIELDS = ("found", "reason", "kind", "p", "Va", "Vd", "Vt", "V", "min_distance", "t_min",
               "t_align", "t_dodge", "dodge_edge", "source", "w_node", "dodge_window")
_COUNT_FIELDS = ("candidates", "after_timing", "after_pruning", "evaluated", "safe",
                 "safe_dodges")
#: every per-row field of the scores and counts (the packed file's scalar fields)
RESULT_FIELDS = ("found", "reason", "kind", "p", "Va", "Vd", "Vt", "V", "min_distance", "t_min",
                 "t_align", "t_dodge", "dodge_edge", "source", "candidates", "after_timing",
                 "after_pruning", "evaluated", "safe", "grid_candidates", "w_node", "dodge_window",
                 "safe_dodges")
#: the timeline's per-segment arrays (``seg_`` + name) and their dtypes / trailing shapes
SEG_FIELDS = ("edge", "t0", "f0", "rate", "place")
_SEG_DTYPE = dict(edge=np.int32, t0=np.float64, f0=np.float64, rate=np.float64,
                  place=np.float64)
#: the timeline's per-row arrays (``seg_`` + name): end, and the reactive entry (-1 / NaN: none)
TIMELINE_ROW_FIELDS = ("end_t", "entry_seg", "entry_t", "blend_s")
ENTRY_FIELDS = ("entry_seg", "entry_t", "blend_s")
_ROW_FILL = dict(end_t=(np.float64, np.nan), entry_seg=(np.int64, -1),
                 entry_t=(np.float64, np.nan), blend_s=(np.float64, np.nan))
PACKED_KEYS = frozenset(RESULT_FIELDS + ("path_offsets", "path_edges", "seg_rows", "seg_offsets")
                        + tuple("seg_" + k for k in SEG_FIELDS)
                        + tuple("seg_" + k for k in TIMELINE_ROW_FIELDS))


# --------------------------------------------------------------------------- CSR helpers
def _gather(off, idx):
    """``(offsets, positions)`` of the ranges ``idx`` of CSR ``off``, in the order of ``idx``."""
    off = np.asarray(off, np.int64)
    idx = np.asarray(idx, np.int64)
    lens = off[idx + 1] - off[idx]
    new = np.zeros(idx.size + 1, np.int64)
    np.cumsum(lens, out=new[1:])
    pos = np.repeat(off[idx] - new[:-1], lens) + np.arange(new[-1], dtype=np.int64)
    return new, pos


def _replace(off, vals, rows, soff, svals, sidx):
    """CSR ``off``/``vals`` with the ranges of ``rows`` replaced by the ranges ``sidx`` of
    ``soff``/``svals`` (``rows`` unique); returns ``(offsets int64, values)``."""
    off = np.asarray(off, np.int64)
    soff = np.asarray(soff, np.int64)
    rows = np.asarray(rows, np.int64)
    sidx = np.asarray(sidx, np.int64)
    base = off[-1]
    start, end = off[:-1].copy(), off[1:].copy()
    start[rows] = soff[sidx] + base
    end[rows] = soff[sidx + 1] + base
    lens = end - start
    new = np.zeros(off.size, np.int64)
    np.cumsum(lens, out=new[1:])
    pos = np.repeat(start - new[:-1], lens) + np.arange(new[-1], dtype=np.int64)
    out = []
    for v, sv in zip(vals, svals):
        # np.take: far faster than [pos] on (S, 4) rows
        if rows.size == off.size - 1:         # every row replaced: no need for the old values
            out.append(np.take(np.asarray(sv, v.dtype), pos - base, axis=0))
        else:
            out.append(np.take(np.concatenate([v, np.asarray(sv, v.dtype)]), pos, axis=0))
    return new, out


def _empty_seg(k, S=0):
    return np.zeros((S, 4) if k == "place" else S, _SEG_DTYPE[k])


# --------------------------------------------------------------------------- the results
@dataclass(repr=False)
class BatchResult:
    """Results of ``n`` queries, struct-of-arrays.

    Scores and counts (all ``(n,)`` unless noted)
    ---------------------------------------------
    found : bool; reason : int8 code (``REASONS``); kind : int8 (0 none, 1 dodge, 2 evade)
    p, Va, Vd, Vt, V, min_distance (m), t_min (s), t_align (s), t_dodge (s) : float64
    dodge_edge : int32 (-1 none); source : int8 index into ``SOURCES``
    dodge_window : (n, 2) float64 -- query seconds of the retimed dodge range (start, end)
    w_node : (n, 3) float64 -- the next node's ground frame in the world (x, z, yaw)
    candidates, after_timing, after_pruning, evaluated, safe : int32 counts per stage
    safe_dodges : int32 -- safe candidates that are dodges (Va < 1), whatever was chosen
    grid_candidates : int32 (the grid's count when the full enumeration followed)

    Chosen paths, CSR over the rows (empty range: no result)
    --------------------------------------------------------
    path_offsets : (n+1,) int32; path_edges : (P,) int32 -- the edges after the current one

    Chosen timelines (for synthesis), CSR over the rows (empty range: no result)
    ---------------------------------------------------------------------------
    seg_offsets : (n+1,) int64 -- row ``i``'s segments are ``seg_offsets[i]:seg_offsets[i+1]``
    seg_edge : (S,) int32 -- the edge a segment plays
    seg_t0 : (S,) float64 -- query seconds at which the segment starts
    seg_f0 : (S,) float64 -- the edge's frame (frames from the edge's start) at ``seg_t0``
    seg_rate : (S,) float64 -- playback rate, edge frames per query second
    seg_place : (S, 4) float64 -- the edge's frame in the next node's ground frame
        (cos, sin, tx, tz: edge-local → node frame; ``w_node`` takes it to the world)
    seg_end_t : (n,) float64 -- query seconds at which the timeline ends (NaN: no result)
    seg_entry_seg : (n,) int64 -- reactive entries: index in the row's timeline of the first
        run-up segment (-1: not a reactive entry)
    seg_entry_t : (n,) float64 -- query seconds of the entry blend's start (NaN: none)
    seg_blend_s : (n,) float64 -- the entry blend's length, s (NaN: none)

    ``fps``: frames/s of the graph that made it (``result[i]`` needs it for the
    scaled edges); set by :meth:`Engine.dodge_batch`, kept by :meth:`concat`
    when every part has the same, NaN when read from a file.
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
    w_node: np.ndarray = None
    dodge_window: np.ndarray = None
    path_offsets: np.ndarray = None
    path_edges: np.ndarray = None
    seg_offsets: np.ndarray = None
    seg_edge: np.ndarray = None
    seg_t0: np.ndarray = None
    seg_f0: np.ndarray = None
    seg_rate: np.ndarray = None
    seg_place: np.ndarray = None
    seg_end_t: np.ndarray = None
    seg_entry_seg: np.ndarray = None
    seg_entry_t: np.ndarray = None
    seg_blend_s: np.ndarray = None
    fps: float = float("nan")

    def __post_init__(self):
        n = int(self.n)
        if self.path_offsets is None:
            self.path_offsets = np.zeros(n + 1, np.int32)
            self.path_edges = np.zeros(0, np.int32)
        if self.seg_offsets is None:
            self.seg_offsets = np.zeros(n + 1, np.int64)
            for k in SEG_FIELDS:
                setattr(self, "seg_" + k, _empty_seg(k))
        for k, (dt, fill) in _ROW_FILL.items():
            if getattr(self, "seg_" + k) is None:
                setattr(self, "seg_" + k, np.full(n, fill, dt))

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

    # ------------------------------------------------------------------ rows
    def path(self, i: int) -> np.ndarray:
        """The chosen path of row ``i`` (edges after the current one; empty: no result)."""
        return self.path_edges[self.path_offsets[i]:self.path_offsets[i + 1]]

    def timeline(self, i: int) -> dict:
        """Row ``i``'s chosen timeline as a dict of copies: ``edge, t0, f0, rate, place``
        (its segments), ``end_t`` and, for a reactive entry, ``entry_seg, entry_t,
        blend_s`` (the ``segments`` of a :class:`DodgeResult`, without ``w_node``)."""
        s0, s1 = int(self.seg_offsets[i]), int(self.seg_offsets[i + 1])
        d = {k: getattr(self, "seg_" + k)[s0:s1].copy() for k in SEG_FIELDS}
        d["end_t"] = float(self.seg_end_t[i])
        if self.seg_entry_seg[i] >= 0:
            d.update(entry_seg=int(self.seg_entry_seg[i]), entry_t=float(self.seg_entry_t[i]),
                     blend_s=float(self.seg_blend_s[i]))
        return d

    def reason_text(self, i: int) -> str:
        return REASONS[int(self.reason[i])]

    def set_chosen(self, rows, k, path_off, path_edges, seg_off, segs, end_t, entry_seg=None,
                   entry_t=None, blend_s=float("nan")) -> None:
        """Rows ``rows`` take the timelines ``k`` of a candidate CSR (paths ``path_off``/
        ``path_edges``, segments ``seg_off`` and ``segs``, a dict ``edge, t0, f0, rate,
        place`` of per-segment arrays, ``end_t`` per candidate); ``entry_seg`` /
        ``entry_t`` per candidate for reactive ones (-1: none), their blend ``blend_s`` s."""
        rows = np.asarray(rows, np.int64)
        k = np.asarray(k, np.int64)
        po, (pe,) = _replace(self.path_offsets, [self.path_edges], rows, path_off,
                             [path_edges], k)
        self.path_offsets, self.path_edges = po.astype(np.int32), pe
        names = ["seg_" + f for f in SEG_FIELDS]
        so, vals = _replace(self.seg_offsets, [getattr(self, f) for f in names], rows, seg_off,
                            [segs[f] for f in SEG_FIELDS], k)
        self.seg_offsets = so
        for f, v in zip(names, vals):
            setattr(self, f, v)
        self.seg_end_t[rows] = end_t[k]
        if entry_seg is None:
            self.seg_entry_seg[rows] = -1
            self.seg_entry_t[rows] = np.nan
            self.seg_blend_s[rows] = np.nan
        else:
            es = np.asarray(entry_seg)[k]
            has = es >= 0
            self.seg_entry_seg[rows] = np.where(has, es, -1)
            self.seg_entry_t[rows] = np.where(has, np.asarray(entry_t, np.float64)[k], np.nan)
            self.seg_blend_s[rows] = np.where(has, float(blend_s), np.nan)

    def take_rows(self, rows, sub: "BatchResult", j) -> None:
        """Rows ``rows`` take the choices (scores, path, timeline) of rows ``j`` of ``sub``;
        the stage counts stay."""
        rows = np.asarray(rows, np.int64)
        j = np.asarray(j, np.int64)
        for f in _ROW_FIELDS:
            getattr(self, f)[rows] = getattr(sub, f)[j]
        segs = {f: getattr(sub, "seg_" + f) for f in SEG_FIELDS}
        self.set_chosen(rows, j, sub.path_offsets, sub.path_edges, sub.seg_offsets, segs,
                        sub.seg_end_t, sub.seg_entry_seg, sub.seg_entry_t, 0.0)
        self.seg_blend_s[rows] = sub.seg_blend_s[j]

    # ------------------------------------------------------------------ blocks
    @classmethod
    def concat(cls, parts) -> "BatchResult":
        """The results of consecutive query ranges (blocks, Dask partitions) as one, in
        order; rows renumbered.  Parts may be :class:`BatchResult` s or :func:`pack` dicts."""
        ps = [unpack(p) if isinstance(p, dict) else p for p in parts]
        if not ps:
            raise ValueError("BatchResult.concat: no results")
        if len(ps) == 1:
            p = ps[0]
            return cls(p.n, **{k: np.array(getattr(p, k)) for k in _ARRAYS}, fps=p.fps)
        d = {k: np.concatenate([getattr(p, k) for p in ps]) for k in RESULT_FIELDS}
        for k in TIMELINE_ROW_FIELDS:
            d["seg_" + k] = np.concatenate([getattr(p, "seg_" + k) for p in ps])
        for off, vals in (("path_offsets", ("path_edges",)),
                          ("seg_offsets", tuple("seg_" + k for k in SEG_FIELDS))):
            base = np.cumsum([0] + [int(getattr(p, off)[-1]) for p in ps])
            d[off] = np.concatenate([[0]] + [np.asarray(getattr(p, off)[1:], np.int64) + base[i]
                                             for i, p in enumerate(ps)]
                                    ).astype(getattr(ps[0], off).dtype)
            for v in vals:
                d[v] = np.concatenate([getattr(p, v) for p in ps])
        fps = {float(p.fps) for p in ps}
        return cls(sum(p.n for p in ps), **d,
                   fps=fps.pop() if len(fps) == 1 else float("nan"))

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


_ARRAYS = (RESULT_FIELDS + ("path_offsets", "path_edges", "seg_offsets")
           + tuple("seg_" + k for k in SEG_FIELDS + TIMELINE_ROW_FIELDS))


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
    j = np.nonzero(take)[0]
    if j.size:
        out.take_rows(rows[j], sub, j)


# --------------------------------------------------------------------------- flat arrays
def pack(r: BatchResult) -> dict:
    """A :class:`BatchResult` as a flat dict of arrays (the ``dodge-results/1`` layout).

    The per-row fields ``(n,)`` (``w_node (n, 3)``, ``dodge_window (n, 2)``), the
    chosen paths CSR (``path_offsets (n+1,) int32``, ``path_edges``), and the
    chosen timelines CSR over the rows with a result only: ``seg_rows (m,) int32``
    (the found rows, ascending), ``seg_offsets (m+1,) int64``, the segments
    ``seg_edge, seg_t0, seg_f0, seg_rate, seg_place`` (as in :class:`BatchResult`)
    and ``seg_end_t, seg_entry_seg, seg_entry_t, seg_blend_s (m,)``.
    """
    d = {k: np.asarray(getattr(r, k)) for k in RESULT_FIELDS}
    d["path_offsets"] = np.asarray(r.path_offsets, np.int32)
    d["path_edges"] = np.asarray(r.path_edges, np.int32)
    rows = np.nonzero(np.asarray(r.found))[0]
    off, pos = _gather(r.seg_offsets, rows)
    d["seg_rows"] = rows.astype(np.int32)
    d["seg_offsets"] = off
    for k in SEG_FIELDS:
        v = getattr(r, "seg_" + k)
        d["seg_" + k] = v if pos.size == v.shape[0] else v[pos]
    for k in TIMELINE_ROW_FIELDS:
        d["seg_" + k] = np.asarray(getattr(r, "seg_" + k))[rows]
    return d


def unpack(d) -> BatchResult:
    """The inverse of :func:`pack` (also reads files without the entry fields)."""
    n = int(np.asarray(d["found"]).shape[0])
    kw = {k: np.array(d[k]) for k in RESULT_FIELDS}
    kw["path_offsets"] = np.array(d["path_offsets"], np.int32)
    kw["path_edges"] = np.array(d["path_edges"], np.int32)
    rows = np.asarray(d["seg_rows"], np.int64)
    so = np.asarray(d["seg_offsets"], np.int64)
    order = np.argsort(rows, kind="stable")
    if np.any(order != np.arange(rows.size)):
        so, pos = _gather(so, order)
        rows = rows[order]
    else:
        pos = None
    lens = np.zeros(n, np.int64)
    lens[rows] = so[1:] - so[:-1]
    off = np.zeros(n + 1, np.int64)
    np.cumsum(lens, out=off[1:])
    kw["seg_offsets"] = off
    for k in SEG_FIELDS:
        v = np.array(d["seg_" + k], _SEG_DTYPE[k])
        if k == "place":
            v = v.reshape(-1, 4)
        kw["seg_" + k] = v if pos is None else v[pos]
    src = rows if pos is None else np.asarray(d["seg_rows"], np.int64)
    for k, (dt, fill) in _ROW_FILL.items():
        a = np.full(n, fill, dt)
        if "seg_" + k in d:
            a[src] = np.asarray(d["seg_" + k], dt)
        kw["seg_" + k] = a
    return BatchResult(n, **kw)


def results_equal(a: BatchResult, b: BatchResult) -> bool:
    """Whether two results hold exactly the same arrays (NaN equal to NaN, dtypes equal)."""
    pa, pb = pack(a), pack(b)
    return all(pa[k].dtype == pb[k].dtype and np.array_equal(
        pa[k], pb[k], equal_nan=pa[k].dtype.kind == "f") for k in PACKED_KEYS)
