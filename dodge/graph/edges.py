"""Per-edge motion data: local frames, transition blends, end transforms.

DESIGN.md §2 and §4 "Motion graph": every edge stores its frames in its own
*local frame* (origin at the root's ground projection at its first frame,
facing +Z) plus the *end transform* ``(dx, dz, dyaw)`` of the node it ends
at, so that a path is placed in the world by composing end transforms.

An edge from node (clip, a) to node (clip, b) plays frames ``a .. b-1``;
frame ``b`` is where the next edge starts, and the end transform is frame
``b``'s ground frame expressed in frame ``a``'s.  A transition from window
``i`` of clip A to window ``j`` of clip B plays ``K`` blended frames
``blend(A[i+k], B'[j+k])`` (B' = B aligned onto A by Kovar's optimal 2D
transform) with Kovar's ease-in/out weights, then lands at ``B[j+K]``.
"""
from __future__ import annotations

import numpy as np

from .. import transform2d as T2
from ..motion import quat as Q


def ground_frames(root_pos: np.ndarray, root_rot: np.ndarray) -> np.ndarray:
    """``(F, 3)`` float64 ground transforms ``(x, z, yaw)`` of each frame's root.

    ``root_pos (F, 3)`` metres, ``root_rot (F, 4)`` quaternions, both in the
    same (world or parent) frame.  Yaw is the heading of the root's +Z axis.
    """
    yaw = Q.yaw_of(root_rot)
    return np.stack([root_pos[:, 0], root_pos[:, 2], yaw], axis=-1).astype(np.float64)


def to_local(root_pos, rotations, origin):
    """Express frames in the local frame ``origin`` = ``(x, z, yaw)``.

    ``root_pos (F, 3)`` and ``rotations (F, J, 4)`` (the root's row world-relative)
    → the same arrays relative to ``origin`` (float32).
    """
    inv = T2.invert(origin)
    rp = T2.apply_points(inv, root_pos).astype(np.float32)
    rot = np.array(rotations, dtype=np.float64, copy=True)
    rot[:, 0] = Q.multiply(T2.yaw_quat(inv[2]), rot[:, 0])
    return rp, Q.normalize(rot).astype(np.float32)


def place(root_pos, rotations, transform):
    """Inverse of :func:`to_local`: put local frames into the parent frame."""
    rp = T2.apply_points(transform, root_pos)
    rot = np.array(rotations, dtype=np.float64, copy=True)
    rot[:, 0] = Q.multiply(T2.yaw_quat(np.asarray(transform)[..., 2]), rot[:, 0])
    return rp, rot


def kovar_blend_weights(K: int) -> np.ndarray:
    """Weights of the *source* clip for the ``K`` blended frames (Kovar 2002 §3.3).

    ``alpha(p) = 2((p+1)/K)^3 - 3((p+1)/K)^2 + 1`` for ``p = 0 .. K-1``: from
    nearly 1 down to exactly 0 at the last blended frame.
    """
    u = (np.arange(K) + 1.0) / K
    return 2 * u ** 3 - 3 * u ** 2 + 1


def align_clip_frames(root_pos, rotations, theta, x0, z0):
    """Apply the 2D rigid transform ``(x0, z0, theta)`` to world frames of a clip."""
    t = np.array([x0, z0, theta], np.float64)
    return place(root_pos, rotations, t)


def blend_transition(rp_a, rot_a, rp_b, rot_b):
    """Blend ``K`` frames of A with ``K`` aligned frames of B (all world frame).

    Root position is interpolated linearly, every joint rotation (root
    included) slerped, with :func:`kovar_blend_weights`.  Returns float64
    ``(K, 3)`` and ``(K, J, 4)``.
    """
    K = rp_a.shape[0]
    wa = kovar_blend_weights(K)
    rp = wa[:, None] * rp_a + (1 - wa)[:, None] * rp_b
    rot = Q.slerp(rot_a, rot_b, (1 - wa)[:, None])
    return rp, rot


def blend_translations(tr_a, tr_b):
    """Blend ``K`` frames of per-joint translations ``(K, J, 3)`` metres (parent
    frames) of A and B linearly with :func:`kovar_blend_weights`, as the root
    position in :func:`blend_transition`.  Returns float64 ``(K, J, 3)``."""
    wa = kovar_blend_weights(tr_a.shape[0])[:, None, None]
    return wa * np.asarray(tr_a, np.float64) + (1 - wa) * np.asarray(tr_b, np.float64)


def place_batch(root_pos, rotations, transforms):
    """Place frames with one transform per frame (``transforms (F, 3)``)."""
    transforms = np.asarray(transforms, np.float64)
    rp = T2.apply_points(transforms, root_pos)
    rot = np.array(rotations, dtype=np.float64, copy=True)
    rot[:, 0] = Q.multiply(T2.yaw_quat(transforms[:, 2]), rot[:, 0])
    return rp, rot
