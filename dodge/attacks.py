"""Attacks: spheres with position, radius and time, one at a time or in sets.

DESIGN.md §2 and §4: an attack is ``(K, 5)`` float32 rows ``x, y, z, r, t``:
metres in the world frame and seconds from the moment of the query, ``t``
non-decreasing.  :class:`Attack` holds one (constructors for the paper's
experiment, a ball thrown at a point, and for real punches taken from
annotated attack clips, so two characters can fight); :class:`AttackBatch`
holds many as one CSR array (all spheres, per-attack offsets), for the large
systematic sets of ``dodge score`` and ``dodge coverage`` (issue 6).

Sets (the paper's experiment, §6: balls thrown from a few metres away at the
character): :func:`random_balls` and :func:`punches` return a list of
:class:`Attack` in the world frame; :func:`sweep` returns a :class:`Sweep`
(an :class:`AttackBatch`).  Attacks aimed at "the character" assume it stands
at ``centre`` facing +Z, which is how :func:`dodge.score.idle_states` places it.

One validator checks attack spheres, single or batched (:func:`_check_spheres`):
errors name the attack, the sphere and the field (``attack[3].r must be > 0``,
``attacks[12][3].t = -0.1 is negative``).

Layering (issue 13): this module is the query type of the search layer
(:mod:`dodge.search` imports it), so it imports only that layer or lower ones
(the foundation modules and :mod:`dodge.graph.edges`); it was two modules,
``dodge/attack.py`` and ``dodge/attacks.py``, with a validator each.
"""
from __future__ import annotations

import zipfile

import numpy as np

from . import transform2d as T2
from ._atomic import atomic_write
from ._csr import gather
from .graph.edges import ground_frames

__all__ = ["Attack", "AttackBatch", "Sweep", "is_sweep_file", "punches", "random_ball_batch",
           "random_balls", "sweep", "validate_attack_array"]

_FIELDS = "xyzrt"


# --------------------------------------------------------------------------- validation
def _numeric(a, name: str) -> np.ndarray:
    """``a`` as a numeric array, or a ValueError naming ``name``."""
    try:
        arr = np.asarray(a)
    except Exception as e:  # ragged lists and the like
        raise ValueError(f"{name}: cannot be read as an array ({e})") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating)
                                   or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name}: dtype must be numeric, got {arr.dtype}")
    return arr


def _check_spheres(arr: np.ndarray, valid: np.ndarray, label, cont=None) -> np.ndarray:
    """The one check of attack spheres; returns them as float32 (same shape).

    ``arr (N, K, 5)`` numeric; ``valid (N, K)`` bool, False on padding rows
    (ignored); ``cont (N, K)`` bool (default ``valid``): row ``k`` continues the
    attack of row ``k-1`` (for CSR data as one row: False where an attack
    starts); ``label(i, k)`` names sphere ``k`` of attack ``i`` in messages
    (``"attack[k]"`` for one attack, ``"attacks[i][k]"`` for a batch).  In
    this order, each naming the first bad sphere of its kind: a value that is
    not finite (or too large for float32), a radius that is not > 0, a time
    before the previous sphere's, a negative time.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        a32 = arr.astype(np.float32)
        bad = ~np.isfinite(a32) & valid[..., None]
        if bad.any():
            i, k, c = np.argwhere(bad)[0]
            v = arr[i, k, c]
            if np.isfinite(v):
                raise ValueError(f"{label(i, k)}.{_FIELDS[c]} = {v:g} is too large for float32")
            raise ValueError(f"{label(i, k)}.{_FIELDS[c]} is not finite ({v})")
        r = a32[..., 3]
        badr = valid & ~(r > 0)
        if badr.any():
            i, k = np.argwhere(badr)[0]
            raise ValueError(f"{label(i, k)}.r must be > 0, got {r[i, k]}")
        t = a32[..., 4]
        dec = (np.diff(t, axis=1) < 0) & valid[:, 1:] & (valid if cont is None else cont)[:, 1:]
        if dec.any():
            i, k = np.argwhere(dec)[0]
            raise ValueError(f"{label(i, k + 1)}.t = {t[i, k + 1]} is before {label(i, k)}.t = "
                             f"{t[i, k]}: times must be non-decreasing")
        neg = valid & (t < 0)
        if neg.any():
            i, k = np.argwhere(neg)[0]
            raise ValueError(f"{label(i, k)}.t = {t[i, k]} is negative: times are seconds from "
                             "the query")
    return a32


def validate_attack_array(a, name: str = "attack") -> np.ndarray:
    """Check an attack array and return it as C-contiguous float32 ``(K, 5)``.

    Raises ``ValueError`` naming the field and the first bad index
    (``attack[3].r must be > 0``); see :func:`_check_spheres`.
    """
    arr = _numeric(a, name)
    if arr.ndim != 2 or arr.shape[1] != 5:
        raise ValueError(f"{name}: shape must be (K, 5) = x, y, z, r, t; got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name}: has no spheres (K = 0)")
    out = _check_spheres(arr[None], np.ones((1, arr.shape[0]), bool),
                         lambda i, k: f"{name}[{k}]")
    return np.ascontiguousarray(out[0])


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
        g0 = ground_frames(clip.root_pos[f0:f0 + 1], clip.rotations[f0:f0 + 1, 0])[0]
        local = T2.apply_points(T2.invert(g0), pos)
        pos = T2.apply_points(np.asarray(attacker_transform, np.float64), local)
        F, k = pos.shape[:2]
        ts = t0 + np.arange(F) / clip.fps
        rows = np.concatenate([pos.reshape(-1, 3), np.full((F * k, 1), radius),
                               np.repeat(ts, k)[:, None]], axis=1)
        return cls(rows, name=f"{a.subtype} {a.clip} {a.start:.2f}s")


# --------------------------------------------------------------------------- sets
def random_balls(n, seed=0, targets=None, distance=(3.0, 5.0), height=(1.0, 2.0),
                 speed=(6.0, 12.0), radius=0.1, fps=60, centre=(0.0, 0.0)):
    """``n`` seeded balls from ``distance`` metres away at ``height`` m, ``speed`` m/s.

    ``targets``: ``(n, 3)`` world points aimed at (e.g. the head or chest as
    the character stands); by default points at 1.2–1.6 m above ``centre``.
    The azimuth of each origin is uniform around the target.
    """
    rng = np.random.default_rng(seed)
    if n < 0:
        raise ValueError("random_balls: n must be >= 0")
    if targets is None:
        targets = np.column_stack([np.full(n, centre[0]), rng.uniform(1.2, 1.6, n),
                                   np.full(n, centre[1])])
    targets = np.asarray(targets, np.float64).reshape(n, 3)
    out = []
    for k in range(n):
        az = rng.uniform(-np.pi, np.pi)
        d = rng.uniform(*distance)
        h = rng.uniform(*height)
        v = rng.uniform(*speed)
        o = np.array([targets[k, 0] + d * np.sin(az), h, targets[k, 2] + d * np.cos(az)])
        out.append(Attack.ball(o, targets[k], v, radius=radius, fps=fps))
    return out


def random_ball_batch(n, seed=0, targets=None, distance=(3.0, 5.0), height=(1.0, 2.0),
                      speed=(6.0, 12.0), radius=0.1, fps=60, centre=(0.0, 0.0),
                      past=0.5) -> "AttackBatch":
    """The balls of :func:`random_balls` made as one CSR :class:`AttackBatch`, with array
    operations (no Python object per ball; about 100 times faster for large ``n``).

    The same draws in the same order as :func:`random_balls` (so the same origins,
    speeds and sample counts); the sphere coordinates may differ from it in the last
    bit (vectorised sin/cos).  ``past`` metres: how far beyond the target each ball
    is sampled (as :meth:`Attack.ball`).
    """
    n = int(n)
    if n < 1:
        raise ValueError("random_ball_batch: n must be >= 1")
    for nm, v in (("radius", radius), ("fps", fps)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"random_ball_batch: {nm} must be > 0, got {v}")
    if not (min(speed) > 0):
        raise ValueError(f"random_ball_batch: speed must be > 0 m/s, got {speed}")
    rng = np.random.default_rng(seed)
    if targets is None:
        targets = np.column_stack([np.full(n, centre[0]), rng.uniform(1.2, 1.6, n),
                                   np.full(n, centre[1])])
    tg = np.asarray(targets, np.float64).reshape(n, 3)
    u = rng.random((n, 4))                    # per ball: azimuth, distance, height, speed
    az = -np.pi + (np.pi - -np.pi) * u[:, 0]
    d = distance[0] + (distance[1] - distance[0]) * u[:, 1]
    h = height[0] + (height[1] - height[0]) * u[:, 2]
    v = speed[0] + (speed[1] - speed[0]) * u[:, 3]
    o = np.column_stack([tg[:, 0] + d * np.sin(az), h, tg[:, 2] + d * np.cos(az)])
    dv = tg - o
    dist = np.linalg.norm(dv, axis=1)
    if not (dist > 1e-6).all():
        raise ValueError("random_ball_batch: a ball's origin and target coincide")
    t_hit = dist / v
    T = (dist + past) / v
    step = 1.0 / fps
    counts = np.ceil((T + 1e-9) / step).astype(np.int64)
    off = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    qi = np.repeat(np.arange(n), counts)
    ts = (np.arange(off[-1]) - off[qi]) * step
    pos = o[qi] + ts[:, None] * (dv / t_hit[:, None])[qi]
    data = np.column_stack([pos, np.full(len(ts), radius), ts]).astype(np.float32)
    if not np.isfinite(data).all():
        raise ValueError("random_ball_batch: a sphere is not finite (check the ranges)")
    return AttackBatch._of(np.ascontiguousarray(data), off)


class AttackBatch:
    """Many attacks as one CSR array of spheres, built without Python objects per attack.

    Attributes
    ----------
    data : (NA, 5) float32 -- every attack's spheres in order: x, y, z, r, t (world
        frame, metres, seconds)
    offsets : (N+1,) int64 -- CSR: attack ``i`` is ``data[offsets[i]:offsets[i+1]]``
    counts : (N,) int32 -- spheres in each attack (>= 1)
    spheres : (N, Kmax, 5) float32 -- the same attacks padded (rows past ``counts[i]``
        are zeros), made on first use: the form of the ``dodge-attacks/1`` file and of
        the constructor

    ``AttackBatch(spheres, counts)`` takes the padded form; :meth:`from_csr` the CSR
    one; ``batch[a:b]`` (and :meth:`take`) is a batch of those attacks without a copy
    of the others.  Validated with array operations; errors name the field and the
    index.
    """

    def __init__(self, spheres, counts=None, name: str = "attacks"):
        s = _numeric(spheres, f"{name}.spheres")
        if s.ndim != 3 or s.shape[2] != 5:
            raise ValueError(f"{name}.spheres: shape must be (N, Kmax, 5), got {s.shape}")
        N, Kmax = s.shape[:2]
        c = np.full(N, Kmax, np.int64) if counts is None else np.asarray(counts)
        if c.shape != (N,) or not np.issubdtype(c.dtype, np.integer):
            raise ValueError(f"{name}.counts: must be ({N},) integers, got {c.shape} {c.dtype}")
        bad = np.nonzero((c < 1) | (c > Kmax))[0]
        if bad.size:
            raise ValueError(f"{name}.counts[{bad[0]}] = {c[bad[0]]} must be in [1, {Kmax}]")
        valid = np.arange(Kmax)[None, :] < c[:, None]                 # (N, Kmax)
        s = _check_spheres(s, valid, lambda i, k: f"{name}[{i}][{k}]")
        self.data = np.ascontiguousarray(s[valid], np.float32)
        self.offsets = np.concatenate([[0], np.cumsum(c)]).astype(np.int64)
        self._padded = None                     # made again on first use (memory)

    @classmethod
    def from_csr(cls, data, offsets, name: str = "attacks") -> "AttackBatch":
        """A batch from CSR arrays: ``data (NA, 5)`` spheres, ``offsets (N+1,)`` (clear
        errors naming the field and the index, as the constructor's)."""
        d = _numeric(data, f"{name}.data")
        if d.ndim != 2 or d.shape[1] != 5:
            raise ValueError(f"{name}.data: shape must be (NA, 5), got {d.shape}")
        o = np.asarray(offsets)
        if o.ndim != 1 or o.size < 1 or not np.issubdtype(o.dtype, np.integer):
            raise ValueError(f"{name}.offsets: must be (N+1,) integers, got {o.shape} {o.dtype}")
        if o[0] != 0 or o[-1] != len(d):
            raise ValueError(f"{name}.offsets must start at 0 and end at {len(d)} (the rows "
                             f"of data), got {o[0]} .. {o[-1]}")
        bad = np.nonzero(np.diff(o) < 1)[0]
        if bad.size:
            raise ValueError(f"{name}.offsets: attack {bad[0]} has no sphere (every attack "
                             f"needs at least one)")
        o = o.astype(np.int64)
        start = np.zeros(len(d), bool)
        start[o[:-1]] = True

        def label(_, k):
            i = int(np.searchsorted(o, k, side="right")) - 1
            return f"{name}[{i}][{k - o[i]}]"
        d32 = _check_spheres(d[None], np.ones((1, len(d)), bool), label, cont=~start[None])[0]
        return cls._of(np.ascontiguousarray(d32, np.float32), o)

    @classmethod
    def _of(cls, data, offsets) -> "AttackBatch":
        """A batch of checked CSR arrays (no second check)."""
        b = cls.__new__(cls)
        b.data, b.offsets, b._padded = data, offsets, None
        return b

    @property
    def counts(self) -> np.ndarray:
        return np.diff(self.offsets).astype(np.int32)

    @property
    def spheres(self) -> np.ndarray:
        if self._padded is None:
            c = self.counts
            out = np.zeros((len(c), int(c.max()) if len(c) else 0, 5), np.float32)
            valid = np.arange(out.shape[1])[None, :] < c[:, None]
            out[valid] = self.data
            self._padded = out
        return self._padded

    def __len__(self) -> int:
        return int(self.offsets.shape[0] - 1)

    def rows(self) -> list:
        """The attacks as a list of ``(K_i, 5)`` float32 views."""
        o = self.offsets
        return [self.data[o[i]:o[i + 1]] for i in range(len(self))]

    def __getitem__(self, i):
        if isinstance(i, slice):
            a, b, step = i.indices(len(self))
            if step != 1:
                return self.take(np.arange(a, b, step))
            o = self.offsets
            b = max(a, b)
            return AttackBatch._of(self.data[o[a]:o[b]], o[a:b + 1] - o[a])
        o = self.offsets
        return Attack(self.data[o[i]:o[i + 1]])

    def take(self, idx) -> "AttackBatch":
        """The attacks ``idx`` (in that order) as a new batch."""
        rows, off = gather(self.offsets, idx)
        return AttackBatch._of(np.take(self.data, rows, axis=0), off)

    @classmethod
    def from_attacks(cls, attacks, name: str = "attacks") -> AttackBatch:
        """A batch of :class:`Attack` s (checked already) or ``(K, 5)`` arrays (checked
        here, errors naming ``name[i]``)."""
        rows = [a.spheres if isinstance(a, Attack) else validate_attack_array(a, f"{name}[{i}]")
                for i, a in enumerate(attacks)]
        if not rows:
            raise ValueError("AttackBatch.from_attacks: no attacks")
        return cls.concat_rows(rows)

    @classmethod
    def concat_rows(cls, rows) -> "AttackBatch":
        """One batch of checked ``(K, 5)`` float32 arrays (no second check)."""
        off = np.concatenate([[0], np.cumsum([len(r) for r in rows])]).astype(np.int64)
        data = np.concatenate(rows) if len(rows) else np.zeros((0, 5), np.float32)
        return cls._of(np.ascontiguousarray(data, np.float32), off)

    @classmethod
    def concat(cls, batches) -> "AttackBatch":
        """The attacks of ``batches`` (AttackBatches) in order, as one batch."""
        batches = list(batches)
        data = np.concatenate([b.data for b in batches]) if batches else np.zeros((0, 5))
        lens = np.concatenate([np.diff(b.offsets) for b in batches]) if batches else []
        off = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
        return cls._of(np.ascontiguousarray(data, np.float32), off)

    def save(self, path) -> None:
        """Write ``.npz`` (``spheres``, ``counts``, ``format``) atomically."""
        atomic_write(path, lambda tmp: np.savez(tmp, spheres=self.spheres, counts=self.counts,
                                                format=np.array("dodge-attacks/1")))

    @classmethod
    def load(cls, path) -> AttackBatch:
        """Read a file written by :meth:`save`; errors name the file and the field."""
        try:
            with np.load(path, allow_pickle=False) as z:
                if "format" not in z or str(z["format"]) != "dodge-attacks/1":
                    raise ValueError(f"{path}: not a dodge attack file (format dodge-attacks/1)")
                for k in ("spheres", "counts"):
                    if k not in z:
                        raise ValueError(f"{path}: missing field {k!r}")
                sph, cnt = z["spheres"], z["counts"]
        except (OSError, zipfile.BadZipFile, EOFError, ValueError) as e:
            if str(path) in str(e):
                raise
            raise ValueError(f"{path}: cannot read attack file ({e})") from None
        try:
            return cls(sph, cnt, name=str(path))
        except ValueError as e:
            raise ValueError(str(e)) from None


# --------------------------------------------------------------------------- sweeps
class Sweep(AttackBatch):
    """An :class:`AttackBatch` of a systematic sweep, with each attack's parameters.

    Made by :func:`sweep`.  Extra attributes (``N`` attacks; A azimuths, H
    heights, S speeds, ``N = A·H·S``; row ``i = (ia·H + ih)·S + iv``):

    azimuth, height, speed : (N,) float32 -- radians (0 = from the front, +Z;
        π/2 = from the +X side), metres above the ground, metres per second
    axes : dict of ``"azimuth" (A,)``, ``"height" (H,)``, ``"speed" (S,)`` float32
    index : (N, 3) int32 -- ``(ia, ih, iv)`` of each attack

    Saved with :meth:`save` as a ``dodge-attacks/1`` file with the extra
    ``sweep_*`` fields, so :meth:`AttackBatch.load` reads it as a plain batch
    and :meth:`Sweep.load` with its parameters.
    """

    def __init__(self, spheres, counts, axes, name: str = "sweep"):
        super().__init__(spheres, counts, name=name)
        ax = {k: np.asarray(axes[k], np.float32).reshape(-1)
              for k in ("azimuth", "height", "speed")}
        A, H, S = (ax[k].size for k in ("azimuth", "height", "speed"))
        if A * H * S != len(self):
            raise ValueError(f"{name}: {len(self)} attacks but the axes give {A}·{H}·{S} = "
                             f"{A * H * S}")
        ia, ih, iv = np.meshgrid(np.arange(A), np.arange(H), np.arange(S), indexing="ij")
        self.index = np.stack([ia.ravel(), ih.ravel(), iv.ravel()], axis=1).astype(np.int32)
        self.axes = ax
        self.azimuth = ax["azimuth"][self.index[:, 0]]
        self.height = ax["height"][self.index[:, 1]]
        self.speed = ax["speed"][self.index[:, 2]]

    @property
    def shape(self) -> tuple:
        """``(A, H, S)``: the sizes of the azimuth, height and speed axes."""
        return tuple(self.axes[k].size for k in ("azimuth", "height", "speed"))

    def save(self, path) -> None:
        """Write ``.npz`` atomically: the batch fields plus ``sweep_azimuth/height/speed``."""
        atomic_write(path, lambda tmp: np.savez(
            tmp, spheres=self.spheres, counts=self.counts, format=np.array("dodge-attacks/1"),
            sweep_azimuth=self.axes["azimuth"], sweep_height=self.axes["height"],
            sweep_speed=self.axes["speed"]))

    @classmethod
    def load(cls, path) -> Sweep:
        """Read a sweep written by :meth:`save` (errors name the file and the field)."""
        b = AttackBatch.load(path)
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in ("sweep_azimuth", "sweep_height", "sweep_speed") if k not in z]
            if missing:
                raise ValueError(f"{path}: not a sweep (missing field {missing[0]!r})")
            axes = {k: z["sweep_" + k] for k in ("azimuth", "height", "speed")}
        for k, v in axes.items():
            if v.ndim != 1 or not np.issubdtype(v.dtype, np.number) or not np.isfinite(v).all():
                raise ValueError(f"{path}: field 'sweep_{k}' must be a finite 1-D numeric array")
        return cls(b.spheres, b.counts, axes, name=str(path))


def is_sweep_file(path) -> bool:
    """Whether the attack file ``path`` holds a :class:`Sweep`'s parameters."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return "sweep_azimuth" in z
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, AttributeError):
        return False


def sweep(azimuths, heights, speeds, distance=4.0, radius=0.1, fps=60, centre=(0.0, 0.0),
          past=0.5) -> Sweep:
    """Balls from every (azimuth, height, speed): systematic coverage of a motion set.

    Each ball starts ``distance`` m from ``centre`` (world ``(x, z)``, where the
    character stands facing +Z) at azimuth ``az`` (radians; 0 in front, π/2
    on the +X side) and height ``h`` m, and flies level at ``speed`` m/s
    through the point ``(centre, h)``; sampled at ``fps`` from t = 0 until
    ``past`` metres beyond it, like :meth:`Attack.ball` (the rows are the same
    numbers).  Built as arrays, no Python object per attack.

    Parameters
    ----------
    azimuths : (A,) radians; heights : (H,) metres; speeds : (S,) m/s
    distance, radius : metres; fps : samples per second; past : metres

    Returns
    -------
    Sweep -- ``N = A·H·S`` attacks, row ``(ia·H + ih)·S + iv``.
    """
    az = np.asarray(azimuths, np.float64).reshape(-1)
    hs = np.asarray(heights, np.float64).reshape(-1)
    vs = np.asarray(speeds, np.float64).reshape(-1)
    for nm, v in (("azimuths", az), ("heights", hs), ("speeds", vs)):
        if v.size == 0:
            raise ValueError(f"sweep: {nm} is empty")
        if not np.isfinite(v).all():
            raise ValueError(f"sweep: {nm}[{int(np.argmax(~np.isfinite(v)))}] is not finite")
    for nm, v in (("speeds", vs), ("heights", hs)):
        bad = np.nonzero(v <= 0)[0]
        if bad.size:
            raise ValueError(f"sweep: {nm}[{bad[0]}] = {v[bad[0]]} must be > 0")
    for nm, v in (("distance", distance), ("radius", radius), ("fps", fps)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"sweep: {nm} must be > 0, got {v}")
    if not (np.isfinite(past) and past >= 0):
        raise ValueError(f"sweep: past must be >= 0 m, got {past}")
    cx, cz = (float(c) for c in np.asarray(centre, np.float64).reshape(2))
    d = float(distance)
    # samples per speed: the same arange as Attack.ball
    ts = [np.arange(0.0, (d + past) / v + 1e-9, 1.0 / fps) for v in vs]
    K = max(len(t) for t in ts)
    A, H, S = az.size, hs.size, vs.size
    out = np.zeros((A, H, S, K, 5), np.float32)
    cnt = np.zeros((A, H, S), np.int32)
    o = np.stack(np.broadcast_arrays(cx + d * np.sin(az)[:, None], hs[None, :],
                                     cz + d * np.cos(az)[:, None]), axis=-1)    # (A, H, 3)
    tg = np.stack(np.broadcast_arrays(np.full((A, H), cx), hs[None, :], np.full((A, H), cz)),
                  axis=-1)
    dd = tg - o
    dist = np.linalg.norm(dd, axis=-1, keepdims=True)                          # (A, H, 1)
    for iv, (v, t) in enumerate(zip(vs, ts)):
        t_hit = dist / v
        pos = o[:, :, None, :] + t[None, None, :, None] * (dd / t_hit)[:, :, None, :]
        k = len(t)
        out[:, :, iv, :k, :3] = pos
        out[:, :, iv, :k, 3] = radius
        out[:, :, iv, :k, 4] = t
        cnt[:, :, iv] = k
    return Sweep(out.reshape(A * H * S, K, 5), cnt.reshape(-1),
                 dict(azimuth=az, height=hs, speed=vs))


# --------------------------------------------------------------------------- punches
def punches(motion_set, reach=0.1, t0=0.3, radius=0.06, joints=None, subtypes=None,
            centre=(0.0, 0.0)) -> list:
    """Real punches from the annotated attack clips, each thrown at a defender at ``centre``.

    For every attack annotation of ``motion_set`` (those whose ``subtype`` is
    in ``subtypes``, when given), the attacker's clip is turned and moved on
    the ground so that its strike comes straight at the defender along -Z:
    the first striking joint's horizontal path, from the range's first frame
    to the frame where it is furthest from there (full extension), points
    along -Z and ends ``reach`` m in front of the defender's vertical axis,
    at world ``(centre.x, centre.z + reach)`` (heights as captured).  The
    striking joints' spheres (``radius`` m) over the range then make an
    :meth:`Attack.from_clip` whose first sphere time is ``t0`` s.

    Returns a list of :class:`Attack` (world frame, metres, seconds).
    """
    if not (np.isfinite(reach) and reach >= 0):
        raise ValueError(f"punches: reach must be >= 0 m, got {reach}")
    if not (np.isfinite(t0) and t0 >= 0):
        raise ValueError(f"punches: t0 must be >= 0 s, got {t0}")
    cx, cz = (float(c) for c in np.asarray(centre, np.float64).reshape(2))
    out = []
    for a in motion_set.actions("attack"):
        if subtypes is not None and a.subtype not in subtypes:
            continue
        clip = motion_set.clip(a.clip)
        j = clip.skeleton.index((list(joints) if joints else list(a.joints))[0])
        f0 = int(np.floor(a.start * clip.fps))
        f1 = min(clip.n_frames - 1, int(np.ceil(a.end * clip.fps)))
        # the joint's path in the attacker's ground frame at f0 (the frame that
        # Attack.from_clip's attacker_transform places)
        g0 = ground_frames(clip.root_pos[f0:f0 + 1], clip.rotations[f0:f0 + 1, 0])[0]
        path = T2.apply_points(T2.invert(g0), clip.positions()[f0:f1 + 1, j])[:, [0, 2]]
        disp = np.linalg.norm(path - path[0], axis=1)
        pe = path[int(np.argmax(disp))]
        d = pe - path[0]
        if np.linalg.norm(d) < 1e-6:
            raise ValueError(f"punches: the {a.kind} {a.clip} {a.start:.2f}s does not move its "
                             "striking joint")
        alpha = np.pi - np.arctan2(d[0], d[1])          # strike heading → -Z
        c, s_ = np.cos(alpha), np.sin(alpha)
        end = np.array([c * pe[0] + s_ * pe[1], -s_ * pe[0] + c * pe[1]])
        place = (cx - end[0], cz + float(reach) - end[1], alpha)
        out.append(Attack.from_clip(motion_set, a, attacker_transform=place, radius=radius,
                                    t0=t0, joints=joints))
    if not out:
        raise ValueError("punches: the motion set has no attack annotations"
                         + (f" of subtypes {sorted(subtypes)}" if subtypes is not None else ""))
    return out
