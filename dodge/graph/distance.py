"""Kovar's frame distance between windows of motion, as a matrix.

Why it exists: the motion graph (DESIGN.md §4 "Motion graph"; Kovar,
Gleicher & Pighin 2002, §3.1) joins two clips where a window of ``K``
frames of one looks like a window of the other after the best rigid 2D
alignment.  Computing that distance for every pair of windows is the costly
part of the build, so it is written here as matrix products plus sums along
diagonals, with one NumPy reference (the specification), a numba back end
(BLAS products, numba diagonal sums; ``dodge/backends/_distance_numba.py``)
and an OpenCL one (``kernels/framedist.cl``), chosen by name: they are the
``frame_distance`` method of the back ends of :mod:`dodge.backends`, the one
registry of every data-parallel step (DESIGN.md §5).  This module checks the
inputs and prepares the blocks; :data:`BACKENDS` names the back ends.

The distance
------------
The point cloud of window ``i`` of a clip ``A`` (``(F, J, 3)`` float32,
metres, world frame, Y up) is ``A[i:i+K]``, ``K*J`` points with weights
``w[k, j] = wk[k] * wj[j]``.  For windows ``P`` (of A) and ``Q`` (of B)::

    D = min over (theta, x0, z0) of  sum_kj w ||P - T Q||^2
    T q = Ry(theta) q + (x0, 0, z0),  Ry(theta)(x, y, z) = (c x + s z, y, -s x + c z)

i.e. ``Q`` (the window of B, the second argument) is moved onto ``P`` by a
rotation about +Y (it turns +Z towards +X, as in :mod:`dodge.transform2d`)
and a translation on the ground.  The minimiser has Kovar's closed form
(:func:`kovar_align`).  Every distance this module returns is the RMS point
distance ``sqrt(max(D, 0) / sum(w))`` in metres.

Expanded form (what the matrix back ends compute, in float64 because it
cancels): with per frame pair cross sums ``Sxx[a,b] = sum_j wj (xa xb + za zb)``,
``Sxz[a,b] = sum_j wj (xa zb - za xb)``, ``Syy[a,b] = sum_j wj ya yb`` (matrix
products), their window sums along diagonals ``Wxx[i,j] = sum_k wk Sxx[i+k, j+k]``
(likewise ``Wxz``, ``Wyy``), the windowed first moments ``Mx[i] = sum_k wk sum_j
wj x[i+k, j]`` (and ``Mz``), squared norms ``N[i] = sum_kj w |p|^2`` and ``W = sum w``::

    a = Wxx - (MxA MxB + MzA MzB) / W      b = Wxz - (MxA MzB - MzA MxB) / W
    D = cA + cB - 2 Wyy - 2 sqrt(a^2 + b^2),   c = N - (Mx^2 + Mz^2) / W
    theta = atan2(b, a)

Each clip is first translated on the ground by its own mean (x, z) (the
distance is invariant to that), which keeps the cancellation small.

Window sums in O(1) per pair (issue 14): with uniform window weights the
``"numba"`` and ``"opencl"`` back ends roll the window sums along each
diagonal, ``Wxx[i, j] = Wxx[i-1, j-1] + w (Sxx[i+K-1, j+K-1] - Sxx[i-1, j-1])``
in float64 (re-anchored by a direct sum every 1,024 rows in numba, every 64
in OpenCL), so a window pair costs its frame products plus a few additions
instead of ``3 K``; other weights sum the ``K`` terms.  The NumPy reference
keeps the direct sum.
"""
from __future__ import annotations

import numpy as np

from .. import backends as _backends

__all__ = [
    "BACKENDS",
    "available_backends",
    "block_distance",
    "frame_distance",
    "kovar_align",
    "pair_distance",
    "taper_weights",
    "window_frames",
]


def window_frames(fps: float, window_s: float = 1.0 / 3.0) -> int:
    """Window length ``K`` in frames: ``max(1, round(window_s * fps))``."""
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    if not (np.isfinite(window_s) and window_s > 0):
        raise ValueError(f"window_s must be a positive number of seconds, got {window_s!r}")
    return max(1, int(round(window_s * fps)))  # noqa: RUF046 (numpy 1.x round gives a float)


def taper_weights(K: int) -> np.ndarray:
    """Window weights ``(K,)`` float64 that taper towards both ends of the window.

    Kovar 2002 §3.1 weights the middle of the window more than its ends; we
    use a raised cosine ``0.5 - 0.5 cos(2 pi (k+1) / (K+1))``, positive
    everywhere, symmetric, largest at the centre.  ``K = 1`` gives ``[1]``.
    """
    K = _check_K(K)
    k = np.arange(K, dtype=np.float64)
    return 0.5 - 0.5 * np.cos(2.0 * np.pi * (k + 1.0) / (K + 1.0))


# ---------------------------------------------------------------- input checks

def _check_K(K) -> int:
    if isinstance(K, bool) or not isinstance(K, (int, np.integer)):
        raise TypeError(f"K (window length in frames) must be an int, got {K!r}")
    if K < 1:
        raise ValueError(f"K (window length in frames) must be >= 1, got {K}")
    return int(K)


def _check_positions(X, name: str) -> np.ndarray:
    X = np.asarray(X)
    if X.ndim != 3 or X.shape[2] != 3:
        raise ValueError(f"{name}: joint positions must be (F, J, 3) metres, got shape {X.shape}")
    if not np.issubdtype(X.dtype, np.floating):
        X = X.astype(np.float64)
    if X.shape[1] == 0:
        raise ValueError(f"{name}: no joints")
    bad = ~np.isfinite(X)
    if bad.any():
        f, j, c = np.argwhere(bad)[0]
        raise ValueError(f"{name}[{f}, {j}, {c}] is not finite ({X[f, j, c]})")
    return X


def _check_weights(w, n: int, name: str) -> np.ndarray:
    if w is None:
        return np.ones(n, np.float64)
    w = np.asarray(w, dtype=np.float64)
    if w.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {w.shape}")
    bad = np.flatnonzero(~np.isfinite(w) | (w < 0))
    if bad.size:
        raise ValueError(f"{name}[{bad[0]}] must be finite and >= 0, got {w[bad[0]]}")
    if not w.sum() > 0:
        raise ValueError(f"{name} must not be all zero")
    return w


def _check_range(r, n: int, name: str):
    if r is None:
        return 0, n
    if isinstance(r, (slice, range)):
        if r.step not in (None, 1):
            raise ValueError(f"{name} must be contiguous (step 1), got step {r.step}")
        start, stop = r.start, r.stop
        if isinstance(r, slice):
            start, stop, _ = r.indices(n)
    else:
        try:
            start, stop = r
        except (TypeError, ValueError):
            raise TypeError(f"{name} must be None, a slice, a range or (start, stop), "
                            f"got {r!r}") from None
    start, stop = int(start), int(stop)
    if not 0 <= start <= stop <= n:
        raise ValueError(f"{name} = ({start}, {stop}) is outside the {n} window starts")
    return start, stop


def _check_inputs(A, B, wj, wk, K):
    A = _check_positions(A, "A")
    B = _check_positions(B, "B")
    if A.shape[1] != B.shape[1]:
        raise ValueError(f"A has {A.shape[1]} joints but B has {B.shape[1]}")
    if K is None:
        if wk is None:
            raise ValueError("K (window length in frames) is required when wk is not given; "
                             "use window_frames(fps)")
        K = len(wk)
    K = _check_K(K)
    for X, name in ((A, "A"), (B, "B")):
        if X.shape[0] < K:
            raise ValueError(f"{name} has {X.shape[0]} frames, fewer than the window K = {K}")
    wj = _check_weights(wj, A.shape[1], "wj")
    wk = _check_weights(wk, K, "wk")
    return A, B, wj, wk, K


# ---------------------------------------------------------------- closed form

def kovar_align(P, Q, w):
    """Kovar's optimal 2D alignment moving window ``Q`` onto window ``P``.

    Parameters
    ----------
    P, Q : (..., K, J, 3) float, metres, world frame (Y up)
        Two windows of joint positions (any leading batch shape, broadcast).
    w : (K, J) float, >= 0
        Point weights ``wk[:, None] * wj[None, :]``.

    Returns
    -------
    theta, x0, z0 : (...) float64 (radians, metres, metres)
        ``T q = Ry(theta) q + (x0, 0, z0)`` minimises ``sum w ||P - T Q||^2``
        (``Ry`` turns +Z towards +X; see the module docstring).  ``Q`` is the
        one moved.  Where the horizontal cross terms vanish, ``theta = 0``.
    """
    P = np.asarray(P, np.float64)
    Q = np.asarray(Q, np.float64)
    w = np.asarray(w, np.float64)
    if P.shape[-1] != 3 or Q.shape[-1] != 3 or P.ndim < 3 or Q.ndim < 3:
        raise ValueError(f"P and Q must be (..., K, J, 3), got {P.shape} and {Q.shape}")
    if P.shape[-3:] != Q.shape[-3:] or w.shape != P.shape[-3:-1]:
        raise ValueError(f"P {P.shape}, Q {Q.shape} and w {w.shape} must agree on (K, J)")
    W = w.sum()
    if not W > 0:
        raise ValueError("kovar_align: the weights w sum to zero")
    ax = (-2, -1)
    px, pz, qx, qz = P[..., 0], P[..., 2], Q[..., 0], Q[..., 2]
    mpx, mpz = (w * px).sum(ax) / W, (w * pz).sum(ax) / W
    mqx, mqz = (w * qx).sum(ax) / W, (w * qz).sum(ax) / W
    cpx, cpz = px - mpx[..., None, None], pz - mpz[..., None, None]
    cqx, cqz = qx - mqx[..., None, None], qz - mqz[..., None, None]
    a = (w * (cpx * cqx + cpz * cqz)).sum(ax)
    b = (w * (cpx * cqz - cpz * cqx)).sum(ax)
    theta = np.arctan2(b, a)
    c, s = np.cos(theta), np.sin(theta)
    x0 = mpx - (c * mqx + s * mqz)
    z0 = mpz - (-s * mqx + c * mqz)
    return theta, x0, z0


def pair_distance(A, B, i, j, K=None, wj=None, wk=None, chunk: int = 256) -> np.ndarray:
    """RMS Kovar distance (metres) of window pairs ``(i[p], j[p])``, one by one.

    The straightforward per-pair form: gather both windows, align ``B``'s
    onto ``A``'s with :func:`kovar_align`, sum the weighted squared
    distances.  Vectorised over pairs in chunks; no expanded form, so it
    serves as an independent check of :func:`frame_distance` and as the
    baseline of the benchmark.

    ``A (FA, J, 3)``, ``B (FB, J, 3)`` float metres world frame; ``i, j (P,)``
    int window starts; returns ``(P,)`` float32 metres.
    """
    A, B, wj, wk, K = _check_inputs(A, B, wj, wk, K)
    i = np.asarray(i, np.int64).reshape(-1)
    j = np.asarray(j, np.int64).reshape(-1)
    if i.shape != j.shape:
        raise ValueError(f"i and j must have the same length, got {i.size} and {j.size}")
    for v, n, name in ((i, A.shape[0] - K + 1, "i"), (j, B.shape[0] - K + 1, "j")):
        bad = np.flatnonzero((v < 0) | (v >= n))
        if bad.size:
            raise ValueError(f"{name}[{bad[0]}] = {v[bad[0]]} is not a window start in [0, {n})")
    w = (wk[:, None] * wj[None, :]).ravel()
    W = w.sum()
    out = np.empty(i.size, np.float32)
    idx = np.arange(K)
    for s in range(0, i.size, chunk):
        P = A[i[s:s + chunk, None] + idx].reshape(-1, K * A.shape[1], 3).astype(np.float64)
        Q = B[j[s:s + chunk, None] + idx].reshape(-1, K * A.shape[1], 3).astype(np.float64)
        px, py, pz = (np.ascontiguousarray(P[..., c]) for c in range(3))
        qx, qy, qz = (np.ascontiguousarray(Q[..., c]) for c in range(3))
        # weighted centroids on the ground, then Kovar's angle and translation
        mpx, mpz, mqx, mqz = px @ w / W, pz @ w / W, qx @ w / W, qz @ w / W
        cpx, cpz = px - mpx[:, None], pz - mpz[:, None]
        cqx, cqz = qx - mqx[:, None], qz - mqz[:, None]
        th = np.arctan2((cpx * cqz - cpz * cqx) @ w, (cpx * cqx + cpz * cqz) @ w)
        c, sn = np.cos(th)[:, None], np.sin(th)[:, None]
        # residual of P - T Q, point by point
        rx = cpx - (c * cqx + sn * cqz)
        rz = cpz - (-sn * cqx + c * cqz)
        ry = py - qy
        out[s:s + chunk] = np.sqrt((rx * rx + ry * ry + rz * rz) @ w / W)
    return out


# ---------------------------------------------------------------- matrix form

class _Prepared:
    """Everything the back ends need for one block (all float64).

    ``LA (MA, 2J)`` = ``[wj x, wj z]`` and ``LY (MA, J)`` = ``wj y`` of the A
    frames ``r0 .. r1+K-2``; ``RX (2J, MB)`` = ``[x; z]``, ``RZ (2J, MB)`` =
    ``[z; -x]``, ``RY (J, MB)`` = ``y`` of the B frames ``c0 .. c1+K-2``
    (x, z relative to the clip's mean); windowed ``mxa, mza, ca (NA,)`` and
    ``mxb, mzb, cb (NB,)``; ``wk (K,)``; ``inv_w`` = 1 / sum of weights.
    """

    def __init__(self, A, B, wj, wk, K, rows, cols):
        self.K, self.wk = K, wk
        (r0, r1), (c0, c1) = rows, cols
        self.shape = (r1 - r0, c1 - c0)
        W = wk.sum() * wj.sum()
        self.inv_w = 1.0 / W
        fa = _frame_terms(A, wj)
        fb = _frame_terms(B, wj)
        self.mxa, self.mza, self.ca = _window_terms(fa, wk, r0, r1, W)
        self.mxb, self.mzb, self.cb = _window_terms(fb, wk, c0, c1, W)
        xa, ya, za = (v[r0:r1 + K - 1] for v in fa[:3])
        xb, yb, zb = (v[c0:c1 + K - 1] for v in fb[:3])
        self.LA = np.ascontiguousarray(np.concatenate([xa * wj, za * wj], axis=1))
        self.LY = np.ascontiguousarray(ya * wj)
        self.RX = np.ascontiguousarray(np.concatenate([xb, zb], axis=1).T)
        self.RZ = np.ascontiguousarray(np.concatenate([zb, -xb], axis=1).T)
        self.RY = np.ascontiguousarray(yb.T)


def _frame_terms(X, wj):
    """Per frame of a whole clip: centred ``x, y, z (F, J)`` and ``sum_j wj x``,
    ``sum_j wj z``, ``sum_j wj |p|^2`` ``(F,)`` (float64, fixed summation order)."""
    X = X.astype(np.float64)
    x = X[..., 0] - X[..., 0].mean()
    z = X[..., 2] - X[..., 2].mean()
    y = X[..., 1]
    mx = np.zeros(X.shape[0])
    mz = np.zeros(X.shape[0])
    n = np.zeros(X.shape[0])
    for jj in range(X.shape[1]):  # explicit order: independent of the block
        mx += wj[jj] * x[:, jj]
        mz += wj[jj] * z[:, jj]
        n += wj[jj] * (x[:, jj] ** 2 + y[:, jj] ** 2 + z[:, jj] ** 2)
    return x, y, z, mx, mz, n


def _window_terms(ft, wk, s0, s1, W):
    """Window sums over ``k`` of the per-frame moments, for window starts ``s0..s1-1``."""
    _, _, _, mx, mz, n = ft
    Mx = np.zeros(s1 - s0)
    Mz = np.zeros(s1 - s0)
    N = np.zeros(s1 - s0)
    for k in range(len(wk)):
        Mx += wk[k] * mx[s0 + k:s1 + k]
        Mz += wk[k] * mz[s0 + k:s1 + k]
        N += wk[k] * n[s0 + k:s1 + k]
    return Mx, Mz, N - (Mx * Mx + Mz * Mz) / W


#: Names of the frame-distance back ends: those of :data:`dodge.backends.BACKENDS`
#: (every one is checked against ``"numpy"``, the specification, in
#: ``tests/test_distance.py``).  Unlike ``get_backend`` there is no ``"auto"``.
BACKENDS = tuple(_backends.BACKENDS)


def block_distance(p: _Prepared, backend: str = "numpy") -> np.ndarray:
    """Distances of a prepared block on back end ``backend`` (a :data:`BACKENDS` name),
    through :meth:`dodge.backends.Backend.frame_distance`."""
    if backend not in BACKENDS:
        raise ValueError(f"frame_distance: unknown backend {backend!r}; "
                         f"known: {available_backends()}")
    return _backends.get_backend(backend).frame_distance(p)


def available_backends() -> list:
    """Names of the registered back ends."""
    return sorted(BACKENDS)


def frame_distance(A, B, wj=None, wk=None, K=None, backend: str = "numpy",
                   rows=None, cols=None) -> np.ndarray:
    """Kovar distance matrix between the windows of two clips (RMS metres).

    Parameters
    ----------
    A : (FA, J, 3) float, metres, world frame (Y up)
        Joint positions of clip A (its windows are the rows).
    B : (FB, J, 3) float, metres, world frame
        Joint positions of clip B (the columns); may be ``A`` itself.
    wj : (J,) float >= 0, optional
        Joint weights (default ones).
    wk : (K,) float >= 0, optional
        Window weights (default ones; see :func:`taper_weights`).
    K : int
        Window length in frames (:func:`window_frames`); defaults to ``len(wk)``.
    backend : {"numpy", "numba", "opencl"}
        ``"numpy"`` is the reference (clear, slow); ``"numba"`` the fast CPU
        one; ``"opencl"`` runs ``kernels/framedist.cl`` on the first GPU (else
        CPU, e.g. PoCL) and raises :class:`dodge.errors.BackendUnavailable`
        where there is no usable device.
    rows, cols : None, slice, range or (start, stop)
        Contiguous ranges of window starts (of A, of B) to compute, so that
        callers can bound memory; default all ``NA = FA-K+1`` / ``NB = FB-K+1``.

    Returns
    -------
    (len(rows), len(cols)) float32, metres
        ``out[r, c]`` is the RMS point distance between window ``rows[r]`` of A
        and window ``cols[c]`` of B after moving B's window onto A's
        (:func:`kovar_align`).

    See Also
    --------
    pair_distance : the same distance pair by pair.
    dodge.graph.transitions.find_transitions : blocked local minima.
    """
    if backend not in BACKENDS:
        raise ValueError(f"frame_distance: unknown backend {backend!r}; "
                         f"known: {available_backends()}")
    A, B, wj, wk, K = _check_inputs(A, B, wj, wk, K)
    rows = _check_range(rows, A.shape[0] - K + 1, "rows")
    cols = _check_range(cols, B.shape[0] - K + 1, "cols")
    return block_distance(_Prepared(A, B, wj, wk, K, rows, cols), backend)
