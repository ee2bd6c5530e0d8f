"""Annotated dodge and attack ranges: the ``dodge-annotations/1`` format.

DESIGN.md §4 "Annotations" (paper §3.2, §4.4): per clip, dodge ranges
``[start, end]`` in seconds (start = the body begins to move away, end = it
is furthest away) with the joints that evade, and attack ranges with the
joints that strike.  The motion-graph builder keeps every range whole inside
one clip edge, and the dodge search works on the dodge ranges, so this file
is where a bad range must be caught, with a message that names the file, the
clip and the entry.  The format and its rules are written up in
``docs/annotations.md``.

The data are small (about a hundred actions), so an :class:`Action` is a
frozen record; the :class:`Annotations` container keeps them in one
canonical order and offers struct-of-arrays views (``starts``, ``ends``,
``clip_ids``, CSR joints) for the array code downstream.
"""
from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from itertools import pairwise
from pathlib import Path

import numpy as np

from .._atomic import atomic_open
from ..errors import AnnotationError
from .ops import mirror_name as _mirror_joint_name

__all__ = ["FORMAT", "KINDS", "NO_DODGES", "Action", "Annotations", "load_annotations",
           "mirror_clip_name", "mirror_note"]

FORMAT = "dodge-annotations/1"
#: The two action kinds; the JSON lists are their plurals.
KINDS = ("dodge", "attack")
_LISTS = {"dodges": "dodge", "attacks": "attack"}
_ENTRY_KEYS = {"start", "end", "kind", "joints", "grade", "note", "side"}
_REQUIRED = ("start", "end", "kind", "joints")
_SIDES = ("left", "right")
_MIRROR_SUFFIX = "-mirror"
#: What a user with unannotated clips is told (build, demo): the graph can only
#: dodge with annotated dodge ranges.
NO_DODGES = ("no dodge is annotated in these clips, so the graph cannot dodge: annotate the "
             "dodge ranges in a dodge-annotations/1 file (docs/annotations.md) and pass it "
             "with -a FILE; `dodge annotate FILES --scale S -o annotations.json` proposes "
             "ranges from the motion for you to check")
#: Frame rounding slack (in frames) so that 0.1 s * 30 fps counts as frame 3.
_FRAME_EPS = 1e-6


def mirror_clip_name(name: str) -> str:
    """``"box-1"`` -> ``"box-1-mirror"`` and back (an involution)."""
    if name.endswith(_MIRROR_SUFFIX) and len(name) > len(_MIRROR_SUFFIX):
        return name[: -len(_MIRROR_SUFFIX)]
    return name + _MIRROR_SUFFIX


_SIDE_WORD = re.compile(r"\b(left|right)\b", re.IGNORECASE)


def _swap_word(m: re.Match) -> str:
    w = m.group(0)
    new = "right" if w.lower() == "left" else "left"
    if w.isupper():
        return new.upper()
    if w[0].isupper():
        return new.capitalize()
    return new


def mirror_note(note: str | None) -> str | None:
    """Swap the words LEFT and RIGHT (any case, whole words only) in a note."""
    return None if note is None else _SIDE_WORD.sub(_swap_word, note)


def side_from_note(note: str | None) -> str | None:
    """``"left"`` or ``"right"`` when the note names exactly one side, else None."""
    if not note:
        return None
    found = {m.group(0).lower() for m in _SIDE_WORD.finditer(note)}
    return found.pop() if len(found) == 1 else None


@dataclass(frozen=True)
class Action:
    """One annotated dodge or attack range of one clip.

    Attributes
    ----------
    clip : str
        Name of the clip (a BVH file's stem by default).
    kind : str
        ``"dodge"`` or ``"attack"``.
    subtype : str
        The entry's ``kind`` in the file: ``duck``, ``slip-lean``, ``punch`` ...
    start, end : float
        Seconds from the clip's first frame, ``0 <= start < end``.
    joints : tuple of str
        The joints that evade (dodge) or strike (attack).
    grade : str or None
        e.g. ``"strong"`` / ``"moderate"``.
    note : str or None
        Free text; the words LEFT/RIGHT in it are swapped by mirroring.
    index : int
        Position of the entry in its clip's ``dodges`` or ``attacks`` list
        (0-based, as in error messages: ``dodge #0`` is the first).
    side : str or None
        ``"left"`` / ``"right"`` (the performer's side the action goes to):
        the entry's ``side`` field, else read from the note when it names
        exactly one side.  Mirroring swaps it.
    """

    clip: str
    kind: str
    subtype: str
    start: float
    end: float
    joints: tuple = ()
    grade: str | None = None
    note: str | None = None
    index: int = 0
    side: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "joints", tuple(self.joints))
        object.__setattr__(self, "start", float(self.start))
        object.__setattr__(self, "end", float(self.end))
        object.__setattr__(self, "index", int(self.index))

    @property
    def duration(self) -> float:
        """``end - start`` in seconds."""
        return self.end - self.start

    @property
    def label(self) -> str:
        """``"clip 'box-1' dodge #3"``: how messages name this entry."""
        return f"clip {self.clip!r} {self.kind} #{self.index}"

    def frames(self, fps: float, n_frames: int | None = None) -> tuple:
        """Inclusive frame range ``(first, last)`` covering ``[start, end]``.

        ``first = floor(start * fps)``, ``last = ceil(end * fps)`` (with a
        1e-6 frame slack against rounding), clipped to ``[0, n_frames - 1]``
        when ``n_frames`` is given.  Returns two Python ints.
        """
        first = math.floor(self.start * fps + _FRAME_EPS)
        last = math.ceil(self.end * fps - _FRAME_EPS)
        first = max(first, 0)
        if n_frames is not None:
            last = min(last, int(n_frames) - 1)
            first = min(first, last)
        return int(first), int(max(last, first))

    def mirrored(self, mirror_name=None) -> Action:
        """The same action on the mirrored clip (see :meth:`Annotations.mirrored`)."""
        if mirror_name is None:
            mirror_name = _mirror_joint_name
        side = None if self.side is None else _SIDES[1 - _SIDES.index(self.side)]
        return replace(self, clip=mirror_clip_name(self.clip),
                       joints=tuple(mirror_name(j) for j in self.joints),
                       note=mirror_note(self.note), side=side)

    def to_dict(self) -> dict:
        """The JSON entry (``side`` only when the note does not imply it)."""
        d = {"start": self.start, "end": self.end, "kind": self.subtype,
             "joints": list(self.joints)}
        if self.grade is not None:
            d["grade"] = self.grade
        if self.note is not None:
            d["note"] = self.note
        if self.side != side_from_note(self.note):
            d["side"] = self.side
        return d


# ----------------------------------------------------------------------------- checks


def _fmt(x) -> str:
    return repr(float(x)) if isinstance(x, (int, float)) else repr(x)


def _check_ranges(actions: Iterable[Action]) -> list:
    """Clip-independent problems of typed actions (``"<label>: <what>"``)."""
    out, by_clip = [], {}
    for a in actions:
        if a.kind not in KINDS:
            out.append(f"{a.label}: kind must be 'dodge' or 'attack', got {a.kind!r}")
            continue
        bad = [n for n in ("start", "end") if not math.isfinite(getattr(a, n))]
        if bad:
            out.append(f"{a.label}: {bad[0]} is {_fmt(getattr(a, bad[0]))}, must be finite")
            continue
        if a.start < 0:
            out.append(f"{a.label}: negative start {_fmt(a.start)}")
        if a.start >= a.end:
            out.append(f"{a.label}: start {_fmt(a.start)} >= end {_fmt(a.end)}")
        elif a.kind == "dodge":
            by_clip.setdefault(a.clip, []).append(a)
        if a.side is not None and a.side not in _SIDES:
            out.append(f"{a.label}: side must be 'left', 'right' or null, got {a.side!r}")
    for dodges in by_clip.values():
        dodges.sort(key=lambda a: (a.start, a.end))
        for prev, cur in pairwise(dodges):
            if cur.start < prev.end:
                out.append(f"{cur.label}: range [{_fmt(cur.start)}, {_fmt(cur.end)}] overlaps "
                           f"dodge #{prev.index} [{_fmt(prev.start)}, {_fmt(prev.end)}]")
    return out


def _clip_map(clips) -> dict:
    if clips is None:
        return None
    if isinstance(clips, Mapping):
        return dict(clips)
    return {c.name: c for c in clips}


def _check_against_clips(actions: Iterable[Action], clips: Mapping,
                         slack_frames: float = 0.5) -> list:
    """Problems of actions against the loaded clips (duration, joint names).

    An action may end ``slack_frames`` frames past the clip's last frame
    (times are written with two decimals)."""
    out = []
    for a in actions:
        clip = clips.get(a.clip)
        if clip is None:
            continue
        limit = clip.duration + slack_frames / clip.fps
        if math.isfinite(a.end) and a.end > limit:
            out.append(f"{a.label}: end {_fmt(a.end)} is beyond the clip's duration "
                       f"{clip.duration:.4f} s ({clip.n_frames} frames at {clip.fps:g} fps)")
        unknown = [j for j in a.joints if not clip.skeleton.has(j)]
        if unknown:
            out.append(f"{a.label}: unknown joint(s) {unknown}; the clip's joints are "
                       f"{list(clip.skeleton.names)}")
    return out


def _raise(problems: list, source: str | None):
    if problems:
        src = source or "<annotations>"
        lines = [f"{src}: {p}" for p in problems]
        err = AnnotationError("\n".join(lines))
        err.source, err.problems = src, lines
        raise err


# ----------------------------------------------------------------------------- container


@dataclass(frozen=True, eq=False)
class Annotations:
    """All annotated actions of a set of clips, in one canonical order.

    Order: clips as listed in ``clip_names`` (file order), within a clip the
    dodges then the attacks, each by ``index``.  Construction checks the
    clip-independent rules (finite times, ``0 <= start < end``, no
    overlapping dodges within a clip, unique indices) and raises
    :class:`~dodge.errors.AnnotationError`.

    Parameters
    ----------
    actions : iterable of Action
    clip_names : tuple of str
        The clips that have an entry (possibly with empty lists); clips of
        ``actions`` that are missing are appended.
    source : str or None
        Where the annotations came from (file path), used in messages.
    about : str or None
        The file's ``about`` text.
    """

    actions: tuple = ()
    clip_names: tuple = ()
    source: str | None = None
    about: str | None = None
    _order: dict = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        acts = tuple(self.actions)
        names = list(dict.fromkeys(str(n) for n in self.clip_names))
        for a in acts:
            if not isinstance(a, Action):
                raise TypeError(f"Annotations: actions must be Action, got {type(a).__name__}")
            if a.clip not in names:
                names.append(a.clip)
        order = {n: i for i, n in enumerate(names)}
        keys = [(a.clip, a.kind, a.index) for a in acts]
        if len(set(keys)) != len(keys):
            dup = min(k for k in keys if keys.count(k) > 1)
            _raise([f"clip {dup[0]!r} {dup[1]} #{dup[2]}: index used twice"], self.source)
        _raise(_check_ranges(acts), self.source)
        kind_rank = {k: i for i, k in enumerate(KINDS)}
        acts = tuple(sorted(acts, key=lambda a: (order[a.clip], kind_rank[a.kind], a.index)))
        object.__setattr__(self, "actions", acts)
        object.__setattr__(self, "clip_names", tuple(names))
        object.__setattr__(self, "_order", order)

    # -- sequence protocol and selections
    def __len__(self) -> int:
        return len(self.actions)

    def __iter__(self):
        return iter(self.actions)

    def __getitem__(self, i) -> Action:
        return self.actions[i]

    def __repr__(self) -> str:
        return (f"Annotations({len(self.clip_names)} clips, {self.n_dodges} dodges, "
                f"{self.n_attacks} attacks, source={self.source!r})")

    def select(self, kind: str | None = None, clip: str | None = None) -> tuple:
        """Actions of one kind (``"dodge"``/``"attack"``/None) and/or one clip."""
        if kind is not None and kind not in KINDS:
            raise ValueError(f"kind must be 'dodge', 'attack' or None, got {kind!r}")
        return tuple(a for a in self.actions
                     if (kind is None or a.kind == kind) and (clip is None or a.clip == clip))

    @property
    def dodges(self) -> tuple:
        return self.select("dodge")

    @property
    def attacks(self) -> tuple:
        return self.select("attack")

    @property
    def n_dodges(self) -> int:
        return int(np.count_nonzero(self.is_dodge))

    @property
    def n_attacks(self) -> int:
        return len(self) - self.n_dodges

    def for_clip(self, name: str) -> Annotations:
        """The annotations of one clip (empty when the clip has no entry)."""
        return self.restrict([name])

    def restrict(self, names: Iterable[str]) -> Annotations:
        """Only the clips in ``names`` (names without an entry are ignored)."""
        keep = set(names)
        return Annotations(tuple(a for a in self.actions if a.clip in keep),
                           tuple(n for n in self.clip_names if n in keep),
                           self.source, self.about)

    def counts(self) -> dict:
        """``{clip: {"dodges": n, "attacks": m}}`` for every clip with an entry."""
        out = {n: {"dodges": 0, "attacks": 0} for n in self.clip_names}
        for a in self.actions:
            out[a.clip][a.kind + "s"] += 1
        return out

    # -- struct-of-arrays views (read-only, in the canonical order)
    @cached_property
    def _soa(self) -> dict:
        acts, order = self.actions, self._order
        d = {"starts": np.array([a.start for a in acts], np.float64),
             "ends": np.array([a.end for a in acts], np.float64),
             "is_dodge": np.array([a.kind == "dodge" for a in acts], bool),
             "clip_ids": np.array([order[a.clip] for a in acts], np.int32),
             "indices": np.array([a.index for a in acts], np.int32),
             "joint_offsets": np.cumsum([0] + [len(a.joints) for a in acts]).astype(np.int32)}
        for v in d.values():
            v.setflags(write=False)
        return d

    starts = property(lambda self: self._soa["starts"],
                      doc="``(N,)`` float64 seconds from the clip's first frame.")
    ends = property(lambda self: self._soa["ends"],
                    doc="``(N,)`` float64 seconds from the clip's first frame.")
    is_dodge = property(lambda self: self._soa["is_dodge"],
                        doc="``(N,)`` bool: True for dodges, False for attacks.")
    clip_ids = property(lambda self: self._soa["clip_ids"],
                        doc="``(N,)`` int32 index of each action's clip in ``clip_names``.")
    indices = property(lambda self: self._soa["indices"],
                       doc="``(N,)`` int32 position of each action in its clip's list.")
    joint_offsets = property(lambda self: self._soa["joint_offsets"],
                             doc="``(N + 1,)`` int32 CSR offsets into :attr:`joint_names`.")

    @property
    def subtypes(self) -> tuple:
        """``(N,)`` tuple of str: each action's subtype (``duck``, ``punch``...)."""
        return tuple(a.subtype for a in self.actions)

    @property
    def joint_names(self) -> tuple:
        """CSR values: all actions' joint names, concatenated."""
        return tuple(j for a in self.actions for j in a.joints)

    def joint_indices(self, skeleton) -> tuple:
        """CSR ``(offsets (N+1,) int32, values (nnz,) int32)`` of joint indices
        in ``skeleton``; a name the skeleton lacks raises AnnotationError."""
        missing = [(a, j) for a in self.actions for j in a.joints if not skeleton.has(j)]
        if missing:
            _raise([f"{a.label}: unknown joint {j!r}" for a, j in missing], self.source)
        vals = np.array([skeleton.index(j) for j in self.joint_names], np.int32)
        vals.setflags(write=False)
        return self.joint_offsets, vals

    # -- transformations
    def check(self, clips, slack_frames: float = 0.5) -> Annotations:
        """Raise AnnotationError when an action of a clip in ``clips`` ends more
        than ``slack_frames`` frames past the clip's last frame or names a
        joint it lacks; returns ``self``."""
        _raise(_check_against_clips(self.actions, _clip_map(clips), slack_frames), self.source)
        return self

    def mirrored(self, mirror_name=None) -> Annotations:
        """The annotations of the mirrored clips (``mirror(clip)``).

        Clip names get ``-mirror`` (or lose it), joint names are swapped by
        ``mirror_name`` (default :func:`dodge.motion.ops.mirror_name`), the
        words LEFT/RIGHT in notes and the ``side`` are swapped; subtypes,
        grades and times are kept.  Mirroring twice gives the original.
        """
        acts = tuple(a.mirrored(mirror_name) for a in self.actions)
        return Annotations(acts, tuple(mirror_clip_name(n) for n in self.clip_names),
                           self.source, self.about)

    @classmethod
    def merge(cls, parts: Iterable[Annotations]) -> Annotations:
        """One container from several (e.g. one file per folder); a clip
        annotated in two of them raises AnnotationError naming both sources."""
        parts = list(parts)
        seen, problems = {}, []
        for p in parts:
            for n in p.clip_names:
                if n in seen:
                    problems.append(f"clip {n!r} is annotated in both {seen[n]} and "
                                    f"{p.source or '<annotations>'}")
                seen.setdefault(n, p.source or "<annotations>")
        _raise(problems, "merge")
        sources = list(dict.fromkeys(p.source for p in parts if p.source))
        abouts = list(dict.fromkeys(p.about for p in parts if p.about))
        return cls(tuple(a for p in parts for a in p.actions),
                   tuple(n for p in parts for n in p.clip_names),
                   " + ".join(sources) or None, "\n".join(abouts) or None)

    def to_dict(self) -> dict:
        """The ``dodge-annotations/1`` document (loads back to equal actions)."""
        clips = {}
        for n in self.clip_names:
            clips[n] = {"dodges": [a.to_dict() for a in self.select("dodge", n)],
                        "attacks": [a.to_dict() for a in self.select("attack", n)]}
        doc = {"format": FORMAT}
        if self.about is not None:
            doc["about"] = self.about
        doc["clips"] = clips
        return doc

    def to_json(self, path, indent: int | None = 1) -> None:
        """Write :meth:`to_dict` to ``path`` atomically (temp file + rename)."""
        with atomic_open(path) as f:
            json.dump(self.to_dict(), f, indent=indent, allow_nan=False)
            f.write("\n")



# ----------------------------------------------------------------------------- loading


def _no_duplicates(pairs):
    d = {}
    for k, v in pairs:
        if k in d:
            raise ValueError(f"duplicate key {k!r} in a JSON object")
        d[k] = v
    return d


def _read(source, name):
    """``(source name, parsed document)`` of a path or a dict."""
    if isinstance(source, Mapping):
        return name or "<dict>", source
    if not isinstance(source, (str, os.PathLike)):
        raise TypeError("load_annotations: expected a path, a dict or Annotations, got "
                        f"{type(source).__name__}")
    src = name or str(source)
    try:
        text = Path(source).read_bytes().decode("utf-8-sig")   # a UTF-8 BOM is allowed
    except OSError as e:
        raise AnnotationError(f"{src}: cannot read: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise AnnotationError(f"{src}: not UTF-8 text (bad byte at offset {e.start})") from None
    try:
        return src, json.loads(text, object_pairs_hook=_no_duplicates)
    except json.JSONDecodeError as e:
        raise AnnotationError(f"{src}: invalid JSON at line {e.lineno} column {e.colno}: "
                              f"{e.msg}") from None
    except ValueError as e:
        raise AnnotationError(f"{src}: invalid JSON: {e}") from None
    except RecursionError:
        raise AnnotationError(f"{src}: invalid JSON: nested too deeply") from None


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _fits_float(x) -> bool:
    try:
        float(x)
    except OverflowError:   # an integer with hundreds of digits
        return False
    return True


def _parse_entry(e, clip: str, kind: str, index: int, problems: list):
    """An :class:`Action` from one JSON entry, or None (problems appended)."""
    label = f"clip {clip!r} {kind} #{index}"
    n0 = len(problems)
    if not isinstance(e, Mapping):
        problems.append(f"{label}: must be an object, got {type(e).__name__}")
        return None
    unknown = sorted(set(e) - _ENTRY_KEYS)
    if unknown:
        problems.append(f"{label}: unknown field(s) {unknown}; allowed: {sorted(_ENTRY_KEYS)}")
    for k in _REQUIRED:
        if k not in e:
            problems.append(f"{label}: missing field {k!r}")
    for k in ("start", "end"):
        if k in e and not _is_number(e[k]):
            problems.append(f"{label}: {k} must be a number of seconds, got {e[k]!r}")
        elif k in e and not _fits_float(e[k]):
            problems.append(f"{label}: {k} is too large ({len(str(e[k]))} digits)")
    if "kind" in e and not (isinstance(e["kind"], str) and e["kind"].strip()):
        problems.append(f"{label}: kind must be a non-empty string, got {e['kind']!r}")
    joints = e.get("joints", [])
    if not isinstance(joints, list) or not all(isinstance(j, str) and j for j in joints):
        problems.append(f"{label}: joints must be a list of joint names, got {joints!r}")
    elif "joints" in e and not joints:
        problems.append(f"{label}: joints is empty (name the joints that move)")
    elif len(set(joints)) != len(joints):
        problems.append(f"{label}: joints lists a name twice: {joints!r}")
    for k in ("grade", "note"):
        if e.get(k) is not None and not isinstance(e[k], str):
            problems.append(f"{label}: {k} must be a string or null, got {e[k]!r}")
    side = e.get("side")
    if side is not None and side not in _SIDES:
        problems.append(f"{label}: side must be 'left', 'right' or null, got {side!r}")
    if len(problems) > n0:
        return None
    note = e.get("note")
    return Action(clip, kind, e["kind"], e["start"], e["end"], tuple(joints), e.get("grade"),
                  note, index, side if "side" in e else side_from_note(note))


def load_annotations(source, clips=None, *, name: str | None = None) -> Annotations:
    """Load and validate a ``dodge-annotations/1`` document.

    Parameters
    ----------
    source : str, os.PathLike, dict or Annotations
        A JSON file, its parsed dict, or annotations to check against ``clips``.
    clips : dict of str to Clip, or iterable of Clip, optional
        When given, only the entries of these clips are kept (one file may
        cover a folder), and each kept action must end within its clip
        (half a frame of slack) and name only joints of its skeleton.
    name : str, optional
        The source name used in messages (default: the path, or ``<dict>``).

    Returns
    -------
    Annotations

    Raises
    ------
    AnnotationError
        Listing every problem found, one per line, each as
        ``"<file>: clip '<clip>' <dodge|attack> #<index>: <what>"`` (index
        0-based); also for unreadable files, bad JSON (line and column) and a
        missing or unknown ``format``.  See ``docs/annotations.md``.
    """
    cm = _clip_map(clips)
    if isinstance(source, Annotations):
        ann = source if cm is None else source.restrict(cm)
        return ann if cm is None else ann.check(cm)
    src, doc = _read(source, name)
    if not isinstance(doc, Mapping):
        _raise([f"the document must be a JSON object, got {type(doc).__name__}"], src)
    if "format" not in doc:
        _raise([f"missing 'format' (expected {FORMAT!r})"], src)
    if doc["format"] != FORMAT:
        _raise([f"format {doc['format']!r} is not supported (expected {FORMAT!r})"], src)
    problems = []
    about = doc.get("about")
    if about is not None and not isinstance(about, str):
        problems.append(f"'about' must be a string, got {type(about).__name__}")
        about = None
    if not isinstance(doc.get("clips"), Mapping):
        what = "missing" if "clips" not in doc else f"a {type(doc['clips']).__name__}"
        _raise(problems + [f"'clips' must be an object of clip entries, got {what}"], src)
    actions, names = [], []
    for cname, entry in doc["clips"].items():
        if not isinstance(entry, Mapping):
            problems.append(f"clip {cname!r}: must be an object with 'dodges' and 'attacks', "
                            f"got {type(entry).__name__}")
            continue
        unknown = sorted(set(entry) - set(_LISTS))
        if unknown:
            problems.append(f"clip {cname!r}: unknown field(s) {unknown}; "
                            "allowed: ['attacks', 'dodges']")
        names.append(cname)
        n0 = len(actions)
        for key, kind in _LISTS.items():
            items = entry.get(key, [])
            if not isinstance(items, list):
                problems.append(f"clip {cname!r}: {key!r} must be a list, "
                                f"got {type(items).__name__}")
                continue
            for i, e in enumerate(items):
                a = _parse_entry(e, cname, kind, i, problems)
                if a is not None:
                    actions.append(a)
        problems += _check_ranges(actions[n0:])      # per clip: messages in file order
    if cm is not None:
        actions = [a for a in actions if a.clip in cm]
        names = [n for n in names if n in cm]
        problems += _check_against_clips(actions, cm)
    _raise(problems, src)
    return Annotations(tuple(actions), tuple(names), src, about)
