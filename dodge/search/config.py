"""Tunables of the dodge search (DESIGN.md §4 "Grid" … "Evaluation and choice")."""
from __future__ import annotations

from dataclasses import dataclass, field

from .grid import GridConfig

ALIGN_MODES = ("arrival", "start")
PRUNE_MODES = ("window", "whole")


@dataclass(frozen=True)
class SearchConfig:
    """Parameters of :class:`dodge.Engine`.

    Attributes
    ----------
    horizon : float, seconds: paths start their last edge within it.
    p_min, p_max : float: bounds of the speed ratio p.
    align : ``"arrival"`` (the dodge's end meets the attack's closest approach
        to the body as it stands) or ``"start"`` (paper: dodge start = first
        attack sphere time).
    prune : ``"window"`` (attack spheres inside the retimed dodge range) or
        ``"whole"`` (paper: the whole attack regardless of time).
    wa, wd, wt : float: weights of V = wa·Va + wd·Vd + wt·Vt.
    clearance : float, metres: a candidate whose minimum sphere distance is
        below this is treated as a hit (a safety margin for the sphere
        approximation of the body; 0 gives the paper's "negative = hit").
    use_grid : bool: try the precomputed grid first.
    fallback : ``"on_fail"`` (enumerate every path when the grid's candidates
        all fail) or ``"on_empty"`` (the paper: only when the grid has none).
    max_paths : int: cap of the full enumeration per query.
    grid : GridConfig
    grid_timing : bool: grid candidates are checked for timing at lookup
        (only paths some p can align; else the next-nearest touched cell);
        False gives the paper's lookup (the nearest touched cell, whatever
        its timing).
    grid_cells : int: with ``grid_timing``, the timed paths of this many
        touched cells (nearest first) are the candidates.
    pruning : bool: slab-mask pruning of graph candidates (False: every
        candidate goes to the exact distance).
    entries : bool: reactive candidates (continue the current motion for τ,
        enter a dodge's run-up, dodge; DESIGN.md §4 "Reactive entries")
        before the graph search; False gives the paper's search alone.
    per_dodge : int: reactive candidates kept per (query, dodge), those with
        p nearest 1 (0: all).
    align_shifts : tuple of float, seconds: a reactive dodge's alignment
        point may meet the alignment moment shifted by each of these (a
        dodge holds its furthest pose for a moment; earlier is safer).  The
        first is tried first; the others only for queries it leaves without
        a dodge (all at once with ``exhaustive=True``).
    prune_entries : bool: slab-mask pruning of reactive candidates too (the
        exact distance decides either way; pruning only saves time).
    graph_fallback : bool: run the graph search for queries the reactive
        candidates leave without a safe path.
    bound : bool: exact distances only where they can decide the choice
        (branch and bound: every candidate is tested for safety against the
        clearance; then, per query, the safe candidate with the best lower
        bound of V gets its exact distance and the others only up to the
        distance at which they could still beat it).  The same choice,
        distances and counts as ``False`` (every safe candidate exact, one
        launch).  Off by default: since the distance kernel culls attack
        spheres by their segment's edge bound, the three launches cost more
        than they save on the boxing graph (docs/batch.md); it pays where
        exact distances are dear (long attacks, many body spheres).  Blocks of
        fewer than ``batch.BOUND_MIN`` candidates take one launch either way.
    """

    horizon: float = 2.0
    p_min: float = 0.5
    p_max: float = 2.0
    align: str = "arrival"
    prune: str = "window"
    wa: float = 1.0
    wd: float = 1.0
    wt: float = 1.0
    clearance: float = 0.02
    use_grid: bool = True
    fallback: str = "on_fail"
    max_paths: int = 20000
    grid: GridConfig = field(default_factory=GridConfig)
    grid_timing: bool = True
    grid_cells: int = 1
    pruning: bool = True
    entries: bool = True
    per_dodge: int = 1
    align_shifts: tuple = (0.0, -0.05, -0.1, -0.15, 0.05, 0.1)
    prune_entries: bool = False
    graph_fallback: bool = False
    bound: bool = False

    def __post_init__(self):
        if self.align not in ALIGN_MODES:
            raise ValueError(f"SearchConfig.align must be one of {ALIGN_MODES}, got {self.align!r}")
        if self.prune not in PRUNE_MODES:
            raise ValueError(f"SearchConfig.prune must be one of {PRUNE_MODES}, got {self.prune!r}")
        if not (0 < self.p_min <= 1 <= self.p_max):
            raise ValueError(f"SearchConfig: need 0 < p_min <= 1 <= p_max, got "
                             f"[{self.p_min}, {self.p_max}]")
        if not self.horizon > 0:
            raise ValueError(f"SearchConfig.horizon must be > 0 s, got {self.horizon}")
        for w in ("wa", "wd", "wt"):
            if not getattr(self, w) >= 0:
                raise ValueError(f"SearchConfig.{w} must be >= 0")
        if self.fallback not in ("on_fail", "on_empty"):
            raise ValueError(f"SearchConfig.fallback must be 'on_fail' or 'on_empty', "
                             f"got {self.fallback!r}")
        if self.per_dodge < 0:
            raise ValueError("SearchConfig.per_dodge must be >= 0")
        if self.clearance < 0:
            raise ValueError("SearchConfig.clearance must be >= 0 m")
