"""Text-level BVH parsing: the HIERARCHY by tokens, the MOTION block in bulk.

Private helper of :mod:`dodge.motion.bvh` (DESIGN.md §3, "clips"): it turns
the text of a BVH file into plain Python/NumPy pieces (joint table, channel
table, ``(F, C)`` float64 channel values) and knows nothing about
quaternions or the :class:`~dodge.motion.skeleton.Skeleton` class.  It
exists as its own module so that the error handling, which is most of the
code, stays readable.

Every problem is raised as :class:`dodge.errors.BVHError` with the 1-based
line of the file where it was found.  The hierarchy parser is iterative
(an explicit stack, nesting limited to :data:`MAX_DEPTH`), and nothing is
allocated from the ``Frames:`` count before the rows have been counted, so
a hostile file can neither recurse nor make it allocate.
"""
from __future__ import annotations

import re
import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import BVHError

MAX_DEPTH = 256
_CHANNELS = {f"{a}{k}": (a.upper(), k[0]) for a in "xyz" for k in ("position", "rotation")}
_MOTION_RE = re.compile(r"^[ \t]*MOTION[ \t]*$", re.MULTILINE | re.IGNORECASE)
_FRAMES_RE = re.compile(r"frames\s*:\s*(.*)", re.IGNORECASE)
_FTIME_RE = re.compile(r"frame\s+time\s*:\s*(.*)", re.IGNORECASE)
_NUM_RE = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_NONFINITE_RE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
_UINT_RE = re.compile(r"\d+", re.ASCII)


def to_float(word: str) -> float:
    """A decimal number as BVH writes it (no hex, underscores or non-ASCII digits).

    Raises ``ValueError`` with ``"not a number"`` or ``"not finite"``.
    """
    if _NUM_RE.fullmatch(word):
        v = float(word)
        if np.isfinite(v):
            return v
        raise ValueError("not finite")
    if _NONFINITE_RE.fullmatch(word):
        raise ValueError("not finite")
    raise ValueError("not a number")


@dataclass
class RawJoint:
    """One ``ROOT``/``JOINT`` block as written in the file (file units)."""

    name: str
    parent: int
    line: int
    offset: tuple | None = None
    channels: list | None = None  # [(axis 'X'|'Y'|'Z', kind 'p'|'r'), ...] in file order
    end_site: tuple | None = None
    has_children: bool = False
    offset_line: int = 0    # line of the OFFSET statement
    end_line: int = 0       # line of the End Site's OFFSET


@dataclass
class RawBVH:
    """The parsed file: joints in file (topological) order and the motion.

    ``values`` is ``(F, C)`` float64 in file units and degrees, ``C`` the
    total channel count in joint order.
    """

    joints: list
    frame_time: float
    values: np.ndarray
    motion_line: int = 0
    data_line: int = 0      # first line after 'Frame Time:' (rows may be preceded by blanks)


class _Tokens:
    """Header tokens with their line numbers; braces are split off words."""

    def __init__(self, text: str, path, eof_line: int):
        toks, lines = [], []
        for ln, line in enumerate(text.split("\n"), 1):
            for t in line.replace("{", " { ").replace("}", " } ").split():
                toks.append(t)
                lines.append(ln)
        self.toks, self.lines, self.i = toks, lines, 0
        self.path, self.eof_line = path, eof_line

    def err(self, reason: str, line: int) -> BVHError:
        return BVHError(reason, self.path, line)

    def peek(self):
        return self.toks[self.i] if self.i < len(self.toks) else None

    def line(self) -> int:
        return self.lines[self.i] if self.i < len(self.toks) else self.eof_line

    def next(self, what: str):
        if self.i >= len(self.toks):
            raise self.err(f"the hierarchy ends early: expected {what}", self.eof_line)
        t, ln = self.toks[self.i], self.lines[self.i]
        self.i += 1
        return t, ln

    def rest_of_line(self, ln: int) -> list:
        """Tokens after the current one that lie on line ``ln`` (stops at braces)."""
        out, toks, lines = [], self.toks, self.lines
        while self.i < len(toks) and lines[self.i] == ln and toks[self.i] not in ("{", "}"):
            out.append(toks[self.i])
            self.i += 1
        return out


def _number_list(tk: _Tokens, words: list, what: str, ln: int) -> tuple:
    if len(words) != 3:
        raise tk.err(f"{what} needs 3 numbers, got {len(words)}", ln)
    vals = []
    for w in words:
        try:
            vals.append(to_float(w))
        except ValueError as e:
            raise tk.err(f"{what}: {w[:30]!r} is {e}", ln) from None
    return tuple(vals)


def _expect_open(tk: _Tokens, what: str) -> None:
    t, ln = tk.next(f"'{{' after {what}")
    if t != "{":
        raise tk.err(f"expected '{{' after {what}, found {t!r}", ln)


def _parse_channels(tk: _Tokens, j: RawJoint, ln: int) -> list:
    words = tk.rest_of_line(ln)
    if not words:
        raise tk.err(f"CHANNELS of {j.name!r} has no count", ln)
    if not _UINT_RE.fullmatch(words[0]):
        raise tk.err(f"CHANNELS of {j.name!r}: count {words[0]!r} is not a non-negative integer",
                     ln)
    n, names = int(words[0]), words[1:]
    if n != len(names):
        raise tk.err(f"channel count mismatch in {j.name!r}: CHANNELS says {n} but lists "
                     f"{len(names)}", ln)
    chans = []
    for c in names:
        ch = _CHANNELS.get(c.lower())
        if ch is None:
            raise tk.err(f"unknown channel {c!r} in {j.name!r} (expected X/Y/Z position or "
                         "rotation)", ln)
        if ch in chans:
            raise tk.err(f"channel {c!r} appears twice in {j.name!r}", ln)
        chans.append(ch)
    return chans


def _check_ready(tk: _Tokens, j: RawJoint, ln: int, why: str) -> None:
    if j.offset is None:
        raise tk.err(f"joint {j.name!r} has no OFFSET {why}", ln)
    if j.channels is None:
        raise tk.err(f"joint {j.name!r} has no CHANNELS {why}", ln)


def _parse_end_site(tk: _Tokens, j: RawJoint, ln: int) -> None:
    t, ln2 = tk.next("'Site' after 'End'")
    if t.lower() != "site":
        raise tk.err(f"expected 'End Site', found 'End {t}'", ln2)
    # some writers name the End Site ("End Site LeftToe_end"); Blender's importer
    # and pybvh ignore the name, and so does dodge (End Sites have no names here)
    tk.rest_of_line(ln2)
    if j.end_site is not None:
        raise tk.err(f"joint {j.name!r} has more than one End Site", ln)
    _expect_open(tk, "End Site")
    offset = None
    while True:
        t, ln3 = tk.next(f"'}}' closing the End Site of {j.name!r} (opened at line {ln})")
        if t == "}":
            break
        if t.upper() != "OFFSET" or offset is not None:
            raise tk.err(f"unexpected {t!r} in the End Site of {j.name!r} (only one OFFSET "
                         "allowed)", ln3)
        offset = _number_list(tk, tk.rest_of_line(ln3), f"End Site OFFSET of {j.name!r}", ln3)
        j.end_line = ln3
    if offset is None:
        raise tk.err(f"End Site of {j.name!r} has no OFFSET", ln3)
    j.end_site = offset


def parse_hierarchy(text: str, path, eof_line: int, motion_line: int | None) -> list:
    """Joints of the HIERARCHY section, in file order (see :class:`RawJoint`)."""
    tk = _Tokens(text, path, eof_line if motion_line is None else motion_line)
    t, ln = tk.next("HIERARCHY")
    if t.upper() != "HIERARCHY":
        raise tk.err(f"missing HIERARCHY: the file starts with {t!r}", ln)
    if tk.peek() is None or tk.peek().upper() != "ROOT":
        what = "end of file" if tk.peek() is None else repr(tk.peek())
        raise tk.err(f"missing ROOT after HIERARCHY (found {what})", tk.line())
    joints, names, stack = [], {}, []

    def open_joint(kw_line: int, parent: int) -> None:
        words = tk.rest_of_line(kw_line)
        if not words:
            raise tk.err("joint without a name", kw_line)
        name = " ".join(words)
        if name in names:
            raise tk.err(f"duplicate joint name {name!r} (first at line "
                         f"{joints[names[name]].line})", kw_line)
        if len(stack) >= MAX_DEPTH:
            raise tk.err(f"joints nested deeper than {MAX_DEPTH} levels", kw_line)
        _expect_open(tk, f"joint {name!r}")
        names[name] = len(joints)
        joints.append(RawJoint(name, parent, kw_line))
        stack.append(len(joints) - 1)

    _, ln = tk.next("ROOT")
    open_joint(ln, -1)
    while stack:
        j = joints[stack[-1]]
        if tk.peek() is None:
            where = "before MOTION" if motion_line is not None else "at end of file"
            raise tk.err(f"unbalanced braces: joint {j.name!r} (opened at line {j.line}) is "
                         f"not closed {where}", tk.eof_line)
        t, ln = tk.next("a joint statement")
        kw = t.upper()
        if t == "}":
            _check_ready(tk, j, ln, "(block closed)")
            stack.pop()
        elif kw == "OFFSET":
            if j.offset is not None:
                raise tk.err(f"joint {j.name!r} has a second OFFSET", ln)
            if j.has_children:
                raise tk.err(f"OFFSET of {j.name!r} comes after its children", ln)
            j.offset = _number_list(tk, tk.rest_of_line(ln), f"OFFSET of {j.name!r}", ln)
            j.offset_line = ln
        elif kw == "CHANNELS":
            if j.channels is not None:
                raise tk.err(f"joint {j.name!r} has a second CHANNELS line", ln)
            if j.has_children:
                raise tk.err(f"CHANNELS of {j.name!r} comes after its children", ln)
            j.channels = _parse_channels(tk, j, ln)
        elif kw == "JOINT":
            _check_ready(tk, j, ln, "before its children")
            j.has_children = True
            open_joint(ln, stack[-1])
        elif kw == "END":
            _check_ready(tk, j, ln, "before its End Site")
            j.has_children = True
            _parse_end_site(tk, j, ln)
        elif kw == "ROOT":
            raise tk.err("a second ROOT inside a joint (only one skeleton per file)", ln)
        else:
            raise tk.err(f"unexpected {t!r} in joint {j.name!r}", ln)
    if tk.peek() is not None:
        t, ln = tk.next("")
        if t == "}":
            raise tk.err("unbalanced braces: '}' without a matching '{'", ln)
        if t.upper() == "ROOT":
            raise tk.err("a second ROOT is not supported (one skeleton per file)", ln)
        raise tk.err(f"unexpected {t!r} after the ROOT block", ln)
    return joints


def _line_count(text: str) -> int:
    return max(1, text.count("\n") + (0 if text.endswith("\n") else 1))


def decode(raw: bytes, path) -> str:
    """UTF-8 text (BOM allowed) with ``\\n`` line ends; BVHError on bad bytes."""
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise BVHError(f"not UTF-8 text (byte 0x{raw[e.start]:02x} at offset {e.start})",
                       path, line) from None
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text


def parse(text: str, path) -> RawBVH:
    """Parse a whole BVH text (already decoded, ``\\n`` line ends)."""
    if not text.strip():
        raise BVHError("empty file", path, 1)
    eof = _line_count(text)
    m = _MOTION_RE.search(text)
    motion_line = None if m is None else text.count("\n", 0, m.start()) + 1
    joints = parse_hierarchy(text if m is None else text[: m.start()], path, eof, motion_line)
    if m is None:
        raise BVHError("missing MOTION section after the hierarchy", path, eof)
    n_chan = sum(len(j.channels) for j in joints)
    if n_chan == 0:
        raise BVHError("the skeleton has no channels, so MOTION cannot hold data", path,
                       motion_line)
    lines = text[m.end():].split("\n")
    # lines[0] is the rest of the MOTION line (empty); lines[k] is file line motion_line + k
    k = 1
    head = []
    for want, rx in (("Frames: <count>", _FRAMES_RE), ("Frame Time: <seconds>", _FTIME_RE)):
        while k < len(lines) and not lines[k].strip():
            k += 1
        ln = motion_line + k
        if k >= len(lines):
            raise BVHError(f"missing '{want}' line after MOTION (end of file)", path, eof)
        mm = rx.fullmatch(lines[k].strip())
        if mm is None:
            raise BVHError(f"expected '{want}', found {lines[k].strip()[:40]!r}", path, ln)
        head.append((mm.group(1).strip(), ln))
        k += 1
    (fr, fr_line), (ft, ft_line) = head
    if not _UINT_RE.fullmatch(fr):
        raise BVHError(f"Frames: {fr!r} is not a non-negative integer", path, fr_line)
    n_frames = int(fr)
    if n_frames == 0:
        raise BVHError("Frames: 0, an empty MOTION section", path, fr_line)
    try:
        frame_time = to_float(ft)
    except ValueError as e:
        raise BVHError(f"Frame Time {ft[:30]!r} is {e}", path, ft_line) from None
    if not frame_time > 0:
        raise BVHError(f"Frame Time must be a positive number of seconds, got {ft!r}", path,
                       ft_line)
    values = _read_rows(lines[k:], motion_line + k, n_frames, n_chan, path, eof)
    return RawBVH(joints, frame_time, values, motion_line, motion_line + k)


def _read_rows(lines: list, first_line: int, n_frames: int, n_chan: int, path,
               eof: int) -> np.ndarray:
    """``(n_frames, n_chan)`` float64 from the data lines; exact errors on failure."""
    vals = None
    if any(ln.strip() for ln in lines):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                vals = np.loadtxt(lines, dtype=np.float64, comments=None, ndmin=2,
                                  max_rows=min(n_frames, len(lines)) + 1)
        except ValueError:
            vals = None
    if vals is not None and vals.shape == (n_frames, n_chan) and np.isfinite(vals).all():
        return vals
    # Slow path: find the first problem, row by row, with its line number.
    rows = []
    for k, line in enumerate(lines):
        words = line.split()
        if not words:
            continue
        ln = first_line + k
        frame = len(rows)
        if frame == n_frames:
            raise BVHError(f"more motion rows than Frames: {n_frames}", path, ln)
        if len(words) != n_chan:
            raise BVHError(f"frame {frame} has {len(words)} values, expected {n_chan}", path, ln)
        try:
            rows.append([to_float(w) for w in words])
        except ValueError as e:
            bad = next(w for w in words if not _is_number(w))
            raise BVHError(f"frame {frame}: value {bad[:30]!r} is {e}", path, ln) from None
    if len(rows) < n_frames:
        raise BVHError(f"truncated MOTION: Frames says {n_frames} but the file has "
                       f"{len(rows)} rows", path, eof)
    # Every row checks out although loadtxt refused the block (it is stricter
    # about some spellings): use the values parsed here.
    return np.array(rows, dtype=np.float64)


def _is_number(w: str) -> bool:
    try:
        to_float(w)
        return True
    except ValueError:
        return False
