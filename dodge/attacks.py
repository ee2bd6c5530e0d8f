"""Attack sets for experiments and batches (balls at random, sweeps, punches).

DESIGN.md §4 and the paper's experiment (§6): balls thrown from a few metres
away at the character.  Every function returns a list of
:class:`~dodge.Attack` in the world frame.
"""
from __future__ import annotations

import numpy as np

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
    def from_attacks(cls, attacks) -> "AttackBatch":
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
        import os
        import tempfile
        from pathlib import Path
        path = Path(path)
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp.npz", dir=path.parent)
        os.close(fd)
        try:
            np.savez(tmp, spheres=self.spheres, counts=self.counts,
                     format=np.array("dodge-attacks/1"))
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    @classmethod
    def load(cls, path) -> "AttackBatch":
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
