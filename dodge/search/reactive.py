"""Reactive candidates: continue the current motion for τ, enter a dodge's run-up, dodge.

DESIGN.md §4 "Reactive entries" (issue 11).  For a query at (edge, frame
``f0``) the current motion continues (the rest of the edge, then
``edge_next``) frame by frame; at every continuation frame ``g`` (τ seconds
after the query, the first within one frame) each dodge ``d`` with an entry
from ``g`` (``graph.arrays["entry_k"]``, see :mod:`dodge.graph.entries`)
gives one candidate: switch at τ into the run-up frame ``r``, blend over the
entry window, play the run-up retimed by ``p`` (where its flags allow) and
the dodge at its own speed, so that the dodge's alignment point meets the
attack's alignment moment.  Per (query, dodge) the ``per_dodge`` candidates
whose ``p`` is nearest 1 are kept (all of them when ``per_dodge <= 0``),
so there are at most |dodges| × ``per_dodge`` candidates a query.  One more
candidate per query is the plain continuation (no dodge).

Every candidate comes back as a timeline of segments in the same form as
:func:`dodge.search.timing.build_timelines` (edge, start time s, start frame,
rate frames/s, placement edge-local → node frame), so pruning, distances
and synthesis treat both kinds alike.

Blend safety: during the entry blend the body is between the continuation
and the run-up; the kernels see only the run-up.  A candidate is dropped
when an attack sphere whose time falls inside the blend comes within the
body's reach (``reach`` m around the vertical through the root, plus the
distance between the two roots, the clearance and :data:`BLEND_MARGIN` for
the support-foot correction) of the character: then neither pose can be
near it, nor anything between them.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..graph.speed import SLOWDOWN_OK, SPEEDUP_OK
from .timing import _place

#: metres added to the blend screen: synthesis moves the root during a blend to keep the
#: support foot planted (:func:`dodge.search.synth.sample_segments`), by less than this
BLEND_MARGIN = 0.3


@nb.njit(cache=True, inline="always")
def _put_seg(seg_edge, seg_t0, seg_f0, seg_rate, seg_place, j, e, t, f0, rate, pl):
    """Write segment ``j`` of the timelines (edge, start s, start frame, rate, placement)."""
    seg_edge[j] = e
    seg_t0[j] = t
    seg_f0[j] = f0
    seg_rate[j] = rate
    for m in range(4):
        seg_place[j, m] = pl[m]


@nb.njit(cache=True, inline="always")
def _compose_pl(p, q):
    """Placement ``p ∘ q`` (both (c, s, tx, tz))."""
    c, s, tx, tz = p
    qc, qs, qx, qz = q
    x = c * qx + s * qz + tx
    z = -s * qx + c * qz + tz
    return (c * qc - s * qs, s * qc + c * qs, x, z)


@nb.njit(cache=True, inline="always")
def _apply(p, x, z):
    c, s, tx, tz = p
    return c * x + s * z + tx, -s * x + c * z + tz


@nb.njit(cache=True, nogil=True)
def enumerate_reactive(q_edge, q_f0, q_place, q_target, att, att_off,
                       fo, edge_end, edge_next, runup_flags, frame_root, ek_off, ek_d, ek_k,
                       entry_place,
                       entry_dodge_edge, runup_off, runup_edge, runup_frame, runup_k, runup_place,
                       chain_off, chain_edge, dodge_t, fps, horizon, p_min, p_max, tol,
                       align_end, per_dodge, blend_s, reach, clearance, y_top, shifts):
    """Candidates of every query (module docstring).

    Per query ``i``: ``q_edge``, ``q_f0`` (frames), ``q_place (n, 4)`` (the
    current edge's frame in the node frame), ``q_target`` (s) the alignment
    moment; ``att (NA, 5)`` node frame, CSR ``att_off``.  ``shifts (S,)``
    seconds: the dodge's alignment point may meet the alignment moment
    shifted by each of these (a dodge holds its furthest pose for a while).

    Returns ``(cq, cd, cp, ctau, code_blend, seg_off, seg_edge, seg_t0,
    seg_f0, seg_rate, seg_place, dwin, dplace, end_t, path_off, path_edges,
    entry_seg)``: per candidate its query, dodge edge (-1 plain), p, entry
    time τ (s, NaN plain), then the timelines (CSR), the retimed dodge range
    (query s), the dodge edge's placement, the timeline end, the path
    (edges after the current one) and the index (within its timeline) of the
    first run-up segment (-1 plain).
    """
    nq = q_edge.shape[0]
    D = entry_dodge_edge.shape[0]
    # pass 1: per query, continuation frames and their candidates (d, r, p, tau, gid)
    cap = 64
    cq = np.empty(cap, np.int64)
    cd = np.empty(cap, np.int64)
    cr = np.empty(cap, np.int64)
    cp = np.empty(cap)
    ctau = np.empty(cap)
    cg = np.empty(cap, np.int64)       # global frame of the continuation at the entry
    cce = np.empty(cap, np.int64)      # its edge
    cci = np.empty(cap, np.int64)      # number of continuation edges after the current one
    cpl = np.empty((cap, 4))           # placement of that edge in the node frame
    csh = np.empty(cap, np.int64)      # alignment shift index
    NSH = shifts.shape[0]
    # per_dodge == 1: per (dodge, shift) group only the running best is kept (the first
    # of the smallest sort key, as the stable sort below would keep), no materialising
    G = D * NSH
    fast = per_dodge == 1
    gkey = np.full(G, np.inf)
    ggen = np.full(G, -1, np.int64)
    gr = np.empty(G, np.int64)
    gp = np.empty(G)
    gtau = np.empty(G)
    gg = np.empty(G, np.int64)
    ge = np.empty(G, np.int64)
    gci = np.empty(G, np.int64)
    gpl = np.empty((G, 4))
    touched = np.empty(G, np.int64)
    # per dodge: its alignment offset and the range of its run-up times, which bound the
    # entry times tau that can give a candidate (a filter only: every test below still runs)
    off_d = np.empty(D)
    trmin = np.full(D, np.inf)
    trmax = np.full(D, -np.inf)
    for d in range(D):
        de = entry_dodge_edge[d]
        s_loc = math.floor(dodge_t[de, 0] * fps + 0.5)
        off_d[d] = (dodge_t[de, 1] if align_end else dodge_t[de, 0]) - s_loc / fps
        for r in range(runup_off[d], runup_off[d + 1]):
            tr = runup_k[r] / fps
            trmin[d] = min(trmin[d], tr)
            trmax[d] = max(trmax[d], tr)
    shmin = np.inf
    shmax = -np.inf
    for si in range(shifts.shape[0]):
        shmin = min(shmin, shifts[si])
        shmax = max(shmax, shifts[si])
    lo_d = np.empty(D)
    hi_d = np.empty(D)
    n = 0
    for i in range(nq):
        # plain continuation candidate
        if n + 1 > cap:
            cap *= 2
            cq = _grow(cq, cap); cd = _grow(cd, cap); cr = _grow(cr, cap)
            cp = _grow(cp, cap); ctau = _grow(ctau, cap); cg = _grow(cg, cap)
            cce = _grow(cce, cap); cci = _grow(cci, cap); cpl = _grow2(cpl, cap)
            csh = _grow(csh, cap)
        csh[n] = 0
        cq[n] = i; cd[n] = -1; cr[n] = -1; cp[n] = 1.0; ctau[n] = np.nan; cg[n] = -1
        cce[n] = q_edge[i]; cci[n] = 0
        for m in range(4):
            cpl[n, m] = q_place[i, m]
        n += 1
        first_dodge = n
        e = q_edge[i]
        pl = (q_place[i, 0], q_place[i, 1], q_place[i, 2], q_place[i, 3])
        f = int(math.ceil(q_f0[i] - 1e-9))
        base_t = (f - q_f0[i]) / fps      # time of frame f
        n_cont = 0
        target = q_target[i]
        nt = 0
        gen = 0
        for d in range(D):
            lo_d[d] = target + shmin - off_d[d] - trmax[d] / p_min - tol - 1e-6
            hi_d[d] = target + shmax - off_d[d] - trmin[d] / p_max + tol + 1e-6
        while True:
            nf = fo[e + 1] - fo[e]
            if f >= nf:
                nx = edge_next[e]
                if nx < 0:
                    break
                pl = _place(pl[0], pl[1], pl[2], pl[3], edge_end[e, 0], edge_end[e, 1],
                            edge_end[e, 2])
                f -= nf
                e = nx
                n_cont += 1
                continue
            tau = base_t
            if tau > target + 1e-9 or tau > horizon:
                break
            g = fo[e] + f
            for u in range(ek_off[g], ek_off[g + 1]):
                d = ek_d[u]
                if tau < lo_d[d] or tau > hi_d[d]:
                    continue
                kk = ek_k[u]
                r = runup_off[d] + kk
                off = off_d[d]
                t_run = runup_k[r] / fps
                t_nat = tau + t_run + off
                fl = runup_flags[r]
                for si in range(NSH):
                    tg = target + shifts[si]
                    if abs(t_nat - tg) <= tol:
                        pk = 1.0
                    else:
                        rem = tg - tau - off
                        if rem <= 0:
                            continue
                        pk = t_run / rem
                        if pk < p_min or pk > p_max:
                            continue
                        if pk > 1.0 and not (fl & SPEEDUP_OK):
                            continue
                        if pk < 1.0 and not (fl & SLOWDOWN_OK):
                            continue
                    if fast:
                        grp = d * NSH + si
                        key = grp * 10.0 + abs(math.log(pk))
                        if ggen[grp] < 0:
                            touched[nt] = grp
                            nt += 1
                        if key < gkey[grp]:
                            gkey[grp] = key; ggen[grp] = gen; gr[grp] = r; gp[grp] = pk
                            gtau[grp] = tau; gg[grp] = g; ge[grp] = e; gci[grp] = n_cont
                            gpl[grp, 0] = pl[0]; gpl[grp, 1] = pl[1]; gpl[grp, 2] = pl[2]
                            gpl[grp, 3] = pl[3]
                        gen += 1
                        continue
                    if n + 1 > cap:
                        cap *= 2
                        cq = _grow(cq, cap); cd = _grow(cd, cap); cr = _grow(cr, cap)
                        cp = _grow(cp, cap); ctau = _grow(ctau, cap); cg = _grow(cg, cap)
                        cce = _grow(cce, cap); cci = _grow(cci, cap); cpl = _grow2(cpl, cap)
                        csh = _grow(csh, cap)
                    cq[n] = i; cd[n] = d; cr[n] = r; cp[n] = pk; ctau[n] = tau; cg[n] = g
                    cce[n] = e; cci[n] = n_cont; csh[n] = si
                    cpl[n, 0] = pl[0]; cpl[n, 1] = pl[1]; cpl[n, 2] = pl[2]; cpl[n, 3] = pl[3]
                    n += 1
            f += 1
            base_t += 1.0 / fps
        if fast and nt > 0:
            # the groups' best candidates, in the order they were generated
            gens = np.empty(nt, np.int64)
            for u in range(nt):
                gens[u] = ggen[touched[u]]
            order = np.argsort(gens)
            if n + nt > cap:
                while n + nt > cap:
                    cap *= 2
                cq = _grow(cq, cap); cd = _grow(cd, cap); cr = _grow(cr, cap)
                cp = _grow(cp, cap); ctau = _grow(ctau, cap); cg = _grow(cg, cap)
                cce = _grow(cce, cap); cci = _grow(cci, cap); cpl = _grow2(cpl, cap)
                csh = _grow(csh, cap)
            for u in range(nt):
                grp = touched[order[u]]
                cq[n] = i; cd[n] = grp // NSH; csh[n] = grp % NSH; cr[n] = gr[grp]
                cp[n] = gp[grp]; ctau[n] = gtau[grp]; cg[n] = gg[grp]; cce[n] = ge[grp]
                cci[n] = gci[grp]
                for mm in range(4):
                    cpl[n, mm] = gpl[grp, mm]
                n += 1
            for u in range(nt):
                grp = touched[u]
                gkey[grp] = np.inf
                ggen[grp] = -1
        # keep the per_dodge candidates nearest p = 1 for each (dodge, shift)
        m = n - first_dodge
        if fast:
            m = 0
        if per_dodge > 0 and m > 0:
            key = np.empty(m)
            for k in range(first_dodge, n):
                key[k - first_dodge] = (cd[k] * NSH + csh[k]) * 10.0 + abs(math.log(cp[k]))
            order = np.argsort(key, kind="mergesort")
            keep = np.zeros(m, np.bool_)
            run = 0
            prev = -1
            for o in range(m):
                k = first_dodge + order[o]
                grp = cd[k] * NSH + csh[k]
                run = run + 1 if grp == prev else 1
                prev = grp
                if run <= per_dodge:
                    keep[order[o]] = True
            w = first_dodge
            for k in range(first_dodge, n):
                if keep[k - first_dodge]:
                    cq[w] = cq[k]; cd[w] = cd[k]; cr[w] = cr[k]; cp[w] = cp[k]
                    ctau[w] = ctau[k]; cg[w] = cg[k]; cce[w] = cce[k]; cci[w] = cci[k]
                    csh[w] = csh[k]
                    for mm in range(4):
                        cpl[w, mm] = cpl[k, mm]
                    w += 1
            n = w
    # pass 2: timelines
    seg_off = np.empty(n + 1, np.int32)
    path_off = np.empty(n + 1, np.int32)
    seg_off[0] = 0
    path_off[0] = 0
    for k in range(n):
        ns = 1 + cci[k]
        npth = cci[k]
        if cd[k] >= 0:
            r = cr[k]
            nch = chain_off[r + 1] - chain_off[r]
            ns += nch + 1           # chain edges, the dodge edge twice (run-up, dodge)
            npth += nch
        else:
            # plain: continue until the horizon
            e = cce[k]
            t = (fo[e + 1] - fo[e] - q_f0[cq[k]]) / fps
            while t < horizon and edge_next[e] >= 0:
                e = edge_next[e]
                ns += 1
                npth += 1
                t += (fo[e + 1] - fo[e]) / fps
        seg_off[k + 1] = seg_off[k] + ns
        path_off[k + 1] = path_off[k] + npth
    NS = seg_off[n]
    seg_edge = np.empty(NS, np.int32)
    seg_t0 = np.empty(NS)
    seg_f0 = np.empty(NS)
    seg_rate = np.empty(NS)
    seg_place = np.empty((NS, 4))
    dwin = np.full((n, 2), np.nan)
    dplace = np.zeros((n, 4))
    end_t = np.empty(n)
    path_edges = np.empty(path_off[n], np.int32)
    entry_seg = np.full(n, -1, np.int64)
    blend_ok = np.ones(n, np.bool_)
    dedge = np.full(n, -1, np.int32)
    for k in range(n):
        i = cq[k]
        j = seg_off[k]
        pj = path_off[k]
        e = q_edge[i]
        pl = (q_place[i, 0], q_place[i, 1], q_place[i, 2], q_place[i, 3])
        t = 0.0
        f0 = q_f0[i]
        n_cont = cci[k] if cd[k] >= 0 else seg_off[k + 1] - seg_off[k] - 1
        for c in range(n_cont + 1):
            _put_seg(seg_edge, seg_t0, seg_f0, seg_rate, seg_place, j, e, t, f0, fps, pl)
            j += 1
            if c > 0:
                path_edges[pj] = e
                pj += 1
            t += (fo[e + 1] - fo[e] - f0) / fps
            if c < n_cont:
                pl = _place(pl[0], pl[1], pl[2], pl[3], edge_end[e, 0], edge_end[e, 1],
                            edge_end[e, 2])
                e = edge_next[e]
                f0 = 0.0
        if cd[k] < 0:
            end_t[k] = t
            continue
        # entry into the run-up at tau
        d = cd[k]
        r = cr[k]
        de = entry_dodge_edge[d]
        dedge[k] = de
        pk = cp[k]
        tau = ctau[k]
        g = cg[k]
        # float64 from the graph's float32 table (exact; the engine keeps no copy)
        ep = (np.float64(entry_place[g, d, 0]), np.float64(entry_place[g, d, 1]),
              np.float64(entry_place[g, d, 2]), np.float64(entry_place[g, d, 3]))
        pd = _compose_pl((cpl[k, 0], cpl[k, 1], cpl[k, 2], cpl[k, 3]), ep)   # dodge edge → node
        for m in range(4):
            dplace[k, m] = pd[m]
        rp = (runup_place[r, 0], runup_place[r, 1], runup_place[r, 2], runup_place[r, 3])
        plc = _compose_pl(pd, rp)
        entry_seg[k] = j - seg_off[k]
        rate = fps * pk
        t = tau
        s_loc = math.floor(dodge_t[de, 0] * fps + 0.5)
        for c in range(chain_off[r], chain_off[r + 1]):
            ce = chain_edge[c]
            fstart = runup_frame[r] if c == chain_off[r] else 0
            _put_seg(seg_edge, seg_t0, seg_f0, seg_rate, seg_place, j, ce, t, fstart, rate, plc)
            j += 1
            path_edges[pj] = ce
            pj += 1
            if ce != de:
                t += (fo[ce + 1] - fo[ce] - fstart) / rate
                plc = _place(plc[0], plc[1], plc[2], plc[3], edge_end[ce, 0], edge_end[ce, 1],
                             edge_end[ce, 2])
            else:
                t += (s_loc - fstart) / rate
                # the dodge at its own speed from its start frame
                _put_seg(seg_edge, seg_t0, seg_f0, seg_rate, seg_place, j, de, t, s_loc, fps, plc)
                j += 1
                dwin[k, 0] = t + dodge_t[de, 0] - s_loc / fps
                dwin[k, 1] = t + dodge_t[de, 1] - s_loc / fps
                end_t[k] = t + (fo[de + 1] - fo[de] - s_loc) / fps
        # blend safety: attack spheres inside the blend vs the reach around both roots
        ce = cce[k]
        ga = g
        ax, az = _apply((cpl[k, 0], cpl[k, 1], cpl[k, 2], cpl[k, 3]), frame_root[ga, 0],
                        frame_root[ga, 2])
        rb = fo[runup_edge[r]] + runup_frame[r]
        bx, bz = _apply(_compose_pl(pd, rp), frame_root[rb, 0], frame_root[rb, 2])
        sep = math.sqrt((ax - bx) ** 2 + (az - bz) ** 2)
        lim = reach + sep + clearance + BLEND_MARGIN
        for a in range(att_off[i], att_off[i + 1]):
            ta = att[a, 4]
            if ta < tau - 1e-9 or ta > tau + blend_s + 1e-9:
                continue
            y = att[a, 1]
            dy = 0.0
            if y > y_top:
                dy = y - y_top
            elif y < 0.0:
                dy = -y
            dh = math.sqrt((att[a, 0] - ax) ** 2 + (att[a, 2] - az) ** 2)
            if math.sqrt(dh * dh + dy * dy) - att[a, 3] < lim:
                blend_ok[k] = False
                break
    return (cq[:n].copy(), dedge, cp[:n].copy(), ctau[:n].copy(), blend_ok, seg_off, seg_edge,
            seg_t0, seg_f0, seg_rate, seg_place, dwin, dplace, end_t, path_off, path_edges,
            entry_seg)


@nb.njit(cache=True)
def _grow(a, cap):
    out = np.empty(cap, a.dtype)
    out[:a.shape[0]] = a
    return out


@nb.njit(cache=True)
def _grow2(a, cap):
    out = np.empty((cap, a.shape[1]), a.dtype)
    out[:a.shape[0]] = a
    return out


def body_reach(graph) -> tuple:
    """``(reach, top)`` metres: the largest horizontal distance of any body sphere's
    surface from its frame's root, and the highest sphere top, over the graph."""
    a = graph.arrays
    sph = a["sphere_frames"]
    root = a["frame_root"]
    dx = sph[:, :, 0] - root[:, None, 0]
    dz = sph[:, :, 2] - root[:, None, 2]
    reach = float((np.sqrt(dx * dx + dz * dz) + sph[:, :, 3]).max())
    top = float((sph[:, :, 1] + sph[:, :, 3]).max())
    return reach, top
