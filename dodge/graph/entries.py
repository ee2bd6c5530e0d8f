"""Reactive dodge entries: from any calm frame into any dodge's run-up (issue 11).

DESIGN.md §4 "Reactive entries".  A dodge is useless if it cannot start in
time, and through the graph's nodes the nearest dodge is about a second
away.  So every annotated dodge may also be *entered* from any frame of
non-action motion whose pose is close enough: the character switches from
its current motion (frame ``g``) into a frame of the dodge's run-up (``k``
frames before the annotated start, ``k >= blend``), blending over a short
window, then plays the rest of the run-up and the dodge.

What is precomputed here (graph arrays, saved with the graph):

``entry_dodge_edge (D,) int32``
    The dodge edges (graph edge ids) that can be entered.
``runup_offsets (D+1,) int32``, ``runup_edge``, ``runup_frame``, ``runup_k (R,) int32``,
``runup_place (R, 4) float32``
    CSR per dodge of its run-up entry frames: the graph edge and the local
    frame of the entry frame, ``k`` = frames before the dodge start, and the
    placement ``(c, s, tx, tz)`` of that edge's local frame in the dodge
    edge's local frame (metres).
``runup_flags (R,) uint8``
    Speed flags the whole run-up from that frame to the dodge start shares
    (per-frame flags of :mod:`dodge.graph.speed`, all frames).
``runup_chain_offsets (R+1,) int32``, ``runup_chain_edge``
    Per entry frame, the edges played from it up to and including the dodge
    edge, in order (the first is ``runup_edge``).
``entry_k (TF, D) int16``
    Per graph frame and dodge, the index (within the dodge's run-up, -1: no
    entry) of the best entry frame: the smallest Kovar distance, below
    ``GraphConfig.entry_threshold``.
``entry_dist (TF, D) float32``
    That distance: RMS point distance (metres) after the optimal 2D
    alignment (Kovar 2002) of the blend windows.
``entry_place (TF, D, 4) float32``
    The optimal alignment: placement of the dodge edge's local frame in the
    local frame of the graph frame's edge.
``edge_next (E,) int32``
    The edge the current motion continues with at the end of each edge: the
    natural successor in the same source clip when it holds no action, else
    the first out-edge that holds none (the continuation of a query).

Windows: the blend window is ``B = round(entry_blend_s * fps)`` frames; the
distance compares frames ``g .. g+B-1`` (continuing into ``edge_next`` past
the edge end) with ``r .. r+B-1`` of the run-up, sampled every
``max(1, round(fps / 30))`` frames, all joints (weights of
``GraphConfig.joint_weights``).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from .. import transform2d as T2
from .config import GraphConfig

__all__ = ["attach_entries", "has_entries", "calm_frames", "next_edges"]

ENTRY_KEYS = ("entry_dodge_edge", "runup_offsets", "runup_edge", "runup_frame", "runup_k",
              "runup_flags",
              "runup_place", "runup_chain_offsets", "runup_chain_edge", "entry_k", "entry_dist",
              "entry_place", "edge_next", "frame_calm")


def has_entries(graph) -> bool:
    return all(k in graph.arrays for k in ENTRY_KEYS)


def _is_calm_edge(a):
    return (a["edge_dodge"] < 0) & (a["edge_attack"] < 0)


def next_edges(a, window_frames: int) -> np.ndarray:
    """``(E,)`` int32: the continuation edge after each edge (see module docstring)."""
    E = len(a["edge_src"])
    calm = _is_calm_edge(a)
    kind, clip = a["edge_kind"], a["edge_clip"]
    f0, fto, cto = a["edge_frame0"], a["edge_frame_to"], a["edge_clip_to"]
    start = {}
    for e in np.nonzero(kind == 0)[0]:
        start[(int(clip[e]), int(f0[e]))] = int(e)
    oo, oe = a["out_offsets"], a["out_edges"]
    nxt = np.full(E, -1, np.int32)
    for e in range(E):
        if kind[e] == 0:
            key = (int(clip[e]), int(fto[e]))
        else:
            key = (int(cto[e]), int(fto[e]) + int(window_frames))
        cand = start.get(key, -1)
        if cand >= 0 and a["edge_src"][cand] == a["edge_dst"][e] and calm[cand]:
            nxt[e] = cand
            continue
        node = a["edge_dst"][e]
        out = oe[oo[node]:oo[node + 1]]
        if out.size:
            c = out[calm[out]]
            nxt[e] = int(c[0] if c.size else out[0])
    return nxt


def calm_frames(a, fps: float, margin_s: float = 0.05) -> np.ndarray:
    """``(TF,)`` bool: frames outside every annotated action range (± margin).

    The recovery after a dodge's end counts as calm (it is no action).
    """
    fo = a["frame_offsets"]
    TF = int(fo[-1])
    calm = np.ones(TF, bool)
    m = margin_s
    for key, tkey, after in (("edge_dodge", "edge_dodge_t", 0.0), ("edge_attack", "edge_attack_t",
                                                                    m)):
        for e in np.nonzero(a[key] >= 0)[0]:
            t0, t1 = (float(v) for v in a[tkey][e])
            n = fo[e + 1] - fo[e]
            t = np.arange(n) / fps
            bad = (t >= t0 - m) & (t <= t1 + after)
            calm[fo[e]:fo[e + 1]][bad] = False
    return calm


def _runups(a, fps, kmin, kmax):
    """Run-up entry frames of every dodge edge (CSR; see module docstring)."""
    kind, clip = a["edge_kind"], a["edge_clip"]
    f0, fto = a["edge_frame0"], a["edge_frame_to"]
    fo = a["frame_offsets"]
    ends = a["edge_end"].astype(np.float64)
    by_end = {}
    for e in np.nonzero(kind == 0)[0]:
        by_end[(int(clip[e]), int(fto[e]))] = int(e)
    dodges = np.nonzero(a["edge_dodge"] >= 0)[0]
    ff = a.get("frame_flags")
    keep_d, off, r_edge, r_frame, r_k, r_place, ch_off, ch_edge = [], [0], [], [], [], [], [0], []
    r_flags = []
    for e in dodges:
        s_loc = int(round(float(a["edge_dodge_t"][e, 0]) * fps))
        # frames before the start, walking back: (edge, local frame, chain edges, placement)
        chain = [int(e)]
        place = {int(e): np.zeros(3)}
        frames = [(int(e), f) for f in range(min(s_loc, fo[e + 1] - fo[e]) - 1, -1, -1)]
        cur = int(e)
        while len(frames) < kmax:
            prv = by_end.get((int(clip[cur]), int(f0[cur])), -1)
            if prv < 0 or a["edge_dst"][prv] != a["edge_src"][cur] or a["edge_dodge"][prv] >= 0:
                break
            place[prv] = T2.compose(place[cur], T2.invert(ends[prv]))
            n = int(fo[prv + 1] - fo[prv])
            frames += [(prv, f) for f in range(n - 1, -1, -1)]
            chain.insert(0, prv)
            cur = prv
        n_here = 0
        # what the run-up from k frames before the start may do: what all its frames allow
        fl = np.array([ff[fo[x] + y] if ff is not None else a["edge_flags"][x]
                       for x, y in frames], np.uint8)
        acc = np.bitwise_and.accumulate(fl) if fl.size else fl
        for k in range(kmin, min(kmax, len(frames)) + 1):
            ed, f = frames[k - 1]
            r_flags.append(int(acc[k - 1]))
            r_edge.append(ed)
            r_frame.append(f)
            r_k.append(k)
            r_place.append(T2.to_placement(place[ed]))
            ch = chain[chain.index(ed):]
            ch_edge += ch
            ch_off.append(ch_off[-1] + len(ch))
            n_here += 1
        if n_here:
            keep_d.append(int(e))
            off.append(off[-1] + n_here)
    return (np.asarray(keep_d, np.int32), np.asarray(off, np.int32),
            np.asarray(r_edge, np.int32), np.asarray(r_frame, np.int32),
            np.asarray(r_k, np.int32), np.asarray(r_place, np.float32).reshape(-1, 4),
            np.asarray(ch_off, np.int32), np.asarray(ch_edge, np.int32),
            np.asarray(r_flags, np.uint8))


@nb.njit(cache=True)
def _windows(pos, fo, edge, frame, nxt, ends, B, step, chain_place, use_place):
    """Blend-window joint positions ``(n, S, J, 3)`` float64 starting at (edge, frame).

    Frames past an edge's end continue in ``nxt[edge]`` (placed by its end
    transform); with no continuation the last frame repeats.  Positions are
    in the starting edge's local frame, or placed by ``chain_place (n, 4)``
    when ``use_place``.
    """
    S = (B + step - 1) // step
    n = edge.shape[0]
    J = pos.shape[1]
    out = np.empty((n, S, J, 3))
    for i in range(n):
        cur = edge[i]
        base = 0
        c, sn, tx, tz = 1.0, 0.0, 0.0, 0.0
        for si in range(S):
            d = si * step
            ff = frame[i] + d - base
            nf = fo[cur + 1] - fo[cur]
            while ff >= nf and nxt[cur] >= 0:
                e0, e1, e2 = ends[cur, 0], ends[cur, 1], ends[cur, 2]
                x = c * e0 + sn * e1 + tx
                z = -sn * e0 + c * e1 + tz
                cy, sy = math.cos(e2), math.sin(e2)
                c, sn = c * cy - sn * sy, sn * cy + c * sy
                tx, tz = x, z
                base += nf
                cur = nxt[cur]
                ff = frame[i] + d - base
                nf = fo[cur + 1] - fo[cur]
            if ff > nf - 1:
                ff = nf - 1
            row = fo[cur] + ff
            for j in range(J):
                px, py, pz = pos[row, j, 0], pos[row, j, 1], pos[row, j, 2]
                qx = c * px + sn * pz + tx
                qz = -sn * px + c * pz + tz
                if use_place:
                    pc, ps = chain_place[i, 0], chain_place[i, 1]
                    out[i, si, j, 0] = pc * qx + ps * qz + chain_place[i, 2]
                    out[i, si, j, 2] = -ps * qx + pc * qz + chain_place[i, 3]
                else:
                    out[i, si, j, 0] = qx
                    out[i, si, j, 2] = qz
                out[i, si, j, 1] = py
    return out


@nb.njit(cache=True, parallel=True)
def _best_entries(win_a, calm, win_b, b_off, w, thresh, feet, foot_slack):
    """Per frame and dodge, the best run-up entry under ``thresh`` (m RMS).

    ``win_a (TF, S, J, 3)`` continuation windows (edge-local), ``win_b (R, S,
    J, 3)`` run-up windows (dodge edge frame), ``w (J,)`` joint weights.
    Returns ``k (TF, D) int16``, ``dist (TF, D) float32``, ``place (TF, D, 4)``.
    Optimal alignment: rotation about +Y and a ground translation maximising
    the weighted correlation of the point clouds (closed form).  The
    placement then keeps that rotation but moves the run-up so that the
    support foot (of ``feet``, the lower one in the continuation's first
    frame) lands where it stands in the continuation: the foot stays
    planted through the blend.  An entry whose other foot would land more
    than ``foot_slack`` metres (horizontally) from where it stands is not
    taken: it would slide across the blend.
    """
    TF, S, J, _ = win_a.shape
    D = b_off.shape[0] - 1
    R = win_b.shape[0]
    wsum = 0.0
    for j in range(J):
        wsum += w[j]
    wsum *= S
    # run-up window statistics
    bmx = np.zeros(R)
    bmz = np.zeros(R)
    bsq = np.zeros(R)
    for r in range(R):
        for s in range(S):
            for j in range(J):
                bmx[r] += w[j] * win_b[r, s, j, 0]
                bmz[r] += w[j] * win_b[r, s, j, 2]
        bmx[r] /= wsum
        bmz[r] /= wsum
        for s in range(S):
            for j in range(J):
                dx = win_b[r, s, j, 0] - bmx[r]
                dz = win_b[r, s, j, 2] - bmz[r]
                bsq[r] += w[j] * (dx * dx + dz * dz)
    kout = np.full((TF, D), -1, np.int16)
    dout = np.full((TF, D), np.inf, np.float32)
    pout = np.zeros((TF, D, 4), np.float32)
    lim = thresh * thresh * wsum
    for g in nb.prange(TF):
        if not calm[g]:
            continue
        amx = 0.0
        amz = 0.0
        for s in range(S):
            for j in range(J):
                amx += w[j] * win_a[g, s, j, 0]
                amz += w[j] * win_a[g, s, j, 2]
        amx /= wsum
        amz /= wsum
        asq = 0.0
        for s in range(S):
            for j in range(J):
                dx = win_a[g, s, j, 0] - amx
                dz = win_a[g, s, j, 2] - amz
                asq += w[j] * (dx * dx + dz * dz)
        # support foot (lower in the continuation's first sample) and the other one
        fs = -1
        fo_ = -1
        if feet.shape[0] > 0:
            fs = feet[0]
            for q in range(feet.shape[0]):
                if win_a[g, 0, feet[q], 1] < win_a[g, 0, fs, 1]:
                    fs = feet[q]
            for q in range(feet.shape[0]):
                if feet[q] != fs:
                    fo_ = feet[q]
        for d in range(D):
            best = np.inf
            bk = -1
            bc = 1.0
            bs = 0.0
            for r in range(b_off[d], b_off[d + 1]):
                P = 0.0
                Q = 0.0
                Y = 0.0
                for s in range(S):
                    for j in range(J):
                        ax = win_a[g, s, j, 0] - amx
                        az = win_a[g, s, j, 2] - amz
                        bx = win_b[r, s, j, 0] - bmx[r]
                        bz = win_b[r, s, j, 2] - bmz[r]
                        dy = win_a[g, s, j, 1] - win_b[r, s, j, 1]
                        P += w[j] * (ax * bx + az * bz)
                        Q += w[j] * (ax * bz - az * bx)
                        Y += w[j] * dy * dy
                m = math.sqrt(P * P + Q * Q)
                d2 = asq + bsq[r] - 2.0 * m + Y
                if d2 >= best or d2 > lim:
                    continue
                c_, s_ = (P / m, Q / m) if m > 0 else (1.0, 0.0)
                if fo_ >= 0:
                    # the other foot of the run-up, aligned with the support feet together
                    ox = win_b[r, 0, fo_, 0] - win_b[r, 0, fs, 0]
                    oz = win_b[r, 0, fo_, 2] - win_b[r, 0, fs, 2]
                    px = win_a[g, 0, fs, 0] + c_ * ox + s_ * oz
                    pz = win_a[g, 0, fs, 2] - s_ * ox + c_ * oz
                    if math.sqrt((px - win_a[g, 0, fo_, 0]) ** 2
                                 + (pz - win_a[g, 0, fo_, 2]) ** 2) > foot_slack:
                        continue
                best = d2
                bk = r - b_off[d]
                bc = c_
                bs = s_
            if bk >= 0 and best <= lim:
                r = b_off[d] + bk
                kout[g, d] = bk
                dout[g, d] = math.sqrt(max(best, 0.0) / wsum)
                # t = anchor_a - R anchor_b, R(x, z) = (c x + s z, -s x + c z)
                ax_, az_, bx_, bz_ = amx, amz, bmx[r], bmz[r]
                if fs >= 0:
                    ax_, az_ = win_a[g, 0, fs, 0], win_a[g, 0, fs, 2]
                    bx_, bz_ = win_b[r, 0, fs, 0], win_b[r, 0, fs, 2]
                pout[g, d, 0] = bc
                pout[g, d, 1] = bs
                pout[g, d, 2] = ax_ - (bc * bx_ + bs * bz_)
                pout[g, d, 3] = az_ - (-bs * bx_ + bc * bz_)
    return kout, dout, pout


def attach_entries(graph, config=None) -> dict:
    """Compute the reactive-entry arrays (module docstring) into ``graph.arrays``.

    ``config``: a :class:`~dodge.graph.config.GraphConfig` (default: the
    graph's own build settings, else the defaults).  Returns statistics.
    """
    if config is None:
        d = dict(graph.meta.get("config") or {})
        fields = GraphConfig.__dataclass_fields__
        kw = {k: v for k, v in d.items() if k in fields}
        if "end_effectors" in kw:
            kw["end_effectors"] = tuple(kw["end_effectors"])
        config = GraphConfig(**kw)
    a = graph.arrays
    fps = float(graph.fps)
    K = int(graph.meta.get("window_frames", config.window_frames(fps)))
    B = max(2, int(round(config.entry_blend_s * fps)))
    kmax = max(B, int(round(config.entry_runup_s * fps)))
    kmin = max(1, int(round(config.entry_min_runup_s * fps)))
    step = max(1, int(round(fps / 30.0)))
    nxt = next_edges(a, K)
    calm = calm_frames(a, fps, config.action_margin_s)
    (dedge, off, r_edge, r_frame, r_k, r_place, ch_off, ch_edge,
     r_flags) = _runups(a, fps, kmin, kmax)
    # float32 (exact in the float64 kernels), cached on the graph: no float64 copy
    pos = graph.local_positions()
    fo = a["frame_offsets"]
    ends = a["edge_end"].astype(np.float64)
    TF = int(fo[-1])
    J = pos.shape[1]
    sk = graph.skeleton
    if config.joint_weights:
        w = np.array([float(config.joint_weights.get(n, 1.0)) for n in sk.names])
    else:
        w = np.ones(J)
    edge_of = np.repeat(np.arange(len(fo) - 1, dtype=np.int64), np.diff(fo))
    local = np.arange(TF, dtype=np.int64) - fo[edge_of]
    fo64 = fo.astype(np.int64)
    win_b = _windows(pos, fo64, r_edge.astype(np.int64), r_frame.astype(np.int64), nxt, ends, B,
                     step, r_place.astype(np.float64), True)
    D = len(dedge)
    k = np.full((TF, D), -1, np.int16)
    dist = np.full((TF, D), np.inf, np.float32)
    place = np.zeros((TF, D, 4), np.float32)
    n_any = n_sum = 0
    if D:
        feet = np.array([sk.index(nm) for nm in ("LeftFoot", "RightFoot", "LeftAnkle",
                                                  "RightAnkle", "lfoot", "rfoot")
                         if sk.has(nm)][:2], np.int64)
        # by blocks of frames: the continuation windows (float64, S x J x 3 per
        # frame) and the kernel's (rows, D) results only ever hold one block
        rows = max(1024, (1 << 21) // D)
        for g0 in range(0, TF, rows):
            g1 = min(TF, g0 + rows)
            win_a = _windows(pos, fo64, edge_of[g0:g1], local[g0:g1], nxt, ends, B, step,
                             np.zeros((1, 4)), False)
            kb, db, pb = _best_entries(win_a, calm[g0:g1], win_b, off, w,
                                       float(config.entry_threshold), feet,
                                       float(config.entry_foot_slack))
            k[g0:g1], dist[g0:g1], place[g0:g1] = kb, db, pb
            has = kb[calm[g0:g1]] >= 0
            n_any += int(has.any(axis=1).sum())
            n_sum += int(has.sum())
            del win_a, kb, db, pb, has
    a.update(entry_dodge_edge=dedge, runup_offsets=off, runup_edge=r_edge, runup_frame=r_frame,
             runup_k=r_k, runup_place=r_place, runup_flags=r_flags, runup_chain_offsets=ch_off,
             runup_chain_edge=ch_edge, entry_k=k, entry_dist=dist,
             entry_place=place, edge_next=nxt, frame_calm=calm)
    graph.meta["entries"] = dict(blend_frames=B, runup_frames=kmax,
                                 threshold=float(config.entry_threshold))
    n_calm = int(calm.sum())
    return dict(dodges=int(len(dedge)), runup_frames=int(len(r_edge)),
                calm_frames=n_calm, frames=TF,
                share_calm_with_entry=n_any / n_calm if n_calm else 0.0,
                mean_dodges_per_frame=n_sum / n_calm if n_calm else 0.0)
