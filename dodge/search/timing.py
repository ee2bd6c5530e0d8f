"""Retiming (speed ratio p) and timelines of candidate paths (DESIGN.md §4 "Speed ratio p").

A candidate's timeline starts with the rest of the current edge (played
as is) and continues with its edges.  Its dodge must meet the attack at the
*alignment moment*: by default the dodge's end meets the attack's arrival
(``align="arrival"``); with ``align="start"`` (the paper) the dodge's start
meets the attack's first sphere time.  If the dodge would come late, the
prefix edges that may be sped up are all scaled by one ratio ``p > 1``; if
early, those that may be slowed down by ``p < 1``.  A candidate needing p
outside ``[p_min, p_max]`` or with no such edge is dropped.

Everything here is numba over all candidates of a query (or batch) at once.
"""
from __future__ import annotations

import numba as nb
from typing import NamedTuple

import numpy as np

from ..graph.speed import SLOWDOWN_OK, SPEEDUP_OK

# reason codes of a dropped candidate
OK, NO_SCALABLE_EDGE, P_OUT_OF_RANGE, TOO_LATE = 0, 1, 2, 3


@nb.njit(cache=True, inline="always")
def solve_one(lead, lead_up, lead_down, t_pre, s_up, s_down, dodge_off, target, p_min, p_max,
              tol):
    """:func:`solve_p` for one candidate: ``(p, code)``."""
    if np.isnan(dodge_off):
        return 1.0, OK
    t_nat = lead + t_pre + dodge_off
    if abs(t_nat - target) <= tol:
        return 1.0, OK
    late = t_nat > target
    S = (s_up + lead_up) if late else (s_down + lead_down)
    if S <= 0.0:
        return 1.0, NO_SCALABLE_EDGE
    R = target - (t_nat - S)   # time left for the scalable part
    if R <= 0.0:
        return np.inf, TOO_LATE
    pk = S / R
    if pk < p_min or pk > p_max:
        return pk, P_OUT_OF_RANGE
    return pk, OK


@nb.njit(cache=True, nogil=True)
def solve_p(lead, lead_up, lead_down, t_pre, s_up, s_down, dodge_off, target, p_min, p_max,
            tol):
    """Speed ratio of each candidate: ``(p (n,), code (n,) int8)``.

    ``lead`` (s) until the next node, of which ``lead_up``/``lead_down`` may
    be sped up / slowed down (the rest of the current edge, by its flags),
    each ``(n,)`` per path (paths of several queries may be mixed),
    ``t_pre``/``s_up``/``s_down`` per path,
    ``dodge_off`` (s): the alignment point's offset inside the dodge edge,
    ``target`` (s, query time) per path.  ``tol`` (s): natural timing within
    it needs no retiming (p = 1).  Plain paths (dodge_off NaN) get p = 1.
    """
    n = t_pre.shape[0]
    p = np.ones(n)
    code = np.zeros(n, np.int8)
    for k in range(n):
        p[k], code[k] = solve_one(lead[k], lead_up[k], lead_down[k], t_pre[k], s_up[k],
                                  s_down[k], dodge_off[k], target[k], p_min, p_max, tol)
    return p, code


@nb.njit(cache=True, nogil=True)
def _place(c, s, tx, tz, e0, e1, e2):
    """Compose placement (c, s, tx, tz) with an end transform (dx, dz, dyaw)."""
    x = c * e0 + s * e1 + tx
    z = -s * e0 + c * e1 + tz
    cy = np.cos(e2)
    sy = np.sin(e2)
    return c * cy - s * sy, s * cy + c * sy, x, z



class Timelines(NamedTuple):
    """Candidates' retimed timelines, CSR over candidates (``n``) and segments (``NS``).

    seg_off : (n+1,) int32 -- candidate ``k`` owns segments ``[seg_off[k], seg_off[k+1])``
    seg_edge : (NS,) int32 -- the edge each segment plays
    seg_t0 : (NS,) float64 s -- query time at which it starts
    seg_f0 : (NS,) float64 frames -- the edge's (fractional) frame at ``seg_t0``
    seg_rate : (NS,) float64 frames/s of query time (``fps * p`` where retimed)
    seg_place : (NS, 4) float64 -- edge-local frame → node frame (cos, sin, tx, tz)
    dwin : (n, 2) float64 s -- the retimed dodge range in query time (NaN: plain)
    dplace : (n, 4) float64 -- the dodge edge's frame in the node frame
    end_t : (n,) float64 s -- the timeline's end
    """

    seg_off: np.ndarray
    seg_edge: np.ndarray
    seg_t0: np.ndarray
    seg_f0: np.ndarray
    seg_rate: np.ndarray
    seg_place: np.ndarray
    dwin: np.ndarray
    dplace: np.ndarray
    end_t: np.ndarray


@nb.njit(cache=True, nogil=True)
def build_timelines(path_offsets, path_edges, p, edge_dur, edge_flags, edge_end, fps,
                    cur_edge, cur_f0, lead, cur_place, dodge_t, dodge_of_path):
    # the rest of the current edge is retimed like the prefix edges (by its flags)
    """Segments of every candidate's retimed timeline.

    Returns ``seg_offsets (n+1,) int32``, ``seg_edge``, ``seg_t0`` (s),
    ``seg_f0`` (frames), ``seg_rate`` (frames/s), ``seg_place (NS, 4)``
    (edge-local → node frame as (c, s, tx, tz), float64), ``dodge_win (n, 2)``
    (query seconds of the retimed dodge range, NaN for plain paths),
    ``dodge_place (n, 4)`` (dodge edge frame → node frame), ``end_t (n,)``.

    Per path (so paths of several queries can be mixed): ``cur_edge (n,)``,
    ``cur_f0 (n,)`` frames, ``lead (n,)`` seconds and ``cur_place (n, 4)`` =
    (c, s, tx, tz) of the current edge's frame in the node frame (the node
    frame is the identity placement).
    """
    n = path_offsets.shape[0] - 1
    seg_offsets = np.empty(n + 1, np.int32)
    seg_offsets[0] = 0
    for k in range(n):
        seg_offsets[k + 1] = seg_offsets[k] + 1 + (path_offsets[k + 1] - path_offsets[k])
    NS = seg_offsets[n]
    seg_edge = np.empty(NS, np.int32)
    seg_t0 = np.empty(NS)
    seg_f0 = np.empty(NS)
    seg_rate = np.empty(NS)
    seg_place = np.empty((NS, 4))
    dodge_win = np.full((n, 2), np.nan)
    dodge_place = np.zeros((n, 4))
    end_t = np.empty(n)
    for k in range(n):
        s0 = seg_offsets[k]
        seg_edge[s0] = cur_edge[k]
        seg_t0[s0] = 0.0
        seg_f0[s0] = cur_f0[k]
        pk = p[k]
        fl0 = edge_flags[cur_edge[k]]
        r0 = fps
        if (pk > 1.0 and (fl0 & SPEEDUP_OK)) or (pk < 1.0 and (fl0 & SLOWDOWN_OK)):
            r0 = fps * pk
        seg_rate[s0] = r0
        for q in range(4):
            seg_place[s0, q] = cur_place[k, q]
        t = lead[k] * fps / r0
        c, s, tx, tz = 1.0, 0.0, 0.0, 0.0
        for i in range(path_offsets[k], path_offsets[k + 1]):
            e = path_edges[i]
            j = s0 + 1 + (i - path_offsets[k])
            seg_edge[j] = e
            seg_t0[j] = t
            seg_f0[j] = 0.0
            fl = edge_flags[e]
            scaled = False
            if i < path_offsets[k + 1] - 1 or dodge_of_path[k] < 0:
                if pk > 1.0 and (fl & SPEEDUP_OK):
                    scaled = True
                elif pk < 1.0 and (fl & SLOWDOWN_OK):
                    scaled = True
            if i == path_offsets[k + 1] - 1 and dodge_of_path[k] >= 0:
                scaled = False  # the dodge itself plays at its own speed
            rate = fps * pk if scaled else fps
            seg_rate[j] = rate
            seg_place[j, 0] = c
            seg_place[j, 1] = s
            seg_place[j, 2] = tx
            seg_place[j, 3] = tz
            if e == dodge_of_path[k] and i == path_offsets[k + 1] - 1:
                dodge_win[k, 0] = t + dodge_t[e, 0]
                dodge_win[k, 1] = t + dodge_t[e, 1]
                dodge_place[k, 0] = c
                dodge_place[k, 1] = s
                dodge_place[k, 2] = tx
                dodge_place[k, 3] = tz
            t += edge_dur[e] * fps / rate
            c, s, tx, tz = _place(c, s, tx, tz, edge_end[e, 0], edge_end[e, 1], edge_end[e, 2])
        end_t[k] = t
    return (seg_offsets, seg_edge, seg_t0, seg_f0, seg_rate, seg_place, dodge_win,
            dodge_place, end_t)
