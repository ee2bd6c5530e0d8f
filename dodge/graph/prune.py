"""Strongly connected component pruning (DESIGN.md §4 "Motion graph").

A motion graph can only play forever inside a strongly connected
component; Kovar keeps the largest.  On small, action-rich sets that can
drop many dodges, so :func:`choose_component` also offers the component
that keeps the most dodges.  Uses SciPy's ``connected_components`` (a
well-kept, C-implemented Tarjan) rather than our own.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components


def components(n_nodes, src, dst):
    """``(n_comp, labels (N,))`` of the strongly connected components."""
    m = csr_matrix((np.ones(len(src), np.int8), (src, dst)), shape=(n_nodes, n_nodes))
    return connected_components(m, directed=True, connection="strong")


def choose_component(arrays, mode: str, fps: float):
    """Which edges to keep: ``(keep (E,) bool, info dict)``.

    ``mode``: ``"largest"`` (most seconds of motion), ``"most_dodges"``, ``"none"``.
    ``info`` reports, per mode, the component sizes so the loss can be shown.
    """
    src, dst = arrays["edge_src"], arrays["edge_dst"]
    n_nodes = len(arrays["node_clip"])
    E = len(src)
    nframes = np.diff(arrays["frame_offsets"])
    if mode == "none":
        return np.ones(E, bool), dict(mode=mode, components=None)
    n_comp, lab = components(n_nodes, src, dst)
    inside = lab[src] == lab[dst]
    seconds = np.bincount(lab[src][inside], weights=nframes[inside], minlength=n_comp) / fps
    dodges = np.bincount(lab[src][inside], weights=(arrays["edge_dodge"][inside] >= 0),
                         minlength=n_comp)
    largest = int(np.argmax(seconds))
    if mode == "largest":
        pick = largest
    else:  # most dodges, ties broken by size
        pick = int(np.lexsort((seconds, dodges))[-1])
    keep = inside & (lab[src] == pick)
    if not keep.any():
        raise ValueError("build_graph: no strongly connected component holds an edge (the "
                         "transitions form no cycle); raise GraphConfig.threshold, add clips, "
                         "or build with prune='none'")
    total = float(nframes.sum() / fps)
    info = dict(mode=mode, components=int(n_comp), kept_seconds=float(seconds[pick]),
                total_edge_seconds=total,
                kept_share=float(seconds[pick] / total) if total else 0.0,
                largest_seconds=float(seconds[largest]), largest_dodges=int(dodges[largest]),
                most_dodges=int(dodges.max()) if n_comp else 0,
                kept_dodges_edges=int(dodges[pick]))
    return keep, info
