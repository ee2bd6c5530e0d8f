"""Attacks: spheres with position, radius and time (DESIGN.md §2, §4).

An attack is ``(K, 5)`` float32 rows ``x, y, z, r, t``: metres in the world
frame and seconds from the moment of the query, ``t`` non-decreasing.
Constructors cover the paper's experiment (a ball thrown at a point) and
real punches taken from annotated attack clips, so two characters can fight.
"""
from __future__ import annotations

import numpy as np

__all__ = ["Attack", "validate_attack_array"]


def validate_attack_array(a, name: str = "attack") -> np.ndarray:
    """Check an attack array and return it as C-contiguous float32 ``(K, 5)``.

    Raises ``ValueError`` naming the field and the first bad index.
    """
    try:
        arr = np.asarray(a)
    except Exception as e:  # ragged lists and the like
        raise ValueError(f"{name}: cannot be read as an array ({e})") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating)
                                   or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name}: dtype must be numeric, got {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 5:
        raise ValueError(f"{name}: shape must be (K, 5) = x, y, z, r, t; got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name}: has no spheres (K = 0)")
    with np.errstate(over="ignore"):
        a32 = arr.astype(np.float32)
    bad = ~np.isfinite(a32)
    if bad.any():
        k, c = np.argwhere(bad)[0]
        if np.isfinite(arr[k, c]):
            raise ValueError(f"{name}[{k}].{'xyzrt'[c]} = {arr[k, c]:g} is too large for float32")
        raise ValueError(f"{name}[{k}].{'xyzrt'[c]} is not finite ({arr[k, c]})")
    arr = a32
    r = arr[:, 3]
    if (r <= 0).any():
        k = int(np.argmax(r <= 0))
        raise ValueError(f"{name}[{k}].r must be > 0, got {r[k]}")
    t = arr[:, 4]
    dec = np.nonzero(np.diff(t) < 0)[0]
    if dec.size:
        k = int(dec[0]) + 1
        raise ValueError(f"{name}[{k}].t = {t[k]} is before {name}[{k - 1}].t = {t[k - 1]}: "
                         "times must be non-decreasing")
    if (t < 0).any():
        k = int(np.argmax(t < 0))
        raise ValueError(f"{name}[{k}].t = {t[k]} is negative: times are seconds from the query")
    return np.ascontiguousarray(arr)


class Attack:
    """An attack: ``spheres (K, 5)`` float32 x, y, z, r, t (world frame, metres, seconds).

    Parameters
    ----------
    spheres : array-like (K, 5)
    name : str, optional label
    """

    __slots__ = ("spheres", "name")

    def __init__(self, spheres, name: str = "attack"):
        self.spheres = validate_attack_array(spheres, "attack")
        self.spheres.setflags(write=False)
        self.name = name

    def __len__(self) -> int:
        return int(self.spheres.shape[0])

    def __repr__(self) -> str:
        t = self.spheres[:, 4]
        return f"Attack({self.name!r}, {len(self)} spheres, t {t[0]:.2f}-{t[-1]:.2f} s)"

    @property
    def times(self) -> np.ndarray:
        return self.spheres[:, 4]

    def crop(self, centre, radius: float) -> "Attack":
        """The spheres within ``radius`` metres of ``centre`` (world, metres), times kept.

        The paper's attack regions are the part of the attack near the
        defender; cropping a ball that way makes its first sphere time the
        moment it comes close (what ``align="start"`` aligns to).
        """
        c = np.asarray(centre, np.float64).reshape(3)
        d = np.linalg.norm(self.spheres[:, :3] - c, axis=1)
        keep = d <= radius
        if not keep.any():
            raise ValueError(f"Attack.crop: no sphere within {radius} m of {c.tolist()}")
        return Attack(self.spheres[keep], name=self.name)

    @classmethod
    def ball(cls, origin, target, speed, radius=0.1, t0=0.0, fps=60, gravity=False,
             duration=None, past=0.5):
        """A ball thrown from ``origin`` at ``target`` (world, metres) at ``speed`` m/s.

        It leaves ``origin`` at time ``t0`` (s) and is sampled at ``fps`` until
        ``past`` metres beyond the target (or for ``duration`` seconds).  With
        ``gravity`` the launch velocity is chosen so that the ballistic path
        (g = 9.81 m/s²) still passes through ``target`` at the same time.
        """
        o = np.asarray(origin, np.float64).reshape(3)
        tg = np.asarray(target, np.float64).reshape(3)
        if not (np.all(np.isfinite(o)) and np.all(np.isfinite(tg))):
            raise ValueError("Attack.ball: origin and target must be finite 3-vectors")
        if not (np.isfinite(speed) and speed > 0):
            raise ValueError(f"Attack.ball: speed must be > 0 m/s, got {speed}")
        if not (np.isfinite(radius) and radius > 0):
            raise ValueError(f"Attack.ball: radius must be > 0 m, got {radius}")
        if not (fps > 0):
            raise ValueError(f"Attack.ball: fps must be > 0, got {fps}")
        d = tg - o
        dist = float(np.linalg.norm(d))
        if dist < 1e-6:
            raise ValueError("Attack.ball: origin and target coincide")
        t_hit = dist / speed
        T = duration if duration is not None else (dist + past) / speed
        ts = np.arange(0.0, T + 1e-9, 1.0 / fps)
        if gravity:
            g = np.array([0.0, -9.81, 0.0])
            v0 = (d - 0.5 * g * t_hit ** 2) / t_hit
            pos = o + ts[:, None] * v0 + 0.5 * g * ts[:, None] ** 2
        else:
            pos = o + ts[:, None] * (d / t_hit)
        rows = np.column_stack([pos, np.full(len(ts), radius), ts + t0])
        return cls(rows, name="ball")

    @classmethod
    def from_clip(cls, motion_set, attack_annotation, attacker_transform=(0.0, 0.0, 0.0),
                  radius=0.06, t0=0.0, joints=None):
        """A real punch: the striking joints' spheres over an annotated attack range.

        ``attack_annotation`` is an attack action of ``motion_set`` (or its
        index among the set's attacks); ``attacker_transform`` ``(x, z, yaw)``
        places the attacker in the world: its root's ground projection at the
        range's first frame goes to ``(x, z)``, facing ``yaw`` (yaw 0 faces +Z).  Sphere times start
        at ``t0`` at the range's first frame.
        """
        from . import transform2d as T2
        acts = list(motion_set.actions("attack"))
        if isinstance(attack_annotation, (int, np.integer)):
            if not 0 <= attack_annotation < len(acts):
                raise ValueError(f"Attack.from_clip: attack index {attack_annotation} out of "
                                 f"range (the set has {len(acts)} attacks)")
            attack_annotation = acts[int(attack_annotation)]
        a = attack_annotation
        clip = motion_set.clip(a.clip)
        names = list(joints or a.joints)
        idx = [clip.skeleton.index(n) for n in names]
        f0 = int(np.floor(a.start * clip.fps))
        f1 = min(clip.n_frames - 1, int(np.ceil(a.end * clip.fps)))
        pos = clip.positions()[f0:f1 + 1][:, idx]          # (F, k, 3), clip world frame
        # in the attacker's ground frame at the range's first frame (root under the
        # origin, facing +Z), then placed in the world by attacker_transform
        from .graph.edges import ground_frames
        g0 = ground_frames(clip.root_pos[f0:f0 + 1], clip.rotations[f0:f0 + 1, 0])[0]
        local = T2.apply_points(T2.invert(g0), pos)
        pos = T2.apply_points(np.asarray(attacker_transform, np.float64), local)
        F, k = pos.shape[:2]
        ts = t0 + np.arange(F) / clip.fps
        rows = np.concatenate([pos.reshape(-1, 3), np.full((F * k, 1), radius),
                               np.repeat(ts, k)[:, None]], axis=1)
        return cls(rows, name=f"{a.subtype} {a.clip} {a.start:.2f}s")
