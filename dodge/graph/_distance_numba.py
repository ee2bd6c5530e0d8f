"""numba kernels of the Kovar frame distance matrix and its local minima.

Why a separate module: :mod:`dodge.graph.distance` holds the specification
(NumPy) and the input checks; this file holds only the compiled loops of the
``"numba"`` back end (DESIGN.md §4 "Motion graph", §5) and of the local
minimum search of :mod:`dodge.graph.transitions`, so that importing those
modules compiles nothing.

The frame pair cross sums are matrix products and stay with BLAS (NumPy):
hand-written numba loops were 8x slower per core here.  What numba does is
the part BLAS cannot: the window sums along diagonals, fused with Kovar's
closed form, and the neighbourhood minimum filter.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit, prange


@njit(inline="always")
def _finish_row(axx, axz, ayy, xa, za, c, mxb, mzb, cb, inv_w, orow):  # pragma: no cover
    for j in range(orow.shape[0]):
        p = axx[j] - (xa * mxb[j] + za * mzb[j]) * inv_w
        q = axz[j] - (xa * mzb[j] - za * mxb[j]) * inv_w
        d = c + cb[j] - 2.0 * ayy[j] - 2.0 * np.sqrt(p * p + q * q)
        orow[j] = np.float32(np.sqrt(max(d, 0.0) * inv_w))


@njit(inline="always")
def _direct_row(s, wk, i, acc, NB):  # pragma: no cover
    """``acc[j] = sum_k wk[k] s[i+k, j+k]`` (the diagonal window sum, term by term)."""
    for j in range(NB):
        acc[j] = 0.0
    for k in range(wk.shape[0]):
        w = wk[k]
        r = s[i + k]
        for j in range(NB):
            acc[j] += w * r[j + k]


@njit(inline="always")
def _roll_row(s, w, K, i, old, new, NB):  # pragma: no cover
    """Uniform weights ``w``: window ``(i, j)`` = window ``(i-1, j-1)`` + the frame
    pair entering - the frame pair leaving; column 0 directly."""
    acc = 0.0
    for k in range(K):
        acc += w * s[i + k, k]
    new[0] = acc
    add = s[i + K - 1]
    sub = s[i - 1]
    for j in range(1, NB):
        new[j] = old[j - 1] + (w * add[j + K - 1] - w * sub[j - 1])


@njit(nogil=True, cache=True)
def window_combine(sxx, sxz, syy, wk, uniform, mxa, mza, ca, mxb, mzb, cb, inv_w,
                   out, group):  # pragma: no cover - compiled
    """Window the cross sums along diagonals and finish Kovar's closed form.

    ``sxx, sxz, syy (NA+K-1, NB+K-1)`` float64 cross sums of the frame pairs
    (``Sxx[a,b] = sum_j wj (xa xb + za zb)``, ``Sxz[a,b] = sum_j wj (xa zb - za xb)``,
    ``Syy[a,b] = sum_j wj ya yb``, from BLAS matrix products);
    ``wk (K,)`` window weights (``uniform``: all equal, which allows the
    rolling update); ``mxa, mza, ca (NA,)`` and ``mxb, mzb, cb (NB,)`` float64
    windowed first moments and centred squared norms (``distance._Prepared``);
    ``inv_w`` = 1 / total weight.  Writes the RMS distance in metres to
    ``out (NA, NB)`` float32.  Rows go in groups of ``group``: the first row
    of a group is summed term by term, the others (uniform weights only) by
    the rolling update, so rounding never accumulates over more than
    ``group`` rows.  Serial and ``nogil``: the caller runs one call per
    thread on separate row strips (see ``distance._numba_backend``).
    """
    NA, NB = out.shape
    K = wk.shape[0]
    w = wk[0]
    for g in range((NA + group - 1) // group):
        i0 = g * group
        i1 = min(NA, i0 + group)
        bx = np.empty((2, NB))
        bz = np.empty((2, NB))
        by = np.empty((2, NB))
        for i in range(i0, i1):
            cur = (i - i0) % 2
            if i == i0 or not uniform:
                _direct_row(sxx, wk, i, bx[cur], NB)
                _direct_row(sxz, wk, i, bz[cur], NB)
                _direct_row(syy, wk, i, by[cur], NB)
            else:
                _roll_row(sxx, w, K, i, bx[1 - cur], bx[cur], NB)
                _roll_row(sxz, w, K, i, bz[1 - cur], bz[cur], NB)
                _roll_row(syy, w, K, i, by[1 - cur], by[cur], NB)
            _finish_row(bx[cur], bz[cur], by[cur], mxa[i], mza[i], ca[i], mxb, mzb, cb,
                        inv_w, out[i])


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


_STRIP = 128  # output rows per numba call: bounds the float64 cross-sum buffers
_GROUP = 16   # rows per rolling group in the numba windowing (see window_combine)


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
    """The ``"numba"`` back end on a ``distance._Prepared`` block ``p``; returns
    ``p.shape`` float32 RMS metres.

    Per strip of rows, cross sums by BLAS then one ``nogil`` numba
    kernel (diagonal window sums + closed form); strips run on a pool of
    ``numba.get_num_threads()`` Python threads.  (BLAS and a ``prange``
    kernel in turn fight over the cores, OpenBLAS threads spin after each
    call; so each worker asks OpenBLAS for one thread, for itself only.)"""
    import numba
    NA, NB = p.shape
    K = p.K
    out = np.empty((NA, NB), np.float32)
    if NA == 0 or NB == 0:
        return out
    uniform = bool(np.all(p.wk == p.wk[0]))
    starts = list(range(0, NA, _STRIP))
    n_workers = max(1, min(numba.get_num_threads(), len(starts)))

    def work(w):
        if n_workers > 1:
            _blas_this_thread_single()
        rows = min(NA, _STRIP) + K - 1
        sxx, sxz, syy = (np.empty((rows, NB + K - 1)) for _ in range(3))
        for s in starts[w::n_workers]:
            e = min(NA, s + _STRIP)
            m = e - s + K - 1
            np.matmul(p.LA[s:s + m], p.RX, out=sxx[:m])
            np.matmul(p.LA[s:s + m], p.RZ, out=sxz[:m])
            np.matmul(p.LY[s:s + m], p.RY, out=syy[:m])
            window_combine(sxx[:m], sxz[:m], syy[:m], p.wk, uniform, p.mxa[s:e],
                           p.mza[s:e], p.ca[s:e], p.mxb, p.mzb, p.cb, p.inv_w,
                           out[s:e], _GROUP)

    if n_workers == 1:
        work(0)
    else:
        with ThreadPoolExecutor(n_workers) as ex:
            list(ex.map(work, range(n_workers)))  # list(): re-raise a worker's error
    return out
