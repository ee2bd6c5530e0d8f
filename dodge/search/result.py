"""What a search returns: :class:`DodgeResult` (DESIGN.md §4 "Evaluation and choice")."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class DodgeResult:
    """The outcome of :meth:`dodge.Engine.dodge`.

    Attributes
    ----------
    found : bool -- a collision-free path was chosen
    reason : str -- why not, when not found ("" otherwise)
    kind : str -- ``"dodge"`` (the path holds a dodge and the attack passes
        through its avoid region: Va < 1), ``"evade"`` (a safe path that the
        attack misses otherwise), or ``""`` (not found).  ``_repr_html_`` gives
        a small table (Jupyter)
    path : (n,) int32 edge ids after the current edge
    dodge_edge : int (-1 if none)
    p : float -- speed ratio; ``scaled_edges`` the edge ids it scales
    Va, Vd, Vt, V : float -- the scores (smaller V is better)
    min_distance : float, metres; ``t_min`` seconds (query time) when it occurs
    t_align : float -- the attack's alignment moment (s); ``t_dodge`` when the
        retimed dodge reaches its alignment point (s)
    dodge_window : (float, float) -- query seconds of the retimed dodge range
        (its annotated start and end), NaN without a dodge
    entry_t : float -- when a reactive entry leaves the current motion (s), NaN
        for a path through the graph's nodes
    counts : dict -- candidates at each stage
    source : ``"grid"``, ``"full"``, ``"exhaustive"`` or ``"reactive"``
    stage_ms : dict -- milliseconds per stage
    """

    found: bool
    reason: str = ""
    kind: str = ""
    path: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    dodge_edge: int = -1
    p: float = 1.0
    scaled_edges: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    Va: float = float("nan")
    Vd: float = float("nan")
    Vt: float = float("nan")
    V: float = float("inf")
    min_distance: float = float("nan")
    t_min: float = float("nan")
    t_align: float = float("nan")
    t_dodge: float = float("nan")
    dodge_window: tuple = (float("nan"), float("nan"))
    counts: dict = field(default_factory=dict)
    source: str = ""
    stage_ms: dict = field(default_factory=dict)
    segments: dict = field(default_factory=dict, repr=False)

    @property
    def entry_t(self) -> float:
        return float(self.segments.get("entry_t", float("nan"))) if self.segments else float("nan")

    def __repr__(self) -> str:
        if not self.found:
            return f"DodgeResult(found=False, reason={self.reason!r}, source={self.source!r})"
        return (f"DodgeResult({self.kind}, path={self.path.tolist()}, p={self.p:.3f}, "
                f"V={self.V:.4f} (Va={self.Va:.3f} Vd={self.Vd:.3f} Vt={self.Vt:.3f}), "
                f"min_distance={self.min_distance:.3f} m, t_align={self.t_align:.3f} s, "
                f"dodge_window=({self.dodge_window[0]:.3f}, {self.dodge_window[1]:.3f}) s, "
                f"source={self.source!r})")

    def _repr_html_(self) -> str:
        from .glance import result_html
        return result_html(self)
