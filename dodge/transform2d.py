"""2D rigid transforms on the ground plane: ``(x, z, yaw)``.

DESIGN.md §2: a transform on the ground is ``(x, z, yaw)``, metres and
radians, yaw the rotation about +Y (it turns +Z towards +X).  A transform
maps local coordinates to its parent's:

    x' = cos(yaw) * x + sin(yaw) * z + tx
    z' = -sin(yaw) * x + cos(yaw) * z + tz        (y is unchanged)

``compose(a, b)`` applies ``b`` first, then ``a`` (``a ∘ b``), so a path's
world placement is ``compose(compose(T0, end_0), end_1) ...``.  All functions
take ``(..., 3)`` arrays ``[x, z, yaw]`` (float64 inside) and broadcast.
"""
from __future__ import annotations

import numpy as np

IDENTITY = np.zeros(3)


def wrap_angle(a):
    """Angles wrapped to ``[-pi, pi)``."""
    return (np.asarray(a, np.float64) + np.pi) % (2 * np.pi) - np.pi


def compose(a, b) -> np.ndarray:
    """``a ∘ b``: the transform that applies ``b`` then ``a``."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = c * b[..., 0] + s * b[..., 1] + a[..., 0]
    z = -s * b[..., 0] + c * b[..., 1] + a[..., 1]
    return np.stack([x, z, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def invert(a) -> np.ndarray:
    """The inverse transform: ``compose(invert(a), a) == identity``."""
    a = np.asarray(a, np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x, z = a[..., 0], a[..., 1]
    # R(-yaw) applied to -t
    ix = -(c * x - s * z)
    iz = -(s * x + c * z)
    return np.stack([ix, iz, wrap_angle(-a[..., 2])], axis=-1)


def apply_points(t, p) -> np.ndarray:
    """Map points ``(..., 3)`` (x, y, z metres) from local to parent frame.

    ``t`` is ``(..., 3)`` and broadcasts against ``p[..., 0]``'s shape
    (pass ``t[:, None]`` to place ``(F, J, 3)`` points with one transform per frame).
    """
    t = np.asarray(t, np.float64)
    p = np.asarray(p, np.float64)
    c, s = np.cos(t[..., 2]), np.sin(t[..., 2])
    x = c * p[..., 0] + s * p[..., 2] + t[..., 0]
    z = -s * p[..., 0] + c * p[..., 2] + t[..., 1]
    return np.stack([x, np.broadcast_to(p[..., 1], x.shape), z], axis=-1)


def yaw_quat(yaw) -> np.ndarray:
    """Quaternions ``(..., 4)`` of rotations by ``yaw`` about +Y.

    The same numbers as ``dodge.motion.quat.axis_angle("Y", yaw)`` (``w, x, y, z``
    order), written out here so that this foundation module imports nothing of
    :mod:`dodge.motion` (the layer above it).
    """
    angle = np.asarray(yaw, dtype=np.float64)
    q = np.zeros(angle.shape + (4,), dtype=np.float64)
    q[..., 0] = np.cos(angle / 2)
    q[..., 2] = np.sin(angle / 2)
    return q


def to_placement(t) -> np.ndarray:
    """``(..., 4)`` float32 ``(cos, sin, tx, tz)``: the kernels' form of a transform."""
    t = np.asarray(t, np.float64)
    return np.stack([np.cos(t[..., 2]), np.sin(t[..., 2]), t[..., 0], t[..., 1]],
                    axis=-1).astype(np.float32)
