"""Attack sets for experiments and batches (balls at random, sweeps, punches).

DESIGN.md §4 and the paper's experiment (§6): balls thrown from a few metres
away at the character.  :func:`random_balls` and :func:`punches` return a
list of :class:`~dodge.Attack` in the world frame; :func:`sweep` returns a
:class:`Sweep` (an :class:`AttackBatch`, one padded array, for the large
systematic sets of ``dodge score`` and ``dodge coverage``, issue 6).
Attacks aimed at "the character" assume it stands at ``centre`` facing +Z,
which is how :func:`dodge.score.idle_states` places it.
"""
from __future__ import annotations

import numpy as np

from ._atomic import atomic_write
from .attack import Attack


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


class AttackBatch:
    """Many attacks as one padded array, built without Python objects per attack.

    Attributes
    ----------
    spheres : (N, Kmax, 5) float32 -- x, y, z, r, t (world frame, metres, seconds);
        rows past ``counts[i]`` are padding and ignored
    counts : (N,) int32 -- spheres in each attack (>= 1)

    Validated with array operations; errors name the field and the index.
    """

    def __init__(self, spheres, counts=None, name: str = "attacks"):
        s = np.asarray(spheres)
        if s.dtype == object or not (np.issubdtype(s.dtype, np.floating)
                                     or np.issubdtype(s.dtype, np.integer)):
            raise ValueError(f"{name}.spheres: dtype must be numeric, got {s.dtype}")
        if s.ndim != 3 or s.shape[2] != 5:
            raise ValueError(f"{name}.spheres: shape must be (N, Kmax, 5), got {s.shape}")
        N, Kmax = s.shape[:2]
        c = np.full(N, Kmax, np.int64) if counts is None else np.asarray(counts)
        if c.shape != (N,) or not np.issubdtype(c.dtype, np.integer):
            raise ValueError(f"{name}.counts: must be ({N},) integers, got {c.shape} {c.dtype}")
        bad = np.nonzero((c < 1) | (c > Kmax))[0]
        if bad.size:
            raise ValueError(f"{name}.counts[{bad[0]}] = {c[bad[0]]} must be in [1, {Kmax}]")
        s = s.astype(np.float32)
        valid = np.arange(Kmax)[None, :] < c[:, None]                 # (N, Kmax)
        fin = np.isfinite(s).all(axis=2) | ~valid
        if not fin.all():
            i, k = np.argwhere(~fin)[0]
            col = int(np.argmax(~np.isfinite(s[i, k])))
            raise ValueError(f"{name}[{i}][{k}].{'xyzrt'[col]} is not finite")
        badr = valid & ~(s[..., 3] > 0)
        if badr.any():
            i, k = np.argwhere(badr)[0]
            raise ValueError(f"{name}[{i}][{k}].r must be > 0, got {s[i, k, 3]}")
        dec = (np.diff(s[..., 4], axis=1) < 0) & valid[:, 1:]
        if dec.any():
            i, k = np.argwhere(dec)[0]
            raise ValueError(f"{name}[{i}][{k + 1}].t is before {name}[{i}][{k}].t: times must "
                             "be non-decreasing")
        neg = valid & (s[..., 4] < 0)
        if neg.any():
            i, k = np.argwhere(neg)[0]
            raise ValueError(f"{name}[{i}][{k}].t is negative: times are seconds from the query")
        self.spheres = np.where(valid[..., None], s, 0).astype(np.float32)
        self.counts = c.astype(np.int32)

    def __len__(self) -> int:
        return int(self.counts.shape[0])

    def rows(self) -> list:
        """The attacks as a list of ``(K_i, 5)`` float32 views."""
        return [self.spheres[i, :self.counts[i]] for i in range(len(self))]

    def __getitem__(self, i) -> Attack:
        return Attack(self.spheres[i, :self.counts[i]])

    @classmethod
    def from_attacks(cls, attacks) -> AttackBatch:
        rows = [a.spheres if isinstance(a, Attack) else np.asarray(a, np.float32) for a in attacks]
        if not rows:
            raise ValueError("AttackBatch.from_attacks: no attacks")
        K = max(len(r) for r in rows)
        out = np.zeros((len(rows), K, 5), np.float32)
        for i, r in enumerate(rows):
            out[i, :len(r)] = r
        return cls(out, np.array([len(r) for r in rows]))

    def save(self, path) -> None:
        """Write ``.npz`` (``spheres``, ``counts``, ``format``) atomically."""
        atomic_write(path, lambda tmp: np.savez(tmp, spheres=self.spheres, counts=self.counts,
                                                format=np.array("dodge-attacks/1")))

    @classmethod
    def load(cls, path) -> AttackBatch:
        """Read a file written by :meth:`save`; errors name the file and the field."""
        import zipfile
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
    import zipfile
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
    numbers).  Built as one padded array, no Python object per attack.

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
    from . import transform2d as T2
    from .graph.edges import ground_frames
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
