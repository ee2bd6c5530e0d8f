"""Query set-up for a batch of queries at once (DESIGN.md §3 "Per query", stage 1).

For every (state, attack): the attack in the frame of the next node, the
time left on the current edge (the lead), the current edge's placement in
the node frame, and the attack's alignment moment — for ``align="arrival"``
the time of its closest approach to the body as it stands at the query
(the current pose's body spheres, interpolated between frames).  Vectorised
over the batch; the closest approach is one numba pass over all spheres.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from .. import transform2d as T2


@nb.njit(cache=True, inline="always")
def _sphere_min(att, k, body, q):
    """Distance of attack sphere ``k`` to the nearest body sphere of query ``q``."""
    best = np.inf
    for b in range(body.shape[1]):
        d = math.sqrt((att[k, 0] - body[q, b, 0]) ** 2 + (att[k, 1] - body[q, b, 1]) ** 2
                      + (att[k, 2] - body[q, b, 2]) ** 2) - att[k, 3] - body[q, b, 3]
        if d < best:
            best = d
    return best


@nb.njit(cache=True)
def _closest(att, att_off, body):
    """Per query: index (global row) of the attack sphere nearest the body, and the distance.

    ``att (NA, 5)`` node frame; ``body (n, B, 4)`` node frame.  The first
    nearest sphere in row order on ties.  Spheres whose distance to the body's
    bounding sphere (a lower bound) exceeds the best so far are skipped, the
    most promising one being measured first; the result is the exhaustive one.
    """
    n = att_off.shape[0] - 1
    B = body.shape[1]
    kbest = np.empty(n, np.int64)
    dbest = np.empty(n)
    for q in range(n):
        k0 = att_off[q]
        k1 = att_off[q + 1]
        kbest[q] = k0
        dbest[q] = np.inf
        if k1 == k0 or B == 0:
            continue
        cx = 0.0
        cy = 0.0
        cz = 0.0
        for b in range(B):
            cx += body[q, b, 0]
            cy += body[q, b, 1]
            cz += body[q, b, 2]
        cx /= B
        cy /= B
        cz /= B
        R = 0.0
        for b in range(B):
            R = max(R, math.sqrt((body[q, b, 0] - cx) ** 2 + (body[q, b, 1] - cy) ** 2
                                 + (body[q, b, 2] - cz) ** 2) + body[q, b, 3])
        R = R * (1.0 + 1e-9) + 1e-9
        lbs = np.empty(k1 - k0)
        kstar = k0
        for k in range(k0, k1):
            lbs[k - k0] = math.sqrt((att[k, 0] - cx) ** 2 + (att[k, 1] - cy) ** 2
                                    + (att[k, 2] - cz) ** 2) - att[k, 3] - R
            if lbs[k - k0] < lbs[kstar - k0]:
                kstar = k
        best = _sphere_min(att, kstar, body, q)
        kb = kstar
        for k in range(k0, k1):
            if k == kstar or lbs[k - k0] > best + 1e-9:
                continue
            d = _sphere_min(att, k, body, q)
            if d < best or (d == best and k < kb):
                best = d
                kb = k
        kbest[q] = kb
        dbest[q] = best
    return kbest, dbest


def prepare_batch(engine, states, atts) -> list:
    """Prepared queries (dicts) for ``states`` and validated ``(K, 5)`` attack arrays.

    Raises ``ValueError`` naming the query index for a state that does not fit
    the graph or an attack that starts beyond the horizon.
    """
    g = engine.graph
    a = g.arrays
    cfg = engine.config
    n = len(states)
    if n == 0:
        return []
    edge = np.fromiter((s.edge for s in states), np.int64, n)
    tim = np.fromiter((s.time for s in states), np.float64, n)
    tr = np.array([s.transform for s in states], np.float64).reshape(n, 3)
    bad = np.nonzero((edge < 0) | (edge >= g.n_edges))[0]
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"query {i}: State.edge = {edge[i]} is not an edge of the graph "
                         f"(0..{g.n_edges - 1})")
    dur = engine.dur[edge]
    bad = np.nonzero(tim > dur + 1e-9)[0]
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"query {i}: State.time = {tim[i]:.4f} s is past the end of edge "
                         f"{edge[i]} ({dur[i]:.4f} s)")
    counts = np.fromiter((len(x) for x in atts), np.int64, n)
    att_off = np.concatenate([[0], np.cumsum(counts)])
    att = np.concatenate(atts).astype(np.float64)
    first = att[att_off[:-1], 4]
    bad = np.nonzero(first > cfg.horizon)[0]
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"query {i}: attack[0].t = {first[i]:.3f} s is beyond the search "
                         f"horizon ({cfg.horizon} s): nothing to dodge yet")
    lead = np.maximum(0.0, dur - tim)
    end = engine._edge_end[edge]
    w_node = T2.compose(tr, end)
    inv = T2.invert(w_node)
    qi = np.repeat(np.arange(n), counts)
    att[:, :3] = T2.apply_points(inv[qi], att[:, :3])
    cur_place = T2.to_placement(T2.invert(end)).astype(np.float64)      # (n, 4)
    # the body as it stands now, in the node frame
    o = engine._frame_off
    nf = (o[edge + 1] - o[edge]).astype(np.float64)
    f = np.clip(tim * engine.fps, 0.0, nf - 1)
    i0 = np.floor(f).astype(np.int64)
    i1 = np.minimum(i0 + 1, nf.astype(np.int64) - 1)
    w = (f - i0)[:, None, None]
    sph = engine._spheres
    body = (1 - w) * sph[o[edge] + i0].astype(np.float64) + w * sph[o[edge] + i1]
    c, s = cur_place[:, 0:1], cur_place[:, 1:2]
    bx = c * body[..., 0] + s * body[..., 2] + cur_place[:, 2:3]
    bz = -s * body[..., 0] + c * body[..., 2] + cur_place[:, 3:4]
    body = np.stack([bx, body[..., 1], bz, body[..., 3]], axis=-1)
    kbest, dnow = _closest(att, att_off, np.ascontiguousarray(body))
    t_align = att[kbest, 4] if cfg.align == "arrival" else first
    node = a["edge_dst"][edge]
    f0 = tim * engine.fps
    return [dict(att=att[att_off[i]:att_off[i + 1]], lead=float(lead[i]), node=int(node[i]),
                 edge=int(edge[i]), f0=float(f0[i]), cur_place=cur_place[i],
                 t_align=float(t_align[i]), w_node=w_node[i], d_now=float(dnow[i]))
            for i in range(n)]
