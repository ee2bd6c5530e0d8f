"""Path enumeration by depth-first search in numba (DESIGN.md §4 "Grid", paper §5.1).

From a node, every path of edges that starts within the horizon is
enumerated.  A *dodge path* is a prefix of non-dodge edges followed by one
dodge edge (the search stops at the first dodge: what follows is the
default policy); a *plain path* has no dodge and runs until it covers the
horizon (or reaches a dead end).  For each path the DFS also returns what
retiming and placement need, so queries do arithmetic only:

``t_pre``   seconds at normal speed before the last (dodge) edge starts
``s_up``    seconds of those prefix edges that may be sped up
``s_down``  seconds of those prefix edges that may be slowed down
``prefix``  (x, z, yaw) of the last edge's local frame in the node's frame

Arrays are returned in a :class:`PathTable` (CSR over edges).

Many routes through a motion graph reach the same node at the same time
with the same placement; their continuations are equivalent for the search.
The DFS therefore keeps a hash set of visited *prefix states* — (node,
time, retimable time, placement) quantised to one frame, ``quant_m`` metres
and ``quant_yaw`` radians — and expands each state once.  This turns an
exponential enumeration into one bounded by the number of distinct states,
and removes duplicate candidates (``dedupe=False`` gives every route).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numba as nb
import numpy as np

from ..graph.speed import SLOWDOWN_OK, SPEEDUP_OK


@dataclass
class PathTable:
    """Enumerated paths (P of them), CSR over edges.

    Attributes
    ----------
    offsets : (P+1,) int32, edges : (sum,) int32 -- the edge ids of each path
    start_node : (P,) int32
    dodge_edge : (P,) int32 -- the last edge if it holds a dodge, else -1
    t_pre, s_up, s_down : (P,) float64 seconds (module docstring)
    prefix : (P, 3) float64 (x, z, yaw) of the last edge's frame in the start node's frame
    total : (P,) float64 seconds of the whole path at normal speed
    truncated : bool -- True if ``max_paths`` stopped the enumeration early
    """

    offsets: np.ndarray
    edges: np.ndarray
    start_node: np.ndarray
    dodge_edge: np.ndarray
    t_pre: np.ndarray
    s_up: np.ndarray
    s_down: np.ndarray
    prefix: np.ndarray
    total: np.ndarray
    truncated: bool = False

    @property
    def n_paths(self) -> int:
        return int(self.dodge_edge.shape[0])

    def path(self, k: int) -> np.ndarray:
        return self.edges[self.offsets[k]:self.offsets[k + 1]]

    @cached_property
    def lengths(self) -> np.ndarray:
        """``(P,)`` int64 edges per path (computed once: grids take from one big table)."""
        return np.diff(self.offsets).astype(np.int64)

    def take(self, idx) -> "PathTable":
        idx = np.asarray(idx, np.int64)
        lens = self.lengths[idx]
        offs = np.zeros(len(idx) + 1, np.int64)
        np.cumsum(lens, out=offs[1:])
        src = np.repeat(self.offsets[idx].astype(np.int64) - offs[:-1], lens) + np.arange(offs[-1])
        return PathTable(offs.astype(np.int32), self.edges[src].astype(np.int32),
                         self.start_node[idx], self.dodge_edge[idx], self.t_pre[idx],
                         self.s_up[idx], self.s_down[idx], self.prefix[idx], self.total[idx],
                         self.truncated)

    @staticmethod
    def concat(tables) -> "PathTable":
        tables = list(tables)
        if not tables:
            return PathTable(np.zeros(1, np.int32), np.zeros(0, np.int32), *(
                np.zeros(0, dt) for dt in (np.int32, np.int32)), *(np.zeros(0) for _ in range(3)),
                np.zeros((0, 3)), np.zeros(0))
        lens = np.concatenate([np.diff(t.offsets) for t in tables])
        return PathTable(np.concatenate([[0], np.cumsum(lens)]).astype(np.int32),
                         np.concatenate([t.edges for t in tables]).astype(np.int32),
                         *(np.concatenate([getattr(t, f) for t in tables]) for f in
                           ("start_node", "dodge_edge", "t_pre", "s_up", "s_down", "prefix",
                            "total")),
                         truncated=any(t.truncated for t in tables))


@nb.njit(cache=True, nogil=True)
def _compose(ax, az, ayaw, bx, bz, byaw):
    c = np.cos(ayaw)
    s = np.sin(ayaw)
    x = c * bx + s * bz + ax
    z = -s * bx + c * bz + az
    y = ayaw + byaw
    y = (y + np.pi) % (2 * np.pi) - np.pi
    return x, z, y


@nb.njit(cache=True, nogil=True)
def _key(a, t, up, dn, x, z, yaw, fps, qm, qyaw):
    """64-bit mixed key of a quantised prefix state."""
    vals = np.empty(7, np.int64)
    vals[0] = a
    vals[1] = int(np.floor(t * fps + 0.5))
    vals[2] = int(np.floor(up * fps + 0.5))
    vals[3] = int(np.floor(dn * fps + 0.5))
    vals[4] = int(np.floor(x / qm + 0.5))
    vals[5] = int(np.floor(z / qm + 0.5))
    vals[6] = int(np.floor(yaw / qyaw + 0.5))
    h = np.uint64(1469598103934665603)
    for k in range(7):
        h = (h ^ np.uint64(vals[k] & 0xFFFFFFFF)) * np.uint64(1099511628211)
        h = (h ^ (h >> np.uint64(29))) * np.uint64(0xBF58476D1CE4E5B9)
    return h | np.uint64(1)   # never 0: 0 marks an empty slot


@nb.njit(cache=True, nogil=True)
def _seen(table, key):
    """Insert ``key`` into the open-addressing set ``table``; True if it was there.

    ``table[0]`` counts the entries (slot 0 is never used for a key); the
    caller stops when the set is 3/4 full.
    """
    mask = np.uint64(table.shape[0] - 1)
    i = key & mask
    while True:
        v = table[i]
        if v == key:
            return True
        if v == 0 and i != 0:
            table[i] = key
            table[0] += np.uint64(1)
            return False
        i = (i + np.uint64(1)) & mask


@nb.njit(cache=True, nogil=True)
def _record(count, n, dodge, total, depth, stack_edge, t_at, up_at, dn_at, px, pz, pyaw,
            o_edges, o_len, o_dodge, o_tpre, o_up, o_down, o_prefix, o_total):
    """Write path ``count``: the first ``n`` stacked edges and the prefix state at ``depth``."""
    for k in range(n):
        o_edges[count, k] = stack_edge[k]
    o_len[count] = n
    o_dodge[count] = dodge
    o_tpre[count] = t_at[depth]
    o_up[count] = up_at[depth]
    o_down[count] = dn_at[depth]
    o_prefix[count, 0] = px[depth]
    o_prefix[count, 1] = pz[depth]
    o_prefix[count, 2] = pyaw[depth]
    o_total[count] = total


@nb.njit(cache=True, nogil=True)
def _dfs(start, out_offsets, out_edges, edge_dst, edge_dur, edge_dodge, edge_flags, edge_end,
         horizon, max_depth, max_paths, want_plain, want_dodge, dedupe, fps, qm, qyaw, seen,
         t_plain, target, lead_fast, lead_slow, p_min, p_max, dodge_off, tol,
         o_edges, o_len, o_dodge, o_tpre, o_up, o_down, o_prefix, o_total):
    """Iterative DFS; fills the o_* buffers, returns (count, truncated)."""
    stack_node = np.empty(max_depth + 1, np.int32)
    stack_next = np.empty(max_depth + 1, np.int32)   # next out-edge slot to try
    stack_edge = np.empty(max_depth + 1, np.int32)
    t_at = np.zeros(max_depth + 2)
    up_at = np.zeros(max_depth + 2)
    dn_at = np.zeros(max_depth + 2)
    px = np.zeros(max_depth + 2)
    pz = np.zeros(max_depth + 2)
    pyaw = np.zeros(max_depth + 2)
    count = 0
    depth = 0
    stack_node[0] = start
    stack_next[0] = out_offsets[start]
    full = np.uint64(3 * seen.shape[0] // 4)
    while depth >= 0:
        if dedupe and seen[0] >= full:
            return count, True
        node = stack_node[depth]
        slot = stack_next[depth]
        if slot >= out_offsets[node + 1]:
            # exhausted: a dead end with no out-edges at all counts as a plain path
            if (want_plain and depth > 0 and t_at[depth] < t_plain
                    and out_offsets[node] == out_offsets[node + 1]):
                if count >= max_paths:
                    return count, True
                _record(count, depth, -1, t_at[depth], depth, stack_edge, t_at, up_at, dn_at,
                        px, pz, pyaw, o_edges, o_len, o_dodge, o_tpre, o_up, o_down, o_prefix,
                        o_total)
                count += 1
            depth -= 1
            continue
        stack_next[depth] = slot + 1
        e = out_edges[slot]
        stack_edge[depth] = e
        dur = edge_dur[e]
        if edge_dodge[e] >= 0:
            if want_dodge and not np.isnan(target):
                fast = (lead_fast + (t_at[depth] - up_at[depth]) + up_at[depth] / p_max
                        + dodge_off[e])
                slow = (lead_slow + (t_at[depth] - dn_at[depth]) + dn_at[depth] / p_min
                        + dodge_off[e])
                if fast > target + tol or slow < target - tol:
                    continue
            if want_dodge and dedupe and _seen(seen, _key(-1 - e, t_at[depth], up_at[depth],
                                                         dn_at[depth], px[depth], pz[depth],
                                                         pyaw[depth], fps, qm, qyaw)):
                continue
            if want_dodge:
                if count >= max_paths:
                    return count, True
                _record(count, depth + 1, e, t_at[depth] + dur, depth, stack_edge, t_at, up_at,
                        dn_at,
                        px, pz, pyaw, o_edges, o_len, o_dodge, o_tpre, o_up, o_down, o_prefix,
                        o_total)
                count += 1
            continue
        t_new = t_at[depth] + dur
        fl = edge_flags[e]
        x, z, yw = _compose(px[depth], pz[depth], pyaw[depth],
                            edge_end[e, 0], edge_end[e, 1], edge_end[e, 2])
        up_new = up_at[depth] + (dur if (fl & SPEEDUP_OK) else 0.0)
        dn_new = dn_at[depth] + (dur if (fl & SLOWDOWN_OK) else 0.0)
        # could a dodge still be reached in time through this prefix?
        dodge_alive = want_dodge and t_new < horizon
        if dodge_alive and not np.isnan(target):
            dodge_alive = lead_fast + (t_new - up_new) + up_new / p_max <= target + tol
        if want_plain and t_at[depth] < t_plain and t_new >= t_plain:
            # the first edge that reaches t_plain ends a plain path
            if count >= max_paths:
                return count, True
            _record(count, depth + 1, -1, t_new, depth, stack_edge, t_at, up_at, dn_at,
                    px, pz, pyaw, o_edges, o_len, o_dodge, o_tpre, o_up, o_down, o_prefix, o_total)
            count += 1
        plain_alive = want_plain and t_new < t_plain
        if not plain_alive and not dodge_alive:
            continue
        if depth + 1 >= max_depth:
            if plain_alive:  # cut by the depth limit: a (short) plain path
                if count >= max_paths:
                    return count, True
                _record(count, depth + 1, -1, t_new, depth, stack_edge, t_at, up_at, dn_at,
                        px, pz, pyaw, o_edges, o_len, o_dodge, o_tpre, o_up, o_down, o_prefix,
                        o_total)
                count += 1
            continue
        if dedupe and _seen(seen, _key(edge_dst[e], t_new, up_new, dn_new, x, z, yw,
                                       fps, qm, qyaw)):
            continue
        depth += 1
        t_at[depth] = t_new
        up_at[depth] = up_new
        dn_at[depth] = dn_new
        px[depth] = x
        pz[depth] = z
        pyaw[depth] = yw
        dst = edge_dst[e]
        stack_node[depth] = dst
        stack_next[depth] = out_offsets[dst]
    return count, False


def _run_dfs(a, dur, edge_end, fps, node, horizon, plain, dodge, max_depth, cap, dedupe,
             quant_m, quant_yaw, timing, plain_until):
    """One DFS with output buffers for ``cap`` paths: ``(count, truncated, buffers)``."""
    o_edges = np.empty((cap, max_depth), np.int32)
    o_len = np.empty(cap, np.int32)
    o_dodge = np.empty(cap, np.int32)
    o_tpre, o_up, o_down, o_total = (np.empty(cap) for _ in range(4))
    o_prefix = np.empty((cap, 3))
    seen = np.zeros(1 << int(np.ceil(np.log2(8 * cap + 16))), np.uint64)
    if timing is None:
        target, lead_fast, lead_slow, p_min, p_max, tol = np.nan, 0.0, 0.0, 1.0, 1.0, 0.0
        dodge_off = np.zeros(len(dur))
    else:
        target, lead_fast, lead_slow, p_min, p_max, tol, dodge_off = (
            timing[k] for k in ("target", "lead_fast", "lead_slow", "p_min", "p_max", "tol",
                                "dodge_off"))
    t_plain = float(horizon if plain_until is None else min(horizon, plain_until))
    n, trunc = _dfs(np.int32(node), a["out_offsets"], a["out_edges"], a["edge_dst"], dur,
                    a["edge_dodge"], a["edge_flags"], edge_end,
                    float(horizon), int(max_depth), int(cap), bool(plain), bool(dodge),
                    bool(dedupe), float(fps), float(quant_m), float(quant_yaw), seen,
                    t_plain, float(target), float(lead_fast), float(lead_slow), float(p_min),
                    float(p_max), np.asarray(dodge_off, np.float64), float(tol),
                    o_edges, o_len, o_dodge, o_tpre, o_up, o_down, o_prefix, o_total)
    return n, trunc, (o_edges, o_len, o_dodge, o_tpre, o_up, o_down, o_prefix, o_total)


_FIVE_DEGREES = float(np.radians(5.0))


def enumerate_paths(graph_arrays, fps, node, horizon=2.0, plain=True, dodge=True,
                    max_depth=32, max_paths=20000, dedupe=True, quant_m=0.05,
                    quant_yaw=_FIVE_DEGREES, timing=None, plain_until=None, dur=None,
                    edge_end=None) -> PathTable:
    """All paths from ``node`` within ``horizon`` seconds (see module docstring).

    ``graph_arrays`` is ``MotionGraph.arrays``.  Dodge paths end at their
    first dodge edge, which must start before the horizon; plain paths end
    at the first edge that reaches the horizon.  At most ``max_paths``
    (``PathTable.truncated`` tells) and ``max_depth`` edges.  ``dur`` (E,)
    seconds and ``edge_end`` (E, 3) float64 may be passed precomputed (the
    engine does, per query).
    """
    a = graph_arrays
    if dur is None:
        dur = np.diff(a["frame_offsets"]).astype(np.float64) / float(fps)
    if edge_end is None:
        edge_end = a["edge_end"].astype(np.float64)
    cap = min(int(max_paths), 1024)      # small buffers first; grow if they overflow
    while True:
        n, trunc, bufs = _run_dfs(a, dur, edge_end, fps, node, horizon, plain, dodge, max_depth,
                                  cap, dedupe, quant_m, quant_yaw, timing, plain_until)
        if not trunc or cap >= max_paths:
            break
        cap = min(int(max_paths), cap * 8)
    o_edges, o_len, o_dodge, o_tpre, o_up, o_down, o_prefix, o_total = bufs
    lens = o_len[:n]
    offs = np.concatenate([[0], np.cumsum(lens)]).astype(np.int32)
    mask = np.arange(max_depth)[None, :] < lens[:, None]
    return PathTable(offs, o_edges[:n][mask].astype(np.int32), np.full(n, node, np.int32),
                     o_dodge[:n].copy(), o_tpre[:n].copy(), o_up[:n].copy(), o_down[:n].copy(),
                     o_prefix[:n].copy(), o_total[:n].copy(), bool(trunc))
