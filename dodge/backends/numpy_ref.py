"""The NumPy reference back end: the *specification* of the region-engine kernels.

Why this module exists: the accelerated back ends (numba, OpenCL) are tested
against this one and must reproduce its bitsets and counts exactly and its
distances within 1e-5 m.  It is written to be read, not to be fast: one
Python loop over sets/pairs/spheres, a boolean image per mask, packed at the
end.  Implements DESIGN.md §4 "Regions and slab masks", "Pruning" and the Vd
distance of "Evaluation", and §5 (the reference implementation).

The functions take already-validated arrays (see :mod:`dodge.backends`, whose
public wrappers check shapes, dtypes and CSR offsets once for every back end)
and the host tables of :func:`dodge.geometry.masks.mask_tables`.  The
rasterisation rule, the bit layout and the placement rule are documented in
:mod:`dodge.geometry.masks`.
"""
from __future__ import annotations

import numpy as np

from ..geometry.masks import MaskTables, apply_placement, candidate_range, pack_bits, popcount

__all__ = ["NumpyBackend"]

F32 = np.float32


def slab_gap(cy, lo, hi):
    """Distance (float32) from height ``cy`` to slab ``[lo, hi]``; 0 inside it."""
    if cy < lo:
        return F32(lo - cy)
    if cy > hi:
        return F32(cy - hi)
    return F32(0.0)


def mark_sphere(image: np.ndarray, sphere: np.ndarray, tab: MaskTables) -> None:
    """OR one sphere into a boolean slab image, in place.

    Parameters
    ----------
    image : (n_slabs, res, res) bool, indexed [slab, iz, ix]
    sphere : (4,) float32, metres, mask frame (x, y, z, r)
    tab : MaskTables
    """
    cx, cy, cz, r = (F32(v) for v in sphere[:4])
    rr = r * r
    xlo, xhi = candidate_range(cx, r, tab.inv_pixel, tab.offset, tab.res)
    zlo, zhi = candidate_range(cz, r, tab.inv_pixel, tab.offset, tab.res)
    if xlo > xhi or zlo > zhi:
        return  # wholly outside the window
    dx = tab.xc[xlo:xhi + 1] - cx  # float32
    dz = tab.zc[zlo:zhi + 1] - cz
    planar = (dx * dx)[None, :] + (dz * dz)[:, None]  # [iz, ix], float32
    for s in range(tab.n_slabs):
        d = slab_gap(cy, tab.yb[s], tab.yb[s + 1])
        hit = planar + d * d <= rr
        image[s, zlo:zhi + 1, xlo:xhi + 1] |= hit


def raster_image(spheres: np.ndarray, place: np.ndarray, tab: MaskTables) -> np.ndarray:
    """Boolean slab images ``(n_slabs, res, res)`` of ``spheres (K, 4+)`` placed by ``place``."""
    image = np.zeros((tab.n_slabs, tab.res, tab.res), dtype=bool)
    placed = apply_placement(place, spheres[:, :4]) if len(spheres) else spheres
    for sph in placed:
        mark_sphere(image, sph, tab)
    return image


def mark_stopped(out, stop_below):
    """Apply the ``stop_below`` rule of ``pair_min_distance`` to its four outputs, in place.

    A pair whose minimum distance is below ``stop_below`` (metres) is reported
    only as such: distance ``-inf``, time NaN, indices -1.  Every back end
    applies this same rule, so results stay comparable pair by pair.
    """
    dmin, tmin, bidx, aidx = out
    if stop_below is not None and np.isfinite(stop_below):
        hit = dmin < stop_below
        dmin[hit] = -np.inf
        tmin[hit] = np.nan
        bidx[hit] = -1
        aidx[hit] = -1
    return out


def mark_capped(out, caps):
    """Apply the ``caps`` rule of ``pair_min_distance`` to its four outputs, in place.

    A pair whose minimum distance exceeds its cap (metres, ``caps (P,)``; ``None``
    or ``inf``: no cap) is reported as beyond it: distance ``+inf``, time NaN,
    indices -1.  Pairs at or below their cap are exact.  The search passes a
    candidate's cap as the largest distance at which it could still be chosen,
    so a back end may skip every attack sphere that cannot come that close.
    """
    if caps is None:
        return out
    dmin, tmin, bidx, aidx = out
    far = dmin > np.asarray(caps, np.float64)
    dmin[far] = np.inf
    tmin[far] = np.nan
    bidx[far] = -1
    aidx[far] = -1
    return out


def _segment_of(t, t0s):
    """Index of the last segment starting at or before ``t`` (0 if ``t`` precedes all)."""
    j = int(np.searchsorted(t0s, t, side="right")) - 1
    return max(j, 0)


class NumpyBackend:
    """Reference implementation; methods take validated arrays and :class:`MaskTables`."""

    name = "numpy"

    def describe(self) -> str:
        return "numpy reference (specification, not optimised)"

    # ------------------------------------------------------------------ rasterise
    def rasterise(self, spheres, set_offsets, placements, tab: MaskTables) -> np.ndarray:
        """``(S, n_slabs, W)`` uint32: the OR of each set's spheres, placed into the mask frame."""
        S = len(placements)
        out = np.zeros((S, tab.n_slabs, tab.words), dtype=np.uint32)
        for k in range(S):
            sph = spheres[set_offsets[k]:set_offsets[k + 1]]
            out[k] = pack_bits(raster_image(sph, placements[k], tab))
        return out

    # ------------------------------------------------------------------ pair_overlap
    def pair_overlap(self, att_spheres, att_offsets, body_masks, avoid_masks, pair_attack,
                     pair_mask, pair_placement, pair_window, tab: MaskTables) -> dict:
        """Per pair and slab: popcounts of attack∩body, attack∩avoid and attack."""
        P = len(pair_attack)
        res = {k: np.zeros((P, tab.n_slabs), dtype=np.int32) for k in ("body", "avoid", "attack")}
        for p in range(P):
            a = pair_attack[p]
            sph = att_spheres[att_offsets[a]:att_offsets[a + 1]]
            t0, t1 = pair_window[p]
            sph = sph[(sph[:, 4] >= t0) & (sph[:, 4] <= t1)]
            att = pack_bits(raster_image(sph, pair_placement[p], tab))  # (n_slabs, W)
            m = pair_mask[p]
            res["body"][p] = popcount(att & body_masks[m])
            res["avoid"][p] = popcount(att & avoid_masks[m])
            res["attack"][p] = popcount(att)
        return res

    # ------------------------------------------------------------------ pair_min_distance
    def pair_min_distance(self, att_spheres, att_offsets, edge_spheres, edge_frame_offsets,
                          seg_offsets, seg_edge, seg_t0, seg_f0, seg_rate, seg_placement,
                          pair_attack, stop_below=None, caps=None):
        """Minimum signed sphere distance per pair along its time-warped path (float64 math).

        Ties keep the first minimum in (attack sphere, body sphere) order.
        ``stop_below``: see :func:`mark_stopped`; ``caps``: see :func:`mark_capped`
        (the exact minimum, then the rules).
        """
        P = len(pair_attack)
        B = edge_spheres.shape[1]
        dmin = np.full(P, np.inf, dtype=np.float64)
        tmin = np.full(P, np.nan, dtype=np.float64)
        bidx = np.full(P, -1, dtype=np.int32)
        aidx = np.full(P, -1, dtype=np.int32)
        for p in range(P):
            a = pair_attack[p]
            s_lo, s_hi = seg_offsets[p], seg_offsets[p + 1]
            t0s = seg_t0[s_lo:s_hi].astype(np.float64)
            for k in range(att_offsets[a], att_offsets[a + 1]):
                if B == 0:
                    break
                x, y, z, r, t = att_spheres[k].astype(np.float64)
                j = s_lo + _segment_of(t, t0s)
                e = seg_edge[j]
                row0 = edge_frame_offsets[e]
                nf = edge_frame_offsets[e + 1] - row0
                f = float(seg_f0[j]) + (t - float(seg_t0[j])) * float(seg_rate[j])
                f = min(max(f, 0.0), nf - 1.0)
                i0 = int(np.floor(f))
                w = f - i0
                i1 = min(i0 + 1, nf - 1)
                s0 = edge_spheres[row0 + i0].astype(np.float64)
                s1 = edge_spheres[row0 + i1].astype(np.float64)
                body = (1.0 - w) * s0 + w * s1  # (B, 4) edge-local
                c, s, tx, tz = seg_placement[j].astype(np.float64)
                bx = c * body[:, 0] + s * body[:, 2] + tx
                bz = -s * body[:, 0] + c * body[:, 2] + tz
                dist = (np.sqrt((x - bx) ** 2 + (y - body[:, 1]) ** 2 + (z - bz) ** 2)
                        - r - body[:, 3])
                b = int(np.argmin(dist))  # first minimum
                if dist[b] < dmin[p]:
                    dmin[p], tmin[p], bidx[p], aidx[p] = dist[b], t, b, k
        return mark_capped(mark_stopped((dmin.astype(np.float32), tmin.astype(np.float32),
                                         bidx, aidx), stop_below), caps)

    # ------------------------------------------------------------------ frame_distance
    def frame_distance(self, p) -> np.ndarray:
        """Kovar frame distances of a prepared block (:class:`dodge.graph.distance._Prepared`).

        The specification: matrix products, then window sums along diagonals,
        then the closed form (see :mod:`dodge.graph.distance`); ``p.shape``
        float32 RMS metres.
        """
        NA, NB = p.shape
        Sxx, Sxz, Syy = p.LA @ p.RX, p.LA @ p.RZ, p.LY @ p.RY
        Wxx, Wxz, Wyy = np.zeros((NA, NB)), np.zeros((NA, NB)), np.zeros((NA, NB))
        for k in range(p.K):  # sum along diagonals: frame pair (i+k, j+k) of window pair (i, j)
            Wxx += p.wk[k] * Sxx[k:k + NA, k:k + NB]
            Wxz += p.wk[k] * Sxz[k:k + NA, k:k + NB]
            Wyy += p.wk[k] * Syy[k:k + NA, k:k + NB]
        a = Wxx - (np.outer(p.mxa, p.mxb) + np.outer(p.mza, p.mzb)) * p.inv_w
        b = Wxz - (np.outer(p.mxa, p.mzb) - np.outer(p.mza, p.mxb)) * p.inv_w
        D = p.ca[:, None] + p.cb[None, :] - 2.0 * Wyy - 2.0 * np.sqrt(a * a + b * b)
        return np.sqrt(np.maximum(D, 0.0) * p.inv_w).astype(np.float32)
