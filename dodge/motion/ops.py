"""Pure operations on clips: resample, mirror, retarget.

A motion set for the graph (DESIGN.md §3, offline ``build``) must be on one
frame rate and one skeleton: the boxing clips are 60 fps and the CMU
avoidance clips 120 fps, and box-3 has other bone lengths than box-1/2
(shared mocap README).  Mirroring doubles the dodges (a slip to the left
becomes one to the right).  Every function returns a new :class:`Clip`
and never changes its input; arrays follow :mod:`dodge.motion.skeleton`
(metres, Y up, quaternions ``(w, x, y, z)``).
"""
from __future__ import annotations

import math
import re
from collections.abc import Collection

import numpy as np

from . import quat as Q
from .skeleton import Clip, Skeleton

__all__ = ["leg_length", "mirror", "mirror_map", "mirror_name", "resample", "retarget"]

# CMU Acclaim (ASF) bones with a side, without their l/r prefix.
_ACCLAIM_SIDED = frozenset({"hipjoint", "femur", "tibia", "foot", "toes", "clavicle", "humerus",
                            "radius", "wrist", "hand", "fingers", "thumb"})
_WORD = re.compile(r"Left|Right|LEFT|RIGHT|(?<![A-Za-z])(?:left|right)(?![a-z])")
_SWAP = {"Left": "Right", "Right": "Left", "LEFT": "RIGHT", "RIGHT": "LEFT",
         "left": "right", "right": "left"}
_PREFIX = re.compile(r"^([LRlr])(?=[A-Z_.\-])")  # LHipJoint, R_hand, l.arm
_SUFFIX = re.compile(r"(?<=[_.\-])([LRlr])$")  # hand_L, arm.R
_LR = {"L": "R", "R": "L", "l": "r", "r": "l"}


# --------------------------------------------------------------------- resample

def resample(clip: Clip, fps: float) -> Clip:
    """The clip at another frame rate.

    Frame ``k`` of the result is at ``k / fps`` seconds; there are
    ``floor(duration * fps) + 1`` of them.  Rotations are slerped (shortest
    arc), ``root_pos`` and ``translations`` interpolated linearly between the
    two neighbouring source frames.  Returns an equal copy when ``fps``
    equals ``clip.fps``.

    Parameters
    ----------
    clip : Clip
    fps : float, frames per second (> 0)
    """
    fps = float(fps)
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"resample: fps must be a positive number, got {fps!r}")
    F = clip.n_frames
    if abs(fps - clip.fps) <= 1e-9 * clip.fps:
        return clip.replace(fps=fps)
    n = math.floor(clip.duration * fps + 1e-9) + 1
    s = np.arange(n, dtype=np.float64) * (clip.fps / fps)
    s_round = np.round(s)
    s = np.where(np.abs(s - s_round) < 1e-9, s_round, s)
    s = np.minimum(s, F - 1)
    i0 = np.floor(s).astype(np.int64)
    i1 = np.minimum(i0 + 1, F - 1)
    a = s - i0  # 0 exactly on source frames: those are copied, not slerped
    rot = clip.rotations
    r = Q.slerp(rot[i0], rot[i1], np.broadcast_to(a[:, None], (n, clip.skeleton.n_joints)))
    exact = a == 0
    r[exact] = rot[i0[exact]]

    def lerp(x):
        x = x.astype(np.float64)
        w = a.reshape((n,) + (1,) * (x.ndim - 1))
        return np.where(w == 0, x[i0], (1 - w) * x[i0] + w * x[i1])

    tr = None if clip.translations is None else lerp(clip.translations)
    return Clip(clip.name, fps, clip.skeleton, lerp(clip.root_pos), r.astype(np.float32), tr)


# --------------------------------------------------------------------- mirror

def mirror_name(name: str, names: Collection[str] | None = None) -> str:
    """The name of the joint on the other side of the body (or ``name`` itself).

    Rules, first match wins: the words ``Left``/``Right`` anywhere
    (``LeftUpLeg``, ``hand_left``; all occurrences swapped); a one-letter
    ``L``/``R`` prefix before a capital or separator (``LHipJoint``,
    ``R_hand``); a ``_L``/``.R`` suffix; a lower-case Acclaim prefix
    (``lfemur``, ``rhand``).  The last rule would turn ``lowerback`` into
    ``rowerback``, so it applies only when the swapped name is in ``names``
    (the skeleton's joints) or, without ``names``, when the rest is one of
    the CMU ASF sided bones (``femur``, ``hand``, ...).
    """
    out = _WORD.sub(lambda m: _SWAP[m.group(0)], name)
    if out != name:
        return out
    for rx in (_PREFIX, _SUFFIX):
        m = rx.search(name)
        if m:
            return name[: m.start(1)] + _LR[m.group(1)] + name[m.end(1):]
    if len(name) > 1 and name[0] in "lr" and name[1].islower():
        swapped = _LR[name[0]] + name[1:]
        if names is not None:
            return swapped if swapped in names else name
        return swapped if name[1:] in _ACCLAIM_SIDED else name
    return name


def mirror_map(skeleton: Skeleton) -> np.ndarray:
    """``(J,)`` int32: for each joint the index of its mirror (itself if central).

    Raises ``ValueError`` naming the joint when a mirror name is missing from
    the skeleton, when two joints claim the same mirror, or when a pair does
    not have mirrored parents.
    """
    names = skeleton.names
    m = np.empty(skeleton.n_joints, np.int32)
    for j, n in enumerate(names):
        other = mirror_name(n, names)
        if not skeleton.has(other):
            raise ValueError(f"mirror_map: joint {n!r} (index {j}) mirrors to {other!r}, "
                             "which the skeleton lacks")
        m[j] = skeleton.index(other)
    for j, n in enumerate(names):
        if m[m[j]] != j:
            raise ValueError(f"mirror_map: joint {n!r} (index {j}) mirrors to "
                             f"{names[m[j]]!r}, which mirrors to {names[m[m[j]]]!r}")
        p, mp = skeleton.parents[j], skeleton.parents[m[j]]
        if (p < 0) != (mp < 0) or (p >= 0 and m[p] != mp):
            raise ValueError(f"mirror_map: joint {n!r} (index {j}) and its mirror "
                             f"{names[m[j]]!r} do not have mirrored parents")
    return m


_REFLECT = np.array([-1.0, 1.0, 1.0])          # x -> -x, the plane x = 0
_REFLECT_Q = np.array([1.0, 1.0, -1.0, -1.0])  # (w, x, y, z) -> (w, x, -y, -z)


def mirror(clip: Clip) -> Clip:
    """The clip reflected across the world plane x = 0, left and right swapped.

    Joint ``j`` of the result takes the motion of its mirror joint ``m[j]``
    (:func:`mirror_map`) reflected: local rotations ``(w, x, -y, -z)``,
    offsets, End Sites, root position and translations with ``x`` negated.
    Then ``positions()[:, j] == reflect(clip.positions()[:, m[j]])``, and
    mirroring twice gives the clip back.  The skeleton keeps the names and
    parents; each joint takes its mirror's channel orders.  The result is
    named ``"<name>-mirror"`` (and a mirrored clip's mirror gets its
    name back).
    """
    sk = clip.skeleton
    m = mirror_map(sk)
    msk = Skeleton(sk.names, sk.parents, sk.offsets[m] * _REFLECT, sk.end_sites[m] * _REFLECT,
                   tuple(sk.rot_orders[i] for i in m), tuple(sk.pos_orders[i] for i in m))
    rot = clip.rotations[:, m] * _REFLECT_Q
    tr = None if clip.translations is None else clip.translations[:, m] * _REFLECT
    sfx = "-mirror"
    name = (clip.name[: -len(sfx)] if clip.name.endswith(sfx) and len(clip.name) > len(sfx)
            else clip.name + sfx)
    return Clip(name, clip.fps, msk, clip.root_pos * _REFLECT,
                rot.astype(np.float32), tr)


# --------------------------------------------------------------------- retarget

_FOOT = re.compile(r"foot|toe|ankle", re.IGNORECASE)


def leg_length(skeleton: Skeleton) -> float:
    """Rest-pose height (metres) of the root above its lowest foot/toe joint.

    Foot joints are those whose name contains ``foot``, ``toe`` or
    ``ankle`` (any case); a skeleton without such names uses its lowest
    joint.  Computed from the offsets (:meth:`Skeleton.rest_positions`).
    """
    rest = skeleton.rest_positions().astype(np.float64)
    feet = [j for j, n in enumerate(skeleton.names) if _FOOT.search(n)]
    low = rest[feet, 1].min() if feet else rest[:, 1].min()
    h = rest[0, 1] - low
    if not h > 0:
        raise ValueError(f"leg_length: the lowest foot joint is not below the root ({h:.4g} m)")
    return float(h)


def retarget(clip: Clip, reference: Skeleton) -> Clip:
    """The clip on ``reference``'s bones: same local rotations, new offsets.

    The two skeletons must have the same joints (names, order, parents);
    otherwise ``ValueError`` names the first joint that differs.  The root
    translation is scaled by ``leg_length(reference) / leg_length(clip)`` so
    that the feet stay on the ground; non-root translations become the
    reference offset plus the clip's displacement from its own offset, scaled
    by the same ratio.  The result has the reference's offsets and End Sites
    and the clip's channel orders.
    """
    sk = clip.skeleton
    for j in range(max(sk.n_joints, reference.n_joints)):
        a = sk.names[j] if j < sk.n_joints else None
        b = reference.names[j] if j < reference.n_joints else None
        if a != b:
            raise ValueError(f"retarget: joint {j} differs: clip has {a!r}, reference has "
                             f"{b!r} (the skeletons must have the same topology)")
        if sk.parents[j] != reference.parents[j]:
            raise ValueError(f"retarget: joint {j} ({a!r}) has parent "
                             f"{sk.names[sk.parents[j]]!r} in the clip but "
                             f"{reference.names[reference.parents[j]]!r} in the reference")
    ratio = leg_length(reference) / leg_length(sk)
    new_sk = Skeleton(sk.names, sk.parents, reference.offsets, reference.end_sites,
                      sk.rot_orders, sk.pos_orders)
    root = clip.root_pos.astype(np.float64) * ratio
    tr = None
    if clip.translations is not None:
        disp = clip.translations.astype(np.float64) - sk.offsets.astype(np.float64)
        tr = reference.offsets.astype(np.float64) + disp * ratio
        tr[:, 0] = root
    return Clip(clip.name, clip.fps, new_sk, root, clip.rotations, tr)
