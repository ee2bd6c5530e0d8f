"""Slab-mask geometry: body spheres and the bitset masks the region kernels fill.

Why this package exists: DESIGN.md §4 ("Regions and slab masks", "Pruning",
the Vd distance of "Evaluation") and §5 describe three data-parallel steps --
rasterising spheres into slab bitsets, overlap counts of (attack, candidate)
pairs, and minimum sphere distances along time-warped paths.  They take
plain arrays (no graph objects), so graph building, search and benchmarks
can all reuse them.  The geometry lives here (:mod:`dodge.geometry.masks`,
:mod:`dodge.geometry.body`); the kernels are reached through a back end of
:mod:`dodge.backends`, the layer above (this package never imports it)::

    from dodge.backends import get_backend
    from dodge.geometry import MaskConfig
    be = get_backend("auto")          # OpenCL if a device exists, else numba
    masks = be.rasterise(spheres, set_offsets, placements, MaskConfig())

The region data a graph saves (body spheres per frame, dodge masks) is made
by :func:`dodge.graph.regions.attach_regions`.  See :mod:`dodge.backends` for
the signatures.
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

__all__ = [
    "MaskConfig",
    "MaskTables",
    "apply_placement",
    "compose",
    "identity_placement",
    "invert",
    "mask_tables",
    "pack_bits",
    "placement",
    "popcount",
    "unpack_bits",
]
