"""A self-contained HTML animation of a motion and an attack (no CDN, works offline).

One HTML file with the frames as inline JSON and a canvas viewer
(:mod:`dodge.viz._viewer`): zoom, pan and orbit, playback speed and frame
stepping, bones coloured by side, a ground grid in metres and a scale bar,
a timeline with the dodge window, and a first view that holds the
character and the attack for the whole clip.  :func:`caption_for` says in
words what a :class:`~dodge.DodgeResult` is (which dodge, from which clip,
how retimed, how close the attack passes).
"""
from __future__ import annotations

import html as _html
import json
import re
from pathlib import Path

import numpy as np

from .._atomic import atomic_open
from ._viewer import TEMPLATE

__all__ = ["animation_html", "caption_for", "joint_sides", "notebook_animation",
           "write_animation"]


def joint_sides(names) -> np.ndarray:
    """``(J,) int8`` side of each joint: 0 middle, 1 left, 2 right (from the names).

    A name is left (right) when it starts with ``Left`` (``Right``), any
    case, or has a separate ``L`` (``R``) token (``Bip01 L Thigh``,
    ``L_Arm``, ``LThigh``: an upper-case L before an upper-case letter), or
    starts with ``l`` (``r``) when the skeleton also has the same name
    starting with the other letter (CMU: ``lfemur`` / ``rfemur``; so
    ``lowerback`` and ``root`` stay in the middle).
    """
    names = [str(n) for n in names]
    have = set(names)
    out = np.zeros(len(names), np.int8)
    for j, n in enumerate(names):
        low = n.lower()
        toks = re.split(r"[\s_.:|-]+", n)
        if low.startswith("left") or "L" in toks[1:] or re.match(r"^L(?=[A-Z_ .-])", n):
            out[j] = 1
        elif low.startswith("right") or "R" in toks[1:] or re.match(r"^R(?=[A-Z_ .-])", n):
            out[j] = 2
        elif low[:1] in ("l", "r") and len(n) > 1:
            other = ("r" if low[0] == "l" else "l")
            twin = (other.upper() if n[0].isupper() else other) + n[1:]
            if twin in have:
                out[j] = 1 if low[0] == "l" else 2
    return out


def caption_for(result, graph=None, clearance: float | None = None) -> str:
    """A sentence about a :class:`~dodge.DodgeResult`: dodge type, clip, p, clearance.

    ``graph`` (the MotionGraph searched) names the dodge's annotation (its
    subtype, clip and seconds); ``clearance`` (m), e.g. an exact capsule
    check, replaces the search's sphere distance ``result.min_distance``.
    """
    if not result.found:
        return f"no safe path: {result.reason}"
    what = "a dodge" if result.kind == "dodge" else "an evasion"
    act = None
    if graph is not None and result.dodge_edge >= 0:
        ai = int(graph.arrays["edge_dodge"][result.dodge_edge])
        act = graph.actions[ai] if ai >= 0 else None
    if act is not None:
        what = (f"{'a' if result.kind == 'dodge' else 'an evasion with a'} "
                f"{act.get('subtype') or 'dodge'} from {act['clip']} "
                f"({act['start']:.2f}–{act['end']:.2f} s)")
    elif result.dodge_edge >= 0:
        what += " with a dodge move"
    else:
        what += " on a plain path (no dodge move)"
    p = result.p
    pace = "at its own speed" if abs(p - 1) < 5e-3 else (
        f"played {abs(p - 1):.0%} {'faster' if p > 1 else 'slower'} (p = {p:.2f})")
    gap = result.min_distance if clearance is None else clearance
    s = f"{what[0].upper()}{what[1:]}, {pace}; the attack passes {gap * 100:.1f} cm from the body"
    if np.isfinite(result.t_min):
        s += f" at {result.t_min:.2f} s"
    w0, w1 = result.dodge_window
    if np.isfinite(w0):
        s += f"; the dodge plays {w0:.2f}–{w1:.2f} s"
    if np.isfinite(result.entry_t):
        s += f", entered from the current motion at {result.entry_t:.2f} s"
    return s + "."


def _view_yaw(att: np.ndarray) -> float:
    """A view across the attack's flight (its direction along the screen), a little turned."""
    if len(att) < 2:
        return 0.6
    d = att[-1, :3] - att[0, :3]
    if np.hypot(d[0], d[2]) < 1e-6:
        return 0.6
    return float(np.arctan2(-d[2], d[0]) + 0.35)


def animation_html(clip, attack=None, dodge_window=None, title="dodge", caption=None,
                   width=720, height=480, start_frame=0, result=None, graph=None,
                   view_yaw=None) -> str:
    """The HTML text of an animation of ``clip`` (world frame) with ``attack`` spheres.

    ``attack`` is an :class:`~dodge.Attack` or ``(K, 5)`` array whose times
    are seconds from the clip's first frame; ``dodge_window`` ``(t0, t1)``
    seconds marks the dodge (timeline, red middle bones).  With ``result``
    (the :class:`~dodge.DodgeResult` whose synthesis ``clip`` is), the
    window defaults to ``result.dodge_window`` and the caption to
    :func:`caption_for` ``(result, graph)``.  ``view_yaw`` (rad) defaults to
    a view across the attack's flight.  The first view frames every joint of
    every frame and the attack's spheres within the clip's time span.
    Opened as ``file.html#t=1.25&yaw=0.6`` the page starts paused at 1.25 s,
    seen from yaw 0.6 rad (also ``pitch=``, ``zoom=``, ``speed=``).
    """
    pos = np.asarray(clip.positions(), np.float64)
    att = np.zeros((0, 5)) if attack is None else np.asarray(getattr(attack, "spheres", attack),
                                                             np.float64)
    if att.ndim != 2 or att.shape[1] != 5:
        raise ValueError(f"animation_html: attack must be (K, 5) spheres, got {att.shape}")
    if result is not None:
        if dodge_window is None and np.isfinite(result.dodge_window[0]):
            dodge_window = result.dodge_window
        if caption is None:
            caption = caption_for(result, graph)
    names = clip.skeleton.names
    head = next((j for j, n in enumerate(names) if "head" in n.lower()), len(names) - 1)
    dur = (clip.n_frames - 1) / clip.fps
    live = att[(att[:, 4] >= -0.5 / clip.fps) & (att[:, 4] <= dur + 0.5 / clip.fps)]
    pts = np.concatenate([pos.reshape(-1, 3), live[:, :3]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = float(max(np.linalg.norm(pts - centre, axis=1).max(), 0.5))
    closest = None
    if len(live):
        f = np.clip(np.round(live[:, 4] * clip.fps).astype(int), 0, clip.n_frames - 1)
        d = np.linalg.norm(pos[f] - live[:, None, :3], axis=2).min(axis=1) - live[:, 3]
        closest = float(live[int(np.argmin(d)), 4])
    grid = [int(np.floor(lo[0])) - 1, int(np.ceil(hi[0])) + 1,
            int(np.floor(lo[2])) - 1, int(np.ceil(hi[2])) + 1]
    data = dict(fps=float(clip.fps), parents=np.asarray(clip.skeleton.parents).tolist(),
                head=int(head), sides=joint_sides(names).tolist(),
                frames=np.round(pos, 4).tolist(), attack=np.round(att, 4).tolist(),
                centre=[float(v) for v in centre], radius=radius, grid=grid,
                view_yaw=float(_view_yaw(att) if view_yaw is None else view_yaw),
                start_frame=int(start_frame), closest=closest,
                dodge=None if dodge_window is None else [float(v) for v in dodge_window])
    text = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    return (TEMPLATE.replace("__TITLE__", _html.escape(str(title)))
            .replace("__CAPTION__", _html.escape(str(caption or "")))
            .replace("__WIDTH__", str(int(width))).replace("__HEIGHT__", str(int(height)))
            .replace("__DATA__", text))


def write_animation(path, clip, attack=None, **kw) -> Path:
    """Write :func:`animation_html` to ``path`` atomically; returns the path."""
    return _write_text(path, animation_html(clip, attack, **kw))


class NotebookAnimation:
    """An animation that Jupyter shows inline (an ``<iframe srcdoc>``), offline like the file.

    ``html`` is the full document of :func:`animation_html`; ``save(path)``
    writes it.  No IPython import is needed: Jupyter calls ``_repr_html_``.
    """

    def __init__(self, html: str, width: int, height: int):
        self.html = html
        self.width = int(width)
        self.height = int(height)

    def _repr_html_(self) -> str:
        return (f'<iframe srcdoc="{_html.escape(self.html, quote=True)}" '
                f'width="{self.width + 20}" height="{self.height + 120}" '
                'style="border:1px solid #ccc" sandbox="allow-scripts"></iframe>')

    def save(self, path) -> Path:
        """Write the document to ``path`` atomically; returns the path."""
        return _write_text(path, self.html)

    def __repr__(self) -> str:
        return f"<NotebookAnimation {len(self.html)} bytes of self-contained HTML>"


def notebook_animation(clip, attack=None, width=720, height=480, **kw) -> NotebookAnimation:
    """:func:`animation_html` wrapped for display in a notebook (offline: no CDN, no widget)."""
    return NotebookAnimation(animation_html(clip, attack, width=width, height=height, **kw),
                             width, height)


def _write_text(path, text: str) -> Path:
    path = Path(path)
    with atomic_open(path) as f:
        f.write(text)
    return path
