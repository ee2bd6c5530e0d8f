"""Synthesis: a search result as motion (DESIGN.md §4 "Synthesis").

The chosen path becomes a world-frame clip: the rest of the current edge,
then the path's edges with their warped timing, resampled at the output
frame rate (root positions interpolated linearly, joint rotations by
slerp), each edge placed by composing the end transforms.
"""
from __future__ import annotations

import numpy as np

from .. import transform2d as T2
from ..motion import quat as Q
from ..motion.skeleton import Clip


def sample_segments(graph, seg, times, with_translations=False):
    """Root ``(T, 3)`` and rotations ``(T, J, 4)`` in the node frame at query ``times``
    (and the per-joint translations ``(T, J, 3)`` or None, with ``with_translations``).

    A reactive timeline (``seg["entry_seg"]``) switches at ``entry_t`` from
    the continuation into the run-up; over the following ``blend_s`` seconds
    the pose blends from the continuation (its segment played on) to the
    run-up with Kovar's ease-in/out weights: root positions (and per-joint
    translations) linearly, joint rotations by slerp.
    """
    times = np.asarray(times, np.float64)
    root, rot, trans = _sample(graph, seg, times)
    j = int(seg.get("entry_seg", -1))
    if j > 0 and seg.get("blend_s", 0.0) > 0:
        t_e, b = float(seg["entry_t"]), float(seg["blend_s"])
        inb = (times >= t_e) & (times < t_e + b)
        if inb.any():
            tb = times[inb]
            cont = {k: np.asarray(seg[k])[j - 1:j] for k in ("edge", "t0", "f0", "rate", "place")}
            ra, qa, ta = _sample(graph, cont, tb)
            u = (tb - t_e) / b
            wa = 2 * u ** 3 - 3 * u ** 2 + 1          # weight of the continuation
            root[inb] = wa[:, None] * ra + (1 - wa)[:, None] * root[inb]
            rot[inb] = Q.slerp(qa, rot[inb], (1 - wa)[:, None])
            if trans is not None:
                trans[inb] = wa[:, None, None] * ta + (1 - wa)[:, None, None] * trans[inb]
    if with_translations:
        return root, rot, trans
    return root, rot


def _sample(graph, seg, times):
    a = graph.arrays
    o = a["frame_offsets"]
    t0 = np.asarray(seg["t0"])
    k = np.clip(np.searchsorted(t0, times, side="right") - 1, 0, len(t0) - 1)
    e = seg["edge"][k]
    nf = (o[e + 1] - o[e]).astype(np.float64)
    f = np.clip(seg["f0"][k] + (times - t0[k]) * seg["rate"][k], 0.0, nf - 1)
    i0 = np.floor(f).astype(np.int64)
    i1 = np.minimum(i0 + 1, nf.astype(np.int64) - 1)
    w = f - i0
    g0 = o[e] + i0
    g1 = o[e] + i1
    root = (1 - w)[:, None] * a["frame_root"][g0] + w[:, None] * a["frame_root"][g1]
    rot = Q.slerp(a["frame_rot"][g0], a["frame_rot"][g1], w[:, None])
    pl = seg["place"][k]                       # (T, 4) edge-local → node frame
    yaw = np.arctan2(pl[:, 1], pl[:, 0])
    tr = np.stack([pl[:, 2], pl[:, 3], yaw], axis=-1)
    root_n = T2.apply_points(tr, root)
    rot = np.array(rot)
    rot[:, 0] = Q.multiply(T2.yaw_quat(yaw), rot[:, 0])
    return root_n, rot, graph.frame_translations(g0, g1, w)


def synthesize(engine, state, result, fps=None, name="dodge") -> Clip:
    """See :meth:`dodge.Engine.synthesize`."""
    if not result.found or not result.segments:
        raise ValueError(f"synthesize: the result has no path ({result.reason or 'not found'})")
    g = engine.graph
    fps = float(fps or g.fps)
    seg = result.segments
    T = int(np.floor(seg["end_t"] * fps + 1e-9)) + 1
    times = np.arange(T) / fps
    root, rot, trans = sample_segments(g, seg, times, with_translations=True)
    w = np.asarray(seg["w_node"], np.float64)
    root_w = T2.apply_points(w, root)
    rot[:, 0] = Q.multiply(T2.yaw_quat(w[2]), rot[:, 0])
    if trans is not None:
        trans[:, 0] = root_w
    return Clip(name, fps, g.skeleton, root_w.astype(np.float32),
                Q.normalize(rot).astype(np.float32), trans)
