"""The OpenCL back end of the region-engine kernels (``kernels/*.cl`` via pyopencl).

Why this module exists: DESIGN.md §5 puts the data-parallel steps on OpenCL
(PoCL on CPU, any GPU driver elsewhere).  This module only marshals arrays
and launches; the kernels are ``kernels/raster.cl``, ``overlap.cl`` and
``distance.cl`` (shared code in ``common.h``), and they reproduce
:mod:`dodge.backends.numpy_ref` bit for bit (distances within 1e-5 m).
Implements DESIGN.md §4 "Regions and slab masks", "Pruning" and the Vd
distance of "Evaluation".

Launch shapes: one work-group per set (``rasterise``) or pair
(``pair_min_distance``), or per ``pairs_per_group`` pairs (``pair_overlap``;
several on a CPU, where PoCL's cost per group is then shared), so the
global size is always a whole number of work-groups, as PoCL requires (no
uneven groups).  The work-group size, the spheres staged in local memory at
a time and the pairs per group are tunables (:class:`OpenCLTuning`); tests
use tiny ones so small inputs cross work-item, chunk and group boundaries.
With one work-item per group (the CPU default) the programs are built with
``-DDODGE_WG1``: local barriers and atomics become plain code.

``pair_min_distance`` culls exactly and stops early (``stop_below``), like
the numba kernel but in a group-wide form (``kernels/distance.cl``): it
needs per-frame bounding spheres of the body (:func:`sphere_bounds`),
computed once per graph array.

Buffers: the graph's large arrays (candidate masks, body spheres and their
bounds) are uploaded once and reused across calls and blocks while the same
array comes back (:meth:`~dodge.backends._opencl_runtime.Runtime.kept`); on
a CPU device they, and large results, are used in place (zero-copy).  Other
inputs are copied per call.

Thread safety: see :mod:`dodge.backends._opencl_runtime` (per-thread queues
and kernels; the kept buffers and bounds are shared under a lock).  Every
call blocks until its results are back.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from ..errors import BackendUnavailable
from ..geometry.masks import MaskTables
from . import _opencl_runtime as R
from .numpy_ref import mark_capped, mark_stopped

__all__ = ["GEOM_DTYPE", "PROGRAMS", "OpenCLBackend", "OpenCLTuning"]

#: Mirrors ``geom_t`` in kernels/common.h.
GEOM_DTYPE = np.dtype([("res", "<i4"), ("n_slabs", "<i4"), ("words", "<i4"),
                       ("grp_rows", "<i4"), ("grp_words", "<i4"), ("inv_pixel", "<f4"),
                       ("offset", "<f4"), ("pad", "<i4")])

#: program file → kernel names.
PROGRAMS = {"raster.cl": ("rasterise",), "overlap.cl": ("pair_overlap",),
            "distance.cl": ("pair_min_distance",)}


@dataclass(frozen=True)
class OpenCLTuning:
    """Launch tunables of the OpenCL back end.

    Parameters
    ----------
    work_group_size : int or None
        Work-items per group for all three kernels; ``None``: 1 on a CPU
        device (PoCL runs work-groups on its threads; larger groups only add
        barrier overhead there: figures in ``docs/design-choices.md``, "Region
        engine"), 64 on others.
    sphere_chunk : int
        Spheres staged in local memory at a time (rasterise, pair_overlap).
    build_options : tuple of str
        Extra compiler options (``-I kernel_dir()`` is always added).
    pairs_per_group : int or None
        Pairs one work-group of ``pair_overlap`` walks in turn; ``None``:
        :data:`PAIRS_PER_GROUP_CPU` on a CPU device (PoCL's cost per
        work-group is then paid once per few pairs), 1 on others (a GPU
        wants many groups).
    """

    work_group_size: int | None = None
    sphere_chunk: int = 64
    build_options: tuple = ()
    pairs_per_group: int | None = None

    def __post_init__(self):
        wg = self.work_group_size
        if wg is not None and (not isinstance(wg, (int, np.integer)) or wg < 1):
            raise ValueError(f"OpenCLTuning.work_group_size must be a positive int, got {wg!r}")
        ppg = self.pairs_per_group
        if ppg is not None and (not isinstance(ppg, (int, np.integer)) or ppg < 1):
            raise ValueError(f"OpenCLTuning.pairs_per_group must be a positive int, got {ppg!r}")
        if not isinstance(self.sphere_chunk, (int, np.integer)) or self.sphere_chunk < 1:
            raise ValueError(f"OpenCLTuning.sphere_chunk must be a positive int, "
                             f"got {self.sphere_chunk!r}")


#: pairs per work-group of pair_overlap on a CPU device (see OpenCLTuning)
PAIRS_PER_GROUP_CPU = 16
#: frame distance: output rows per launch pair (bounds the float64 cross-sum buffers)
DIST_STRIP = 1024
#: frame distance: window pairs per work-item along a diagonal (framedist_window_roll)
DIST_ROLL = 64

#: body spheres per bounding block in pair_min_distance (consecutive spheres lie on one limb)
SPHERE_BLOCK = 6


def stop_f32(stop_below) -> np.float32:
    """``stop_below`` as the kernel's float32 threshold, rounded *down* (``-inf``: none).

    A pair the kernel stops (float32 distance < threshold <= stop_below) is
    then always below ``stop_below`` for :func:`mark_stopped` as well.
    """
    if stop_below is None or np.isneginf(stop_below):
        return np.float32(-np.inf)
    f = np.float32(stop_below)
    if np.isfinite(f) and float(f) > float(stop_below):
        f = np.nextafter(f, np.float32(-np.inf))
    return np.float32(f)


def sphere_bounds(es: np.ndarray, blk: int) -> tuple:
    """Bounding spheres of each frame's body spheres: whole body and blocks of ``blk``.

    Parameters
    ----------
    es : (TF, B, 4) float32, metres, edge-local frame (x, y, z, r)

    Returns
    -------
    fb : (TF, 4) float32
        Centre (x, y, z) and radius of a sphere containing every body sphere of the frame.
    bb : (TF, ceil(B / blk), 4) float32
        The same for each block of ``blk`` consecutive body spheres.

    Radii are padded (relative and absolute 1e-5 m, then rounded up to float32)
    so that rounding never makes a bound too tight.  A body sphere interpolated
    between two frames lies inside the interpolation of their bounds, which is
    what ``kernels/distance.cl`` uses as a lower bound.
    """
    e = es.astype(np.float64)
    TF, B = e.shape[:2]
    nblk = max(1, -(-B // blk))

    def bound(part):
        c = part[..., :3].mean(axis=-2)
        R = (np.linalg.norm(part[..., :3] - c[..., None, :], axis=-1) + part[..., 3]).max(-1)
        out = np.empty(part.shape[:-2] + (4,), np.float32)
        out[..., :3] = c
        r = R * (1.0 + 1e-5) + 1e-5
        r32 = r.astype(np.float32)
        out[..., 3] = np.where(r32 < r, np.nextafter(r32, np.float32(np.inf)), r32)
        return out

    if B == 0:
        return np.zeros((TF, 4), np.float32), np.zeros((TF, nblk, 4), np.float32)
    fb = bound(e)
    bb = np.empty((TF, nblk, 4), np.float32)
    for i in range(nblk):
        bb[:, i] = bound(e[:, i * blk:(i + 1) * blk])
    return fb, bb


def geometry(tab: MaskTables) -> np.ndarray:
    """The ``geom_t`` struct of ``tab`` (row groups of whole words, see common.h)."""
    grp_rows = 32 // math.gcd(tab.res, 32)
    g = np.zeros((), dtype=GEOM_DTYPE)
    g["res"], g["n_slabs"], g["words"] = tab.res, tab.n_slabs, tab.words
    g["grp_rows"], g["grp_words"] = grp_rows, grp_rows * tab.res // 32
    g["inv_pixel"], g["offset"] = tab.inv_pixel, tab.offset
    return g


class OpenCLBackend:
    """OpenCL implementation; methods take validated arrays and :class:`MaskTables`.

    Parameters
    ----------
    device : int, str, pyopencl.Device or None
        See :func:`dodge.backends._opencl_runtime.pick_device`.
    work_group_size, sphere_chunk, build_options, pairs_per_group
        See :class:`OpenCLTuning`.
    """

    name = "opencl"

    def __init__(self, device=None, work_group_size=None, sphere_chunk=64, build_options=(),
                 pairs_per_group=None):
        self.rt = R.Runtime(R.pick_device(device))
        self.cl = self.rt.cl
        wg = work_group_size
        if wg is None:
            wg = 1 if self.rt.is_cpu else 64
        ppg = pairs_per_group
        if ppg is None:
            ppg = PAIRS_PER_GROUP_CPU if self.rt.is_cpu else 1
        self.tuning = OpenCLTuning(int(wg), int(sphere_chunk), tuple(build_options), int(ppg))
        self.wg = self.tuning.work_group_size
        self._options = self.tuning.build_options + (("-DDODGE_WG1",) if self.wg == 1 else ())
        self.ppg = self.tuning.pairs_per_group
        self._lock = threading.Lock()
        self._es_cache = None
        if self.wg > self.rt.device.max_work_group_size:
            raise ValueError(f"work_group_size={self.wg} exceeds the device's maximum "
                             f"{self.rt.device.max_work_group_size}")

    def describe(self) -> str:
        return f"opencl on {self.rt.describe()}, work-group {self.wg}"

    def build_all(self, extra_options=()):
        """Build every program now (e.g. with ``("-Werror",)``); returns the programs."""
        opts = self._options + tuple(extra_options)
        return {name: self.rt.build(name, opts) for name in PROGRAMS}

    def _kernel(self, prog, name):
        return self.rt.kernel(prog, name, self._options)

    def _run(self, knl, n_groups, args, outs):
        q = self.rt.queue()
        knl.set_args(*args)
        self.cl.enqueue_nd_range_kernel(q, knl, (n_groups * self.wg,), (self.wg,))
        self.rt.read_back_all(q, outs)

    def _tables(self, tab):
        d = self.rt.to_device
        return d(tab.xc), d(tab.zc), d(tab.yb), geometry(tab)

    # ------------------------------------------------------------------ rasterise
    def rasterise(self, spheres, set_offsets, placements, tab: MaskTables) -> np.ndarray:
        S = len(placements)
        if S == 0 or len(spheres) == 0:
            return np.zeros((S, tab.n_slabs, tab.words), dtype=np.uint32)
        out = np.zeros((S, tab.n_slabs, tab.words), dtype=np.uint32)
        d = self.rt.to_device
        xc, zc, yb, g = self._tables(tab)
        ob = self.rt.out_buffer(out)
        # used in place (a CPU device), the zeroed host array needs only the live rows
        zeroed = np.int32(bool(ob.flags & self.cl.mem_flags.USE_HOST_PTR))
        ch = self.tuning.sphere_chunk
        L = self.cl.LocalMemory
        args = (d(spheres), d(set_offsets), d(placements), xc, zc, yb, g, np.int32(ch), zeroed,
                ob, L(4 * tab.words), L(16 * ch), L(16 * ch))
        self._run(self._kernel("raster.cl", "rasterise"), S, args, [(out, ob)])
        return out

    # ------------------------------------------------------------------ pair_overlap
    def pair_overlap(self, att, att_off, body, avoid, pa, pm, pp, pw, tab: MaskTables) -> dict:
        P = len(pa)
        out = {k: np.zeros((P, tab.n_slabs), dtype=np.int32) for k in ("body", "avoid", "attack")}
        if P == 0 or len(att) == 0:
            return out
        d = self.rt.to_device
        xc, zc, yb, g = self._tables(tab)
        obs = [self.rt.out_buffer(out[k]) for k in ("body", "avoid", "attack")]
        ch = self.tuning.sphere_chunk
        L = self.cl.LocalMemory
        ppg = self.ppg
        k = self.rt.kept
        args = (d(att), d(att_off), k(body), k(avoid), d(pa), d(pm), d(pp), d(pw), xc, zc, yb,
                g, np.int32(ch), np.int32(P), np.int32(ppg), *obs, L(4 * tab.words),
                L(16 * ch), L(16 * ch), L(12 * tab.n_slabs))
        outs = [(out[k], b) for k, b in zip(("body", "avoid", "attack"), obs)]
        self._run(self._kernel("overlap.cl", "pair_overlap"), -(-P // ppg), args, outs)
        return out

    # ------------------------------------------------------------------ pair_min_distance
    def _body_buffers(self, es):
        """Device buffers of ``es`` and of its bounds (:func:`sphere_bounds`): built and
        uploaded once while the same large array (the graph's) comes back (see
        :meth:`Runtime.kept`); for a small one they are made afresh (cheap)."""
        key = (id(es), es.ctypes.data, es.shape)
        with self._lock:
            hit = self._es_cache
        small = es.nbytes < self.rt.KEEP_MIN_BYTES   # cheap: recomputed every call
        if small or hit is None or hit[0] != key:
            fb, bb = sphere_bounds(es, SPHERE_BLOCK)
            hit = (key, es, fb, bb)          # holds es: its id stays unique while cached
            with self._lock:
                self._es_cache = hit
        _, _, fb, bb = hit
        if small:
            d = self.rt.to_device
            return d(es), d(fb), d(bb), bb.shape[1], hit
        k = self.rt.kept
        return k(es), k(fb, always=True), k(bb, always=True), bb.shape[1], hit

    def pair_min_distance(self, att, att_off, es, e_off, s_off, se, st0, sf0, srate, sp, pa,
                          stop_below=None, caps=None):
        """``caps``: the rule of :func:`~dodge.backends.numpy_ref.mark_capped` (the kernel
        skips what cannot come within them, then the rule on its distances)."""
        P = len(pa)
        dmin = np.full(P, np.inf, np.float32)
        tmin = np.full(P, np.nan, np.float32)
        bidx = np.full(P, -1, np.int32)
        aidx = np.full(P, -1, np.int32)
        B = es.shape[1]
        if P == 0 or len(att) == 0 or B == 0:
            return mark_capped(mark_stopped((dmin, tmin, bidx, aidx), stop_below), caps)
        d = self.rt.to_device
        # kept alive until the launch has finished (to_device may use it in place)
        caps32 = np.ascontiguousarray(np.full(P, np.inf) if caps is None else caps, np.float32)
        d_es, d_fb, d_bb, nblk, _keep = self._body_buffers(es)
        outs = [(h, self.rt.out_buffer(h)) for h in (dmin, tmin, bidx, aidx)]
        L = self.cl.LocalMemory
        args = (d(att), d(att_off), d_es, d(e_off), d(s_off), d(se), d(st0), d(sf0), d(srate),
                d(sp), d(pa), np.int32(B), d_fb, d_bb, np.int32(nblk), np.int32(SPHERE_BLOCK),
                stop_f32(stop_below), d(caps32), *(b for _, b in outs),
                L(4 * self.wg), L(4 * self.wg), L(4 * self.wg))
        self._run(self._kernel("distance.cl", "pair_min_distance"), P, args, outs)
        # the kernel stops a pair at its first distance below stop_below (exact otherwise);
        # the rule then reports every pair below it as such
        return mark_capped(mark_stopped((dmin, tmin, bidx, aidx), stop_below), caps)

    # ------------------------------------------------------------------ frame_distance
    def frame_distance(self, p) -> np.ndarray:
        """Kovar frame distances of a prepared block (:class:`dodge.graph.distance._Prepared`).

        ``kernels/framedist.cl``: cross sums, then windowing + closed form, in
        float64.  Uniform window weights roll the window sums along the
        diagonals (``framedist_window_roll``, O(1) per pair); other weights sum
        ``K`` terms per pair (``framedist_window``).  The device must support
        fp64 (``cl_khr_fp64``); the programs are built without this back end's
        region-kernel options (as before the distance joined this class).
        """
        cl = self.cl
        rt = self.rt
        dev = rt.device
        if "cl_khr_fp64" not in dev.extensions:
            raise BackendUnavailable(f"frame_distance: OpenCL device {dev.name.strip()!r} has "
                                     "no fp64 (cl_khr_fp64), which the distance needs")
        NA, NB = p.shape
        out = np.empty((NA, NB), np.float32)
        if NA == 0 or NB == 0:
            return out
        K, J = p.K, p.LY.shape[1]
        MB = NB + K - 1
        q = rt.queue()
        cross = rt.kernel("framedist.cl", "framedist_cross")
        window = rt.kernel("framedist.cl", "framedist_window")
        roll = rt.kernel("framedist.cl", "framedist_window_roll")
        uniform = bool(np.all(p.wk == p.wk[0]))
        # frame-major features: A rows [wj x, wj z, wj y], B rows [x, z, y] (B's from RX, RY)
        la = np.ascontiguousarray(np.concatenate([p.LA, p.LY], axis=1))
        rb = np.ascontiguousarray(np.concatenate([p.RX, p.RY], axis=0).T)
        mf = cl.mem_flags

        def ro(a):  # a read-only copy on the device (own buffers: no host memory is shared)
            return cl.Buffer(rt.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR,
                             hostbuf=np.ascontiguousarray(a))

        d_rb, d_wk = ro(rb), ro(p.wk)
        d_b = [ro(v) for v in (p.mxb, p.mzb, p.cb)]
        rows = min(NA, DIST_STRIP)
        d_s = [cl.Buffer(rt.ctx, mf.READ_WRITE, (rows + K - 1) * MB * 8) for _ in range(3)]
        d_out = cl.Buffer(rt.ctx, mf.WRITE_ONLY, rows * NB * 4)
        i32, f64 = np.int32, np.float64
        L0, L1 = 16, 4
        for s in range(0, NA, DIST_STRIP):
            e = min(NA, s + DIST_STRIP)
            m = e - s + K - 1
            d_la = ro(la[s:s + m])
            d_a = [ro(v[s:e]) for v in (p.mxa, p.mza, p.ca)]
            g = (-(-MB // L0) * L0, -(-m // L1) * L1)
            cross(q, g, (L0, L1), i32(m), i32(MB), i32(J), d_la, d_rb, *d_s)
            if uniform:  # O(1) per pair: rolling sums along the diagonals, DIST_ROLL rows each
                n_diag = e - s + NB - 1
                n_seg = -(-min(e - s, NB) // DIST_ROLL)  # segments along the longest diagonal
                g = (-(-n_diag // L0) * L0, -(-n_seg // L1) * L1)
                roll(q, g, (L0, L1), i32(e - s), i32(NB), i32(K), i32(MB), i32(DIST_ROLL), *d_s,
                     f64(p.wk[0]), *d_a, *d_b, f64(p.inv_w), d_out)
            else:
                g = (-(-NB // L0) * L0, -(-(e - s) // L1) * L1)
                window(q, g, (L0, L1), i32(e - s), i32(NB), i32(K), i32(MB), *d_s, d_wk, *d_a,
                       *d_b, f64(p.inv_w), d_out)
            cl.enqueue_copy(q, out[s:e], d_out, is_blocking=True)
        return out
