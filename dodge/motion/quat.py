"""Quaternion and rotation helpers used by the motion model.

Conventions (used everywhere in dodge):

* A quaternion is ``(..., 4)`` = ``(w, x, y, z)``, unit length, Hamilton
  product, and rotates column vectors actively: ``v' = q v q*``.
* Rotation matrices are ``(..., 3, 3)`` acting on column vectors.
* Euler angles follow BVH: channels listed ``Zrotation Yrotation Xrotation``
  with values ``(a, b, c)`` give ``R = Rz(a) @ Ry(b) @ Rx(c)``; the order
  string is written ``"ZYX"``.  Angles here are radians (the BVH reader
  converts from degrees).

Names follow fairmotion's rule ``<from>2<to>``: ``Q2R`` quaternion to
rotation matrix, ``R2Q``, ``E2Q`` Euler to quaternion, ``Q2E``.
Every op accepts any leading batch shape and never changes its input.
"""
from __future__ import annotations

import numpy as np

_AXES = {"X": 0, "Y": 1, "Z": 2}


def normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)``; a zero quaternion becomes identity."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    out = np.where(n > 0, q / np.where(n > 0, n, 1.0), np.array([1.0, 0, 0, 0]))
    return out


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of ``(..., 4)`` quaternions (broadcasting)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``(..., 3)`` by unit quaternions ``(..., 4)``."""
    return np.einsum("...ij,...j->...i", Q2R(q), np.asarray(v, dtype=np.float64))


def Q2R(q: np.ndarray) -> np.ndarray:
    """Quaternions ``(..., 4)`` (w, x, y, z) to rotation matrices ``(..., 3, 3)``."""
    q = normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    r = np.empty(q.shape[:-1] + (3, 3), dtype=np.float64)
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def R2Q(r: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` to unit quaternions with ``w >= 0``."""
    r = np.asarray(r, dtype=np.float64)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    # Shepperd's method: pick the largest of the four squared components.
    t = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22,
                  1 - m00 + m11 - m22, 1 - m00 - m11 + m22], axis=-1)
    k = np.argmax(t, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(t, k[..., None], -1)[..., 0], 1e-300)) * 2
    q = np.empty(r.shape[:-2] + (4,), dtype=np.float64)
    c0 = k == 0
    c1 = k == 1
    c2 = k == 2
    c3 = k == 3
    q[c0] = np.stack([s[c0] / 4, (r[c0, 2, 1] - r[c0, 1, 2]) / s[c0],
                      (r[c0, 0, 2] - r[c0, 2, 0]) / s[c0], (r[c0, 1, 0] - r[c0, 0, 1]) / s[c0]], -1)
    q[c1] = np.stack([(r[c1, 2, 1] - r[c1, 1, 2]) / s[c1], s[c1] / 4,
                      (r[c1, 0, 1] + r[c1, 1, 0]) / s[c1], (r[c1, 0, 2] + r[c1, 2, 0]) / s[c1]], -1)
    q[c2] = np.stack([(r[c2, 0, 2] - r[c2, 2, 0]) / s[c2], (r[c2, 0, 1] + r[c2, 1, 0]) / s[c2],
                      s[c2] / 4, (r[c2, 1, 2] + r[c2, 2, 1]) / s[c2]], -1)
    q[c3] = np.stack([(r[c3, 1, 0] - r[c3, 0, 1]) / s[c3], (r[c3, 0, 2] + r[c3, 2, 0]) / s[c3],
                      (r[c3, 1, 2] + r[c3, 2, 1]) / s[c3], s[c3] / 4], -1)
    q = np.where(q[..., :1] < 0, -q, q)
    return normalize(q)


def axis_angle(axis: str, angle: np.ndarray) -> np.ndarray:
    """Quaternions for rotations by ``angle`` (radians, any shape) about X, Y or Z."""
    angle = np.asarray(angle, dtype=np.float64)
    q = np.zeros(angle.shape + (4,), dtype=np.float64)
    q[..., 0] = np.cos(angle / 2)
    q[..., 1 + _AXES[axis]] = np.sin(angle / 2)
    return q


def E2Q(angles: np.ndarray, order: str) -> np.ndarray:
    """Euler angles ``(..., 3)`` radians in BVH channel ``order`` to quaternions.

    ``order="ZYX"`` with angles ``(a, b, c)`` is ``Rz(a) Ry(b) Rx(c)``.
    """
    angles = np.asarray(angles, dtype=np.float64)
    if len(order) != 3 or set(order) - set("XYZ"):
        raise ValueError(f"Euler order must be three of X, Y, Z, got {order!r}")
    q = axis_angle(order[0], angles[..., 0])
    for i in (1, 2):
        q = multiply(q, axis_angle(order[i], angles[..., i]))
    return q


def Q2E(q: np.ndarray, order: str) -> np.ndarray:
    """Quaternions to Euler angles ``(..., 3)`` radians in BVH channel ``order``.

    Works for every order of three distinct axes (Tait-Bryan) by reading the
    rotation matrix; the inverse of :func:`E2Q` away from gimbal lock.
    """
    r = Q2R(q)
    i, j, k = (_AXES[a] for a in order)
    if len({i, j, k}) != 3:
        raise ValueError(f"Q2E needs three distinct axes, got {order!r}")
    # sign of the permutation (i, j, k)
    sign = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    # R = R_i(a) R_j(b) R_k(c): R[i, k] = sign * sin(b)
    sb = np.clip(sign * r[..., i, k], -1.0, 1.0)
    b = np.arcsin(sb)
    a = np.arctan2(-sign * r[..., j, k], r[..., k, k])
    c = np.arctan2(-sign * r[..., i, j], r[..., i, i])
    # gimbal lock: put everything into a
    lock = np.abs(sb) > 1 - 1e-9
    if np.any(lock):
        a_l = np.arctan2(sign * r[..., k, j], r[..., j, j])
        a = np.where(lock, a_l, a)
        c = np.where(lock, 0.0, c)
    return np.stack([a, b, c], axis=-1)


def slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation between unit quaternions, shortest arc.

    ``a``, ``b`` are ``(..., 4)``; ``t`` broadcasts against ``(...)``.
    """
    a = normalize(a)
    b = normalize(b)
    t = np.asarray(t, dtype=np.float64)[..., None]
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0, -b, b)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    st = np.sin(theta)
    small = st < 1e-6
    safe = np.where(small, 1.0, st)
    wa = np.where(small, 1 - t, np.sin((1 - t) * theta) / safe)
    wb = np.where(small, t, np.sin(t * theta) / safe)
    return normalize(wa * a + wb * b)


def yaw_of(q: np.ndarray) -> np.ndarray:
    """Heading (radians about +Y) of the rotated +Z axis, ``atan2(x, z)``."""
    fwd = Q2R(q)[..., :, 2]
    return np.arctan2(fwd[..., 0], fwd[..., 2])
