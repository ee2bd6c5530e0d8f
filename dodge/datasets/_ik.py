"""Analytic two-bone IK and small rotation helpers for the synthetic boxer.

The embedded data set (:mod:`dodge.datasets.synthetic`) is posed from
targets rather than from hand-tuned joint angles: each planted foot must keep
its world position exactly (DESIGN.md §4 "Speed flags" and the motion graph
both read the feet), and each punch must move the hand along a controlled
path.  A two-bone chain (thigh + shin, upper arm + forearm) with a hinge in
the middle has a closed-form solution, written here once for legs and arms.

Conventions are those of :mod:`dodge.motion.quat`: rotation matrices act on
column vectors, Y is up, lengths are metres.  Every function takes arrays
with a leading frame axis ``F`` and works on all frames at once.
"""
from __future__ import annotations

import numpy as np

__all__ = ["bend_to_distance", "normalize3", "rot_y", "two_bone_ik"]


def normalize3(v: np.ndarray) -> np.ndarray:
    """Unit vectors ``(..., 3)`` float64 (zero vectors stay zero)."""
    v = np.asarray(v, np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-12, n, 1.0)


def rot_y(angle: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` float64 about +Y by ``angle`` radians.

    ``rot_y(a) @ (0, 0, 1) = (sin a, 0, cos a)``: a positive angle turns +Z
    towards +X, the yaw convention of DESIGN.md §2.
    """
    a = np.asarray(angle, np.float64)
    c, s = np.cos(a), np.sin(a)
    r = np.zeros(a.shape + (3, 3))
    r[..., 0, 0] = c
    r[..., 0, 2] = s
    r[..., 1, 1] = 1.0
    r[..., 2, 0] = -s
    r[..., 2, 2] = c
    return r


def bend_to_distance(bend: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """Root-to-tip distance (metres) of a two-bone chain bent by ``bend`` radians.

    ``bend = 0`` is straight (``l1 + l2``); the hinge's interior angle is
    ``pi - bend``.
    """
    b = np.asarray(bend, np.float64)
    return np.sqrt(l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * np.cos(b))


def _frame_from(d: np.ndarray, f: np.ndarray, h: np.ndarray) -> np.ndarray:
    """``(F, 3, 3)`` matrices with columns ``h, d, f`` (all ``(F, 3)``)."""
    return np.stack([h, d, f], axis=-1)


def two_bone_ik(base: np.ndarray, target: np.ndarray, pole: np.ndarray,
                l1: float, l2: float, rest_dir, rest_pole, max_reach: float = 0.9999):
    """Solve a hinge chain so that its tip lands on ``target``.

    Parameters
    ----------
    base : (F, 3) float, metres, world frame
        Position of the chain's first joint (hip or shoulder).
    target : (F, 3) float, metres, world frame
        Where the tip (ankle or wrist) must be.
    pole : (F, 3) float, world frame
        A direction the middle joint (knee, elbow) should point towards; it
        must not be parallel to ``target - base``.
    l1, l2 : float, metres
        Lengths of the first and second bone.
    rest_dir : (3,) float
        Direction of both bones in the rest pose, in the chain's parent frame
        (legs ``(0, -1, 0)``, left arm ``(1, 0, 0)``).
    rest_pole : (3,) float
        The direction the middle joint points when the rest chain bends
        (legs ``(0, 0, 1)``: knees forward; arms ``(0, 0, -1)``: elbows back).
    max_reach : float
        Fraction of ``l1 + l2`` the chain may stretch to; targets farther
        away are not reached (the returned ``reached`` flag says where).

    Returns
    -------
    r_upper : (F, 3, 3) float64
        World rotation of the first bone (it maps ``rest_dir`` onto the
        first bone's direction).
    r_lower : (F, 3, 3) float64
        World rotation of the second bone: ``r_upper @ hinge(bend)``, a pure
        rotation about the rest hinge axis ``rest_pole x rest_dir``.
    bend : (F,) float64 radians
        Hinge flexion, 0 for a straight chain.
    reached : (F,) bool
        False where the target was out of reach and the tip falls short.
    """
    base = np.asarray(base, np.float64)
    target = np.asarray(target, np.float64)
    b0 = normalize3(np.asarray(rest_dir, np.float64))
    f0 = normalize3(np.asarray(rest_pole, np.float64))
    h0 = np.cross(f0, b0)
    to = target - base
    dist = np.linalg.norm(to, axis=-1)
    lo, hi = abs(l1 - l2) + 1e-6, (l1 + l2) * max_reach
    reached = (dist <= hi + 1e-9) & (dist >= lo - 1e-9)
    d = np.clip(dist, lo, hi)
    u = normalize3(to)
    # Middle joint: distance a along u, r off the line towards the pole.
    a = (l1 * l1 - l2 * l2 + d * d) / (2.0 * d)
    r = np.sqrt(np.maximum(l1 * l1 - a * a, 0.0))
    p = np.asarray(pole, np.float64)
    p_perp = normalize3(p - np.sum(p * u, -1, keepdims=True) * u)
    mid = a[:, None] * u + r[:, None] * p_perp
    d1 = normalize3(mid)
    f1 = normalize3(p_perp - np.sum(p_perp * d1, -1, keepdims=True) * d1)
    h1 = np.cross(f1, d1)
    world = _frame_from(d1, f1, h1)
    rest = np.stack([h0, b0, f0], axis=-1)
    r_upper = world @ rest.T
    cos_int = np.clip((l1 * l1 + l2 * l2 - d * d) / (2.0 * l1 * l2), -1.0, 1.0)
    bend = np.pi - np.arccos(cos_int)
    r_lower = r_upper @ _axis_rotation(h0, bend)
    return r_upper, r_lower, bend, reached


def _axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: ``(F, 3, 3)`` rotations about one unit ``axis`` (3,) by ``angle`` (F,)."""
    k = normalize3(axis)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    a = np.asarray(angle, np.float64)[:, None, None]
    return np.eye(3) + np.sin(a) * K + (1.0 - np.cos(a)) * (K @ K)
