"""Proposed annotations: dodge and attack ranges found in the motion itself.

A motion graph can only dodge with annotated dodge ranges (DESIGN.md §4
"Annotations", paper §3.2 and §4.4), and a new user's clips come without
them.  :func:`propose` reads the motion and proposes ranges in the
``dodge-annotations/1`` format (:mod:`dodge.annotations`) for the user to
check and correct; ``dodge annotate FILES -o proposed.json`` writes them.

How (all in a *body frame* per frame: origin at the root's ground
projection, heading of the root smoothed over 0.5 s, +Z forward, +X the
performer's left, Y up and absolute):

* **Guard.**  The rolling median over :attr:`ProposeConfig.guard_s` (3 s)
  of the head's and each hand's body-frame position: where the performer
  holds them when not acting.
* **Dodges.**  The head's displacement from its guard (the torso's too: the
  displacement is the larger of the head's and the chest's, each smoothed
  over 0.1 s).  A peak above :attr:`~ProposeConfig.dodge_min_m` is a dodge
  whose ``end`` is the peak (the body furthest away) and whose ``start`` is
  the last moment before it when the displacement was below
  :attr:`~ProposeConfig.dodge_onset` of the peak (the body begins to move
  away).  Its kind is ``duck`` when the head went mostly down,
  ``slip-lean`` when mostly sideways, ``lean-pull`` when mostly back; the
  note says the side and size as the CMU boxing file does
  (``"slip/lean LEFT 16cm"``) so mirroring swaps it.
* **Attacks.**  Per hand, the distance from the chest.  A peak of it that
  lies :attr:`~ProposeConfig.reach_min_m` beyond the hand's guard, reached
  at a hand speed above :attr:`~ProposeConfig.strike_speed` (m/s, body
  frame) is a punch: ``end`` at full extension, ``start`` where the
  hand's speed last rose through the threshold before it.

The thresholds are data (:class:`ProposeConfig`).  Agreement with the hand
annotations of the CMU boxing clips is measured by :func:`agreement` (see
``docs/annotations.md`` for the figures).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .annotations import FORMAT, Action, Annotations
from .geometry.body import body_part
from .motion import quat as Q
from .motion.ops import mirror_name
from .motion.skeleton import Clip

__all__ = ["ProposeConfig", "agreement", "propose", "propose_clip"]


@dataclass(frozen=True)
class ProposeConfig:
    """Thresholds of :func:`propose` (metres, seconds, m/s)."""

    guard_s: float = 3.0          # rolling-median window of the guard pose
    smooth_s: float = 0.1         # smoothing of displacements and speeds
    dodge_min_m: float = 0.10     # head/chest displacement at a dodge's peak
    dodge_onset: float = 0.3      # start: displacement below this share of the peak
    dodge_gap_s: float = 1.0      # peaks closer than this are one dodge
    dodge_max_s: float = 1.5      # longest proposed dodge range
    reach_min_m: float = 0.15     # hand extension beyond its guard at a punch's peak
    strike_speed: float = 2.0     # hand speed (m/s) a punch must reach
    attack_gap_s: float = 0.25    # peaks of one hand closer than this are one punch
    attack_max_s: float = 0.5     # longest proposed attack range


def _rolling(x: np.ndarray, w: int, fn) -> np.ndarray:
    """``fn`` over a centred window of ``w`` frames along axis 0 (edges padded)."""
    w = max(1, int(w)) | 1
    pad = np.pad(x, [(w // 2, w // 2)] + [(0, 0)] * (x.ndim - 1), mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, w, axis=0)
    return fn(win, axis=-1)


def _body_frame(clip: Clip, smooth: int) -> tuple:
    """``(origin (F, 3), yaw (F,))``: root ground point (y = 0) and smoothed heading."""
    yaw = np.unwrap(Q.yaw_of(clip.rotations[:, 0].astype(np.float64)))
    yaw = _rolling(yaw, smooth, np.mean)
    origin = clip.root_pos.astype(np.float64).copy()
    origin[:, 1] = 0.0
    return origin, yaw


def _to_body(p: np.ndarray, origin: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """World points ``(F, 3)`` into the body frame (rotate by -yaw about +Y)."""
    d = p - origin
    c, s = np.cos(yaw), np.sin(yaw)
    # yaw rotates +Z towards +X: x' = c x - s z, z' = s x + c z is the inverse
    return np.stack([c * d[:, 0] - s * d[:, 2], d[:, 1], s * d[:, 0] + c * d[:, 2]], axis=-1)


def _peaks(v: np.ndarray, minimum: float, gap: int) -> list:
    """Frames of local maxima of ``v`` above ``minimum``, the highest within ``gap``."""
    cand = np.nonzero((v[1:-1] >= v[:-2]) & (v[1:-1] > v[2:]) & (v[1:-1] >= minimum))[0] + 1
    out = []
    for f in sorted(cand, key=lambda f: -v[f]):
        if all(abs(f - g) >= gap for g in out):
            out.append(int(f))
    return sorted(out)


def _joints(clip: Clip) -> dict:
    """Head chain and per-side (hand, forearm) joint indices, by name and body part."""
    sk = clip.skeleton
    parts = [body_part(n) for n in sk.names]
    head = next((j for j, p in enumerate(parts) if p == "head"), None)
    if head is None:
        raise ValueError(f"{clip.name}: no head joint (a joint named '*head*') to follow")
    chain = [head]
    while len(chain) < 4 and sk.parents[chain[-1]] > 0:
        chain.append(int(sk.parents[chain[-1]]))
    hands = {}
    for j, p in enumerate(parts):
        par = int(sk.parents[j])
        if p == "hand" and par >= 0 and parts[par] == "forearm":
            side = _side(sk.names[j])
            if side and side not in hands:
                hands[side] = (j, par)
    return dict(head=head, chest=chain[min(2, len(chain) - 1)], chain=chain, hands=hands)


def _side(name: str):
    """``"left"``/``"right"`` for a sided joint name (``LeftHand``, ``lhand``, ``R_Hand``)."""
    n = name.lower()
    if "left" in n:
        return "left"
    if "right" in n:
        return "right"
    if mirror_name(name) != name:
        return "left" if n[0] == "l" or n.endswith("l") else "right"
    return None


def _dodges(clip, pos, origin, yaw, J, cfg, fps):
    sm = max(1, round(cfg.smooth_s * fps))
    guard_w = round(cfg.guard_s * fps)
    disp = {}
    for key in ("head", "chest"):
        b = _to_body(pos[:, J[key]], origin, yaw)
        b = _rolling(b, sm, np.mean)
        disp[key] = b - _rolling(b, guard_w, np.median)
    mag = np.maximum(np.linalg.norm(disp["head"], axis=-1), np.linalg.norm(disp["chest"], axis=-1))
    out = []
    names = [clip.skeleton.names[j] for j in J["chain"]]
    prev_end = -1
    for f in _peaks(mag, cfg.dodge_min_m, round(cfg.dodge_gap_s * fps)):
        lo = max(prev_end + 1, f - round(cfg.dodge_max_s * fps))
        if f - lo < 2:
            continue
        below = np.nonzero(mag[lo:f] < cfg.dodge_onset * mag[f])[0]
        s = lo + (int(below[-1]) if below.size else 0)
        if f - s < 2:
            continue
        d = disp["head"][f]
        side = "LEFT" if d[0] > 0 else "RIGHT"
        if -d[1] > 0.5 * np.linalg.norm(d):
            kind, note = "duck", f"duck {-d[1] * 100:.0f}cm"
        elif abs(d[0]) >= abs(d[2]) or d[2] > 0:
            kind, note = "slip-lean", f"slip/lean {side} {abs(d[0]) * 100:.0f}cm"
        else:
            kind, note = "lean-pull", f"lean/pull BACK {-d[2] * 100:.0f}cm"
        out.append(Action(clip.name, "dodge", kind, s / fps, f / fps, tuple(names),
                          grade="proposed", note=note, index=len(out)))
        prev_end = f
    return out


def _attacks(clip, pos, origin, yaw, J, cfg, fps):
    sm = max(1, round(cfg.smooth_s * fps))
    guard_w = round(cfg.guard_s * fps)
    chest = _to_body(pos[:, J["chest"]], origin, yaw)
    out = []
    for hand, fore in (J["hands"][k] for k in sorted(J["hands"])):
        h = _to_body(pos[:, hand], origin, yaw)
        speed = np.linalg.norm(np.gradient(_rolling(h, sm, np.mean), axis=0), axis=-1) * fps
        reach = np.linalg.norm(h - chest, axis=-1)
        beyond = reach - _rolling(reach, guard_w, np.median)
        for f in _peaks(beyond, cfg.reach_min_m, round(cfg.attack_gap_s * fps)):
            lo = max(0, f - round(cfg.attack_max_s * fps))
            if speed[lo:f + 1].max() < cfg.strike_speed:
                continue
            fast = np.nonzero(speed[lo:f + 1] >= cfg.strike_speed)[0]
            s = lo + int(fast[0])
            if f - s < 1:
                s = f - 1
            names = (clip.skeleton.names[hand], clip.skeleton.names[fore])
            out.append(Action(clip.name, "attack", "punch", s / fps, f / fps, names,
                              grade="proposed"))
    out.sort(key=lambda a: a.start)
    return [replace(a, index=i) for i, a in enumerate(out)]


def propose_clip(clip: Clip, config: ProposeConfig | None = None) -> list:
    """Proposed dodge and attack :class:`~dodge.annotations.Action` s of one clip."""
    cfg = config or ProposeConfig()
    fps = clip.fps
    pos = clip.positions().astype(np.float64)
    origin, yaw = _body_frame(clip, round(0.5 * fps))
    J = _joints(clip)
    return _dodges(clip, pos, origin, yaw, J, cfg, fps) + _attacks(clip, pos, origin, yaw, J,
                                                                   cfg, fps)


def propose(clips, config: ProposeConfig | None = None) -> Annotations:
    """Proposed annotations of ``clips`` (Clips or a MotionSet), to be checked by eye.

    Every entry has ``grade: "proposed"``; the ``about`` text says how they were found.
    """
    clips = list(getattr(clips, "clips", clips))
    acts = [a for c in clips for a in propose_clip(c, config)]
    cfg = config or ProposeConfig()
    about = (f"Proposed by `dodge annotate` ({FORMAT}): dodges where the head or chest moves "
             f"more than {cfg.dodge_min_m * 100:.0f} cm from its guard (3 s rolling median in "
             f"the body frame), attacks where a hand reaches {cfg.reach_min_m * 100:.0f} cm "
             f"beyond its guard at over {cfg.strike_speed:g} m/s. Check every range by eye, "
             "fix start/end, delete false ones, and remove grade 'proposed' once checked.")
    return Annotations(tuple(acts), tuple(c.name for c in clips), None, about)


def _overlaps(a: Action, b: Action) -> bool:
    return a.clip == b.clip and a.start <= b.end and b.start <= a.end


def agreement(proposed: Annotations, reference: Annotations) -> dict:
    """How ``proposed`` matches ``reference`` (hand annotations), per kind.

    For ``dodge`` and ``attack``: ``recall`` = share of reference ranges
    overlapped by a proposal, ``precision`` = share of proposals overlapping
    a reference range, counts, and ``end_error_s``: the median |end - end|
    of each overlapped reference range to its nearest overlapping proposal.
    Only clips in both are compared.
    """
    clips = set(proposed.clip_names) & set(reference.clip_names)
    out = {}
    for kind in ("dodge", "attack"):
        P = [a for a in proposed.select(kind) if a.clip in clips]
        R = [a for a in reference.select(kind) if a.clip in clips]
        hit_r = [r for r in R if any(_overlaps(p, r) for p in P)]
        hit_p = [p for p in P if any(_overlaps(p, r) for r in R)]
        err = [min(abs(p.end - r.end) for p in P if _overlaps(p, r)) for r in hit_r]
        out[kind] = dict(reference=len(R), proposed=len(P),
                         recall=len(hit_r) / len(R) if R else float("nan"),
                         precision=len(hit_p) / len(P) if P else float("nan"),
                         end_error_s=float(np.median(err)) if err else float("nan"))
    return out
