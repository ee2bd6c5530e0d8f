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
from ..motion.skeleton import Clip, forward_kinematics
from .reactive import BLEND_MARGIN


def sample_segments(graph, seg, times, with_translations=False):
    """Root ``(T, 3)`` and rotations ``(T, J, 4)`` in the node frame at query ``times``
    (and the per-joint translations ``(T, J, 3)`` or None, with ``with_translations``).

    A reactive timeline (``seg["entry_seg"]``) switches at ``entry_t`` from
    the continuation into the run-up; over the following ``blend_s`` seconds
    the pose blends from the continuation (its segment played on) to the
    run-up with Kovar's ease-in/out weights: root positions (and per-joint
    translations) linearly, joint rotations by slerp.  The support foot (the
    lower foot of the continuation at ``entry_t``) is kept planted through the
    blend: the root moves horizontally so that the blended pose's foot is where
    the two motions' feet are (both stand on it: the entry's alignment put the
    run-up's foot on the continuation's).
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
            rb, qb = root[inb].copy(), rot[inb].copy()
            tbb = None if trans is None else trans[inb].copy()
            u = (tb - t_e) / b
            wa = 2 * u ** 3 - 3 * u ** 2 + 1          # weight of the continuation
            rc = wa[:, None] * ra + (1 - wa)[:, None] * rb
            qc = Q.slerp(qa, qb, (1 - wa)[:, None])
            tc = None if trans is None else wa[:, None, None] * ta + (1 - wa)[:, None, None] * tbb
            rc = _plant_support_foot(graph, cont, t_e, wa, (ra, qa, ta), (rb, qb, tbb),
                                     (rc, qc, tc))
            root[inb], rot[inb] = rc, qc
            if trans is not None:
                trans[inb] = tc
    if with_translations:
        return root, rot, trans
    return root, rot


_FEET = ("LeftFoot", "RightFoot", "LeftAnkle", "RightAnkle", "lfoot", "rfoot")


def _plant_support_foot(graph, cont, t_e, wa, pose_a, pose_b, pose_c):
    """The blended root ``(T, 3)`` moved horizontally so the support foot stays put."""
    sk = graph.skeleton
    feet = [sk.index(n) for n in _FEET if sk.has(n)][:2]
    if not feet:
        return pose_c[0]
    r0, q0, t0 = _sample(graph, cont, np.array([t_e]))
    p0 = forward_kinematics(sk, r0, q0, t0)[0][0]
    f = feet[int(np.argmin(p0[feet, 1]))]
    fa = forward_kinematics(sk, *pose_a)[0][:, f]
    fb = forward_kinematics(sk, *pose_b)[0][:, f]
    fc = forward_kinematics(sk, *pose_c)[0][:, f]
    want = wa[:, None] * fa + (1 - wa)[:, None] * fb
    d = np.stack([want[:, 0] - fc[:, 0], want[:, 2] - fc[:, 2]], axis=-1)
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    d *= np.minimum(1.0, BLEND_MARGIN / np.maximum(n, 1e-12))   # the search allowed for this
    out = np.array(pose_c[0], np.float64, copy=True)
    out[:, 0] += d[:, 0]
    out[:, 2] += d[:, 1]
    return out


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
