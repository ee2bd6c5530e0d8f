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
        ``fast_m``, *static* if none moves ``static_m`` over the whole edge.
    end_effectors : tuple of str
        Joint names measured for speed flags (those present are used).
    max_out, max_in : int
        At most this many transitions leave (land) within one neighbourhood
        of a clip, the best first (0: no cap).  Keeps periodic motion from
        flooding the graph with interchangeable transitions.
    max_edge_s : float
        Clip edges longer than this are split at action-free frames (so
        paths stay short enough to retime and search); 0 disables.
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
    slow_m: float = 0.08
    fast_m: float = 0.20
    static_m: float = 0.05
    end_effectors: tuple = field(default=(
        "LeftHand", "RightHand", "LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase",
        "LeftWrist", "RightWrist", "lhand", "rhand", "lfoot", "rfoot"))
    max_out: int = 6
    max_in: int = 6
    max_edge_s: float = 0.5
    coarse_fps: float = 0.0

    def __post_init__(self):
        if not self.window_s > 0:
            raise ValueError(f"GraphConfig.window_s must be > 0, got {self.window_s}")
        if not self.threshold > 0:
            raise ValueError(f"GraphConfig.threshold must be > 0 metres, got {self.threshold}")
        if self.prune not in PRUNE_MODES:
            raise ValueError(f"GraphConfig.prune must be one of {PRUNE_MODES}, got {self.prune!r}")
        if self.max_edge_s < 0:
            raise ValueError("GraphConfig.max_edge_s must be >= 0")
        if not (self.coarse_fps >= 0 and self.coarse_fps < float("inf")):
            raise ValueError(f"GraphConfig.coarse_fps must be 0 (off) or a frame rate > 0, "
                             f"got {self.coarse_fps}")

    def window_frames(self, fps: float) -> int:
        return max(2, int(round(self.window_s * fps)))
