"""The region engine: slab-mask geometry and the batched kernels behind it.

Why this package exists: DESIGN.md §4 ("Regions and slab masks", "Pruning",
the Vd distance of "Evaluation") and §5 describe three data-parallel steps --
rasterising spheres into slab bitsets, overlap counts of (attack, candidate)
pairs, and minimum sphere distances along time-warped paths.  They take
plain arrays (no graph objects), so graph building, search and benchmarks
can all reuse them.  The geometry lives in :mod:`dodge.engine.masks`; the
kernels are reached through a back end::

    from dodge.engine import MaskConfig, get_backend
    be = get_backend("auto")          # OpenCL if a device exists, else numba
    masks = be.rasterise(spheres, set_offsets, placements, MaskConfig())

See :mod:`dodge.backends` for the signatures.
"""
from __future__ import annotations

from .masks import (
    MaskConfig,
    MaskTables,
    apply_placement,
    compose,
    identity_placement,
    invert,
    mask_tables,
    pack_bits,
    placement,
    popcount,
    unpack_bits,
)

_FROM_BACKENDS = ("Backend", "available_backends", "get_backend")


def __getattr__(name):
    # dodge.backends imports dodge.engine.masks, so re-export it lazily (no import cycle).
    if name in _FROM_BACKENDS:
        from .. import backends
        return getattr(backends, name)
    raise AttributeError(f"module 'dodge.engine' has no attribute {name!r}")


__all__ = [
    "Backend",
    "MaskConfig",
    "MaskTables",
    "apply_placement",
    "available_backends",
    "compose",
    "get_backend",
    "identity_placement",
    "invert",
    "mask_tables",
    "pack_bits",
    "placement",
    "popcount",
    "unpack_bits",
]
