"""dodge: narrow, well-timed dodges for fighting-game characters.

A motion graph (Kovar, Gleicher & Pighin 2002) is built from motion-capture
clips with annotated dodges and attacks; when an attack comes (spheres with
position, radius and time) the search finds the best path that contains a
dodge, retimes it so the dodge meets the attack, checks collisions with
slab-mask bitsets and sphere distances on an OpenCL / numba / NumPy back
end, and returns the path and the motion.  See ``DESIGN`` notes in the docs.

The public names are imported lazily, so ``import dodge`` stays cheap.
"""
from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    # motion I/O
    "Skeleton": "dodge.motion.skeleton", "Clip": "dodge.motion.skeleton",
    "load_bvh": "dodge.motion.bvh", "write_bvh": "dodge.motion.bvh",
    "resample": "dodge.motion.ops", "mirror": "dodge.motion.ops", "retarget": "dodge.motion.ops",
    # annotations and motion sets
    "load_annotations": "dodge.annotations", "Annotations": "dodge.annotations",
    "Action": "dodge.annotations",
    "MotionSet": "dodge.motionset", "load_motion_set": "dodge.motionset",
    # graph
    "GraphConfig": "dodge.graph.config", "build_graph": "dodge.graph.build",
    "MotionGraph": "dodge.graph.model", "load_graph": "dodge.graph.io",
    # engine and search
    "MaskConfig": "dodge.geometry.masks", "BodyModel": "dodge.geometry.body",
    "get_backend": "dodge.backends", "available_backends": "dodge.backends",
    "Attack": "dodge.attacks", "Engine": "dodge.search.engine",
    "SearchConfig": "dodge.search.config", "GridConfig": "dodge.search.grid",
    "build_grids": "dodge.search.grid",
    "State": "dodge.search.state", "DodgeResult": "dodge.search.result",
    "Player": "dodge.player",
    # errors
    "DodgeError": "dodge.errors", "BVHError": "dodge.errors",
    "AnnotationError": "dodge.errors", "GraphFileError": "dodge.errors",
    "BackendUnavailable": "dodge.errors",
}

__all__ = sorted(_EXPORTS) + ["datasets", "attacks", "__version__"]


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    if name in ("datasets", "attacks", "viz", "distributed"):
        return importlib.import_module(f"dodge.{name}")
    raise AttributeError(f"module 'dodge' has no attribute {name!r}")


def __dir__():
    return __all__
