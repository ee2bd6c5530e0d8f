"""All clips as one frame library, scanned in tiles of the window-pair matrix.

Why it exists: DESIGN.md §4 "Motion graph" builds transitions from the local
minima of the Kovar distance between every pair of windows of every pair of
clips (Kovar, Gleicher & Pighin 2002, §3.1-3.2).  For hours of capture
(issue 14) that matrix (N x N window pairs, N ~ 10^5 .. 10^6) can never be
held, and per clip-pair blocks are small, badly shaped matrix products.  So
the clips are concatenated into one *library* of frames, prepared once, and
the matrix of *global* window starts is computed tile by tile, each tile
reduced to its transition candidates as soon as it is made
(:func:`tile_minima`); only the candidates leave a tile.

Global windows
--------------
Clip ``c`` holds frames ``start[c] .. start[c+1]-1``; global window ``g``
covers frames ``g .. g+K-1``.  It is *valid* if those frames lie in one clip
(``g <= start[c+1] - K``): a window that would span two clips is computed
(it is part of a tile's matrix products) but never used.  Each clip is
centred on the ground by its own mean (x, z), as
:func:`dodge.graph.distance.frame_distance` does, which keeps the float64
cancellation of the expanded form small.

Joints that coincide in every frame of every clip (CMU skeletons have four
joints at the root, three at the lower neck, thumbs at the hands) are merged
into one with the summed weight: the distance is unchanged (it is a weighted
sum over points) and the matrix products get shorter (31 -> 24 joints for the
CMU subject-16 set).

Tiles and the halo
------------------
A tile is a block ``[r0, r1) x [c0, c1)`` of global window starts.  Its local
minimum decisions need every value within ``±n`` (the neighbourhood) of a
core entry, clipped to the candidate's own clip pair, so the tile is computed
with a halo of ``n`` rows and columns on each side (clipped to the library).
The Kovar distance is symmetric (``D(P, Q) = D(Q, P)``: aligning ``Q`` onto
``P`` or ``P`` onto ``Q`` leaves the same residual), and so are the candidate
rules (one allowed-window mask for rows and columns, ``|i - j| >= K`` within
a clip), so only tiles with ``r0 <= c0`` are computed; a tile above the
diagonal also gives the mirrored candidates of the tile below it.
"""
from __future__ import annotations

import time

import numpy as np

from ..backends import _distance_numba as nb
from .distance import _frame_terms, _Prepared, _window_terms, block_distance

__all__ = ["FrameLibrary", "tile_minima", "tiles"]


def _merge_joints(clips, wj):
    """Groups of joints equal in every frame of every clip -> (representatives, weights)."""
    J = clips[0].shape[1]
    rep = list(range(J))
    for j in range(J):
        for k in range(j):
            if rep[k] != k:
                continue
            if all(np.array_equal(c[:, j], c[:, k]) for c in clips):
                rep[j] = k
                break
    keep = [j for j in range(J) if rep[j] == j]
    w = np.zeros(J)
    for j in range(J):
        w[rep[j]] += wj[j]
    return np.asarray(keep, np.int64), w[keep]


class FrameLibrary:
    """The clips of a build as one struct of arrays (module docstring).

    Parameters
    ----------
    clips : list of (F_c, J, 3) float arrays, metres, world frame
        Checked joint positions (one skeleton).
    K : int
        Window length in frames.
    wj : (J,) float64
        Joint weights.
    wk : (K,) float64
        Window weights.
    allowed : list of (F_c - K + 1,) bool, optional
        Per clip, the windows a transition may start or land on
        (:func:`dodge.graph.transitions.allowed_windows`); default all.

    Attributes
    ----------
    start : (C+1,) int64
        First frame of each clip (and the total frame count ``F``).
    x, y, z : (F, J') float64, metres
        Positions of the merged joints, x and z relative to their clip's mean.
    wj : (J',) float64
        Merged joint weights; ``joints`` the representatives' indices.
    mx, mz, cn : (G,) float64
        Windowed first moments and centred squared norms of the ``G = F-K+1``
        global windows (``distance._Prepared``; zero where not valid).
    ok : (G,) bool
        Valid and allowed window.
    clip : (G,) int32
        Clip of each window's first frame.
    lo, hi : (G,) int64
        First and last valid window start of that clip (``hi < lo`` when the
        clip is shorter than ``K``).
    """

    def __init__(self, clips, K, wj, wk, allowed=None):
        self.K = int(K)
        self.wk = np.asarray(wk, np.float64)
        lengths = np.array([c.shape[0] for c in clips], np.int64)
        self.start = np.concatenate([[0], np.cumsum(lengths)])
        F = int(self.start[-1])
        self.joints, self.wj = _merge_joints(clips, np.asarray(wj, np.float64))
        J = self.joints.size
        G = max(F - self.K + 1, 0)
        self.G = G
        self.x, self.y, self.z = (np.empty((F, J)) for _ in range(3))
        self.mx, self.mz, self.cn = (np.zeros(G) for _ in range(3))
        self.ok = np.zeros(G, bool)
        self.clip = np.zeros(G, np.int32)
        self.lo = np.zeros(G, np.int64)
        self.hi = np.zeros(G, np.int64)
        W = self.wk.sum() * self.wj.sum()
        for c, X in enumerate(clips):
            s, e = int(self.start[c]), int(self.start[c + 1])
            ft = _clip_terms(X[:, self.joints], self.wj)
            self.x[s:e], self.y[s:e], self.z[s:e] = ft[:3]
            n = e - s - self.K + 1
            ge = min(e, G)
            self.clip[s:ge] = c
            self.lo[s:ge] = s
            self.hi[s:ge] = s + n - 1
            if n > 0:
                self.mx[s:s + n], self.mz[s:s + n], self.cn[s:s + n] = _window_terms(
                    ft, self.wk, 0, n, W)
                self.ok[s:s + n] = True if allowed is None else allowed[c]
        self.inv_w = 1.0 / W

    @property
    def n_frames(self) -> int:
        return int(self.start[-1])

    def window_pairs(self) -> int:
        """Valid window pairs of the whole matrix (all ordered clip pairs)."""
        n = np.maximum(np.diff(self.start) - self.K + 1, 0)
        return int(n.sum()) ** 2

    def local(self, g):
        """Global window starts ``g`` -> ``(clip, window start in the clip)``, int64."""
        g = np.asarray(g, np.int64)
        c = self.clip[g].astype(np.int64)
        return c, g - self.start[c]

    def prepared(self, rows, cols) -> _Prepared:
        """The back ends' input for global window rows ``[r0, r1)`` x cols ``[c0, c1)``."""
        (r0, r1), (c0, c1) = rows, cols
        K = self.K
        p = _Prepared.__new__(_Prepared)
        p.K, p.wk, p.shape, p.inv_w = K, self.wk, (r1 - r0, c1 - c0), self.inv_w
        p.mxa, p.mza, p.ca = self.mx[r0:r1], self.mz[r0:r1], self.cn[r0:r1]
        p.mxb, p.mzb, p.cb = self.mx[c0:c1], self.mz[c0:c1], self.cn[c0:c1]
        xa, ya, za = (v[r0:r1 + K - 1] for v in (self.x, self.y, self.z))
        xb, yb, zb = (v[c0:c1 + K - 1] for v in (self.x, self.y, self.z))
        wj = self.wj
        p.LA = np.ascontiguousarray(np.concatenate([xa * wj, za * wj], axis=1))
        p.LY = np.ascontiguousarray(ya * wj)
        p.RX = np.ascontiguousarray(np.concatenate([xb, zb], axis=1).T)
        p.RZ = np.ascontiguousarray(np.concatenate([zb, -xb], axis=1).T)
        p.RY = np.ascontiguousarray(yb.T)
        return p

    def distance(self, rows, cols, backend="numba") -> np.ndarray:
        """Kovar distance (float32 RMS metres) of global windows ``rows x cols``."""
        return block_distance(self.prepared(rows, cols), backend)


def _clip_terms(X, wj):
    """``distance._frame_terms`` of one clip (centred on its own mean)."""
    return _frame_terms(X, wj)


def tiles(G: int, block: int) -> list:
    """The tiles ``(r0, r1, c0, c1)`` on and above the diagonal, row-major."""
    edges = list(range(0, G, block)) + [G]
    return [(edges[a], edges[a + 1], edges[b], edges[b + 1])
            for a in range(len(edges) - 1) for b in range(a, len(edges) - 1)]


def tile_minima(lib: FrameLibrary, tile, n: int, threshold: float, backend: str = "numba",
                halo: int | None = None, mirror: bool = True):
    """Transition candidates of one tile and of its mirror image.

    Parameters
    ----------
    lib : FrameLibrary
    tile : (r0, r1, c0, c1)
        Core of global window starts, ``r0 <= c0`` (from :func:`tiles`).
    n : int
        Neighbourhood (window starts) of the local minimum test.
    threshold : float
        Kept candidates are below it (RMS metres, exclusive).
    backend : str
        :data:`dodge.graph.distance.BACKENDS` name.
    halo : int, optional
        Window starts computed around the core (default ``n``: exact local
        minima).  A smaller halo tests each neighbourhood only within the
        computed box (the coarse-to-fine refinement, :mod:`dodge.graph.coarse`).
    mirror : bool
        Add the mirrored candidates of an off-diagonal tile (default True).

    Returns
    -------
    gi, gj : (P,) int64
        Global window starts (leave at ``gi``, land at ``gj``), mirrored
        pairs of an off-diagonal tile included, unsorted.
    dist : (P,) float32, metres
    stats : dict
        ``pairs_evaluated`` (computed, halo and invalid windows included) and
        ``candidates`` (below threshold, allowed and minimal among their 3 x 3
        neighbours, before the whole neighbourhood is tested),
        ``seconds_distance`` and ``seconds_minima`` (this tile's wall time),
        ``cpu_seconds_distance`` (this process's CPU time of the distance).
    """
    r0, r1, c0, c1 = tile
    G = lib.G
    h = n if halo is None else int(halo)
    er0, er1 = max(0, r0 - h), min(G, r1 + h)
    ec0, ec1 = max(0, c0 - h), min(G, c1 + h)
    t, cpu = time.perf_counter(), time.process_time()
    D = lib.distance((er0, er1), (ec0, ec1), backend)
    t1, cpu = time.perf_counter(), time.process_time() - cpu
    # per row / column of D: the first and last window of its clip (D coordinates)
    rlo = np.maximum(lib.lo[er0:er1] - er0, 0)
    rhi = np.minimum(lib.hi[er0:er1] - er0, er1 - er0 - 1)
    clo = np.maximum(lib.lo[ec0:ec1] - ec0, 0)
    chi = np.minimum(lib.hi[ec0:ec1] - ec0, ec1 - ec0 - 1)
    ci, cj = nb.select_global(D, r0 - er0, c0 - ec0, r1 - r0, c1 - c0, np.float32(threshold),
                              lib.ok[r0:r1], lib.ok[c0:c1], lib.clip[r0:r1], lib.clip[c0:c1],
                              r0 - c0, lib.K, rlo, rhi, clo, chi, n)
    st = {"pairs_evaluated": int(D.size), "candidates": int(ci.size),
          "seconds_distance": t1 - t, "cpu_seconds_distance": cpu}
    if ci.size:
        # the whole neighbourhood: ±n, clipped to the candidate's clips
        bl = np.maximum(ci - n, rlo[ci])
        bh = np.minimum(ci + n, rhi[ci])
        cl = np.maximum(cj - n, clo[cj])
        ch = np.minimum(cj + n, chi[cj])
        is_min = np.empty(ci.size, np.bool_)
        nb.local_minima_bounded(D, ci, cj, bl, bh, cl, ch, is_min)
        ci, cj = ci[is_min], cj[is_min]
    gi, gj, d = ci + er0, cj + ec0, D[ci, cj]
    st["seconds_minima"] = time.perf_counter() - t1
    if mirror and r0 != c0:  # the mirror tile below the diagonal (D is symmetric)
        gi, gj, d = np.concatenate([gi, gj]), np.concatenate([gj, gi]), np.concatenate([d, d])
    return gi, gj, d, st
