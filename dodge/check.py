"""An exact collision check of a synthesised motion against an attack.

Independent of the engine's sphere approximation and rasterisation: the
body is a capsule along every bone (radius by body part, the same table as
:mod:`dodge.geometry.body`) plus a head sphere, evaluated on the clip's
frames interpolated to each attack sphere's own time.  Used by ``dodge
demo`` to count hits among returned dodges (DESIGN.md §6 "Quality").
"""
from __future__ import annotations

import numpy as np

from .geometry.body import BodyModel, body_part, extended_points


def _segment_distance(p, a, b):
    """Distance from points ``p (..., 3)`` to segments ``a``→``b`` ``(..., 3)``."""
    ab = b - a
    L2 = np.sum(ab * ab, axis=-1)
    t = np.where(L2 > 0, np.sum((p - a) * ab, axis=-1) / np.where(L2 > 0, L2, 1), 0.0)
    t = np.clip(t, 0.0, 1.0)
    q = a + t[..., None] * ab
    return np.linalg.norm(p - q, axis=-1)


def capsule_clearance(clip, attack, model: BodyModel | None = None, t_offset: float = 0.0):
    """Smallest signed distance (m) between the attack and the body capsules.

    ``clip`` is world-frame; its frame 0 is at query time ``t_offset``.
    Returns ``(distance, time)``; attack spheres after the clip's end are
    compared with its last frame.
    """
    from .motion.skeleton import forward_kinematics
    model = model or BodyModel()
    att = np.asarray(getattr(attack, "spheres", attack), np.float64)
    sk = clip.skeleton
    pos, _, sites = forward_kinematics(sk, clip.root_pos, clip.rotations, clip.translations,
                                       end_sites=True)
    f = np.clip((att[:, 4] - t_offset) * clip.fps, 0, clip.n_frames - 1)
    i0 = np.floor(f).astype(int)
    i1 = np.minimum(i0 + 1, clip.n_frames - 1)
    w = (f - i0)[:, None, None]
    P = (1 - w) * pos[i0] + w * pos[i1]
    S = (1 - w) * np.nan_to_num(sites[i0]) + w * np.nan_to_num(sites[i1])
    S = np.where(np.isnan(sites[i0]), P, S)
    J = sk.n_joints
    ext = extended_points(sk, P, S, model)
    A, B, R = [], [], []
    head = None
    for j in range(J):
        part = body_part(sk.names[j])
        if part == "head" and head is None:
            head = j
            continue
        kids = sk.children(j) or ([J + j] if np.all(np.isfinite(sk.end_sites[j])) else [])
        for k in kids:
            A.append(j); B.append(k); R.append(model.radii[part])
    A, B, R = np.array(A), np.array(B), np.array(R)
    c = att[:, None, :3]
    d = _segment_distance(c, ext[:, A], ext[:, B]) - R[None] - att[:, None, 3]
    best = d.min(axis=1)
    if head is not None:
        dh = np.linalg.norm(att[:, :3] - ext[:, 2 * J], axis=-1) - model.radii["head"] - att[:, 3]
        best = np.minimum(best, dh)
    k = int(np.argmin(best))
    return float(best[k]), float(att[k, 4])
