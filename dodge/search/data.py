"""The search data: everything the search stages read, built once per engine (issue 13).

In the spirit of Motion Matching's ``database`` (STYLE.md): the stages of the
search (:mod:`dodge.search.prepare`, :mod:`~dodge.search.reactive_eval`,
:mod:`~dodge.search.batch`) are functions of this frozen struct and of the query
arrays (:class:`~dodge.search.prepare.Queries`); none reads an engine's private
state.  :class:`~dodge.search.engine.Engine` makes one (``engine.data``) from its
graph, configuration and back end.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ReactiveData:
    """The reactive-entry arrays (:mod:`dodge.graph.entries`) as the enumerator takes them.

    ``fo (E+1,)`` frame offsets; ``edge_end (E, 3)``; ``edge_next (E,)``;
    ``runup_flags``; ``frame_root (TF, 3)`` metres; the valid entries of every frame
    as CSR ``ek_off (TF+1,)``, ``ek_d`` (dodge index), ``ek_k`` (run-up frame index);
    ``entry_place (TF, D, 4)`` float32; ``entry_dodge_edge (D,)``; run-ups CSR over dodges
    ``runup_off (D+1,)``, ``runup_edge``, ``runup_frame``, ``runup_k`` (frames before the
    dodge), ``runup_place (R, 4)``; run-up edge chains CSR ``chain_off``, ``chain_edge``;
    ``dodge_t (E, 2)`` seconds; ``reach``/``top`` metres (the body's horizontal reach
    around its root, the highest sphere top); ``blend_s`` seconds (the entry blend).
    """

    fo: np.ndarray
    edge_end: np.ndarray
    edge_next: np.ndarray
    runup_flags: np.ndarray
    frame_root: np.ndarray
    ek_off: np.ndarray
    ek_d: np.ndarray
    ek_k: np.ndarray
    entry_place: np.ndarray
    entry_dodge_edge: np.ndarray
    runup_off: np.ndarray
    runup_edge: np.ndarray
    runup_frame: np.ndarray
    runup_k: np.ndarray
    runup_place: np.ndarray
    chain_off: np.ndarray
    chain_edge: np.ndarray
    dodge_t: np.ndarray
    reach: float
    top: float
    blend_s: float


@dataclass(frozen=True)
class SearchData:
    """The precomputed arrays of a graph, with the configuration and back end that the
    stages use.  ``E`` edges, ``TF`` frames, ``B`` body spheres a frame.

    config : SearchConfig; backend : the region-kernel back end (``backend.impl`` takes
        validated arrays)
    fps : float frames/s; n_edges : int
    dur : (E,) float64 s -- edge durations
    edge_end : (E, 3) float64 -- each edge's end frame in its start frame (x, z, yaw)
    edge_flags : (E,) -- speed flags (:mod:`dodge.graph.speed`)
    edge_dst : (E,) -- the node each edge ends at
    edge_mask : (E,) -- region-mask row of each dodge edge
    dodge_t : (E, 2) float64 s -- each dodge edge's dodge range (0 for others)
    spheres : (TF, B, 4) float32 m -- body spheres per frame, each edge's local frame
    frame_off : (E+1,) int32 -- CSR of frames over edges
    mask_body, mask_avoid : uint32 slab bitsets (regions)
    tables : MaskTables (slab geometry)
    reactive : ReactiveData or None (``config.entries`` off)
    """

    config: object
    backend: object
    fps: float
    n_edges: int
    dur: np.ndarray
    edge_end: np.ndarray
    edge_flags: np.ndarray
    edge_dst: np.ndarray
    edge_mask: np.ndarray
    dodge_t: np.ndarray
    spheres: np.ndarray
    frame_off: np.ndarray
    mask_body: np.ndarray
    mask_avoid: np.ndarray
    tables: object
    reactive: ReactiveData | None

    @property
    def blend_s(self) -> float:
        """Seconds of the entry blend (0 without reactive entries)."""
        return 0.0 if self.reactive is None else self.reactive.blend_s
