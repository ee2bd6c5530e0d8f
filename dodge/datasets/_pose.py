"""Joint rotations of a synthetic clip from its control curves.

Third step of :mod:`dodge.datasets.synthetic`: the pelvis and spine are set
from the curves' angles, then the legs and arms are solved with the analytic
two-bone IK of :mod:`._ik`: each leg puts its ankle exactly on the foot
target of :mod:`._curves` (so a planted foot does not slide), each arm
blends its hand between the guard spot in front of the chin and the punch
direction, interpolating the elbow angle so that its speed stays bounded.

Output follows :mod:`dodge.motion.skeleton`: ``root_pos`` ``(F, 3)``
float32 metres, world frame; ``rotations`` ``(F, J, 4)`` float32 unit
quaternions ``(w, x, y, z)``, each joint relative to its parent, signs made
continuous over time.
"""
from __future__ import annotations

import numpy as np

from ..motion import quat as Q
from ._ik import bend_to_distance, normalize3, rot_y, two_bone_ik

__all__ = ["pose_clip"]

_SIDES = ("Left", "Right")


def _euler(a: np.ndarray) -> np.ndarray:
    """``(F, 3)`` yaw, pitch, roll radians -> ``(F, 3, 3)`` ``Ry @ Rx @ Rz``."""
    return Q.Q2R(Q.E2Q(a, "YXZ"))


def _apply(r: np.ndarray, v) -> np.ndarray:
    return np.einsum("fij,...j->fi", r, np.asarray(v, np.float64)) if np.ndim(v) == 1 \
        else np.einsum("fij,fj->fi", r, v)


def _leg_clearance(window_frames, hips_pos, r_hips, skel, c, cfg):
    """Metres to lower the pelvis per frame so each ankle target stays in reach."""
    F = hips_pos.shape[0]
    need = np.zeros(F)
    for i, side in enumerate(_SIDES):
        j = skel.index(side + "UpLeg")
        l1 = float(np.linalg.norm(skel.offsets[skel.index(side + "Leg")]))
        l2 = float(np.linalg.norm(skel.offsets[skel.index(side + "Foot")]))
        hip = hips_pos + _apply(r_hips, skel.offsets[j].astype(np.float64))
        tgt = c["foot_pos"][i]
        horiz2 = (hip[:, 0] - tgt[:, 0]) ** 2 + (hip[:, 2] - tgt[:, 2]) ** 2
        reach = cfg.max_leg_reach * (l1 + l2)
        vert = np.sqrt(np.maximum(reach * reach - horiz2, 0.0))
        need = np.maximum(need, (hip[:, 1] - tgt[:, 1]) - vert)
    need = np.maximum(need, 0.0)
    if not np.any(need > 0):
        return need
    # Max filter then a shorter box filter: smooth and never below ``need``.
    k = max(int(np.rint(window_frames * 0.5)), 1)
    pad = np.pad(need, k, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * k + 1).max(axis=1)
    ker = np.ones(2 * k + 1) / (2 * k + 1)
    return np.convolve(np.pad(win, k, mode="edge"), ker, mode="valid")


def pose_clip(skel, c: dict, cfg, fps: float):
    """Root positions and local rotations for the curves ``c`` of :func:`._curves.build_curves`.

    Returns
    -------
    root_pos : (F, 3) float32, metres, world frame
    rotations : (F, J, 4) float32, unit quaternions (w, x, y, z), local
    leg_drop : (F,) float64, metres the pelvis was lowered to keep the feet
        in reach (0 almost everywhere; reported for diagnostics)
    """
    F = c["t"].size
    J = skel.n_joints
    off = skel.offsets.astype(np.float64)
    R = np.broadcast_to(np.eye(3), (F, J, 3, 3)).copy()
    g = c["ground"]
    r_head = rot_y(g[:, 2])
    pel = c["pelvis"].copy()
    pel[:, 0] += g[:, 2]
    r_hips = _euler(pel)
    h = c["hips"]
    hips_pos = np.stack([g[:, 0], np.zeros(F), g[:, 1]], -1)
    hips_pos += _apply(r_head, np.stack([h[:, 0], np.zeros(F), h[:, 2]], -1))
    hips_pos[:, 1] += h[:, 1]
    drop = _leg_clearance(cfg.leg_smoothing_seconds * fps, hips_pos, r_hips, skel, c, cfg)
    hips_pos[:, 1] -= drop
    R[:, 0] = r_hips

    # Legs: ankle on the target, knee towards the foot's forward (a little outwards).
    for i, side in enumerate(_SIDES):
        ju, jl, jf = (skel.index(side + n) for n in ("UpLeg", "Leg", "Foot"))
        hip = hips_pos + _apply(r_hips, off[ju])
        r_foot = rot_y(c["foot_yaw"][i])
        pole = _apply(r_foot, np.array([0.1 if i == 0 else -0.1, 0.0, 1.0]))
        r_up, r_lo, _, _ = two_bone_ik(hip, c["foot_pos"][i], pole,
                                       float(np.linalg.norm(off[jl])),
                                       float(np.linalg.norm(off[jf])),
                                       (0.0, -1.0, 0.0), (0.0, 0.0, 1.0), cfg.max_leg_reach + 0.01)
        R[:, ju] = np.swapaxes(r_hips, 1, 2) @ r_up
        R[:, jl] = np.swapaxes(r_up, 1, 2) @ r_lo
        R[:, jf] = np.swapaxes(r_lo, 1, 2) @ r_foot

    # Spine, neck and head from the curves' angles.
    js, js1, jn, jh = (skel.index(n) for n in ("Spine", "Spine1", "Neck1", "Head"))
    half = _euler(c["spine"] * 0.5)
    R[:, js] = half
    R[:, js1] = half
    R[:, jn] = _euler(c["neck"])
    R[:, jh] = _euler(c["head"])
    r_sp = r_hips @ half
    p_sp = hips_pos + _apply(r_hips, off[js])
    r_chest = r_sp @ half
    p_chest = p_sp + _apply(r_sp, off[js1])

    # Arms: the hand goes from the guard spot to the punch direction.
    for i, side in enumerate(_SIDES):
        sgn = 1.0 if i == 0 else -1.0
        jc, ja, jf, jw = (skel.index(side + n) for n in ("Shoulder", "Arm", "ForeArm", "Hand"))
        l1 = float(np.linalg.norm(off[jf]))
        l2 = float(np.linalg.norm(off[jw]))
        r_cl_local = rot_y(-sgn * c["clavicle"][i])
        R[:, jc] = r_cl_local
        r_cl = r_chest @ r_cl_local
        p_cl = p_chest + _apply(r_chest, off[jc])
        shoulder = p_cl + _apply(r_cl, off[ja])
        guard = p_chest + _apply(r_chest, np.asarray(cfg.guard_hands[i], np.float64))
        to_g = guard - shoulder
        d_g = np.linalg.norm(to_g, axis=-1)
        bend_g = np.pi - np.arccos(np.clip((l1 * l1 + l2 * l2 - d_g * d_g) / (2 * l1 * l2),
                                           -1.0, 1.0))
        s = c["punch"][i][:, None]
        u_p = _apply(r_head, c["punch_dir"][i])
        u = normalize3((1.0 - s) * normalize3(to_g) + s * u_p)
        bend = (1.0 - s[:, 0]) * bend_g + s[:, 0] * c["punch_bend"][i]
        target = shoulder + bend_to_distance(bend, l1, l2)[:, None] * u
        pole = _apply(r_chest, normalize3(np.array([sgn * cfg.elbow_out, -1.0, -0.3])))
        r_up, r_lo, _, _ = two_bone_ik(shoulder, target, pole, l1, l2,
                                       (sgn, 0.0, 0.0), (0.0, 0.0, -1.0))
        R[:, ja] = np.swapaxes(r_cl, 1, 2) @ r_up
        R[:, jf] = np.swapaxes(r_up, 1, 2) @ r_lo

    q = Q.R2Q(R)
    # Continuous signs over time (q and -q are one rotation).
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    q[1:] *= flips[..., None]
    return hips_pos.astype(np.float32), q.astype(np.float32), drop
