"""Slab-mask geometry: the configuration, the host-side tables and 2D placements.

Why this module exists: every back end (NumPy reference, numba, OpenCL) must
produce *bit-identical* slab masks.  That only works if they all evaluate the
same float32 expression on the same float32 inputs, so everything that would
otherwise be recomputed differently per back end -- pixel-centre coordinates,
slab bounds, the cosine and sine of a placement -- is computed here, once, on
the host, and handed to the kernels as plain arrays.  Implements DESIGN.md §4
"Regions and slab masks" (the geometry) and the placements used by "Pruning".

Mask layout
-----------
Space around a frame is cut into ``n_slabs`` horizontal slabs of
``slab_height`` metres starting at ``y0`` (slab ``s`` spans
``[yb[s], yb[s+1]]``).  Each slab is a ``res x res`` bit image of
``pixel``-metre pixels centred on the frame origin; pixel ``(ix, iz)`` has its
centre at::

    x = (ix + 0.5 - res/2) * pixel        z = (iz + 0.5 - res/2) * pixel

Bits are stored row-major with row = ``iz`` and column = ``ix``: bit index
``b = iz*res + ix`` lives in uint32 word ``b // 32`` at bit ``b % 32`` (LSB
first).  A mask is a ``(n_slabs, words_per_slab)`` uint32 array
(``words_per_slab = res*res // 32``; 512 for the default ``res=128``).
``res*res`` must be a multiple of 128 bits so that a slab is a whole number
of 128-bit vectors.

Rasterisation rule (all float32, in exactly this order, no fused multiply-add):
a sphere ``(cx, cy, cz, r)`` in the mask frame sets pixel ``(ix, iz)`` of slab
``s`` iff ``(dx*dx + dz*dz) + d*d <= r*r`` with ``dx = xc[ix] - cx``,
``dz = zc[iz] - cz`` and ``d`` = 0 when ``yb[s] <= cy <= yb[s+1]``, else the
distance from ``cy`` to the nearer slab bound.

Placements
----------
A placement is 4 float32 ``(c, s, tx, tz)`` mapping a point of a local frame
into a parent frame::

    x' = (c*x + s*z) + tx        z' = (-s*x + c*z) + tz        y' = y

i.e. a rotation by ``yaw`` about +Y (``c = cos yaw``, ``s = sin yaw``; a
positive yaw turns +Z towards +X, as :func:`dodge.motion.quat.yaw_of`)
followed by the translation ``(tx, tz)``.  :func:`placement`, :func:`compose`
and :func:`invert` work in float64 and round the result to float32 once, so
no kernel ever evaluates a trigonometric function.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

__all__ = [
    "MaskConfig",
    "MaskTables",
    "apply_placement",
    "candidate_range",
    "compose",
    "identity_placement",
    "invert",
    "mask_tables",
    "pack_bits",
    "placement",
    "popcount",
    "unpack_bits",
]


@dataclass(frozen=True)
class MaskConfig:
    """Geometry of the slab masks (DESIGN.md §4, defaults from the paper).

    Parameters
    ----------
    slab_height : float
        Height of one slab, metres (default 0.30).
    n_slabs : int
        Number of slabs (default 7: 0 to 2.1 m).
    y0 : float
        Height of the bottom of slab 0, metres (default 0.0, the ground).
    res : int
        Pixels per side of a slab image (default 128); ``res*res`` must be a
        multiple of 128.
    pixel : float
        Pixel edge length, metres (default 0.02).
    """

    slab_height: float = 0.30
    n_slabs: int = 7
    y0: float = 0.0
    res: int = 128
    pixel: float = 0.02
    _tables: dict = field(default_factory=dict, init=False, repr=False, compare=False,
                          hash=False)

    def __post_init__(self):
        for name in ("n_slabs", "res"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool):
                raise TypeError(f"MaskConfig.{name} must be an int, got {v!r}")
            if v <= 0:
                raise ValueError(f"MaskConfig.{name} must be positive, got {v}")
        for name in ("slab_height", "pixel"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"MaskConfig.{name} must be a positive finite number, got {v}")
        if not np.isfinite(float(self.y0)):
            raise ValueError(f"MaskConfig.y0 must be finite, got {self.y0}")
        if (self.res * self.res) % 128:
            raise ValueError(
                f"MaskConfig.res={self.res}: res*res={self.res * self.res} bits per slab must "
                "be a multiple of 128 (whole 128-bit vectors); use a multiple of 16"
            )

    @property
    def words_per_slab(self) -> int:
        """uint32 words per slab: ``res*res // 32``."""
        return self.res * self.res // 32

    @property
    def mask_shape(self) -> tuple:
        """Shape of one mask: ``(n_slabs, words_per_slab)``."""
        return (self.n_slabs, self.words_per_slab)

    @property
    def mask_bytes(self) -> int:
        """Bytes of one mask (all slabs)."""
        return self.n_slabs * self.words_per_slab * 4

    @property
    def half_width(self) -> float:
        """Half the side of the window, metres: ``res * pixel / 2``."""
        return self.res * self.pixel / 2.0

    def tables(self) -> MaskTables:
        """The float32 tables every back end uses (computed once, cached, read-only)."""
        t = self._tables.get("t")
        if t is None:
            t = mask_tables(self)
            self._tables["t"] = t
        return t


class MaskTables(NamedTuple):
    """Host-computed tables shared by all back ends (see module docstring).

    Attributes
    ----------
    xc : (res,) float32, metres, mask frame
        x of pixel-column centres.
    zc : (res,) float32, metres, mask frame
        z of pixel-row centres.
    yb : (n_slabs+1,) float32, metres
        Slab bounds; slab ``s`` is ``[yb[s], yb[s+1]]``.
    res, n_slabs, words : int
        Pixels per side, slab count, uint32 words per slab.
    inv_pixel : float32
        ``1 / pixel`` (only used for conservative candidate ranges).
    offset : float32
        ``res/2 - 0.5``: fractional pixel index of the frame origin.
    """

    xc: np.ndarray
    zc: np.ndarray
    yb: np.ndarray
    res: int
    n_slabs: int
    words: int
    inv_pixel: np.float32
    offset: np.float32


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def mask_tables(cfg: MaskConfig) -> MaskTables:
    """Compute the pixel-centre and slab-bound tables of ``cfg`` (float64 → float32)."""
    i = np.arange(cfg.res, dtype=np.float64)
    centres = ((i + 0.5 - cfg.res / 2.0) * float(cfg.pixel)).astype(np.float32)
    yb = (float(cfg.y0) + np.arange(cfg.n_slabs + 1, dtype=np.float64)
          * float(cfg.slab_height)).astype(np.float32)
    return MaskTables(
        xc=_ro(centres.copy()),
        zc=_ro(centres.copy()),
        yb=_ro(yb),
        res=int(cfg.res),
        n_slabs=int(cfg.n_slabs),
        words=cfg.words_per_slab,
        inv_pixel=np.float32(1.0 / float(cfg.pixel)),
        offset=np.float32(cfg.res / 2.0 - 0.5),
    )


def candidate_range(c, r, inv_pixel, offset, res):
    """Conservative range of pixel indices a sphere may touch along one axis.

    The range only limits which pixels the exact test is evaluated on; any
    superset gives the same bits.  It is widened by half a pixel plus a
    relative margin (1e-5 of the index magnitude) that covers float32
    rounding of far-away or huge spheres.  The reference tests every pixel
    of this box; the fast back ends use it for rows and find the run of set
    pixels of each row directly (see ``numba_be._mark``).

    Parameters
    ----------
    c, r : float32 scalars, metres, mask frame
        Centre coordinate on this axis and radius.
    inv_pixel, offset : float32
        From :class:`MaskTables`.
    res : int

    Returns
    -------
    (lo, hi) : int
        Inclusive; ``lo > hi`` when the sphere misses the window.
    """
    f32 = np.float32
    c = f32(c)
    r = f32(r)
    marg = f32(0.5) + f32(1e-5) * ((abs(c) + r) * inv_pixel + f32(res))
    lo = np.floor((c - r) * inv_pixel + offset - marg)
    hi = np.ceil((c + r) * inv_pixel + offset + marg)
    lo = max(lo, f32(0.0))
    hi = min(hi, f32(res - 1))
    return int(lo), int(hi)


# --------------------------------------------------------------------------- placements

def placement(x, z, yaw) -> np.ndarray:
    """Placement ``(c, s, tx, tz)`` of a local frame at ``(x, z)`` with heading ``yaw``.

    Parameters
    ----------
    x, z : float or array, metres, parent frame
        Where the local origin lands.
    yaw : float or array, radians
        Rotation about +Y (positive turns +Z towards +X).

    Returns
    -------
    (..., 4) float32
        ``(cos yaw, sin yaw, x, z)``, computed in float64 then rounded;
        maps local → parent (see module docstring).
    """
    x, z, yaw = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (x, z, yaw)))
    out = np.stack([np.cos(yaw), np.sin(yaw), x, z], axis=-1)
    return out.astype(np.float32)


def identity_placement(n: int | None = None) -> np.ndarray:
    """``(4,)`` (or ``(n, 4)``) float32 identity placements ``(1, 0, 0, 0)``."""
    one = np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32)
    return one if n is None else np.tile(one, (int(n), 1))


def _split(p):
    p = np.asarray(p, dtype=np.float64)
    if p.shape[-1:] != (4,):
        raise ValueError(f"a placement must have a last axis of 4 (c, s, tx, tz), got {p.shape}")
    return p[..., 0], p[..., 1], p[..., 2], p[..., 3]


def compose(a, b) -> np.ndarray:
    """Placement of ``a ∘ b``: apply ``b`` (local → middle) then ``a`` (middle → parent).

    Parameters
    ----------
    a, b : (..., 4) float32 placements (broadcasting)

    Returns
    -------
    (..., 4) float32
        Computed in float64; the rotation part is renormalised to unit
        length so chains of compositions do not drift.
    """
    ca, sa, xa, za = _split(a)
    cb, sb, xb, zb = _split(b)
    c = ca * cb - sa * sb
    s = sa * cb + ca * sb
    n = np.hypot(c, s)
    n = np.where(n > 0, n, 1.0)
    tx = ca * xb + sa * zb + xa
    tz = -sa * xb + ca * zb + za
    return np.stack([c / n, s / n, tx, tz], axis=-1).astype(np.float32)


def invert(a) -> np.ndarray:
    """Inverse placement (parent → local) of ``(..., 4)`` placements, float64 → float32."""
    c, s, tx, tz = _split(a)
    n = np.hypot(c, s)
    n = np.where(n > 0, n, 1.0)
    c, s = c / n, s / n
    return np.stack([c, -s, -(c * tx - s * tz), -(s * tx + c * tz)], axis=-1).astype(np.float32)


def apply_placement(p, points) -> np.ndarray:
    """Map points ``(..., 3)`` (x, y, z; or spheres ``(..., 4+)``: extra columns kept).

    Uses the kernels' float32 rule ``x' = (c*x + s*z) + tx``,
    ``z' = (-s*x + c*z) + tz``; ``p`` is ``(4,)`` or broadcasts against the
    leading axes.  Returns a new float32 array.
    """
    p = np.asarray(p, dtype=np.float32)
    out = np.array(points, dtype=np.float32, copy=True)
    c, s, tx, tz = (p[..., i] for i in range(4))
    x = out[..., 0].copy()
    z = out[..., 2].copy()
    out[..., 0] = (c * x + s * z) + tx
    out[..., 2] = ((-s) * x + c * z) + tz
    return out


# --------------------------------------------------------------------------- bit helpers

def pack_bits(image) -> np.ndarray:
    """Pack a boolean image ``(..., res, res)`` [iz, ix] into ``(..., res*res//32)`` uint32."""
    image = np.asarray(image, dtype=bool)
    lead = image.shape[:-2]
    flat = image.reshape(lead + (-1,))
    if flat.shape[-1] % 32:
        raise ValueError(f"pack_bits: {flat.shape[-1]} bits is not a multiple of 32")
    by = np.packbits(flat, axis=-1, bitorder="little")
    return np.ascontiguousarray(by).view("<u4").astype(np.uint32)


def unpack_bits(mask, res: int) -> np.ndarray:
    """Inverse of :func:`pack_bits`: ``(..., W)`` uint32 → ``(..., res, res)`` bool [iz, ix]."""
    m = np.ascontiguousarray(np.asarray(mask, dtype=np.uint32).astype("<u4"))
    bits = np.unpackbits(m.view(np.uint8), axis=-1, bitorder="little").astype(bool)
    return bits.reshape(m.shape[:-1] + (res, res))


def popcount(words, axis=-1) -> np.ndarray:
    """Number of set bits of uint32 ``words`` summed over ``axis`` → int64."""
    w = np.ascontiguousarray(np.asarray(words, dtype=np.uint32))
    if hasattr(np, "bitwise_count"):
        return np.bitwise_count(w).sum(axis=axis, dtype=np.int64)
    by = w.astype("<u4").view(np.uint8).reshape(w.shape + (4,))
    return np.unpackbits(by, axis=-1).sum(axis=-1, dtype=np.int64).sum(axis=axis)
