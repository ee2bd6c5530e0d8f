"""The numba back end of the region-engine kernels (CPU, multi-threaded).

Why this module exists: it is the fast CPU path when no OpenCL device is
present (DESIGN.md §5) and the fallback of ``get_backend("auto")``.  It
implements exactly the rules of :mod:`dodge.backends.numpy_ref` (the
specification) for DESIGN.md §4 "Regions and slab masks", "Pruning" and the
Vd distance of "Evaluation".

Bit-exactness: every value that decides a bit is float32 and evaluated in the
specification's order (numba does not contract ``a*b + c`` into a fused
multiply-add unless ``fastmath`` is on, which it is not here).  Constants are
``np.float32`` module globals: a Python float literal would promote the whole
expression to float64 and change the bits.

Work split: ``prange`` over blocks of pairs (sets); each block owns one
scratch mask, and for every pair only the words its attack touched are
AND-ed, popcounted and cleared again, so the per-pair cost follows the
attack's size, not the mask's.  Popcount is LLVM's ``ctpop`` (one
instruction on x86-64 with POPCNT).

Thread safety: calls are serialised by a module lock (numba's default
``workqueue`` threading layer must not be entered from two threads at once;
each call is already parallel inside).  Distances are computed in float64.
"""
from __future__ import annotations

import math
import threading

import numpy as np
from numba import config, njit, prange

from ..geometry.masks import MaskTables
from . import _distance_numba
from .numpy_ref import mark_capped, mark_stopped

__all__ = ["NumbaBackend"]

ZERO = np.float32(0.0)
HALF = np.float32(0.5)
MARG = np.float32(1e-5)
_lock = threading.Lock()

if config.DISABLE_JIT:  # pragma: no cover - exercised by the NUMBA_DISABLE_JIT coverage run
    def _popc(x):
        return int(x).bit_count()
else:
    from numba import types
    from numba.core.extending import intrinsic

    @intrinsic
    def _ctpop32(typingctx, x):
        sig = types.uint32(types.uint32)

        def codegen(context, builder, signature, args):
            return builder.ctpop(args[0])

        return sig, codegen

    @njit(cache=True, inline="always")
    def _popc(x):
        return np.int64(_ctpop32(np.uint32(x)))


@njit(cache=True, inline="always")
def _cand(c, r, inv_pixel, offset, res):
    """Conservative pixel range (float32), as :func:`dodge.geometry.masks.candidate_range`."""
    marg = HALF + MARG * ((abs(c) + r) * inv_pixel + np.float32(res))
    lo = math.floor((c - r) * inv_pixel + offset - marg)
    hi = math.ceil((c + r) * inv_pixel + offset + marg)
    return max(lo, 0), min(hi, res - 1)


@njit(cache=True, inline="always")
def _hit(ix, xc, cx, dz2, dd, rr):
    dx = xc[ix] - cx
    return (dx * dx + dz2) + dd <= rr


@njit(cache=True, inline="always")
def _clampi(v, lo, hi):
    """``v`` (float) clamped to ``[lo, hi]`` before the conversion to int."""
    return int(min(max(v, np.float32(lo)), np.float32(hi)))


@njit(cache=True)
def _anchor(xc, cx, inv_pixel, offset, res):
    """Column whose centre is nearest ``cx`` (argmin of ``|xc[ix] - cx|`` in float32)."""
    e = _clampi(math.floor(cx * inv_pixel + offset + HALF), 0, res - 1)
    best = e
    bd = abs(xc[e] - cx)
    if e > 0 and abs(xc[e - 1] - cx) < bd:
        best = e - 1
        bd = abs(xc[e - 1] - cx)
    if e < res - 1 and abs(xc[e + 1] - cx) < bd:
        best = e + 1
    return best


@njit(cache=True, inline="always")
def _fill(mask, s, b0, b1):
    """Set bits ``b0..b1`` (inclusive) of slab ``s``."""
    w0 = b0 >> 5
    w1 = b1 >> 5
    lo = (0xFFFFFFFF << (b0 & 31)) & 0xFFFFFFFF
    hi = 0xFFFFFFFF >> (31 - (b1 & 31))
    if w0 == w1:
        mask[s, w0] = mask[s, w0] | np.uint32(lo & hi)
    else:
        mask[s, w0] = mask[s, w0] | np.uint32(lo)
        for w in range(w0 + 1, w1):
            mask[s, w] = np.uint32(0xFFFFFFFF)
        mask[s, w1] = mask[s, w1] | np.uint32(hi)


@njit(cache=True, inline="always")
def _mark(mask, cx, cy, cz, r, xc, zc, yb, inv_pixel, offset, res, tlo, thi):
    """OR one float32 sphere (mask frame) into ``mask (n_slabs, W)``; widen touched ranges.

    Along a row the exact test is monotone in ``|xc[ix] - cx|`` (every
    rounding step is monotone), so the set pixels form one run around the
    anchor column: its ends are found from a sqrt estimate corrected by the
    exact test, and the run is filled word by word.  The bits are those of
    testing every pixel.
    """
    rr = r * r
    xlo, xhi = _cand(cx, r, inv_pixel, offset, res)
    if xlo > xhi:
        return
    zlo, zhi = _cand(cz, r, inv_pixel, offset, res)
    if zlo > zhi:
        return
    m = _anchor(xc, cx, inv_pixel, offset, res)
    dm = xc[m] - cx
    dm2 = dm * dm
    fm = np.float32(m)
    flast = np.float32(res - 1)
    for s in range(mask.shape[0]):
        ylo = yb[s]
        yhi = yb[s + 1]
        if cy < ylo:
            d = ylo - cy
        elif cy > yhi:
            d = cy - yhi
        else:
            d = ZERO
        dd = d * d
        if dd > rr:
            continue
        for iz in range(zlo, zhi + 1):
            dz = zc[iz] - cz
            dz2 = dz * dz
            if not ((dm2 + dz2) + dd <= rr):  # the anchor pixel: the row's best chance
                continue
            hw = np.sqrt(max(rr - dd - dz2, ZERO))
            L = int(min(max(np.ceil((cx - hw) * inv_pixel + offset), ZERO), fm))
            if _hit(L, xc, cx, dz2, dd, rr):
                while L > 0 and _hit(L - 1, xc, cx, dz2, dd, rr):
                    L -= 1
            else:
                while not _hit(L, xc, cx, dz2, dd, rr):
                    L += 1
            R = int(min(max(np.floor((cx + hw) * inv_pixel + offset), fm), flast))
            if _hit(R, xc, cx, dz2, dd, rr):
                while R < res - 1 and _hit(R + 1, xc, cx, dz2, dd, rr):
                    R += 1
            else:
                while not _hit(R, xc, cx, dz2, dd, rr):
                    R -= 1
            _fill(mask, s, iz * res + L, iz * res + R)
        wlo = (zlo * res + xlo) >> 5
        whi = (zhi * res + xhi) >> 5
        tlo[s] = min(tlo[s], wlo)
        thi[s] = max(thi[s], whi)


@njit(cache=True, inline="always")
def _place(p, x, z):
    c = p[0]
    s = p[1]
    return (c * x + s * z) + p[2], ((-s) * x + c * z) + p[3]


@njit(cache=True, parallel=True)
def _rasterise(spheres, set_offsets, placements, xc, zc, yb, inv_pixel, offset, res, out):
    S = placements.shape[0]
    n_slabs = out.shape[1]
    for k in prange(S):
        tlo = np.zeros(n_slabs, np.int64)
        thi = np.zeros(n_slabs, np.int64)
        pl = placements[k]
        for i in range(set_offsets[k], set_offsets[k + 1]):
            cx, cz = _place(pl, spheres[i, 0], spheres[i, 2])
            _mark(out[k], cx, spheres[i, 1], cz, spheres[i, 3], xc, zc, yb, inv_pixel, offset,
                  res, tlo, thi)


@njit(cache=True, parallel=True)
def _pair_overlap(att, att_off, body, avoid, pa, pm, pp, pw, xc, zc, yb, inv_pixel, offset,
                  res, out_b, out_v, out_a, block):
    P = pa.shape[0]
    n_slabs = body.shape[1]
    W = body.shape[2]
    nblk = (P + block - 1) // block
    for blk in prange(nblk):
        mask = np.zeros((n_slabs, W), np.uint32)
        tlo = np.empty(n_slabs, np.int64)
        thi = np.empty(n_slabs, np.int64)
        for p in range(blk * block, min(P, (blk + 1) * block)):
            for s in range(n_slabs):
                tlo[s] = W
                thi[s] = -1
            a = pa[p]
            pl = pp[p]
            t0 = pw[p, 0]
            t1 = pw[p, 1]
            for k in range(att_off[a], att_off[a + 1]):
                t = att[k, 4]
                if t < t0 or t > t1:
                    continue
                cx, cz = _place(pl, att[k, 0], att[k, 2])
                _mark(mask, cx, att[k, 1], cz, att[k, 3], xc, zc, yb, inv_pixel, offset, res,
                      tlo, thi)
            m = pm[p]
            for s in range(n_slabs):
                nb = 0
                nv = 0
                na = 0
                for w in range(tlo[s], thi[s] + 1):
                    v = mask[s, w]
                    if v != 0:
                        na += _popc(v)
                        nb += _popc(v & body[m, s, w])
                        nv += _popc(v & avoid[m, s, w])
                        mask[s, w] = 0
                out_b[p, s] = nb
                out_v[p, s] = nv
                out_a[p, s] = na


@njit(cache=True, parallel=True)
def _frame_bounds(es, out):
    """Bounding sphere of each frame's body spheres: ``out (TF, 4)`` float64 centre, radius."""
    TF = es.shape[0]
    B = es.shape[1]
    for f in prange(TF):
        cx = 0.0
        cy = 0.0
        cz = 0.0
        for b in range(B):
            cx += es[f, b, 0]
            cy += es[f, b, 1]
            cz += es[f, b, 2]
        cx /= max(B, 1)
        cy /= max(B, 1)
        cz /= max(B, 1)
        R = 0.0
        for b in range(B):
            d = math.sqrt((es[f, b, 0] - cx) ** 2 + (es[f, b, 1] - cy) ** 2
                          + (es[f, b, 2] - cz) ** 2) + es[f, b, 3]
            R = max(R, d)
        out[f, 0] = cx
        out[f, 1] = cy
        out[f, 2] = cz
        out[f, 3] = R * (1.0 + 1e-6) + 1e-6


@njit(cache=True, parallel=True)
def _block_bounds(es, blk, out):
    """Bounding sphere of each block of ``blk`` consecutive body spheres, per frame.

    ``out (TF, nblk, 4)`` float64 centre, radius (padded outwards by a relative
    and an absolute 1e-6 so rounding never makes a bound too tight).
    """
    TF = es.shape[0]
    B = es.shape[1]
    nblk = out.shape[1]
    for f in prange(TF):
        for i in range(nblk):
            b0 = i * blk
            b1 = min(B, b0 + blk)
            cx = 0.0
            cy = 0.0
            cz = 0.0
            for b in range(b0, b1):
                cx += es[f, b, 0]
                cy += es[f, b, 1]
                cz += es[f, b, 2]
            m = max(b1 - b0, 1)
            cx /= m
            cy /= m
            cz /= m
            R = 0.0
            for b in range(b0, b1):
                d = math.sqrt((es[f, b, 0] - cx) ** 2 + (es[f, b, 1] - cy) ** 2
                              + (es[f, b, 2] - cz) ** 2) + es[f, b, 3]
                R = max(R, d)
            out[f, i, 0] = cx
            out[f, i, 1] = cy
            out[f, i, 2] = cz
            out[f, i, 3] = R * (1.0 + 1e-6) + 1e-6


@njit(cache=True)
def _edge_bounds(fb, e_off, out):
    """Bounding sphere of each edge's frames, from the frame bounds ``fb (TF, 4)``:
    ``out (E, 4)`` float64 centre (edge-local), radius (padded like the frame bounds)."""
    E = e_off.shape[0] - 1
    for e in range(E):
        lo = e_off[e]
        hi = e_off[e + 1]
        if hi <= lo:
            out[e, 0] = 0.0
            out[e, 1] = 0.0
            out[e, 2] = 0.0
            out[e, 3] = np.inf
            continue
        cx = 0.0
        cy = 0.0
        cz = 0.0
        for f in range(lo, hi):
            cx += fb[f, 0]
            cy += fb[f, 1]
            cz += fb[f, 2]
        cx /= hi - lo
        cy /= hi - lo
        cz /= hi - lo
        R = 0.0
        for f in range(lo, hi):
            d = math.sqrt((fb[f, 0] - cx) ** 2 + (fb[f, 1] - cy) ** 2
                          + (fb[f, 2] - cz) ** 2) + fb[f, 3]
            R = max(R, d)
        out[e, 0] = cx
        out[e, 1] = cy
        out[e, 2] = cz
        out[e, 3] = R * (1.0 + 1e-6) + 1e-6


@njit(cache=True, inline="always")
def _locate(att, k, slo, shi, st0, se, e_off, sf0, srate, jhint):
    """Segment, frames and weight of attack sphere ``k`` on a pair's timeline.

    The segment is the last with ``seg_t0 <= t`` (the first if none).  Attack
    times are non-decreasing, so the search walks forward from ``jhint`` (the
    previous sphere's segment) and falls back to a binary search otherwise.
    """
    t = np.float64(att[k, 4])
    j = jhint
    if j < slo or j >= shi or st0[j] > att[k, 4]:
        lo = slo + 1
        hi = shi
        while lo < hi:
            mid = (lo + hi) // 2
            if st0[mid] <= att[k, 4]:
                lo = mid + 1
            else:
                hi = mid
        j = lo - 1
    else:
        while j + 1 < shi and st0[j + 1] <= att[k, 4]:
            j += 1
    e = se[j]
    row0 = e_off[e]
    nf = e_off[e + 1] - row0
    f = np.float64(sf0[j]) + (t - np.float64(st0[j])) * np.float64(srate[j])
    f = min(max(f, 0.0), nf - 1.0)
    i0 = math.floor(f)
    w = f - i0
    i1 = min(i0 + 1, nf - 1)
    return j, row0 + i0, row0 + i1, w


@njit(cache=True, inline="always")
def _frame_bound_placed(g0, g1, w, pl, bounds):
    """The body's bounding sphere between frames ``g0`` and ``g1`` (weight ``w``), placed by
    ``pl``: ``(x, y, z, radius)`` in the query frame.  Valid for every interpolated body
    sphere: the interpolated centre, grown by the larger radius and the centres' gap."""
    c, s, tx, tz = np.float64(pl[0]), np.float64(pl[1]), np.float64(pl[2]), np.float64(pl[3])
    bx = (1.0 - w) * bounds[g0, 0] + w * bounds[g1, 0]
    by = (1.0 - w) * bounds[g0, 1] + w * bounds[g1, 1]
    bz = (1.0 - w) * bounds[g0, 2] + w * bounds[g1, 2]
    bR = max(bounds[g0, 3], bounds[g1, 3]) + math.sqrt(
        (bounds[g1, 0] - bounds[g0, 0]) ** 2 + (bounds[g1, 1] - bounds[g0, 1]) ** 2
        + (bounds[g1, 2] - bounds[g0, 2]) ** 2)
    return c * bx + s * bz + tx, by, -s * bx + c * bz + tz, bR


@njit(cache=True, inline="always")
def _bound_exceeds(att, k, g0, g1, w, pl, bounds, lim):
    """Whether sphere ``k``'s distance to the frame bound (a lower bound of its distance to
    the body) exceeds ``lim``, decided on squared distances (no sqrt)."""
    BX, by, BZ, bR = _frame_bound_placed(g0, g1, w, pl, bounds)
    m = lim + bR + att[k, 3]
    return m < 0.0 or ((att[k, 0] - BX) ** 2 + (att[k, 1] - by) ** 2
                       + (att[k, 2] - BZ) ** 2) > m * m


@njit(cache=True, inline="always")
def _body_min_blocked(att, k, g0, g1, w, pl, es, bb, blk, thresh):
    """:func:`_body_min` over the blocks of body spheres that can come within ``thresh``.

    A block is skipped when the distance to its interpolated bounding sphere
    (a lower bound of every sphere in it: the interpolated spheres stay inside
    the interpolated bound) exceeds ``thresh``; the others are scanned in body
    sphere order, so the first-minimum rule is kept for every sphere that can
    reach ``thresh``.  Returns ``(inf, -1)`` when every block is skipped.
    """
    c, s, tx, tz = np.float64(pl[0]), np.float64(pl[1]), np.float64(pl[2]), np.float64(pl[3])
    ax = np.float64(att[k, 0])
    ay = np.float64(att[k, 1])
    az = np.float64(att[k, 2])
    ar = np.float64(att[k, 3])
    B = es.shape[1]
    best = np.inf
    bbest = -1
    for i in range(bb.shape[1]):
        x = (1.0 - w) * bb[g0, i, 0] + w * bb[g1, i, 0]
        y = (1.0 - w) * bb[g0, i, 1] + w * bb[g1, i, 1]
        z = (1.0 - w) * bb[g0, i, 2] + w * bb[g1, i, 2]
        R = (1.0 - w) * bb[g0, i, 3] + w * bb[g1, i, 3]
        X = c * x + s * z + tx
        Z = -s * x + c * z + tz
        # skip when sqrt(D2) - ar - R > min(thresh, best + 1e-6), without the sqrt
        m = min(thresh, best + 1e-6) + ar + R
        if m < 0.0 or (ax - X) ** 2 + (ay - y) ** 2 + (az - Z) ** 2 > m * m:
            continue
        for b in range(i * blk, min(B, (i + 1) * blk)):
            x = (1.0 - w) * es[g0, b, 0] + w * es[g1, b, 0]
            y = (1.0 - w) * es[g0, b, 1] + w * es[g1, b, 1]
            z = (1.0 - w) * es[g0, b, 2] + w * es[g1, b, 2]
            r = (1.0 - w) * es[g0, b, 3] + w * es[g1, b, 3]
            X = c * x + s * z + tx
            Z = -s * x + c * z + tz
            dist = math.sqrt((ax - X) ** 2 + (ay - y) ** 2 + (az - Z) ** 2) - ar - r
            if dist < best:
                best = dist
                bbest = b
    return best, bbest


@njit(cache=True, parallel=True)
def _pair_min_distance(att, att_off, es, e_off, s_off, se, st0, sf0, srate, sp, pa,
                       dmin, tmin, bidx, aidx, bounds, bblocks, blk, stop, caps, ebounds):
    """Exact minimum per pair, evaluating as little as the bounds allow.

    1. a coarse lower bound of every attack sphere: its distance to the
       bounding sphere of its segment's whole edge (``ebounds``, placed once
       per segment; no frame lookup);
    2. the sphere of the smallest coarse bound is evaluated first;
    3. every other sphere whose coarse bound can still beat (or tie) the best
       is located on its frames; if its frame bound (``bounds``) can too, it
       is evaluated, over only the blocks of body spheres whose own bound can
       (``bblocks``, ``blk`` spheres each).
    Exact: the same minimum and the same first-minimum tie rule, in (attack
    row, body sphere) order, as the reference (every sphere pair that reaches
    the minimum is evaluated, whatever the order).  A pair stops at the first
    distance below ``stop`` (-inf: never); ``mark_stopped`` then reports it as
    below.  ``caps (P,)`` (inf: none): spheres and blocks whose bound exceeds
    the pair's cap (plus 1e-6 m) are never evaluated, so the minimum is exact
    whenever it is within that; ``mark_capped`` then reports every pair beyond
    its cap as ``+inf``, on the float32 distances, exactly as the reference."""
    P = pa.shape[0]
    B = es.shape[1]
    for p in prange(P):
        a = pa[p]
        slo = s_off[p]
        shi = s_off[p + 1]
        k0 = att_off[a]
        n = att_off[a + 1] - k0
        cap = caps[p]
        best = np.inf
        bt = np.nan
        bb = -1
        bk = -1
        if B > 0 and n > 0:
            # 1. coarse bounds: segments walked forward (attack times are non-decreasing)
            lbs = np.empty(n)
            kstar = k0
            j = slo
            cx, cy, cz, cr = _edge_bound_placed(ebounds, se[j], sp[j])
            for k in range(k0, k0 + n):
                jj = j
                if st0[jj] > att[k, 4] and jj > slo:
                    jj = slo                  # out of order: start again (exact either way)
                while jj + 1 < shi and st0[jj + 1] <= att[k, 4]:
                    jj += 1
                if jj != j:
                    j = jj
                    cx, cy, cz, cr = _edge_bound_placed(ebounds, se[j], sp[j])
                lb = (math.sqrt((att[k, 0] - cx) ** 2 + (att[k, 1] - cy) ** 2
                                + (att[k, 2] - cz) ** 2) - cr - att[k, 3])
                lbs[k - k0] = lb
                if lb < lbs[kstar - k0]:
                    kstar = k
            # 2. the most promising sphere first
            if lbs[kstar - k0] <= cap + 1e-6:
                j, g0, g1, w = _locate(att, kstar, slo, shi, st0, se, e_off, sf0, srate, slo)
                best, bb = _body_min_blocked(att, kstar, g0, g1, w, sp[j], es, bblocks, blk,
                                             cap + 1e-6)
                if bb >= 0:
                    bk = kstar
                # 3. the others that can still reach the best
                j = slo
                for k in range(k0, k0 + n):
                    if best < stop:
                        break
                    lim = min(best, cap) + 1e-6
                    if k == kstar or lbs[k - k0] > lim:
                        continue
                    j, g0, g1, w = _locate(att, k, slo, shi, st0, se, e_off, sf0, srate, j)
                    if _bound_exceeds(att, k, g0, g1, w, sp[j], bounds, lim):
                        continue
                    d, b = _body_min_blocked(att, k, g0, g1, w, sp[j], es, bblocks, blk, lim)
                    if b >= 0 and (d < best or (d == best and k < bk)):
                        best = d
                        bb = b
                        bk = k
            if bk >= 0:
                bt = np.float64(att[bk, 4])
        if best < stop:                  # stopped (or exact) below stop: reported as such
            best = -np.inf
            bt = np.nan
            bb = -1
            bk = -1
        dmin[p] = best
        tmin[p] = bt
        bidx[p] = bb
        aidx[p] = bk


@njit(cache=True, inline="always")
def _edge_bound_placed(ebounds, e, pl):
    """Edge ``e``'s bounding sphere placed by ``pl`` (edge-local → query frame)."""
    c, s, tx, tz = np.float64(pl[0]), np.float64(pl[1]), np.float64(pl[2]), np.float64(pl[3])
    x = ebounds[e, 0]
    z = ebounds[e, 2]
    return c * x + s * z + tx, ebounds[e, 1], -s * x + c * z + tz, ebounds[e, 3]


# Serial twins of the parallel kernels (the same Python bodies; ``prange`` runs as
# ``range``).  Small launches (a single game-loop query) go here: starting the
# thread pool costs more than the work, and on a loaded machine far more.
def _serial(f):
    """The serial twin of a parallel kernel (plain Python under NUMBA_DISABLE_JIT=1); it
    releases the GIL, so threads of :func:`serial_here` run it side by side."""
    return njit(cache=True, nogil=True)(getattr(f, "py_func", f))


_pair_overlap_serial = _serial(_pair_overlap)
_pair_min_distance_serial = _serial(_pair_min_distance)
_rasterise_serial = _serial(_rasterise)

#: launches with fewer pairs (sets) than this run serially
SERIAL_BELOW = 64

_here = threading.local()


class serial_here:
    """Context manager: numba launches of this thread use the serial twins (no lock, no
    thread pool), for callers that run their own threads, one per core
    (:meth:`dodge.search.engine.Engine.dodge_batch` on large batches)."""

    def __enter__(self):
        self._old = getattr(_here, "serial", False)
        _here.serial = True
        return self

    def __exit__(self, *exc):
        _here.serial = self._old
        return False


def in_serial_thread() -> bool:
    """Whether this thread is inside :class:`serial_here`."""
    return getattr(_here, "serial", False)


def _launch(fn_par, fn_ser, n, *args):
    """Run the parallel kernel (under the process-wide lock: numba's thread pool is not
    re-entrant) or, for small launches and in :class:`serial_here` threads, its twin."""
    if n < SERIAL_BELOW or getattr(_here, "serial", False):
        fn_ser(*args)
    else:
        with _lock:
            fn_par(*args)
#: body spheres per bounding block in pair_min_distance (consecutive spheres lie on one limb)
SPHERE_BLOCK = 6


class NumbaBackend:
    """numba implementation; methods take validated arrays and :class:`MaskTables`.

    Parameters
    ----------
    block : int
        Pairs per parallel task of ``pair_overlap`` (each task reuses one
        scratch mask).
    """

    name = "numba"

    def __init__(self, block: int = 32):
        self.block = int(block)
        self._bounds_cache = (None, None)

    def _bounds(self, es, e_off):
        """Bounding spheres of ``es``: per frame (whole body, and blocks of
        :data:`SPHERE_BLOCK` spheres) and per edge (``e_off`` CSR), cached for the
        last arrays seen (the graph's)."""
        key, val = self._bounds_cache
        k = (id(es), es.shape, es.ctypes.data, id(e_off), e_off.shape, e_off.ctypes.data)
        if key != k:
            whole = np.empty((es.shape[0], 4), np.float64)
            _frame_bounds(es, whole)
            blocks = np.empty((es.shape[0], max(1, -(-es.shape[1] // SPHERE_BLOCK)), 4))
            _block_bounds(es, SPHERE_BLOCK, blocks)
            edges = np.empty((len(e_off) - 1, 4), np.float64)
            _edge_bounds(whole, np.asarray(e_off, np.int64), edges)
            val = (whole, blocks, edges)
            self._bounds_cache = (k, val)
        return val

    def describe(self) -> str:
        from numba import get_num_threads
        return f"numba (parallel, {get_num_threads()} threads)"

    def rasterise(self, spheres, set_offsets, placements, tab: MaskTables) -> np.ndarray:
        out = np.zeros((len(placements), tab.n_slabs, tab.words), dtype=np.uint32)
        _launch(_rasterise, _rasterise_serial, len(placements), spheres, set_offsets,
                placements, tab.xc, tab.zc, tab.yb, tab.inv_pixel, tab.offset, tab.res, out)
        return out

    def pair_overlap(self, att, att_off, body, avoid, pa, pm, pp, pw, tab: MaskTables) -> dict:
        P = len(pa)
        out = {k: np.zeros((P, tab.n_slabs), dtype=np.int32) for k in ("body", "avoid", "attack")}
        _launch(_pair_overlap, _pair_overlap_serial, P, att, att_off, body, avoid, pa, pm, pp,
                pw, tab.xc, tab.zc, tab.yb, tab.inv_pixel, tab.offset, tab.res, out["body"],
                out["avoid"], out["attack"], self.block)
        return out

    def pair_min_distance(self, att, att_off, es, e_off, s_off, se, st0, sf0, srate, sp, pa,
                          stop_below=None, caps=None):
        P = len(pa)
        caps = (np.full(P, np.inf) if caps is None
                else np.ascontiguousarray(caps, np.float64))
        dmin = np.empty(P, np.float32)
        tmin = np.empty(P, np.float32)
        bidx = np.empty(P, np.int32)
        aidx = np.empty(P, np.int32)
        bounds, blocks, edges = self._bounds(es, e_off)
        _launch(_pair_min_distance, _pair_min_distance_serial, P, att, att_off, es, e_off,
                s_off, se, st0, sf0, srate, sp, pa, dmin, tmin, bidx, aidx, bounds, blocks,
                SPHERE_BLOCK, -np.inf if stop_below is None else np.float64(stop_below), caps,
                edges)
        return mark_capped(mark_stopped((dmin, tmin, bidx, aidx), stop_below), caps)

    def frame_distance(self, p) -> np.ndarray:
        """Kovar frame distances of a prepared block (:class:`dodge.graph.distance._Prepared`):
        BLAS cross sums + numba diagonal windowing, by strips
        (:func:`dodge.backends._distance_numba.run`; it runs its own worker threads
        and numba ``nogil`` calls, so it does not take the module lock)."""
        return _distance_numba.run(p)
