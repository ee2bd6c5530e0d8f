"""Per-frame control curves of one synthetic clip, from its timeline.

Second step of :mod:`dodge.datasets.synthetic` (after :mod:`._schedule`):
the events become smooth curves sampled at the clip's frame times, the
ground path of the root, where each foot is planted or swinging, how far the
pelvis drops or shifts, how the spine bends and twists and how far each arm
has gone into a punch.  :mod:`._pose` then solves the joints from them.

Frames used here: the *heading frame* is the ground frame of the character
(origin at the root's ground point, +Z the way it faces, +X its left); the
world frame is DESIGN.md §2's (Y up, ground y = 0).  Angles are radians:
``pitch`` about +X (positive bends the spine forward), ``roll`` about +Z
(positive tips it towards -X, the character's right), ``yaw`` about +Y.
"""
from __future__ import annotations

import numpy as np

from ._ik import rot_y
from ._schedule import LOCOMOTION, Event

__all__ = ["build_curves", "ramp", "smoothstep"]


def smoothstep(u: np.ndarray) -> np.ndarray:
    """Cubic ease ``3u^2 - 2u^3`` of ``u`` clipped to [0, 1] (peak slope 1.5)."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def ramp(u: np.ndarray, a: float = 0.2) -> np.ndarray:
    """Ease with cosine-rounded corners and a straight middle (peak slope ``1/(1-a)``).

    Its speed rises over ``[0, a]``, is constant, and falls over
    ``[1-a, 1]``: a punch gets its distance with a lower peak joint speed
    than with :func:`smoothstep`.
    """
    u = np.clip(np.asarray(u, np.float64), 0.0, 1.0)
    k = np.pi / a

    def head(x):
        return x / 2.0 - np.sin(k * x) / (2.0 * k)

    full = 1.0 - a
    out = np.where(u < a, head(u), a / 2.0 + (u - a))
    out = np.where(u > 1.0 - a, full - head(1.0 - u), out)
    return out / full


def _bump(t: np.ndarray, e: Event, ease=smoothstep) -> np.ndarray:
    """0 before ``e.t0``, rising to 1 at the extreme, holding, back to 0."""
    up = ease((t - e.t0) / e.rise)
    if e.back <= 0:
        return up
    down = ease((t - e.t_extreme - e.hold) / e.back)
    return up * (1.0 - down)


def _sway(t: np.ndarray, rng_params: np.ndarray, amp: float) -> np.ndarray:
    """Slow idle sway: a sum of sines with drawn frequencies and phases."""
    out = np.zeros_like(t)
    for f, ph, a in rng_params:
        out += a * np.sin(2 * np.pi * f * t + ph)
    return amp * out


def _stance(cfg):
    """Ankle offsets ``(2, 3)`` metres in the heading frame and foot yaws ``(2,)``."""
    pos = np.array([cfg.lead_foot, cfg.rear_foot], np.float64)
    pos = np.concatenate([pos[:, :1], np.full((2, 1), cfg.ankle_height), pos[:, 1:]], axis=1)
    yaw = np.radians(np.array([cfg.lead_foot_yaw_degrees, cfg.rear_foot_yaw_degrees]))
    return pos, yaw


def _locomotion(t, events, cfg, c):
    """Root ground path (gx, gz, heading) and foot targets (world ankles, yaws)."""
    F = t.size
    stance, stance_yaw = _stance(cfg)
    g = np.zeros(3)  # x, z, heading
    feet = [stance[i].copy() for i in range(2)]
    fyaw = [float(stance_yaw[i]) for i in range(2)]
    c["ground"] = np.zeros((F, 3))
    c["foot_pos"] = np.repeat(np.stack(feet)[:, None], F, axis=1)  # (2, F, 3)
    c["foot_yaw"] = np.repeat(np.array(fyaw)[:, None], F, axis=1)  # (2, F)
    c["planted"] = np.ones((2, F), bool)
    for e in events:
        if e.kind not in LOCOMOTION:
            continue
        p = e.params
        d_local = np.array([p["dx"], 0.0, p["dz"]])
        d_world = rot_y(g[2]) @ d_local
        g_new = np.array([g[0] + d_world[0], g[1] + d_world[2], g[2] + p["dyaw"]])
        sel = t >= e.t0
        w = smoothstep((t[sel] - e.t0) / e.rise)[:, None]
        c["ground"][sel] = g + (g_new - g) * w
        # Landing spots: the stance around the new root pose.
        new_pos = [np.array([g_new[0], 0.0, g_new[1]]) + rot_y(g_new[2]) @ stance[i]
                   for i in range(2)]
        new_yaw = [g_new[2] + stance_yaw[i] for i in range(2)]
        # The foot on the side of travel goes first (lead foot for turns to the left).
        if abs(p["dx"]) + abs(p["dz"]) > 1e-9:
            score = [float(stance[i] @ d_local) for i in range(2)]
            first = int(np.argmax(score))
        else:
            first = 0 if p["dyaw"] > 0 else 1
        half = e.rise / 2.0
        for k, i in enumerate((first, 1 - first)):
            s0 = e.t0 + k * half
            sel = t >= s0
            u = (t[sel] - s0) / half
            w = smoothstep(u)[:, None]
            pos = feet[i] + (new_pos[i] - feet[i]) * w
            pos[:, 1] = cfg.ankle_height + p["lift"] * np.sin(np.pi * np.clip(u, 0.0, 1.0))
            c["foot_pos"][i, sel] = pos
            c["foot_yaw"][i, sel] = fyaw[i] + (new_yaw[i] - fyaw[i]) * w[:, 0]
            c["planted"][i, sel] = u >= 1.0
            feet[i], fyaw[i] = new_pos[i], new_yaw[i]
        g = g_new


def build_curves(events: list, cfg, fps: float, duration: float, sway: np.ndarray) -> dict:
    """All control curves of one clip.

    Parameters
    ----------
    events : list of :class:`._schedule.Event`, in time order
    cfg : SyntheticConfig
    fps : float, frames per second
    duration : float, seconds (the clip has ``round(duration * fps) + 1`` frames)
    sway : (6, 3, 3) float64
        Drawn idle-sway parameters (frequency Hz, phase rad, weight) for six
        channels: bounce, spine pitch, spine roll, spine yaw, head yaw, hips x.

    Returns
    -------
    dict of arrays over ``F`` frames:
        ``t`` (F,) s; ``ground`` (F, 3) = x m, z m, heading rad (world);
        ``hips`` (F, 3) m = x shift, height, z shift (heading frame; height
        absolute); ``pelvis`` (F, 3) rad = yaw, pitch, roll relative to the
        heading; ``spine``, ``neck``, ``head`` (F, 3) rad = yaw, pitch, roll
        (``spine`` is the total over Spine and Spine1); ``clavicle`` (2, F)
        rad protraction of the left and right shoulder; ``punch`` (2, F) in
        [0, 1]; ``punch_dir`` (2, F, 3) unit, heading frame; ``punch_bend``
        (2, F) rad elbow flexion at full extension; ``foot_pos`` (2, F, 3) m
        world ankle targets; ``foot_yaw`` (2, F) rad; ``planted`` (2, F)
        bool.  Index 0 is the left (lead) side, 1 the right (rear).
    """
    F = int(np.rint(duration * fps)) + 1
    t = np.arange(F) / fps
    c = {"t": t}
    _locomotion(t, events, cfg, c)
    hips = np.zeros((F, 3))
    hips[:, 1] = cfg.hips_height + _sway(t, sway[0], cfg.bounce_amplitude)
    hips[:, 0] = _sway(t, sway[5], 0.01)
    pelvis = np.zeros((F, 3))
    pelvis[:, 0] = np.radians(cfg.pelvis_yaw_degrees)
    spine = np.zeros((F, 3))
    spine[:, 0] = np.radians(cfg.chest_yaw_degrees - cfg.pelvis_yaw_degrees)
    spine[:, 1] = np.radians(cfg.guard_lean_degrees) + _sway(t, sway[1], np.radians(1.5))
    spine[:, 2] = _sway(t, sway[2], np.radians(1.5))
    spine[:, 0] += _sway(t, sway[3], np.radians(2.0))
    neck = np.zeros((F, 3))
    head = np.zeros((F, 3))
    head_yaw = _sway(t, sway[4], np.radians(3.0))
    clav = np.zeros((2, F))
    punch = np.zeros((2, F))
    pdir = np.zeros((2, F, 3))
    pdir[..., 2] = 1.0
    pbend = np.zeros((2, F))
    quiet = np.zeros(F)  # 1 during a dodge: damps the bounce
    for e in events:
        p = e.params
        if e.kind == "punch":
            w = _bump(t, e, ramp)
            i = 0 if p["side"] > 0 else 1
            punch[i] = np.maximum(punch[i], w)
            win = (t >= e.t0) & (t <= e.t1)
            d = np.array([-p["side"] * p["aim_x"], p["aim_y"], 1.0])
            pdir[i, win] = d / np.linalg.norm(d)
            pbend[i, win] = p["bend"]
            # A jab turns the lead shoulder forward (negative yaw), a cross the rear one.
            twist = -p["side"] * p["twist"] * w
            spine[:, 0] += twist * (0.75 if p["side"] < 0 else 1.0)
            pelvis[:, 0] += twist * (0.25 if p["side"] < 0 else 0.0)
            spine[:, 1] += p["lean"] * w
            clav[i] += p["clavicle"] * w
            neck[:, 0] -= 0.5 * twist
            head[:, 0] -= 0.4 * twist
            continue
        if e.kind in ("step", "turn"):
            continue
        w = _bump(t, e)
        quiet = np.maximum(quiet, w)
        if e.kind == "duck":
            hips[:, 1] -= p["drop"] * w
            hips[:, 2] -= p["back"] * w
            pelvis[:, 1] += 0.3 * p["flex"] * w
            spine[:, 1] += 0.7 * p["flex"] * w
            neck[:, 1] -= 0.25 * p["flex"] * w
            head[:, 1] -= 0.35 * p["flex"] * w
        elif e.kind == "slip":
            s = p["side"]
            hips[:, 0] += s * p["shift"] * w
            hips[:, 1] -= p["drop"] * w
            pelvis[:, 2] -= s * 0.15 * p["roll"] * w
            spine[:, 2] -= s * 0.85 * p["roll"] * w
            spine[:, 1] += p["pitch"] * w
            neck[:, 2] -= s * 0.15 * p["roll"] * w
            head[:, 2] += s * 0.6 * p["roll"] * w
        elif e.kind == "lean":
            hips[:, 2] -= p["back"] * w
            hips[:, 1] -= p["drop"] * w
            pelvis[:, 1] -= 0.2 * p["ext"] * w
            spine[:, 1] -= 0.8 * p["ext"] * w
            neck[:, 1] -= 0.2 * p["ext"] * w
            head[:, 1] += 0.7 * p["ext"] * w
        elif e.kind == "side-step":
            s = p["side"]
            hips[:, 1] -= p["drop"] * w
            spine[:, 2] -= s * p["roll"] * w
            head[:, 2] += s * 0.5 * p["roll"] * w
    # Dodges damp the bounce to 30 %.
    hips[:, 1] -= 0.7 * quiet * _sway(t, sway[0], cfg.bounce_amplitude)
    head[:, 0] += head_yaw
    # The head faces the opponent: undo the guard's chest yaw in neck and head.
    neck[:, 0] -= 0.5 * np.radians(cfg.chest_yaw_degrees)
    head[:, 0] -= 0.5 * np.radians(cfg.chest_yaw_degrees)
    c.update(hips=hips, pelvis=pelvis, spine=spine, neck=neck, head=head, clavicle=clav,
             punch=punch, punch_dir=pdir, punch_bend=pbend)
    return c
