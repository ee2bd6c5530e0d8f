"""Where the character is: :class:`State` (DESIGN.md §3 "Per query").

A state is the edge being played, the time into it (seconds) and the world
placement ``(x, z, yaw)`` of that edge's local frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import transform2d as T2


@dataclass(frozen=True)
class State:
    """``edge`` (int), ``time`` (seconds into the edge), ``transform`` ``(x, z, yaw)`` world."""

    edge: int
    time: float = 0.0
    transform: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        t = np.asarray(self.transform, np.float64).reshape(-1)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValueError("State.transform must be 3 finite numbers (x, z, yaw), "
                             f"got {self.transform}")
        object.__setattr__(self, "transform", tuple(float(v) for v in t))
        if not np.isfinite(self.time) or self.time < 0:
            raise ValueError(f"State.time must be a finite number of seconds >= 0, got {self.time}")

    def check(self, graph) -> None:
        """Raise ``ValueError`` if this state does not fit ``graph``."""
        if not 0 <= int(self.edge) < graph.n_edges:
            raise ValueError(f"State.edge = {self.edge} is not an edge of the graph "
                             f"(0..{graph.n_edges - 1})")
        dur = graph.edge_duration[int(self.edge)]
        if self.time > dur + 1e-9:
            raise ValueError(f"State.time = {self.time:.4f} s is past the end of edge "
                             f"{self.edge} ({dur:.4f} s)")

    def next_transform(self, graph) -> np.ndarray:
        """World ``(x, z, yaw)`` of the next node's frame."""
        return T2.compose(np.asarray(self.transform), graph.arrays["edge_end"][self.edge])


def initial_state(graph, edge: int | None = None, transform=(0.0, 0.0, 0.0)) -> State:
    """A state at the start of ``edge`` (default: the first edge without an action)."""
    if edge is None:
        a = graph.arrays
        calm = np.nonzero((a["edge_dodge"] < 0) & (a["edge_attack"] < 0) & (a["edge_kind"] == 0))[0]
        edge = int(calm[0]) if calm.size else 0
    return State(int(edge), 0.0, tuple(transform))
