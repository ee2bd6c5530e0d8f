"""The motion data model: a :class:`Skeleton` and a :class:`Clip`.

Struct-of-arrays, as in Holden's Motion-Matching and fairmotion's
``Skeleton``/``Motion`` (DESIGN.md §2): a clip is a handful of arrays over
all frames, never a list of per-frame objects.

Units and frames
----------------
* Lengths are metres, time is seconds, angles radians.  Y is up.
* ``Skeleton.offsets`` ``(J, 3)`` float32, metres, each joint's rest
  translation in its parent's frame.
* ``Clip.root_pos`` ``(F, 3)`` float32, metres, world frame: the root's
  translation channels.
* ``Clip.rotations`` ``(F, J, 4)`` float32 unit quaternions ``(w, x, y, z)``
  (see :mod:`dodge.motion.quat`), each joint's rotation relative to its
  parent (the root's relative to the world).
* ``Clip.translations`` ``(F, J, 3)`` float32 metres or ``None``: per-frame
  local translations, only for skeletons where a non-root joint has
  position channels.  Where a joint has position channels the channel
  values *replace* its OFFSET (the root included); other rows equal the
  offsets.

Forward kinematics: ``world_pos[j] = world_pos[p] + world_rot[p] @ t[j]`` and
``world_rot[j] = world_rot[p] @ rot[j]`` with ``p = parents[j]``.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import quat as Q

__all__ = ["Skeleton", "Clip", "forward_kinematics", "rest_skeleton"]


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Skeleton:
    """Joint names, parents in topological order and rest offsets.

    Parameters
    ----------
    names : tuple of str
        Unique joint names, ``J`` of them.
    parents : (J,) int32
        Parent index of each joint, ``-1`` for the root (joint 0 only);
        ``parents[j] < j`` (topological order).
    offsets : (J, 3) float32, metres, parent frame
        Rest translation of each joint from its parent.
    end_sites : (J, 3) float32, metres, joint frame
        Offset of the joint's BVH ``End Site``; a row of NaN where the joint
        has none.
    rot_orders : tuple of str
        Per joint, the Euler order of its rotation channels in the BVH file
        (e.g. ``"ZYX"``), or ``""`` where it has none.
    pos_orders : tuple of str
        Per joint, the order of its position channels (e.g. ``"XYZ"``) or ``""``.
    """

    names: tuple
    parents: np.ndarray
    offsets: np.ndarray
    end_sites: np.ndarray = None
    rot_orders: tuple = None
    pos_orders: tuple = None
    _index: dict = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        names = tuple(str(n) for n in self.names)
        J = len(names)
        parents = np.asarray(self.parents, dtype=np.int32).reshape(-1)
        offsets = np.asarray(self.offsets, dtype=np.float32).reshape(J, 3)
        if parents.shape != (J,):
            raise ValueError(f"Skeleton: parents has {parents.size} entries for {J} joints")
        if J == 0:
            raise ValueError("Skeleton: no joints")
        if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, J)):
            raise ValueError("Skeleton: parents must be -1 for joint 0 and < j for joint j")
        if len(set(names)) != J:
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"Skeleton: duplicate joint names {dup}")
        end_sites = (np.full((J, 3), np.nan, np.float32) if self.end_sites is None
                     else np.asarray(self.end_sites, dtype=np.float32).reshape(J, 3))
        rot = tuple(self.rot_orders) if self.rot_orders is not None else ("ZYX",) * J
        pos = tuple(self.pos_orders) if self.pos_orders is not None else ("XYZ",) + ("",) * (J - 1)
        if len(rot) != J or len(pos) != J:
            raise ValueError("Skeleton: rot_orders and pos_orders need one entry per joint")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", _ro(parents.copy()))
        object.__setattr__(self, "offsets", _ro(offsets.copy()))
        object.__setattr__(self, "end_sites", _ro(end_sites.copy()))
        object.__setattr__(self, "rot_orders", rot)
        object.__setattr__(self, "pos_orders", pos)
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(names)})

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of joint ``name``; ``KeyError`` naming the known joints if absent."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"no joint named {name!r}; joints are {list(self.names)}") from None

    def has(self, name: str) -> bool:
        return name in self._index

    def children(self, j: int) -> list:
        return [int(c) for c in np.nonzero(self.parents == j)[0]]

    def with_offsets(self, offsets: np.ndarray) -> "Skeleton":
        """A copy with other rest offsets ``(J, 3)`` metres."""
        return replace(self, offsets=np.asarray(offsets, np.float32), _index=None)

    def same_topology(self, other: "Skeleton") -> bool:
        return self.names == other.names and np.array_equal(self.parents, other.parents)

    def rest_positions(self) -> np.ndarray:
        """``(J, 3)`` float32 metres: joint positions in the rest pose, root at origin."""
        F = 1
        rot = np.zeros((F, self.n_joints, 4), np.float32)
        rot[..., 0] = 1
        return forward_kinematics(self, np.zeros((F, 3), np.float32), rot)[0][0]

    def __repr__(self) -> str:
        return f"Skeleton({self.n_joints} joints, root={self.names[0]!r})"


def forward_kinematics(skeleton: Skeleton, root_pos: np.ndarray, rotations: np.ndarray,
                       translations: np.ndarray | None = None, end_sites: bool = False):
    """Vectorised FK over all frames.

    Parameters
    ----------
    root_pos : (F, 3) metres, world
    rotations : (F, J, 4) unit quaternions (w, x, y, z), local
    translations : (F, J, 3) metres or None (see module docstring)
    end_sites : bool
        Also return the world positions of End Sites ``(F, J, 3)`` (NaN rows
        for joints without one).

    Returns
    -------
    positions : (F, J, 3) float32, metres, world frame
    world_rot : (F, J, 3, 3) float64 rotation matrices, world frame
    [site_pos] : (F, J, 3) float32, only when ``end_sites``
    """
    R = Q.Q2R(np.asarray(rotations))
    F, J = R.shape[:2]
    off = skeleton.offsets.astype(np.float64)
    if translations is not None:
        t_all = np.asarray(translations, np.float64)
    else:
        t_all = None
    pos = np.empty((F, J, 3), np.float64)
    grot = np.empty((F, J, 3, 3), np.float64)
    pos[:, 0] = np.asarray(root_pos, np.float64)
    grot[:, 0] = R[:, 0]
    for j in range(1, J):
        p = skeleton.parents[j]
        t = t_all[:, j] if t_all is not None else off[j]
        pos[:, j] = pos[:, p] + np.einsum("fij,fj->fi", grot[:, p], np.broadcast_to(t, (F, 3)))
        grot[:, j] = grot[:, p] @ R[:, j]
    out = [pos.astype(np.float32), grot]
    if end_sites:
        es = skeleton.end_sites.astype(np.float64)
        site = pos + np.einsum("fjik,jk->fji", grot, np.nan_to_num(es))
        site[:, np.isnan(es[:, 0])] = np.nan
        out.append(site.astype(np.float32))
    return tuple(out)


def fk_positions(skeleton: Skeleton, root_pos: np.ndarray, rotations: np.ndarray,
                 translations: np.ndarray | None = None, end_sites: bool = False,
                 block: int = 8192):
    """Joint positions ``(F, J, 3)`` float32 (and End Sites when ``end_sites``), by blocks.

    The same numbers as :func:`forward_kinematics` (each frame is computed on
    its own), without its ``(F, J, 3, 3)`` float64 world rotations: the
    float64 temporaries only ever hold ``block`` frames, so the memory is
    the float32 output plus a constant (a graph's local positions over
    millions of frames).
    """
    rotations = np.asarray(rotations)
    F, J = rotations.shape[:2]
    pos = np.empty((F, J, 3), np.float32)
    site = np.empty((F, J, 3), np.float32) if end_sites else None
    for a in range(0, F, block):
        b = min(F, a + block)
        tr = None if translations is None else translations[a:b]
        r = forward_kinematics(skeleton, root_pos[a:b], rotations[a:b], tr, end_sites=end_sites)
        pos[a:b] = r[0]
        if end_sites:
            site[a:b] = r[2]
    return (pos, site) if end_sites else pos


def rest_skeleton(skeleton: Skeleton, translations: np.ndarray | None) -> Skeleton:
    """The skeleton whose offsets are the bones the motion really has.

    Where a clip carries per-joint translations ``(F, J, 3)`` metres (position
    channels on non-root joints), the OFFSET lines of the file may be
    anything; bone lengths for body spheres are then the per-joint median of
    the translations over frames (the root's row keeps its offset).  Returns
    ``skeleton`` itself when ``translations`` is None.
    """
    if translations is None:
        return skeleton
    med = np.median(np.asarray(translations, np.float64), axis=0)
    med[0] = skeleton.offsets[0]
    return skeleton.with_offsets(med)


@dataclass(frozen=True, eq=False)
class Clip:
    """One motion clip: a skeleton and per-frame root positions and rotations.

    Attributes
    ----------
    name : str
    fps : float, frames per second
    skeleton : Skeleton
    root_pos : (F, 3) float32, metres, world frame
    rotations : (F, J, 4) float32, unit quaternions (w, x, y, z), local
    translations : (F, J, 3) float32 metres, or None (module docstring)
    """

    name: str
    fps: float
    skeleton: Skeleton
    root_pos: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray | None = None

    def __post_init__(self):
        rp = np.asarray(self.root_pos, np.float32)
        rot = np.asarray(self.rotations, np.float32)
        J = self.skeleton.n_joints
        if rot.ndim != 3 or rot.shape[1:] != (J, 4):
            raise ValueError(f"Clip {self.name!r}: rotations must be (F, {J}, 4), got {rot.shape}")
        F = rot.shape[0]
        if rp.shape != (F, 3):
            raise ValueError(f"Clip {self.name!r}: root_pos must be ({F}, 3), got {rp.shape}")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"Clip {self.name!r}: fps must be positive, got {self.fps}")
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "root_pos", _ro(rp.copy() if rp is self.root_pos else rp))
        object.__setattr__(self, "rotations", _ro(rot.copy() if rot is self.rotations else rot))
        if self.translations is not None:
            tr = np.asarray(self.translations, np.float32)
            if tr.shape != (F, J, 3):
                raise ValueError(f"Clip {self.name!r}: translations must be ({F}, {J}, 3)")
            object.__setattr__(self, "translations", _ro(tr))

    @property
    def n_frames(self) -> int:
        return self.rotations.shape[0]

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.n_frames - 1) / self.fps

    @property
    def times(self) -> np.ndarray:
        """``(F,)`` float64 seconds of each frame from the first."""
        return np.arange(self.n_frames) / self.fps

    def positions(self, end_sites: bool = False):
        """World joint positions ``(F, J, 3)`` float32 metres (vectorised FK).

        With ``end_sites=True`` returns ``(positions, site_positions)``.
        """
        out = forward_kinematics(self.skeleton, self.root_pos, self.rotations,
                                 self.translations, end_sites=end_sites)
        return (out[0], out[2]) if end_sites else out[0]

    def global_rotations(self) -> np.ndarray:
        """``(F, J, 3, 3)`` float64 world rotation matrices."""
        return forward_kinematics(self.skeleton, self.root_pos, self.rotations,
                                  self.translations)[1]

    def slice(self, start: int, stop: int, name: str | None = None) -> "Clip":
        """Frames ``[start, stop)`` as a new clip."""
        tr = None if self.translations is None else self.translations[start:stop]
        return Clip(name or self.name, self.fps, self.skeleton, self.root_pos[start:stop],
                    self.rotations[start:stop], tr)

    def replace(self, **kw) -> "Clip":
        return replace(self, **kw)

    def to_bvh(self, path, **kw) -> None:
        """Write this clip as BVH (see :func:`dodge.motion.bvh.write_bvh`)."""
        from .bvh import write_bvh
        write_bvh(self, path, **kw)

    def __repr__(self) -> str:
        return (f"Clip({self.name!r}, {self.n_frames} frames @ {self.fps:g} fps, "
                f"{self.skeleton.n_joints} joints)")
