"""A motion set: the clips and annotations that one motion graph is built from.

DESIGN.md §3 (offline pipeline: "clips + annotations -> ...") and §4
"Annotations".  The graph builder needs every clip on one joint topology
and one frame rate, and the annotated ranges of exactly those clips; this
module is where BVH files, annotation files and the motion ops (resample,
mirror, retarget) are put together into that one validated object, so the
builder never has to check it again.

Choices (also in ``docs/annotations.md``):

* Clips at different frame rates without ``fps=`` are resampled to the first
  clip's rate, with a ``UserWarning`` and a line in :attr:`MotionSet.notes`.
* Clips with different joint names or parents are an error unless
  ``retarget_to`` is given.  Clips with the same topology but other bone
  lengths (CMU box-1 and box-3) are allowed: then ``skeleton`` is None.
* ``mirror=True`` appends ``<name>-mirror`` for every clip and the mirrored
  annotations.  A mirrored copy is retargeted onto its source clip's
  skeleton (an asymmetric skeleton mirrors into another one, which the graph
  builder would refuse); with ``retarget_to`` every clip, mirrored copies
  included, goes onto that skeleton instead.
"""
from __future__ import annotations

import os
import warnings
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .annotations import Annotations, load_annotations, mirror_clip_name
from .errors import AnnotationError
from .motion.skeleton import Clip, Skeleton

__all__ = ["MotionSet", "load_motion_set"]

#: Rest offsets closer than this (metres) count as one skeleton.
OFFSET_ATOL = 1e-6
#: Resampling can shorten a clip by up to one frame, so the set accepts an
#: action ending up to this many frames past its clip's last frame.
_END_SLACK_FRAMES = 1.0


def _same_skeleton(a: Skeleton, b: Skeleton) -> bool:
    return a is b or (a.same_topology(b) and np.allclose(a.offsets, b.offsets,
                                                         rtol=0, atol=OFFSET_ATOL))


def _topology_message(clips, labels) -> str | None:
    """None when all clips share joint names and parents, else the message."""
    groups = []
    for c, lab in zip(clips, labels):
        for g in groups:
            if g[0].skeleton.same_topology(c.skeleton):
                g[1].append(lab)
                break
        else:
            groups.append((c, [lab]))
    if len(groups) == 1:
        return None
    ref = groups[0][0].skeleton
    parts = [f"{', '.join(groups[0][1])}: {ref.n_joints} joints"]
    for c, labs in groups[1:]:
        sk = c.skeleton
        n = min(sk.n_joints, ref.n_joints)
        diff = [j for j in range(n) if sk.names[j] != ref.names[j]
                or sk.parents[j] != ref.parents[j]]
        first = (f"joint {diff[0]} is {sk.names[diff[0]]!r}, not {ref.names[diff[0]]!r}"
                 if diff else "extra or missing joints at the end")
        parts.append(f"{', '.join(labs)}: {sk.n_joints} joints ({first})")
    return ("clips have different skeletons (joint names or parents differ): "
            + "; ".join(parts) + ". Load them as separate motion sets, or pass retarget_to="
            "<a Skeleton, a Clip, a clip name or 'first'> to put them on one skeleton (retarget "
            "keeps rotations, so it needs the same joint names and parents)")


@dataclass(frozen=True, eq=False)
class MotionSet:
    """Clips on one topology and frame rate, with their annotations.

    Parameters
    ----------
    clips : tuple of Clip
        Unique names, one joint topology (names and parents), one ``fps``.
    annotations : Annotations, optional
        Only for clips of the set; checked against them (ends within the
        clip, up to one frame of slack for resampled clips; known joints).
    notes : tuple of str
        What the loader did (resampled, retargeted, mirrored ...).

    Attributes
    ----------
    skeleton : Skeleton or None
        The common skeleton when every clip has the same topology and rest
        offsets (within 1e-6 m), else None (e.g. two performers).
    fps : float
        The common frame rate, frames per second.
    """

    clips: tuple
    annotations: Annotations = None
    notes: tuple = ()
    skeleton: Skeleton | None = field(init=False, default=None)
    fps: float = field(init=False, default=0.0)

    def __post_init__(self):
        clips = tuple(self.clips)
        if not clips:
            raise ValueError("MotionSet: no clips")
        for i, c in enumerate(clips):
            if not isinstance(c, Clip):
                raise TypeError(f"MotionSet: clips[{i}] is a {type(c).__name__}, not a Clip")
        names = [c.name for c in clips]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"MotionSet: clip names must be unique; repeated: {dup}")
        rates = sorted({c.fps for c in clips})
        if rates[-1] - rates[0] > 1e-9 * rates[-1]:
            per = ", ".join(f"{c.name} {c.fps:g}" for c in clips)
            raise ValueError(f"MotionSet: clips have different frame rates ({per}); resample "
                             "them (dodge.motion.ops.resample or load_motion_set(fps=...))")
        msg = _topology_message(clips, names)
        if msg:
            raise ValueError("MotionSet: " + msg)
        ann = Annotations() if self.annotations is None else self.annotations
        if not isinstance(ann, Annotations):
            raise TypeError("MotionSet: annotations must be Annotations or None; use "
                            "MotionSet.from_clips for a path or a dict")
        extra = sorted(set(ann.clip_names) - set(names))
        if extra:
            raise AnnotationError(f"{ann.source or '<annotations>'}: annotations for clips "
                                  f"not in the set: {extra}")
        cm = {c.name: c for c in clips}
        ann.check(cm, slack_frames=_END_SLACK_FRAMES)
        sk0 = clips[0].skeleton
        common = sk0 if all(_same_skeleton(sk0, c.skeleton) for c in clips) else None
        object.__setattr__(self, "clips", clips)
        object.__setattr__(self, "annotations", ann)
        object.__setattr__(self, "notes", tuple(str(n) for n in self.notes))
        object.__setattr__(self, "skeleton", common)
        object.__setattr__(self, "fps", float(clips[0].fps))
        object.__setattr__(self, "_by_name", {n: i for i, n in enumerate(names)})

    @classmethod
    def from_clips(cls, clips, annotations=None, notes=()) -> MotionSet:
        """A set from clips in memory (e.g. generated data).

        ``annotations`` may be Annotations, a ``dodge-annotations/1`` dict, a
        path or None; it is validated against ``clips`` and its entries for
        other clips are dropped (as :func:`~dodge.annotations.load_annotations`).
        """
        clips = tuple(clips)
        ann = None if annotations is None else load_annotations(annotations, clips)
        return cls(clips, ann, tuple(notes))

    # -- lookup
    @property
    def names(self) -> tuple:
        """Clip names, in set order."""
        return tuple(c.name for c in self.clips)

    def clip_index(self, name: str) -> int:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"no clip named {name!r}; clips are {list(self.names)}") from None

    def clip(self, name: str) -> Clip:
        """The clip called ``name`` (KeyError listing the names otherwise)."""
        return self.clips[self.clip_index(name)]

    def actions(self, kind: str | None = None) -> tuple:
        """Annotated actions, all or of one kind (``"dodge"`` / ``"attack"``)."""
        return self.annotations.select(kind)

    # -- sizes and frame indexing
    @property
    def total_frames(self) -> int:
        return int(sum(c.n_frames for c in self.clips))

    @property
    def duration(self) -> float:
        """Sum of the clips' durations (``Clip.duration``), seconds."""
        return float(sum(c.duration for c in self.clips))

    @property
    def clip_offsets(self) -> np.ndarray:
        """``(C + 1,)`` int32 CSR offsets: clip ``c``'s frames are global frames
        ``clip_offsets[c] : clip_offsets[c + 1]`` of the concatenated set."""
        off = np.cumsum([0] + [c.n_frames for c in self.clips]).astype(np.int32)
        off.setflags(write=False)
        return off

    def frame_ranges(self) -> np.ndarray:
        """``(N, 2)`` int32 inclusive ``(first, last)`` frames within its clip of
        every action, aligned with ``annotations`` (``Action.frames``)."""
        out = [a.frames(self.fps, self.clip(a.clip).n_frames) for a in self.annotations]
        return np.array(out, np.int32).reshape(-1, 2)

    def action_masks(self, kind: str | None = None) -> list:
        """Per clip, ``(F_c,)`` bool: True on frames inside an annotated range
        (of ``kind``, or any); the ``exclude`` input of the transition search."""
        masks = [np.zeros(c.n_frames, bool) for c in self.clips]
        for a in self.annotations.select(kind):
            first, last = a.frames(self.fps, self.clip(a.clip).n_frames)
            masks[self.clip_index(a.clip)][first:last + 1] = True
        return masks

    def summary(self) -> dict:
        """Plain-data overview (JSON-serialisable) of clips, sizes and actions."""
        ann = self.annotations
        counts = ann.counts()
        return {
            "clips": len(self.clips),
            "fps": self.fps,
            "frames": self.total_frames,
            "duration_s": round(self.duration, 4),
            "joints": self.clips[0].skeleton.n_joints,
            "common_skeleton": self.skeleton is not None,
            "dodges": ann.n_dodges,
            "attacks": ann.n_attacks,
            "dodge_subtypes": dict(Counter(a.subtype for a in ann.dodges)),
            "attack_subtypes": dict(Counter(a.subtype for a in ann.attacks)),
            "per_clip": [{"name": c.name, "frames": c.n_frames,
                          "duration_s": round(c.duration, 4),
                          "dodges": counts.get(c.name, {}).get("dodges", 0),
                          "attacks": counts.get(c.name, {}).get("attacks", 0)}
                         for c in self.clips],
            "notes": list(self.notes),
        }

    def __repr__(self) -> str:
        return (f"MotionSet({len(self.clips)} clips, {self.total_frames} frames @ "
                f"{self.fps:g} fps, {self.annotations.n_dodges} dodges, "
                f"{self.annotations.n_attacks} attacks, "
                f"skeleton={'common' if self.skeleton is not None else 'per clip'})")


# ----------------------------------------------------------------------------- loading


def _bvh_files(paths) -> list:
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    files = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() == ".bvh" and q.is_file())
            if not found:
                raise FileNotFoundError(f"load_motion_set: no .bvh files in folder {p}")
            files += found
        elif p.is_file():
            files.append(p)
        else:
            raise FileNotFoundError(f"load_motion_set: no such file or folder: {p}")
    if not files:
        raise ValueError("load_motion_set: no BVH paths given")
    return files


def _load_annotation_sources(annotations, clips: dict, notes: list) -> Annotations:
    if annotations is None:
        return Annotations()
    if isinstance(annotations, (str, os.PathLike, Mapping, Annotations)):
        annotations = [annotations]
    parts = [load_annotations(a, clips) for a in annotations]
    for part in parts:
        if not part.clip_names:
            msg = (f"annotations {part.source or '<annotations>'} cover none of the loaded "
                   f"clips {sorted(clips)}")
            warnings.warn(msg, UserWarning, stacklevel=3)
            notes.append(msg)
    return Annotations.merge(parts) if len(parts) > 1 else parts[0]


def _reference(retarget_to, clips: list) -> Skeleton | None:
    if retarget_to is None:
        return None
    if isinstance(retarget_to, Skeleton):
        return retarget_to
    if isinstance(retarget_to, Clip):
        return retarget_to.skeleton
    if retarget_to == "first":
        return clips[0].skeleton
    if isinstance(retarget_to, str):
        for c in clips:
            if c.name == retarget_to:
                return c.skeleton
        raise ValueError(f"load_motion_set: retarget_to={retarget_to!r} is not a loaded clip; "
                         f"clips are {[c.name for c in clips]} (or pass 'first', a Clip or "
                         "a Skeleton)")
    raise TypeError("load_motion_set: retarget_to must be a Skeleton, a Clip, a clip name, "
                    f"'first' or None, got {type(retarget_to).__name__}")


def load_motion_set(paths, annotations=None, scale: float = 1.0, fps: float | None = None,
                    mirror: bool = False, retarget_to=None) -> MotionSet:
    """Load BVH clips and their annotations into one validated :class:`MotionSet`.

    Parameters
    ----------
    paths : path or list of paths
        BVH files; a folder stands for its ``*.bvh`` files, sorted by name.
        Clip names are the file stems and must be unique.
    annotations : path, dict, Annotations, list of those, or None
        ``dodge-annotations/1`` sources, validated against the loaded clips
        (entries of other clips are dropped); a clip annotated in two
        sources is an error.
    scale : float
        Length unit of the files in metres (0.01 for centimetre files).
    fps : float, optional
        Resample every clip to this rate (annotation times are seconds, so
        they are kept).  Without it, clips at other rates than the first
        clip's are resampled to that rate with a warning.
    mirror : bool
        Append the mirrored copy ``<name>-mirror`` of every clip and the
        mirrored annotations (a dodge to the left gives one to the right);
        each copy is on its source clip's skeleton (retargeted, see the module
        docstring), so ``mirror=True`` alone keeps one skeleton per performer.
    retarget_to : Skeleton, Clip, str or None
        Put every clip (mirrored copies included) on this skeleton: a
        Skeleton, a Clip's skeleton, the name of a loaded clip, or
        ``"first"``.  Without it, clips whose joint names or parents differ
        raise ValueError naming the files.

    Returns
    -------
    MotionSet
        With ``notes`` saying what was resampled, mirrored and retargeted.
    """
    from .motion import ops
    from .motion.bvh import load_bvh

    files = _bvh_files(paths)
    clips, where = [], {}
    for p in files:
        c = load_bvh(p, scale=scale)
        if c.name in where:
            raise ValueError(f"load_motion_set: two files give clip name {c.name!r}: "
                             f"{where[c.name]} and {p}")
        where[c.name] = str(p)
        clips.append(c)
    notes = [f"loaded {len(clips)} clips from {len(files)} files (scale {scale:g})"]
    ann = _load_annotation_sources(annotations, {c.name: c for c in clips}, notes)
    ref = _reference(retarget_to, clips)
    if ref is None:
        msg = _topology_message(clips, [where[c.name] for c in clips])
        if msg:
            raise ValueError("load_motion_set: " + msg)

    target = fps
    if target is None and len({c.fps for c in clips}) > 1:
        target = clips[0].fps
        rates = ", ".join(f"{c.name} {c.fps:g}" for c in clips)
        msg = (f"clips have different frame rates ({rates}); resampled to the first clip's "
               f"{target:g} fps (pass fps= to choose)")
        warnings.warn(msg, UserWarning, stacklevel=2)
        notes.append(msg)
    if target is not None:
        if not (np.isfinite(target) and target > 0):
            raise ValueError(f"load_motion_set: fps must be positive, got {target!r}")
        changed = [c.name for c in clips if abs(c.fps - target) > 1e-9 * target]
        clips = [ops.resample(c, target) if c.name in changed else c for c in clips]
        if changed:
            notes.append(f"resampled {changed} to {target:g} fps")

    if mirror:
        sk = clips[0].skeleton
        mm = ops.mirror_map(sk)
        pair = {sk.names[i]: sk.names[int(mm[i])] for i in range(sk.n_joints)}
        mirrored = []
        for c in clips:
            m = ops.mirror(c)
            if ref is None and not _same_skeleton(m.skeleton, c.skeleton):
                # a mirrored skeleton has the other side's bone lengths; it joins
                # its source's skeleton so that the set keeps one per performer
                m = ops.retarget(m, c.skeleton)
            mirrored.append(m if m.name == mirror_clip_name(c.name)
                            else m.replace(name=mirror_clip_name(c.name)))
        clash = sorted({m.name for m in mirrored} & {c.name for c in clips})
        if clash:
            raise ValueError(f"load_motion_set: mirrored clip names {clash} clash with loaded "
                             "clips; do not pass mirror=True for files that are mirrors")
        ann = Annotations.merge([ann, ann.mirrored(lambda j: pair.get(j, j))])
        clips = clips + mirrored
        notes.append(f"mirrored {len(mirrored)} clips (names '<clip>-mirror')"
                     + ("" if ref is not None else ", each on its source clip's skeleton"))

    if ref is not None:
        moved = [c.name for c in clips if not _same_skeleton(c.skeleton, ref)]
        clips = [ops.retarget(c, ref) if c.name in moved else c for c in clips]
        notes.append(f"retargeted {moved} onto the reference skeleton ({ref.n_joints} joints)"
                     if moved else "all clips already on the reference skeleton")
    ms = MotionSet(tuple(clips), ann, tuple(notes))
    if ms.skeleton is None:
        n = len({c.skeleton.offsets.tobytes() for c in ms.clips})
        note = (f"the clips have {n} different rest skeletons (bone lengths), so skeleton is "
                "None; pass retarget_to to put them on one")
        ms = MotionSet(ms.clips, ms.annotations, (*ms.notes, note))
    return ms
