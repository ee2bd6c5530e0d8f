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
