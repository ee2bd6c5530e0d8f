"""Tunables of the motion-graph build (DESIGN.md §4 "Motion graph", "Speed flags").

One frozen dataclass, :class:`GraphConfig`; every default is the one the
design notes give.  Units: seconds, metres.
"""
from __future__ import annotations

from dataclasses import dataclass, field

PRUNE_MODES = ("largest", "most_dodges", "none")


@dataclass(frozen=True)
class GraphConfig:
    """Parameters of :func:`dodge.build_graph`.

    Attributes
    ----------
    window_s : float
        Kovar window length in seconds (K = round(window_s * fps) frames, ≥ 2).
    threshold : float
        Largest RMS point distance (metres) of a transition.
    neighbourhood_s : float
        Local minima are taken over ±neighbourhood (seconds) in both clips.
    joint_weights : dict or None
        Joint name → weight for the point-cloud distance (missing joints 1.0).
    distance_backend : str
        Back end of the frame distance matrix (``"numba"``, ``"numpy"``, ``"opencl"``).
    block : int
        Block size (window starts) of the blocked distance matrix.
    action_margin_s : float
        Extra seconds around each annotated range in which no transition may
        start or land.
    prune : str
        ``"largest"``: keep the largest strongly connected component (Kovar);
        ``"most_dodges"``: keep the SCC that contains the most dodges;
        ``"none"``: keep everything (dead ends included: walks may stop).
    speed_window_s, slow_m, fast_m, static_m : float
        Speed flags of DESIGN §4: an edge is *slow* if no end effector moves
        ``slow_m`` within any ``speed_window_s`` window, *fast* if one moves
        ``fast_m``, *static* if none moves ``static_m`` within
        ``static_window_s``.  Windows are centred on each frame of the source
        clip, so flags do not depend on where edges are split.
    end_effectors : tuple of str
        Joint names measured for speed flags (those present are used).
    max_out, max_in : int
        At most this many transitions leave (land) within one neighbourhood
        of a clip, the best first (0: no cap).  Keeps periodic motion from
        flooding the graph with interchangeable transitions.
    max_edge_s : float
        Clip edges longer than this are split at action-free frames (so
        paths stay short enough to retime and search); 0 disables.
    entry_threshold : float
        Largest Kovar distance (RMS metres over the blend window) of a
        reactive entry from a calm frame into a dodge's run-up (issue 11;
        not limited by ``max_out``/``max_in``).
    entry_blend_s : float
        Length of the entry blend (seconds, at most 0.15 by default design).
    entry_runup_s : float
        How far before a dodge's annotated start an entry may land (seconds).
    entry_min_runup_s : float
        How close to a dodge's annotated start an entry may land (seconds;
        the blend may overlap the dodge's first frames when this is below
        ``entry_blend_s``).
    entry_foot_slack : float
        Metres: an entry is taken only if, with the support feet together, the
        other foot of the run-up lands within this of where it stands (else it
        would slide across the blend).  Off in effect by default (1 m): on the
        boxing data 0.08 m halved the avoided balls and hardly reduced the
        sliding during blends.
    entries : bool
        Compute the reactive entries at build time.
    coarse_fps : float
        0 (default): transitions are the local minima of the whole matrix at
        the native frame rate.  Otherwise the matrix is first scanned at
        about this frame rate (every ``round(fps / coarse_fps)``-th frame) and
        each candidate found there is refined at the native rate in its
        neighbourhood (:mod:`dodge.graph.coarse`): an approximation that misses
        a few transitions and is faster only on libraries with few
        transitions per pair of minutes (``docs/large-builds.md``).
    """

    window_s: float = 1.0 / 3.0
    threshold: float = 0.10
    neighbourhood_s: float = 0.5
    joint_weights: dict | None = None
    distance_backend: str = "numba"
    block: int = 2048
    action_margin_s: float = 0.05
    prune: str = "largest"
    speed_window_s: float = 0.25
    static_window_s: float = 1.0
    slow_m: float = 0.08
    fast_m: float = 0.20
    static_m: float = 0.05
    end_effectors: tuple = field(default=(
        "LeftHand", "RightHand", "LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase",
        "LeftWrist", "RightWrist", "lhand", "rhand", "lfoot", "rfoot"))
    max_out: int = 6
    max_in: int = 6
    max_edge_s: float = 0.5
    entry_threshold: float = 0.15
    entry_blend_s: float = 0.1
    entry_runup_s: float = 0.3
    entry_min_runup_s: float = 0.05
    entry_foot_slack: float = 1.0
    entries: bool = True
    coarse_fps: float = 0.0

    def __post_init__(self):
        if not self.window_s > 0:
            raise ValueError(f"GraphConfig.window_s must be > 0, got {self.window_s}")
        if not self.threshold > 0:
            raise ValueError(f"GraphConfig.threshold must be > 0 metres, got {self.threshold}")
        if self.prune not in PRUNE_MODES:
            raise ValueError(f"GraphConfig.prune must be one of {PRUNE_MODES}, got {self.prune!r}")
        if not self.entry_threshold > 0:
            raise ValueError("GraphConfig.entry_threshold must be > 0 metres")
        if not 0 < self.entry_blend_s <= self.entry_runup_s:
            raise ValueError("GraphConfig: need 0 < entry_blend_s <= entry_runup_s (seconds), got "
                             f"{self.entry_blend_s}, {self.entry_runup_s}")
        if self.max_edge_s < 0:
            raise ValueError("GraphConfig.max_edge_s must be >= 0")
        if not (self.coarse_fps >= 0 and self.coarse_fps < float("inf")):
            raise ValueError(f"GraphConfig.coarse_fps must be 0 (off) or a frame rate > 0, "
                             f"got {self.coarse_fps}")

    def window_frames(self, fps: float) -> int:
        return max(2, int(round(self.window_s * fps)))
