"""Results that read at a glance: rows, tables and reprs of search results (issue 15).

A :class:`~dodge.search.batch.BatchResult` is struct-of-arrays (one entry
per query); users in a notebook want a row as a
:class:`~dodge.search.result.DodgeResult`, a ``pandas.DataFrame`` of the
scalars, and a short repr that never dumps whole arrays.  The helpers live
here so ``batch.py`` only gains thin methods; everything is computed from
the result's own arrays (no engine needed), except the edge ids a row
scales, which need the graph's frame rate (``BatchResult.fps``).
"""
from __future__ import annotations

import html

import numpy as np

__all__ = ["batch_columns", "batch_html", "batch_repr", "batch_row", "result_html"]


def batch_row(out, i: int, fps: float | None = None):
    """Row ``i`` of ``out`` as a :class:`DodgeResult` (what :meth:`Engine.result` gives).

    ``fps`` (frames/s, the graph's) decides which edges count as scaled
    (their playback rate differs from it); default ``out.fps``, set by
    :meth:`Engine.dodge_batch`.  A result read back from a file does not
    carry it: pass ``fps=graph.fps``.
    """
    from .results import KINDS, SOURCES
    from .result import DodgeResult
    n = out.n
    if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)):
        raise TypeError(f"BatchResult indices must be integers, not {type(i).__name__}")
    i = int(i)
    if i < -n or i >= n:
        raise IndexError(f"BatchResult index {i} out of range for {n} queries")
    i %= max(n, 1)
    counts = dict(candidates=int(out.candidates[i]), after_timing=int(out.after_timing[i]),
                  after_pruning=int(out.after_pruning[i]), evaluated=int(out.evaluated[i]),
                  safe=int(out.safe[i]), safe_dodges=int(out.safe_dodges[i]))
    if out.grid_candidates[i]:
        counts["grid_candidates"] = int(out.grid_candidates[i])
    src = SOURCES[int(out.source[i])]
    if not out.found[i]:
        return DodgeResult(False, reason=out.reason_text(i), source=src, counts=counts,
                           t_align=float(out.t_align[i]))
    fps = getattr(out, "fps", float("nan")) if fps is None else float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError("BatchResult: the graph's frame rate is unknown (a result merged or "
                         "read from a file): use result.row(i, fps=graph.fps) or "
                         "engine.result(result, i)")
    seg = out.timeline(i)
    seg["w_node"] = out.w_node[i].copy()
    sc = np.abs(seg["rate"] - fps) > 1e-9
    scaled = np.unique(seg["edge"][sc]).astype(np.int32)
    return DodgeResult(
        True, kind=KINDS[int(out.kind[i])], path=out.path(i).copy(),
        dodge_edge=int(out.dodge_edge[i]), p=float(out.p[i]), scaled_edges=scaled,
        Va=float(out.Va[i]), Vd=float(out.Vd[i]),
        Vt=float(out.Vt[i]), V=float(out.V[i]), min_distance=float(out.min_distance[i]),
        t_min=float(out.t_min[i]), t_align=float(out.t_align[i]),
        t_dodge=float(out.t_dodge[i]), counts=counts, source=src, segments=seg,
        dodge_window=(float(out.dodge_window[i, 0]), float(out.dodge_window[i, 1])))


#: the scalars that mean something only for a found row (NaN elsewhere in the table)
_FOUND_ONLY = ("p", "V", "Va", "Vd", "Vt", "min_distance", "t_min", "t_dodge")


def batch_columns(out) -> dict:
    """One column per field of ``out`` (name → (n,) array), texts for the codes.

    ``found`` bool; ``kind`` ``"dodge"``/``"evade"``/``"none"``; ``V, Va, Vd,
    Vt, p``; ``min_distance`` (m); ``t_min, t_align, t_dodge`` (query s);
    ``dodge_start, dodge_end`` (query s, the retimed dodge range);
    ``dodge_edge`` (-1 none); ``source`` (``"grid"`` …); ``reason`` (text,
    "" when found); the stage counts; ``path_edges`` (edges of the chosen
    path).  Scores of rows without a result are NaN.
    """
    from .batch import KINDS, REASONS, SOURCES
    f = np.asarray(out.found, bool)
    cols = dict(found=f.copy(), kind=np.array([KINDS[k] or "none" for k in out.kind], object))
    for k in ("V", "Va", "Vd", "Vt", "p", "min_distance", "t_min", "t_align", "t_dodge"):
        v = np.asarray(getattr(out, k), np.float64)
        cols[k] = np.where(f, v, np.nan) if k in _FOUND_ONLY else v.copy()
    win = np.asarray(out.dodge_window, np.float64).reshape(out.n, 2)
    cols["dodge_start"] = np.where(f, win[:, 0], np.nan)
    cols["dodge_end"] = np.where(f, win[:, 1], np.nan)
    cols["dodge_edge"] = np.asarray(out.dodge_edge).copy()
    cols["source"] = np.array([SOURCES[s] for s in out.source], object)
    cols["reason"] = np.array([REASONS[int(c)] for c in out.reason], object)
    for k in ("candidates", "grid_candidates", "after_timing", "after_pruning", "evaluated",
              "safe"):
        cols[k] = np.asarray(getattr(out, k)).copy()
    po = out.path_offsets
    cols["path_edges"] = np.array([np.asarray(out.path_edges[po[i]:po[i + 1]]).tolist()
                                   if po is not None else [] for i in range(out.n)], object) \
        if out.n else np.zeros(0, object)
    return cols


def _shares(out) -> list:
    """``[(label, count, share)]`` of found / dodged / evaded / not found."""
    n = out.n
    found = int(np.count_nonzero(out.found))
    dodged = int(np.count_nonzero(out.kind == 1))
    evaded = int(np.count_nonzero(out.kind == 2))
    d = max(n, 1)
    return [("found", found, found / d), ("dodged", dodged, dodged / d),
            ("evaded", evaded, evaded / d), ("not found", n - found, (n - found) / d)]


def _sources(out) -> list:
    from .batch import SOURCES
    c = np.bincount(np.asarray(out.source, np.int64), minlength=len(SOURCES))
    return [(SOURCES[k], int(c[k])) for k in range(len(SOURCES)) if c[k]]


def batch_repr(out) -> str:
    """One line: counts and shares, the sources; never an array."""
    if out.n == 0:
        return "BatchResult(0 queries)"
    sh = _shares(out)
    parts = [f"{c} {lab} ({s:.0%})" for lab, c, s in sh]
    src = ", ".join(f"{k} {c}" for k, c in _sources(out))
    md = np.asarray(out.min_distance)[np.asarray(out.found, bool)]
    clear = f"; median clearance {np.median(md) * 100:.1f} cm" if md.size else ""
    return f"BatchResult({out.n} queries: {', '.join(parts)}{clear}; source: {src})"


def _table(rows, head=None) -> str:
    e = html.escape
    h = ("<tr>" + "".join(f"<th>{e(str(c))}</th>" for c in head) + "</tr>") if head else ""
    body = "".join("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table>{h}{body}</table>"


def batch_html(out) -> str:
    """A small HTML table: counts and shares, sources, clearance and p of the found rows."""
    rows = [("queries", out.n, "")] + [(lab, c, f"{s:.1%}") for lab, c, s in _shares(out)]
    rows += [(f"source: {k}", c, f"{c / max(out.n, 1):.1%}") for k, c in _sources(out)]
    f = np.asarray(out.found, bool)
    if f.any():
        md = np.asarray(out.min_distance)[f] * 100
        p = np.asarray(out.p)[f]
        rows.append(("clearance (cm), median [min, max]", f"{np.median(md):.1f}",
                     f"[{md.min():.1f}, {md.max():.1f}]"))
        rows.append(("p, median [min, max]", f"{np.median(p):.3f}",
                     f"[{p.min():.3f}, {p.max():.3f}]"))
    return "<b>BatchResult</b>" + _table(rows, ("", "count", "share"))


def result_html(r) -> str:
    """A small HTML table of one :class:`DodgeResult`."""
    if not r.found:
        rows = [("found", "no"), ("reason", r.reason), ("source", r.source),
                ("t_align (s)", f"{r.t_align:.3f}")]
    else:
        w0, w1 = r.dodge_window
        rows = [("kind", r.kind), ("p", f"{r.p:.3f}"),
                ("clearance (m)", f"{r.min_distance:.3f}"),
                ("V (Va, Vd, Vt)", f"{r.V:.4f} ({r.Va:.3f}, {r.Vd:.3f}, {r.Vt:.3f})"),
                ("attack aligns at (s)", f"{r.t_align:.3f}"),
                ("dodge window (s)", "none" if not np.isfinite(w0) else f"{w0:.3f} – {w1:.3f}"),
                ("path", " ".join(map(str, np.asarray(r.path).tolist()))),
                ("source", r.source)]
        if np.isfinite(r.entry_t):
            rows.insert(5, ("reactive entry at (s)", f"{r.entry_t:.3f}"))
    return "<b>DodgeResult</b>" + _table(rows)
