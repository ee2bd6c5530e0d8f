"""BVH files in and out: :func:`load_bvh` and :func:`write_bvh`.

The mocap that feeds the motion graph (DESIGN.md §3, offline ``build``) is
BVH, and synthesised dodges are exported as BVH (§4, "Synthesis").  This is
a reader written for dodge rather than a wrapper: the hierarchy is parsed
by tokens (:mod:`dodge.motion._bvh_parse`), the MOTION block is read by
NumPy in one go, and all Euler channels of all frames are turned into
quaternions in a few vectorised calls to :func:`dodge.motion.quat.E2Q`.

Conventions are those of :mod:`dodge.motion.skeleton`: metres after
``scale``, quaternions ``(w, x, y, z)``, position channels *replace* a
joint's OFFSET.  Malformed input raises only :class:`dodge.errors.BVHError`
(``"file:line: reason"``); the writer is atomic (temporary file in the same
folder, then :func:`os.replace`) and never creates a missing folder.

Tolerated as Blender's importer and pybvh tolerate them: ``End Site`` followed
by a name (the name is ignored), and joint names with spaces (3ds Max Biped
``Bip01 R Thigh``): a name is the words after ``JOINT`` joined by one space,
and the writer writes it verbatim, so such names round-trip (chosen over
quoting or mapping to ``_`` because that is what 3ds Max writes and Blender
and pybvh read back unchanged).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .._atomic import atomic_open
from ..errors import BVHError
from . import quat as Q
from ._bvh_parse import decode, parse
from .skeleton import Clip, Skeleton
from .units import check_units

__all__ = ["MAX_LENGTH", "load_bvh", "parse_bvh_text", "write_bvh"]

_AX = {"X": 0, "Y": 1, "Z": 2}

#: Largest |length| (metres, after ``scale``) of an OFFSET, End Site or position
#: channel: keeps the float32 clip, and forward kinematics over the deepest
#: allowed hierarchy, finite.
MAX_LENGTH = 1.0e9


def _round_fps(frame_time: float) -> float:
    fps = 1.0 / frame_time
    r = round(fps)
    return float(r) if r > 0 and abs(fps - r) <= 1e-3 * fps else fps


def _check_scale(scale) -> float:
    s = float(scale)
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"scale must be a positive finite number, got {scale!r}")
    return s


def _partial_rotation(angles: np.ndarray, order: str) -> np.ndarray:
    """``(F, k)`` radians about the ``k < 3`` axes of ``order`` → ``(F, 4)``."""
    q = np.zeros(angles.shape[:1] + (4,))
    q[:, 0] = 1.0
    for i, a in enumerate(order):
        q = Q.multiply(q, Q.axis_angle(a, angles[:, i]))
    return q


def _row_line(text: str, data_line: int, frame: int) -> int:
    """File line of motion row ``frame`` (blank lines skipped, as the reader does)."""
    lines = text.split("\n")
    n = -1
    for i in range(data_line - 1, len(lines)):
        if lines[i].strip():
            n += 1
            if n == frame:
                return i + 1
    return data_line


def _check_lengths(raw, scale: float, path, text: str) -> None:
    """BVHError (file, line) for a length beyond ±MAX_LENGTH metres after ``scale``."""
    limit = MAX_LENGTH / scale
    why = f"beyond ±{MAX_LENGTH:g} m after scale {scale:g}"
    for j in raw.joints:
        for what, v, ln in (("OFFSET", j.offset, j.offset_line),
                            ("End Site OFFSET", j.end_site, j.end_line)):
            if v is not None and max(abs(x) for x in v) > limit:
                raise BVHError(f"{what} of {j.name!r} ({max(v, key=abs):g}) is {why}", path, ln)
    cols, col = [], 0
    for j in raw.joints:
        cols += [(col + i, j.name, a) for i, (a, k) in enumerate(j.channels) if k == "p"]
        col += len(j.channels)
    if cols:
        big = np.abs(raw.values[:, [c for c, _, _ in cols]]) > limit
        if big.any():
            f, i = (int(x) for x in np.argwhere(big)[0])
            c, name, a = cols[i]
            raise BVHError(f"frame {f}: {a}position of {name!r} ({raw.values[f, c]:g}) is {why}",
                           path, _row_line(text, raw.data_line, f))


def parse_bvh_text(text: str, scale: float = 1.0, name: str = "clip", path=None) -> Clip:
    """Build a :class:`Clip` from BVH text (``path`` only names the file in errors).

    See :func:`load_bvh`.  ``text`` may use CRLF or CR line ends.
    """
    scale = _check_scale(scale)
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    raw = parse(text, path)
    _check_lengths(raw, scale, path, text)
    joints, vals = raw.joints, raw.values
    F, J = vals.shape[0], len(joints)
    offsets = np.array([j.offset for j in joints], np.float64) * scale
    ends = np.array([j.end_site if j.end_site is not None else (np.nan,) * 3 for j in joints],
                    np.float64) * scale
    rot_orders, pos_orders = [], []
    rot_cols, pos_cols = [], []
    col = 0
    for j in joints:
        r = [(a, col + i) for i, (a, k) in enumerate(j.channels) if k == "r"]
        p = [(a, col + i) for i, (a, k) in enumerate(j.channels) if k == "p"]
        col += len(j.channels)
        rot_orders.append("".join(a for a, _ in r))
        pos_orders.append("".join(a for a, _ in p))
        rot_cols.append([c for _, c in r])
        pos_cols.append(p)

    rot = np.zeros((F, J, 4), np.float64)
    rot[..., 0] = 1.0
    by_order: dict = {}
    for ji, o in enumerate(rot_orders):
        if len(o) == 3:
            by_order.setdefault(o, []).append(ji)
        elif o:
            rot[:, ji] = _partial_rotation(np.deg2rad(vals[:, rot_cols[ji]]), o)
    for o, js in by_order.items():
        cols = np.array([rot_cols[ji] for ji in js])  # (Jg, 3)
        rot[:, js] = Q.E2Q(np.deg2rad(vals[:, cols]), o)

    root_pos = np.repeat(offsets[:1], F, axis=0)
    for a, c in pos_cols[0]:
        root_pos[:, _AX[a]] = vals[:, c] * scale
    translations = None
    if any(pos_cols[1:]):
        translations = np.repeat(offsets[None], F, axis=0)
        translations[:, 0] = root_pos
        for ji in range(1, J):
            for a, c in pos_cols[ji]:
                translations[:, ji, _AX[a]] = vals[:, c] * scale
    sk = Skeleton(tuple(j.name for j in joints), np.array([j.parent for j in joints]),
                  offsets, ends, tuple(rot_orders), tuple(pos_orders))
    return Clip(name, _round_fps(raw.frame_time), sk, root_pos, rot.astype(np.float32),
                translations)


def load_bvh(path, scale: float = 1.0, name: str | None = None,
             check_size: bool = True) -> Clip:
    """Read a BVH file into a :class:`~dodge.motion.skeleton.Clip`.

    Parameters
    ----------
    path : str or path-like
    scale : float
        Multiplies OFFSETs, End Sites and position channels: the factor from
        file units to metres (0.01 for centimetres, 0.05644 for CMU units).
    name : str, optional
        Clip name; defaults to the file stem.
    check_size : bool
        Warn (:class:`dodge.motion.units.UnitWarning`, naming ``--scale``)
        when the standing height is outside 0.5-2.5 m after ``scale``.

    Returns
    -------
    Clip
        ``root_pos`` ``(F, 3)`` float32 metres world; ``rotations``
        ``(F, J, 4)`` float32 local unit quaternions; ``translations``
        ``(F, J, 3)`` float32 metres only when a non-root joint has position
        channels; ``fps = 1 / Frame Time``, rounded to the nearest integer
        when within 1e-3 relative.  The skeleton keeps each joint's channel
        orders (``rot_orders``/``pos_orders``; partial ones such as ``"ZX"``
        or ``""`` are allowed) for :func:`write_bvh`.

    Raises
    ------
    dodge.errors.BVHError
        Any malformed content, with the file and 1-based line; also a length
        (OFFSET, End Site, position channel) beyond :data:`MAX_LENGTH` metres
        after ``scale``.
    OSError
        The file cannot be read.
    """
    path = Path(path)
    with open(path, "rb") as fh:
        raw = fh.read()
    text = decode(raw, str(path))
    clip = parse_bvh_text(text, scale, path.stem if name is None else name, str(path))
    if check_size:
        check_units(clip, scale, str(path))
    return clip


# --------------------------------------------------------------------- writing

def _full_order(order: str) -> str:
    """A 3-axis order that contains ``order`` as a subsequence, missing axes in
    positions where the Euler decomposition of a pure ``order`` rotation is
    unique (middle for 2 axes, the end for 1)."""
    missing = [a for a in "XYZ" if a not in order]
    if len(order) == 2:
        return order[0] + missing[0] + order[1]
    return order + "".join(missing)


def _euler_degrees(q: np.ndarray, order: str, joint: str) -> np.ndarray:
    """``(F, 4)`` quaternions → ``(F, len(order))`` degrees; ValueError if lossy."""
    if not order:
        ang = 2 * np.arctan2(np.linalg.norm(q[:, 1:], axis=-1), np.abs(q[:, 0]))
        if ang.size and ang.max() > 1e-4:
            raise ValueError(f"joint {joint!r} has no rotation channels but rotates by up to "
                             f"{np.degrees(ang.max()):.4g} degrees")
        return np.zeros((q.shape[0], 0))
    full = _full_order(order)
    e = np.degrees(Q.Q2E(q, full))
    keep = [full.index(a) for a in order]
    drop = [i for i in range(3) if i not in keep]
    if drop and e.size and np.abs(e[:, drop]).max() > np.degrees(1e-4):
        raise ValueError(f"joint {joint!r} has only {order} rotation channels but its rotation "
                         f"needs other axes (up to {np.abs(e[:, drop]).max():.4g} degrees)")
    return e[:, keep]


def _header(sk: Skeleton, scale: float, precision: int) -> str:
    fmt = f"{{:.{precision}f}}"

    def vec(v):
        return " ".join(fmt.format(float(x) / scale + 0.0) for x in v)

    out = ["HIERARCHY"]
    J = sk.n_joints
    kids = [[] for _ in range(J)]
    for j in range(1, J):
        kids[int(sk.parents[j])].append(j)
    # iterative depth-first walk: ("open", j, depth) / ("close", j, depth)
    todo = [("open", 0, 0)]
    while todo:
        op, j, d = todo.pop()
        ind = "\t" * d
        if op == "close":
            out.append(f"{ind}}}")
            continue
        out.append(f"{ind}{'ROOT' if j == 0 else 'JOINT'} {sk.names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET {vec(sk.offsets[j])}")
        ch = [f"{a}position" for a in sk.pos_orders[j]] + [f"{a}rotation"
                                                           for a in sk.rot_orders[j]]
        out.append(f"{ind}\tCHANNELS {len(ch)}" + "".join(" " + c for c in ch))
        if not np.isnan(sk.end_sites[j, 0]):
            out += [f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET {vec(sk.end_sites[j])}",
                    f"{ind}\t}}"]
        todo.append(("close", j, d))
        todo.extend(("open", c, d + 1) for c in reversed(kids[j]))
    return "\n".join(out) + "\n"


def _depth_first(sk: Skeleton) -> list:
    """Joint indices in the depth-first order of the written file."""
    kids = [[] for _ in range(sk.n_joints)]
    for j in range(1, sk.n_joints):
        kids[int(sk.parents[j])].append(j)
    order, todo = [], [0]
    while todo:
        j = todo.pop()
        order.append(j)
        todo.extend(reversed(kids[j]))
    return order


def _channel_matrix(clip: Clip, scale: float) -> np.ndarray:
    """``(F, C)`` float64 channel values in file units and degrees, file order."""
    sk = clip.skeleton
    F = clip.n_frames
    rot = clip.rotations.astype(np.float64)
    tr = clip.translations
    cols = []
    for j in _depth_first(sk):
        name = sk.names[j]
        if j == 0:
            pos = clip.root_pos.astype(np.float64)
        elif tr is not None:
            pos = tr[:, j].astype(np.float64)
            if not sk.pos_orders[j] and np.abs(pos - sk.offsets[j]).max() > 1e-6:
                raise ValueError(f"joint {name!r} has no position channels but its "
                                 "translations differ from its OFFSET")
        else:
            pos = np.broadcast_to(sk.offsets[j].astype(np.float64), (F, 3))
        if j == 0 and set(sk.pos_orders[0]) != set("XYZ"):
            missing = [a for a in "XYZ" if a not in sk.pos_orders[0]]
            dev = np.abs(pos[:, [_AX[a] for a in missing]] - sk.offsets[0, [_AX[a] for a in
                                                                              missing]])
            if dev.size and dev.max() > 1e-6:
                raise ValueError(f"root {name!r} moves along {''.join(missing)} but has no "
                                 "position channel for it")
        for a in sk.pos_orders[j]:
            cols.append(pos[:, _AX[a]] / scale)
        e = _euler_degrees(rot[:, j], sk.rot_orders[j], name)
        cols.extend(e[:, i] for i in range(e.shape[1]))
    return np.stack(cols, axis=1) if cols else np.zeros((F, 0))


def _writable_name(name: str) -> bool:
    """True when ``name`` reads back unchanged: words split by single spaces.

    3ds Max Biped names such as ``Bip01 R Thigh`` are written as they are
    (``JOINT Bip01 R Thigh``), as 3ds Max writes them and Blender's importer
    and pybvh read them; the reader joins the words of the line with one space.
    """
    return bool(name) and " ".join(name.split()) == name and not any(c in "{}" for c in name)


def write_bvh(clip: Clip, path, scale: float = 1.0, precision: int = 6) -> None:
    """Write ``clip`` as a BVH file, atomically.

    Parameters
    ----------
    clip : Clip
        Lengths in metres; the skeleton's ``rot_orders``/``pos_orders`` give
        each joint's channels (the orders it was read with).
    path : str or path-like
    scale : float
        Lengths are *divided* by ``scale`` on write, so a clip read with
        ``scale=0.01`` and written with ``scale=0.01`` is centimetres again.
    precision : int
        Decimals of every written number.

    Raises
    ------
    ValueError
        A joint's rotation or translation cannot be expressed by its
        channels (e.g. a joint with only a ``Z`` rotation channel that
        rotates about X), or a joint name would not read back (braces, tabs,
        line breaks, leading, trailing or repeated spaces; single spaces as in
        ``Bip01 R Thigh`` are written verbatim and round-trip).
    FileNotFoundError
        The folder of ``path`` does not exist (it is not created).

    A BVH file lists joints depth-first; a skeleton in another topological
    order is written depth-first (children in index order), so it reads back
    with its joints permuted (the names still identify them).

    The data go to a temporary file in the target folder which replaces
    ``path`` only once complete: a failure never leaves a half-written file.
    """
    scale = _check_scale(scale)
    precision = int(precision)
    if not 0 <= precision <= 17:
        raise ValueError(f"precision must be 0..17 decimals, got {precision}")
    sk = clip.skeleton
    for n in sk.names:
        if not _writable_name(n):
            raise ValueError(f"joint name {n!r} cannot be written to BVH: names are written "
                             "verbatim and read back as their words joined by single spaces, "
                             "so a name must be non-empty words (no braces) separated by "
                             "single spaces, without tabs or line breaks")
    path = Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"write_bvh: the folder {str(path.parent)!r} does not exist "
                                f"(create it first; {str(path)!r} was not written)")
    vals = _channel_matrix(clip, scale)
    vals = np.where(vals == 0, 0.0, vals)  # no "-0.000000" for exact zeros
    header = _header(sk, scale, precision)
    row = " ".join([f"%.{precision}f"] * vals.shape[1])
    motion = f"MOTION\nFrames: {clip.n_frames}\nFrame Time: {1.0 / clip.fps:.10g}\n"
    with atomic_open(path, newline="\n") as fh:
        fh.write(header)
        fh.write(motion)
        fh.write("\n".join(row % tuple(r) for r in vals.tolist()))
        fh.write("\n")
