"""Back-end registry and the one input-checking path of the region-engine kernels.

Why this module exists: DESIGN.md §5 asks for one reference implementation
(NumPy) and accelerated ones (numba, OpenCL) behind a single signature.  The
back end is chosen by name through the explicit registry :data:`BACKENDS`;
:class:`Backend` validates every input once (shapes, dtypes, CSR offsets,
index ranges, finiteness) with a ``ValueError`` naming the argument and the
index, then dispatches to the implementation.  Nothing here imports numba or
pyopencl at import time: asking for a back end that cannot run raises
:class:`dodge.errors.BackendUnavailable` with the reason.

The kernels (DESIGN.md §4 "Regions and slab masks", "Pruning", the Vd
distance of "Evaluation", and "Motion graph" for the frame distance):

* :meth:`Backend.rasterise` -- spheres → slab bitsets;
* :meth:`Backend.pair_overlap` -- per (attack, candidate) pair, popcounts of
  attack ∩ body-always, attack ∩ avoid and of the attack mask, per slab;
* :meth:`Backend.pair_min_distance` -- per pair, the minimum signed distance
  between attack spheres and time-warped, interpolated body spheres;
* :meth:`Backend.frame_distance` -- Kovar's frame distance of a block of
  window pairs (the graph build's costly step).  Its inputs are checked and
  prepared by :func:`dodge.graph.distance.frame_distance`, the public entry;
  this registry is the only one (issue 13: the distance kept its own before).

Thread safety: every back end may be called from several threads at once.
The NumPy one holds no state; numba serialises its (internally parallel)
calls with a lock; OpenCL uses one command queue and kernel objects per
thread (see :mod:`dodge.backends._opencl_runtime`).
"""
from __future__ import annotations

import logging
import os
import threading

import numpy as np

from ..geometry.masks import MaskConfig
from ..errors import BackendUnavailable
from . import _opencl_runtime as R

__all__ = ["BACKENDS", "Backend", "BackendUnavailable", "available_backends", "get_backend"]

log = logging.getLogger("dodge.backends")


def _make_numpy(**kw):
    if kw:
        raise TypeError(f"the numpy back end takes no options, got {sorted(kw)}")
    from .numpy_ref import NumpyBackend
    return NumpyBackend()


def _make_numba(**kw):
    if kw:
        raise TypeError(f"the numba back end takes no options, got {sorted(kw)}")
    try:
        from .numba_be import NumbaBackend
    except ImportError as exc:  # pragma: no cover - numba is a hard dependency
        raise BackendUnavailable(f"numba back end unavailable: {exc}") from exc
    return NumbaBackend()


def _make_opencl(**kw):
    from .opencl_be import OpenCLBackend
    return OpenCLBackend(**kw)


#: name → factory; factories raise BackendUnavailable when the back end cannot run.
BACKENDS = {"numpy": _make_numpy, "numba": _make_numba, "opencl": _make_opencl}

_cache: dict = {}
_cache_lock = threading.Lock()


# --------------------------------------------------------------------------- input checks
#: Largest |coordinate|, radius or time accepted (metres / seconds): keeps every
#: float32 intermediate of the kernels finite.
MAX_COORD = 1.0e6


def _arr(fn, name, a, shape, kinds, dtype):
    arr = np.asarray(a)
    if arr.dtype.kind not in kinds:
        want = {"f": "a floating-point", "iu": "an integer", "u": "an unsigned"}[kinds]
        raise ValueError(f"{fn}: {name} must have {want} dtype, got {arr.dtype}")
    if arr.ndim != len(shape) or any(w is not None and w != n for w, n in zip(shape, arr.shape)):
        want = "(" + ", ".join("*" if w is None else str(w) for w in shape) + ")"
        raise ValueError(f"{fn}: {name} must have shape {want}, got {arr.shape}")
    return arr


def _first(bad) -> str:
    idx = np.argwhere(bad)[0]
    return "[" + ", ".join(str(int(i)) for i in idx) + "]"


def _f32(fn, name, a, shape, limit=MAX_COORD):
    """Float input → C-contiguous float32, finite and within ±limit (inf allowed if None)."""
    arr = _arr(fn, name, a, shape, "f", np.float32)
    out = np.ascontiguousarray(arr, dtype=np.float32)
    bad = np.isnan(out) if limit is None else ~(np.abs(out) <= limit)
    if bad.any():
        i = _first(bad)
        raise ValueError(f"{fn}: {name}{i} = {out[tuple(np.argwhere(bad)[0])]} is not a finite "
                         f"number" + ("" if limit is None else f" within ±{limit:g}"))
    return out


def _i32(fn, name, a, shape):
    arr = _arr(fn, name, a, shape, "iu", np.int32)
    if arr.size and (arr.min() < -2**31 or arr.max() >= 2**31):
        raise ValueError(f"{fn}: {name} has values outside the int32 range")
    return np.ascontiguousarray(arr, dtype=np.int32)


def _radius(fn, name, arr, col=3):
    bad = arr[..., col] < 0
    if bad.any():
        raise ValueError(f"{fn}: {name}{_first(bad)} has a negative radius "
                         f"{arr[..., col][bad][0]}")


def _csr(fn, name, off, n_values, n_rows=None):
    off = _i32(fn, name, off, (None if n_rows is None else n_rows + 1,))
    if len(off) == 0:
        raise ValueError(f"{fn}: {name} must hold at least one entry (0)")
    if off[0] != 0:
        raise ValueError(f"{fn}: {name}[0] must be 0, got {off[0]}")
    dec = np.nonzero(np.diff(off) < 0)[0]
    if len(dec):
        i = int(dec[0]) + 1
        raise ValueError(f"{fn}: {name} must be non-decreasing: {name}[{i}] = {off[i]} < "
                         f"{name}[{i - 1}] = {off[i - 1]}")
    if off[-1] != n_values:
        raise ValueError(f"{fn}: {name}[-1] = {off[-1]} must equal the number of rows it "
                         f"indexes ({n_values})")
    return off


def _index(fn, name, idx, n, what):
    bad = (idx < 0) | (idx >= n)
    if bad.any():
        i = int(np.nonzero(bad)[0][0])
        raise ValueError(f"{fn}: {name}[{i}] = {idx[i]} is out of range [0, {n}) ({what})")


def _check_cfg(cfg):
    if not isinstance(cfg, MaskConfig):
        raise TypeError(f"cfg must be a dodge.geometry.MaskConfig, got {type(cfg).__name__}")


def _check_rasterise(spheres, set_offsets, placements):
    fn = "rasterise"
    spheres = _f32(fn, "spheres", spheres, (None, 4))
    _radius(fn, "spheres", spheres)
    placements = _f32(fn, "placements", placements, (None, 4))
    set_offsets = _csr(fn, "set_offsets", set_offsets, len(spheres), len(placements))
    return spheres, set_offsets, placements


def _check_attack(fn, att_spheres, att_offsets):
    att = _f32(fn, "att_spheres", att_spheres, (None, 5))
    _radius(fn, "att_spheres", att)
    off = _csr(fn, "att_offsets", att_offsets, len(att))
    return att, off


def _check_pair_overlap(att_spheres, att_offsets, body_masks, avoid_masks, pair_attack,
                        pair_mask, pair_placement, pair_window, cfg):
    fn = "pair_overlap"
    att, att_off = _check_attack(fn, att_spheres, att_offsets)
    masks = []
    for name, m in (("body_masks", body_masks), ("avoid_masks", avoid_masks)):
        m = np.asarray(m)
        if m.dtype != np.uint32:
            raise ValueError(f"{fn}: {name} must be uint32 bitsets, got {m.dtype}")
        _arr(fn, name, m, (None, cfg.n_slabs, cfg.words_per_slab), "u", np.uint32)
        masks.append(np.ascontiguousarray(m))
    body, avoid = masks
    if len(body) != len(avoid):
        raise ValueError(f"{fn}: body_masks has {len(body)} masks but avoid_masks has "
                         f"{len(avoid)}; pair_mask indexes both")
    pa = _i32(fn, "pair_attack", pair_attack, (None,))
    P = len(pa)
    pm = _i32(fn, "pair_mask", pair_mask, (P,))
    pp = _f32(fn, "pair_placement", pair_placement, (P, 4))
    pw = _f32(fn, "pair_window", pair_window, (P, 2), limit=None)
    _index(fn, "pair_attack", pa, len(att_off) - 1, "attacks in att_offsets")
    _index(fn, "pair_mask", pm, len(body), "masks in body_masks")
    inv = pw[:, 0] > pw[:, 1]
    if inv.any():
        i = int(np.nonzero(inv)[0][0])
        raise ValueError(f"{fn}: pair_window[{i}] = {pw[i].tolist()} has t0 > t1")
    return att, att_off, body, avoid, pa, pm, pp, pw


def _check_pair_min_distance(att_spheres, att_offsets, edge_spheres, edge_frame_offsets,
                             seg_offsets, seg_edge, seg_t0, seg_f0, seg_rate, seg_placement,
                             pair_attack):
    fn = "pair_min_distance"
    att, att_off = _check_attack(fn, att_spheres, att_offsets)
    es = _f32(fn, "edge_spheres", edge_spheres, (None, None, 4))
    _radius(fn, "edge_spheres", es)
    e_off = _csr(fn, "edge_frame_offsets", edge_frame_offsets, len(es))
    pa = _i32(fn, "pair_attack", pair_attack, (None,))
    P = len(pa)
    _index(fn, "pair_attack", pa, len(att_off) - 1, "attacks in att_offsets")
    se = _i32(fn, "seg_edge", seg_edge, (None,))
    NS = len(se)
    s_off = _csr(fn, "seg_offsets", seg_offsets, NS, P)
    empty = np.nonzero(np.diff(s_off) == 0)[0]
    if len(empty):
        raise ValueError(f"{fn}: pair {int(empty[0])} has no path segment "
                         "(seg_offsets must give every pair at least one)")
    t0 = _f32(fn, "seg_t0", seg_t0, (NS,))
    f0 = _f32(fn, "seg_f0", seg_f0, (NS,))
    rate = _f32(fn, "seg_rate", seg_rate, (NS,))
    sp = _f32(fn, "seg_placement", seg_placement, (NS, 4))
    _index(fn, "seg_edge", se, len(e_off) - 1, "edges in edge_frame_offsets")
    nf = np.diff(e_off)[se] if NS else np.zeros(0, np.int32)
    if (nf < 1).any():
        j = int(np.nonzero(nf < 1)[0][0])
        raise ValueError(f"{fn}: seg_edge[{j}] = {se[j]} names an edge with no frames")
    if NS > 1:
        starts = np.zeros(NS, dtype=bool)
        starts[s_off[:-1]] = True
        down = np.nonzero((np.diff(t0) < 0) & ~starts[1:])[0]
        if len(down):
            j = int(down[0]) + 1
            raise ValueError(f"{fn}: seg_t0 must not decrease within a pair's path: "
                             f"seg_t0[{j}] = {t0[j]} < seg_t0[{j - 1}] = {t0[j - 1]}")
    return att, att_off, es, e_off, s_off, se, t0, f0, rate, sp, pa


class Backend:
    """A back end behind the common, validated signatures.

    Obtain one with :func:`get_backend`.  ``name`` is ``"numpy"``,
    ``"numba"`` or ``"opencl"``; ``impl`` is the implementation object.
    """

    def __init__(self, name: str, impl):
        self.name = name
        self.impl = impl

    def __repr__(self):
        return f"<dodge Backend {self.name}: {self.describe()}>"

    def describe(self) -> str:
        """One line naming the back end and, for OpenCL, the device."""
        return self.impl.describe()

    def rasterise(self, spheres, set_offsets, placements, cfg: MaskConfig | None = None):
        """Rasterise sets of spheres into slab masks (the OR of each set's spheres).

        Parameters
        ----------
        spheres : (N, 4) float32, metres, each set's own frame
            ``x, y, z, r`` (``r >= 0``).
        set_offsets : (S+1,) int32
            CSR: set ``k`` is ``spheres[set_offsets[k]:set_offsets[k+1]]``.
        placements : (S, 4) float32
            ``(c, s, tx, tz)`` set frame → mask frame (see :mod:`dodge.geometry.masks`).
        cfg : MaskConfig, optional
            Mask geometry (default ``MaskConfig()``).

        Returns
        -------
        (S, n_slabs, W) uint32
            Bitsets in the layout of :mod:`dodge.geometry.masks`.
        """
        cfg = MaskConfig() if cfg is None else cfg
        _check_cfg(cfg)
        spheres, set_offsets, placements = _check_rasterise(spheres, set_offsets, placements)
        return self.impl.rasterise(spheres, set_offsets, placements, cfg.tables())

    def pair_overlap(self, att_spheres, att_offsets, body_masks, avoid_masks, pair_attack,
                     pair_mask, pair_placement, pair_window, cfg: MaskConfig | None = None):
        """Overlap counts of (attack, candidate mask) pairs, all pairs in one launch.

        Parameters
        ----------
        att_spheres : (NA, 5) float32
            ``x, y, z, r`` (metres, each attack's frame) and ``t`` (seconds).
        att_offsets : (A+1,) int32
            CSR over attacks.
        body_masks, avoid_masks : (M, n_slabs, W) uint32
            Per candidate mask, in the candidate's mask frame.
        pair_attack, pair_mask : (P,) int32
            The attack and the mask row of each pair.
        pair_placement : (P, 4) float32
            Attack frame → the candidate's mask frame.
        pair_window : (P, 2) float32, seconds
            ``[t0, t1]`` inclusive; only attack spheres with ``t0 <= t <= t1``
            count (``(-inf, inf)`` for the whole attack); ``t0 <= t1``.
        cfg : MaskConfig, optional

        Returns
        -------
        dict of (P, n_slabs) int32
            ``body`` = |attack ∩ body|, ``avoid`` = |attack ∩ avoid|,
            ``attack`` = |attack| (pixel counts per slab).
        """
        cfg = MaskConfig() if cfg is None else cfg
        _check_cfg(cfg)
        args = _check_pair_overlap(att_spheres, att_offsets, body_masks, avoid_masks,
                                    pair_attack, pair_mask, pair_placement, pair_window, cfg)
        return self.impl.pair_overlap(*args, cfg.tables())

    def pair_min_distance(self, att_spheres, att_offsets, edge_spheres, edge_frame_offsets,
                          seg_offsets, seg_edge, seg_t0, seg_f0, seg_rate, seg_placement,
                          pair_attack, stop_below=None, caps=None):
        """Minimum signed distance between each pair's attack and its time-warped body.

        Parameters
        ----------
        att_spheres : (NA, 5) float32
            ``x, y, z, r`` (metres, query frame) and ``t`` (seconds, query time).
        att_offsets : (A+1,) int32
            CSR over attacks.
        edge_spheres : (TF, B, 4) float32, metres, each edge's local frame
            Body spheres per frame; edge ``e`` owns rows
            ``[edge_frame_offsets[e], edge_frame_offsets[e+1])``.
        edge_frame_offsets : (E+1,) int32
            CSR over edges (frames).
        seg_offsets : (P+1,) int32
            CSR: pair ``p``'s path is segments ``[seg_offsets[p], seg_offsets[p+1])``;
            every pair has at least one, with non-decreasing ``seg_t0``.
        seg_edge : (NS,) int32
            Edge of each segment (that edge must have at least one frame).
        seg_t0 : (NS,) float32, seconds
            Query time at which the segment starts.
        seg_f0 : (NS,) float32, frames
            Fractional frame of the edge at ``seg_t0``.
        seg_rate : (NS,) float32, frames per second of query time
            ``fps * p`` (the time warp).
        seg_placement : (NS, 4) float32
            Edge-local → query frame.
        pair_attack : (P,) int32
        stop_below : float or None, metres
            When given, a pair whose minimum distance is below it is reported
            only as such (distance ``-inf``, time NaN, indices -1) and a back
            end may stop that pair at the first distance below it; every other
            pair is exact.  The search passes its clearance: a hit candidate
            needs no exact distance.
        caps : (P,) float, metres, or None
            When given, a pair whose minimum distance exceeds its cap is
            reported only as beyond it (distance ``+inf``, time NaN, indices -1)
            and a back end may skip every attack sphere that cannot come within
            the cap; pairs at or below their cap are exact.  The search passes
            the largest distance at which a candidate could still be chosen.

        For an attack sphere at time ``t`` the segment is the last with
        ``seg_t0 <= t`` (the first if ``t`` precedes all); the frame
        ``f = seg_f0 + (t - seg_t0) * seg_rate`` is clamped to ``[0, nf-1]``
        and body spheres are linearly interpolated between ``floor(f)`` and
        the next frame.  Distance = ``|c_att - c_body| - r_att - r_body``.

        Returns
        -------
        min_dist : (P,) float32, metres (``+inf`` for an empty attack)
        t_min : (P,) float32, seconds (time of the minimising attack sphere; NaN if none)
        body_idx : (P,) int32 (body sphere index in ``[0, B)``; -1 if none)
        att_idx : (P,) int32 (global row of ``att_spheres``; -1 if none)

        Ties keep the first minimum in (attack row, body sphere) order.
        """
        args = _check_pair_min_distance(att_spheres, att_offsets, edge_spheres,
                                         edge_frame_offsets, seg_offsets, seg_edge, seg_t0,
                                         seg_f0, seg_rate, seg_placement, pair_attack)
        if stop_below is not None:
            try:
                stop_below = float(stop_below)
            except (TypeError, ValueError):
                raise ValueError(f"pair_min_distance: stop_below must be a number or None, "
                                 f"got {stop_below!r}") from None
            if np.isnan(stop_below):
                raise ValueError("pair_min_distance: stop_below is NaN")
        if caps is not None:
            caps = np.asarray(caps, np.float64)
            if caps.shape != (len(args[10]),):
                raise ValueError(f"pair_min_distance: caps must have shape ({len(args[10])},) "
                                 f"(one per pair), got {caps.shape}")
            if np.isnan(caps).any():
                raise ValueError(f"pair_min_distance: caps[{int(np.argmax(np.isnan(caps)))}] "
                                 f"is NaN")
        return self.impl.pair_min_distance(*args, stop_below=stop_below, caps=caps)


    def frame_distance(self, block):
        """Kovar frame distances (RMS metres) of one prepared block of window pairs.

        Parameters
        ----------
        block : dodge.graph.distance._Prepared
            Made (and its clips checked) by :func:`dodge.graph.distance.frame_distance`
            or :meth:`dodge.graph.library.FrameLibrary.prepared`: float64
            ``LA (MA, 2J)``, ``LY (MA, J)``, ``RX, RZ (2J, MB)``, ``RY (J, MB)``,
            windowed ``mxa, mza, ca (NA,)`` and ``mxb, mzb, cb (NB,)``, ``wk (K,)``,
            ``K``, ``inv_w`` and ``shape = (NA, NB)``.

        Returns
        -------
        (NA, NB) float32, metres
            The numpy reference is the specification; numba and OpenCL agree
            with it to float32 rounding (``tests/test_distance.py``).
        """
        return self.impl.frame_distance(block)


def _opencl_auto_device():
    """``(device, "")`` the automatic choice (a probed device, environment ignored), or
    ``(None, reason)`` when OpenCL cannot run or no device passes the probe."""
    try:
        return R.pick_device(None, use_env=False), ""
    except BackendUnavailable as exc:
        return None, str(exc)


def _is_gpu(dev) -> bool:
    cl = R.import_cl()
    return bool(dev.type & (cl.device_type.GPU | cl.device_type.ACCELERATOR))


def get_backend(name: str = "auto", **options) -> Backend:
    """Return the back end ``name`` (cached per name and options).

    Parameters
    ----------
    name : {"auto", "numpy", "numba", "opencl"}
        ``"auto"``: OpenCL when a device is named (``device=`` or
        ``$DODGE_OPENCL_DEVICE``), or when the first device that passes the
        probe (:func:`dodge.backends._opencl_runtime.pick_device`) is a GPU
        or accelerator; else numba, the faster back end on a CPU.  Choosing
        numba is logged at INFO only, never as a warning (it is the intended
        CPU back end, not a failure); ``dodge doctor`` shows why.
    **options
        OpenCL only: ``device`` (name substring or index; default
        ``$DODGE_OPENCL_DEVICE``, else the first GPU, else the first CPU),
        ``work_group_size`` (int), ``sphere_chunk`` (int), ``pairs_per_group`` (int).

    Raises
    ------
    BackendUnavailable
        The back end cannot run here (the message says why).
    ValueError
        Unknown name.
    TypeError
        ``name`` is not a str.
    """
    if not isinstance(name, str):
        raise TypeError(f"get_backend: name must be a str, got {name!r}")
    key_name = name.lower()
    if key_name == "auto":
        named = options.get("device") is not None or bool(os.environ.get("DODGE_OPENCL_DEVICE"))
        if named:
            key_name = "opencl"          # a named device is used (or its probe failure raised)
        else:
            dev, why = _opencl_auto_device()
            if dev is not None and _is_gpu(dev):
                key_name = "opencl"
            else:                        # the intended CPU back end: no warning
                log.info("dodge: backend='auto' uses numba (%s)",
                         why or "OpenCL only on the CPU, where numba is faster")
                key_name = "numba"
                options = {k: v for k, v in options.items()
                           if k not in ("device", "work_group_size", "sphere_chunk",
                                        "pairs_per_group")}
    if key_name not in BACKENDS:
        raise ValueError(f"get_backend: unknown back end {name!r}; choose from "
                         f"{['auto', *BACKENDS]}")
    if key_name == "opencl" and options.get("device") is None:
        env = os.environ.get("DODGE_OPENCL_DEVICE")
        if env:
            options = {**options, "device": env}
    key = (key_name, tuple(sorted(options.items())))
    with _cache_lock:
        be = _cache.get(key)
        if be is None:
            be = Backend(key_name, BACKENDS[key_name](**options))
            _cache[key] = be
    return be


def available_backends() -> dict:
    """``{name: reason or ""}``: an empty reason means the back end can run here."""
    out = {}
    for n in BACKENDS:
        try:
            get_backend(n)
            out[n] = ""
        except BackendUnavailable as exc:
            out[n] = str(exc)
    return out
