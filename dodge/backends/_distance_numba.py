"""numba kernels of the Kovar frame distance matrix and its local minima.

Why a separate module: :mod:`dodge.graph.distance` holds the input checks
and prepares the blocks; :meth:`dodge.backends.numpy_ref.NumpyBackend.frame_distance`
is the specification.  This file holds only the compiled loops of the
``"numba"`` back end (:meth:`dodge.backends.numba_be.NumbaBackend.frame_distance`
calls :func:`run`; DESIGN.md §4 "Motion graph", §5) and of the local minimum
search of :mod:`dodge.graph.transitions`, so that importing those modules
compiles nothing.  It lives in :mod:`dodge.backends` (it was
``dodge/graph/_distance_numba.py``) so that the frame distance has the one
back-end registry of the region kernels, and the back ends import nothing of
the graph layer above them (issue 13).

The frame pair cross sums are matrix products and stay with BLAS (NumPy):
hand-written numba loops were much slower per core (the figure is in
``docs/large-builds.md``, "How the transition scan works").  What numba does is
the part BLAS cannot: the window sums along diagonals, fused with Kovar's
closed form, and the neighbourhood minimum filter.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit, prange


@njit(nogil=True, cache=True)
def window_rows(s2, syy, wk, uniform, direct_first, row0, group, carry, mxa, mza, ca, mxb,
                mzb, cb, inv_w, out):  # pragma: no cover - compiled
    """Window the cross sums along diagonals, O(1) per window pair, and finish
    Kovar's closed form, for ``n = out.shape[0]`` consecutive rows.

    ``s2 (n+K, 2*MB)`` float64 holds, per frame row, ``Sxx`` in columns
    ``[0, MB)`` and ``Sxz`` in ``[MB, 2 MB)``; ``syy (n+K, MB)`` holds ``Syy``
    (``MB = NB + K - 1``).  Buffer row ``b`` is frame row ``f0 - 1 + b``
    where ``f0`` is the first output row's window start: output row ``r``
    sums buffer rows ``r+1 .. r+K`` and, rolling, adds row ``r+K`` and drops
    row ``r``.  With uniform weights ``wk`` the window sums roll along each
    diagonal (``U[i, j] = U[i-1, j-1] + S[i+K-1, j+K-1] - S[i-1, j-1]``,
    float64), re-anchored by a direct ``K``-term row where ``(row0 + r) % group
    == 0``, on the first row when ``direct_first`` and in column 0; otherwise every row
    is summed directly (O(K)).  ``carry (3, NB)`` float64 holds the unweighted
    window sums ``Uxx, Uxz, Uyy`` of the row before the first (read when not
    ``direct_first``) and gets those of the last row (uniform weights only).
    ``mxa, mza, ca (n,)``, ``mxb, mzb, cb (NB,)``, ``inv_w``: as in
    ``distance._Prepared``.  Writes ``out (n, NB)`` float32 RMS metres.
    """
    n, NB = out.shape
    K = wk.shape[0]
    MB = NB + K - 1
    cur = np.empty((3, NB))
    prev = np.empty((3, NB))
    if not direct_first:
        prev[:, :] = carry
    for r in range(n):
        ww = wk[0] if uniform else 1.0
        xa = mxa[r]
        za = mza[r]
        cr = ca[r]
        orow = out[r]
        c0 = cur[0]
        c1 = cur[1]
        c2 = cur[2]
        if (not uniform) or (r == 0 and direct_first) or (row0 + r) % group == 0:
            # direct: all K terms (weighted when not uniform; then finish with ww = 1)
            for j in range(NB):
                c0[j] = 0.0
                c1[j] = 0.0
                c2[j] = 0.0
            for k in range(K):
                wt = 1.0 if uniform else wk[k]
                rx = s2[r + 1 + k]
                ry = syy[r + 1 + k]
                for j in range(NB):
                    c0[j] += wt * rx[j + k]
                    c1[j] += wt * rx[MB + j + k]
                    c2[j] += wt * ry[j + k]
            j1 = 0
        else:
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            for k in range(K):  # column 0 starts a diagonal: direct
                a0 += s2[r + 1 + k, k]
                a1 += s2[r + 1 + k, MB + k]
                a2 += syy[r + 1 + k, k]
            c0[0] = a0
            c1[0] = a1
            c2[0] = a2
            _finish(c0, c1, c2, ww, xa, za, cr, mxb, mzb, cb, inv_w, orow, 0, 1)
            # rolling along the diagonals, fused with the closed form
            ax = s2[r + K, K - 1:]
            bx = s2[r + K, MB + K - 1:]
            sx = s2[r]
            tx = s2[r, MB:]
            ay = syy[r + K, K - 1:]
            sy = syy[r]
            p0 = prev[0]
            p1 = prev[1]
            p2 = prev[2]
            for j in range(1, NB):
                u0 = p0[j - 1] + (ax[j] - sx[j - 1])
                u1 = p1[j - 1] + (bx[j] - tx[j - 1])
                u2 = p2[j - 1] + (ay[j] - sy[j - 1])
                c0[j] = u0
                c1[j] = u1
                c2[j] = u2
                p = ww * u0 - (xa * mxb[j] + za * mzb[j]) * inv_w
                q = ww * u1 - (xa * mzb[j] - za * mxb[j]) * inv_w
                d = cr + cb[j] - 2.0 * ww * u2 - 2.0 * np.sqrt(p * p + q * q)
                orow[j] = np.sqrt(np.float32(max(d, 0.0) * inv_w))
            j1 = NB
        _finish(c0, c1, c2, ww, xa, za, cr, mxb, mzb, cb, inv_w, orow, j1, NB)
        cur, prev = prev, cur
    if uniform and n > 0:
        carry[:, :] = prev


@njit(inline="always")
def _finish(u0, u1, u2, ww, xa, za, cr, mxb, mzb, cb, inv_w, orow, j0, j1):  # pragma: no cover
    """Kovar's closed form on window sums ``u0, u1, u2`` (``Uxx, Uxz, Uyy``)."""
    for j in range(j0, j1):
        p = ww * u0[j] - (xa * mxb[j] + za * mzb[j]) * inv_w
        q = ww * u1[j] - (xa * mzb[j] - za * mxb[j]) * inv_w
        d = cr + cb[j] - 2.0 * ww * u2[j] - 2.0 * np.sqrt(p * p + q * q)
        orow[j] = np.sqrt(np.float32(max(d, 0.0) * inv_w))


@njit(parallel=True, cache=True)
def row_min_filter(D, n, rows, out):  # pragma: no cover - compiled
    """``out[r, j] = min(D[r, j-n : j+n+1])`` (clipped to the row) for each row ``r``
    in ``rows`` (int64); other rows of ``out`` are left as they are.  float32."""
    C = D.shape[1]
    for t in prange(rows.shape[0]):
        r = rows[t]
        row = D[r]
        m = out[r]
        for j in range(C):
            m[j] = row[j]
        for d in range(1, n + 1):
            for j in range(C - d):
                m[j] = min(m[j], row[j + d])
            for j in range(d, C):
                m[j] = min(m[j], row[j - d])


@njit(parallel=True, cache=True)
def local_minima_at(D, rowmin, n, ii, jj, out):  # pragma: no cover - compiled
    """For each candidate ``(ii[c], jj[c])`` of ``D (R, C)``: is ``D`` there <= every
    value within ``±n`` rows and columns (clipped to ``D``)?  ``rowmin`` is
    :func:`row_min_filter` of ``D`` (at least on the rows within ``±n`` of the
    candidates); writes ``out (P,)`` bool."""
    R = D.shape[0]
    for c in prange(ii.shape[0]):
        i = ii[c]
        j = jj[c]
        v = D[i, j]
        ok = True
        for r in range(max(0, i - n), min(R, i + n + 1)):
            if rowmin[r, j] < v:
                ok = False
                break
        out[c] = ok


@njit(parallel=True, cache=True)
def local_minima_direct(D, n, ii, jj, out):  # pragma: no cover - compiled
    """Same answer as :func:`local_minima_at`, by scanning each candidate's whole
    ``(2n+1)^2`` neighbourhood (stops at the first smaller value): cheaper when
    candidates are few."""
    R, C = D.shape
    for c in prange(ii.shape[0]):
        i = ii[c]
        j = jj[c]
        v = D[i, j]
        ok = True
        for r in range(max(0, i - n), min(R, i + n + 1)):
            for q in range(max(0, j - n), min(C, j + n + 1)):
                if D[r, q] < v:
                    ok = False
                    break
            if not ok:
                break
        out[c] = ok


@njit(cache=True)
def select_candidates(D, ro, co, nr, nc, thr, oka, okb, same, diag, K):  # pragma: no cover
    """Entries of the core ``D[ro:ro+nr, co:co+nc]`` that may be transitions:
    ``< thr``, ``oka[u]`` and ``okb[v]`` allowed, and (``same`` clip) ``|u - v +
    diag| >= K``.  Returns their ``(rows, cols)`` in ``D``'s coordinates, int64."""
    cnt = 0
    for u in range(nr):
        if not oka[u]:
            continue
        row = D[ro + u]
        for v in range(nc):
            if row[co + v] < thr and okb[v] and not (same and abs(u - v + diag) < K):
                cnt += 1
    ii = np.empty(cnt, np.int64)
    jj = np.empty(cnt, np.int64)
    c = 0
    for u in range(nr):
        if not oka[u]:
            continue
        row = D[ro + u]
        for v in range(nc):
            if row[co + v] < thr and okb[v] and not (same and abs(u - v + diag) < K):
                ii[c] = ro + u
                jj[c] = co + v
                c += 1
    return ii, jj


@njit(cache=True)
def select_global(D, ro, co, nr, nc, thr, oka, okb, clipa, clipb, diag, K, rlo, rhi, clo,
                  chi, n):  # pragma: no cover - compiled
    """Entries of the core ``D[ro:ro+nr, co:co+nc]`` of a library tile that may
    be transitions: ``< thr``, ``oka[u]`` and ``okb[v]`` allowed, within one
    clip (``clipa[u] == clipb[v]``) ``|u - v + diag| >= K``, and not larger
    than any of their 3 x 3 neighbours (``min(n, 1)`` around them, ``n`` the
    neighbourhood).  ``rlo, rhi (R,)`` / ``clo, chi (C,)``:
    per row / column of ``D`` the first and last row / column of its clip
    (``D`` coordinates), which bound every neighbourhood.  Returns the
    ``(rows, cols)`` in ``D``'s coordinates, int64 (one pass into a buffer
    of ``nr * nc / 64 + 64``; a second pass only when that overflows)."""
    m = min(n, 1)
    cap = nr * nc // 64 + 64
    ii = np.empty(cap, np.int64)
    jj = np.empty(cap, np.int64)
    for _ in range(2):
        c = 0
        for r in range(ro, ro + nr):
            u = r - ro
            if not oka[u]:
                continue
            row = D[r]
            r_lo = max(rlo[r], r - m)
            r_hi = min(rhi[r], r + m)
            for q in range(co, co + nc):
                v = row[q]
                if not v < thr:
                    continue
                w = q - co
                if not okb[w]:
                    continue
                if clipa[u] == clipb[w] and abs(u - w + diag) < K:
                    continue
                ok = True
                q_lo = max(clo[q], q - m)
                q_hi = min(chi[q], q + m)
                for rr in range(r_lo, r_hi + 1):
                    for qq in range(q_lo, q_hi + 1):
                        if D[rr, qq] < v:
                            ok = False
                if ok:
                    if c < cap:
                        ii[c] = r
                        jj[c] = q
                    c += 1
        if c <= cap:
            break
        cap = c
        ii = np.empty(cap, np.int64)
        jj = np.empty(cap, np.int64)
    return ii[:c].copy(), jj[:c].copy()


@njit(parallel=True, cache=True)
def local_minima_bounded(D, ii, jj, rlo, rhi, clo, chi, out):  # pragma: no cover - compiled
    """For each candidate ``c``: is ``D[ii[c], jj[c]]`` <= every value of
    ``D[rlo[c]:rhi[c]+1, clo[c]:chi[c]+1]``?  Scans the box row by row and
    stops at the first smaller value, after a look at the 3 x 3 neighbours
    first (most candidates fail there); writes ``out (P,)`` bool."""
    for c in prange(ii.shape[0]):
        i = ii[c]
        j = jj[c]
        v = D[i, j]
        ok = True
        for r in range(max(rlo[c], i - 1), min(rhi[c], i + 1) + 1):
            for q in range(max(clo[c], j - 1), min(chi[c], j + 1) + 1):
                if D[r, q] < v:
                    ok = False
        if not ok:
            out[c] = False
            continue
        for r in range(rlo[c], rhi[c] + 1):
            row = D[r]
            for q in range(clo[c], chi[c] + 1):
                if row[q] < v:
                    ok = False
                    break
            if not ok:
                break
        out[c] = ok


_STRIP = 64     # output rows per BLAS call (the cross-sum buffers are (_STRIP + K) rows)
_GROUP = 1024   # rows between direct re-anchors of the rolling window sums


def _blas_this_thread_single() -> None:
    """Ask NumPy's OpenBLAS to use one thread for calls from this thread only
    (``openblas_set_num_threads_local``, OpenBLAS >= 0.3.27); a no-op where
    NumPy uses another BLAS.  Other threads of the process are unaffected."""
    global _BLAS_LOCAL
    if _BLAS_LOCAL is None:
        _BLAS_LOCAL = False
        import ctypes
        from pathlib import Path
        libs = Path(np.__file__).resolve().parent.parent / "numpy.libs"
        for lib in sorted(libs.glob("*openblas*.so*")):
            try:
                fn = ctypes.CDLL(str(lib)).openblas_set_num_threads_local
            except (OSError, AttributeError):
                continue
            fn.argtypes, fn.restype = [ctypes.c_int], ctypes.c_int
            _BLAS_LOCAL = fn
            break
    if _BLAS_LOCAL:
        _BLAS_LOCAL(1)


_BLAS_LOCAL = None


def run(p) -> np.ndarray:
    """The ``"numba"`` back end on a ``dodge.graph.distance._Prepared`` block ``p``; returns
    ``p.shape`` float32 RMS metres.

    The rows are cut into one contiguous range per worker thread
    (``numba.get_num_threads()``).  A worker walks its range in strips of
    ``_STRIP`` rows: BLAS computes the cross sums of each frame row once (the
    last ``K`` rows of a strip's buffer are carried to the next one, so no
    frame row is multiplied twice), then one ``nogil`` numba call
    (:func:`window_rows`) rolls the window sums down the diagonals and
    finishes the closed form.  (BLAS and a ``prange`` kernel in turn fight
    over the cores, OpenBLAS threads spin after each call; so each worker
    asks OpenBLAS for one thread, for itself only.)"""
    import numba
    NA, NB = p.shape
    K = p.K
    out = np.empty((NA, NB), np.float32)
    if NA == 0 or NB == 0:
        return out
    uniform = bool(np.all(p.wk == p.wk[0]))
    MB = NB + K - 1
    RXZ = np.ascontiguousarray(np.concatenate([p.RX, p.RZ], axis=1))  # (2J, 2 MB)
    n_workers = max(1, min(numba.get_num_threads(), -(-NA // _STRIP)))
    bounds = [NA * w // n_workers for w in range(n_workers + 1)]

    def work(w):
        if n_workers > 1:
            _blas_this_thread_single()
        r0, r1 = bounds[w], bounds[w + 1]
        s2 = np.empty((_STRIP + K, 2 * MB))
        syy = np.empty((_STRIP + K, MB))
        carry = np.zeros((3, NB))
        for s in range(r0, r1, _STRIP):
            e = min(r1, s + _STRIP)
            n = e - s
            if s == r0:  # buffer row b = frame row s - 1 + b; row 0 unused
                np.matmul(p.LA[s:e + K - 1], RXZ, out=s2[1:n + K])
                np.matmul(p.LY[s:e + K - 1], p.RY, out=syy[1:n + K])
            else:        # keep the last K frame rows, add the strip's new ones
                s2[:K] = s2[_STRIP:_STRIP + K]
                syy[:K] = syy[_STRIP:_STRIP + K]
                np.matmul(p.LA[s + K - 1:e + K - 1], RXZ, out=s2[K:n + K])
                np.matmul(p.LY[s + K - 1:e + K - 1], p.RY, out=syy[K:n + K])
            window_rows(s2[:n + K], syy[:n + K], p.wk, uniform, s == r0, s - r0, _GROUP, carry,
                        p.mxa[s:e], p.mza[s:e], p.ca[s:e], p.mxb, p.mzb, p.cb, p.inv_w,
                        out[s:e])

    if n_workers == 1:
        work(0)
    else:
        with ThreadPoolExecutor(n_workers) as ex:
            list(ex.map(work, range(n_workers)))  # list(): re-raise a worker's error
    return out


@njit(parallel=True, cache=True)
def box_minima(x, y, z, wj, w, mx, mz, cn, ok, clip, lo, hi, K, inv_w, boxes, h, n, thr,
               cap, out_i, out_j, out_d, count):  # pragma: no cover - compiled
    """Native local minima in many small boxes of the library's window-pair
    matrix at once (the refinement of :mod:`dodge.graph.coarse`).

    ``x, y, z (F, J)`` float64 centred positions and ``wj (J,)`` merged weights,
    ``w`` the (uniform) window weight, ``mx, mz, cn, ok, clip, lo, hi (G,)``,
    ``K``, ``inv_w``: a :class:`~dodge.graph.library.FrameLibrary`.
    ``boxes (B, 4)`` int64 cores ``r0, r1, c0, c1`` of global window starts;
    each is computed with a halo of ``h`` (clipped to the library), its
    frame products by loops, its window sums rolled along the diagonals, and
    the core entries below ``thr``, allowed, off the own-clip band ``|i - j|
    < K``, that are ``<=`` every value within ``±n`` (clipped to their clips and
    to the computed box) are written to ``out_i, out_j (B, cap)`` int64,
    ``out_d (B, cap)`` float32; ``count (B,)`` gets their number (more than
    ``cap``: only the first ``cap`` are written).
    """
    G = mx.shape[0]
    J = wj.shape[0]
    for b in prange(boxes.shape[0]):
        r0, r1, c0, c1 = boxes[b, 0], boxes[b, 1], boxes[b, 2], boxes[b, 3]
        er0 = max(0, r0 - h)
        er1 = min(G, r1 + h)
        ec0 = max(0, c0 - h)
        ec1 = min(G, c1 + h)
        R = er1 - er0
        C = ec1 - ec0
        MA = R + K - 1
        MB = C + K - 1
        # frame products as small matrix products (BLAS): the box's (R+K-1) x
        # (C+K-1) frame pairs are most of its cost (K-1 frames past each side)
        wxa = np.empty((MA, J))
        wza = np.empty((MA, J))
        wya = np.empty((MA, J))
        for a in range(MA):
            for jj in range(J):
                wxa[a, jj] = wj[jj] * x[er0 + a, jj]
                wza[a, jj] = wj[jj] * z[er0 + a, jj]
                wya[a, jj] = wj[jj] * y[er0 + a, jj]
        xb = np.ascontiguousarray(x[ec0:ec0 + MB].T)
        zb = np.ascontiguousarray(z[ec0:ec0 + MB].T)
        yb = np.ascontiguousarray(y[ec0:ec0 + MB].T)
        sxx = np.dot(wxa, xb) + np.dot(wza, zb)
        sxz = np.dot(wxa, zb) - np.dot(wza, xb)
        syy = np.dot(wya, yb)
        D = np.empty((R, C), np.float32)
        ux = np.empty((R, C))
        uz = np.empty((R, C))
        uy = np.empty((R, C))
        for i in range(R):
            for q in range(C):
                if i == 0 or q == 0:
                    t0 = 0.0
                    t1 = 0.0
                    t2 = 0.0
                    for k in range(K):
                        t0 += sxx[i + k, q + k]
                        t1 += sxz[i + k, q + k]
                        t2 += syy[i + k, q + k]
                else:
                    t0 = ux[i - 1, q - 1] + (sxx[i + K - 1, q + K - 1] - sxx[i - 1, q - 1])
                    t1 = uz[i - 1, q - 1] + (sxz[i + K - 1, q + K - 1] - sxz[i - 1, q - 1])
                    t2 = uy[i - 1, q - 1] + (syy[i + K - 1, q + K - 1] - syy[i - 1, q - 1])
                ux[i, q] = t0
                uz[i, q] = t1
                uy[i, q] = t2
                xa = mx[er0 + i]
                za = mz[er0 + i]
                xb = mx[ec0 + q]
                zb = mz[ec0 + q]
                p = w * t0 - (xa * xb + za * zb) * inv_w
                s = w * t1 - (xa * zb - za * xb) * inv_w
                d = cn[er0 + i] + cn[ec0 + q] - 2.0 * w * t2 - 2.0 * np.sqrt(p * p + s * s)
                D[i, q] = np.sqrt(np.float32(max(d, 0.0) * inv_w))
        c = 0
        for gi in range(r0, r1):
            if not ok[gi]:
                continue
            i = gi - er0
            ilo = max(max(lo[gi], gi - n), er0) - er0
            ihi = min(min(hi[gi], gi + n), er1 - 1) - er0
            for gj in range(c0, c1):
                q = gj - ec0
                v = D[i, q]
                if not (v < thr and ok[gj]):
                    continue
                if clip[gi] == clip[gj] and abs(gi - gj) < K:
                    continue
                qlo = max(max(lo[gj], gj - n), ec0) - ec0
                qhi = min(min(hi[gj], gj + n), ec1 - 1) - ec0
                good = True
                # the 3 x 3 around it first (inside the ±n box): most entries of a
                # smooth matrix are not minima and show it there; same answer
                for rr in range(max(ilo, i - 1), min(ihi, i + 1) + 1):
                    for qq in range(max(qlo, q - 1), min(qhi, q + 1) + 1):
                        if D[rr, qq] < v:
                            good = False
                if good:
                    for rr in range(ilo, ihi + 1):
                        for qq in range(qlo, qhi + 1):
                            if D[rr, qq] < v:
                                good = False
                                break
                        if not good:
                            break
                if good:
                    if c < cap:
                        out_i[b, c] = gi
                        out_j[b, c] = gj
                        out_d[b, c] = v
                    c += 1
        count[b] = c
