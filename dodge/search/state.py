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


@dataclass(frozen=True)
class States:
    """Many states as arrays (struct of arrays): ``edge (n,) int64``, ``time (n,) float64``
    seconds into each edge, ``transform (n, 3) float64`` world ``(x, z, yaw)`` of each
    edge's local frame.  :meth:`Engine.dodge_batch <dodge.search.engine.Engine.dodge_batch>`
    takes it as it is (or a sequence of :class:`State`); ``states[i]`` is a State,
    ``states[a:b]`` and :meth:`take` are States again.
    """

    edge: np.ndarray
    time: np.ndarray
    transform: np.ndarray

    def __post_init__(self):
        e = np.asarray(self.edge)
        t = np.asarray(self.time, np.float64).reshape(-1)
        tr = np.asarray(self.transform, np.float64)
        if e.dtype.kind not in "iu" and not (e.size == 0 or np.all(np.mod(e, 1) == 0)):
            raise ValueError("States.edge must hold integers")
        e = e.astype(np.int64).reshape(-1)
        n = e.shape[0]
        if t.shape != (n,):
            raise ValueError(f"States: {n} edges but time has shape {t.shape}")
        if tr.shape != (n, 3):
            raise ValueError(f"States: transform must have shape ({n}, 3), got {tr.shape}")
        bad = np.nonzero(~np.isfinite(t) | (t < 0))[0]
        if bad.size:
            raise ValueError(f"States.time[{int(bad[0])}] must be a finite number of seconds "
                             f">= 0, got {t[bad[0]]}")
        bad = np.nonzero(~np.isfinite(tr).all(axis=1))[0]
        if bad.size:
            raise ValueError(f"States.transform[{int(bad[0])}] must be 3 finite numbers "
                             f"(x, z, yaw), got {tr[bad[0]]}")
        object.__setattr__(self, "edge", e)
        object.__setattr__(self, "time", t)
        object.__setattr__(self, "transform", tr)

    @classmethod
    def of(cls, states) -> "States":
        """``states`` as States: itself, a sequence of :class:`State`, or a dict of arrays
        (``edge``, ``time``, ``transform``, as ``dodge.score.states_arrays`` gives)."""
        if isinstance(states, States):
            return states
        if isinstance(states, dict):
            return cls(states["edge"], states["time"], states["transform"])
        states = list(states)
        for i, s in enumerate(states):
            if not isinstance(s, State):
                raise TypeError(f"states[{i}] is a {type(s).__name__}, not a State")
        n = len(states)
        return cls(np.fromiter((s.edge for s in states), np.int64, n),
                   np.fromiter((s.time for s in states), np.float64, n),
                   np.array([s.transform for s in states], np.float64).reshape(n, 3))

    def __len__(self) -> int:
        return int(self.edge.shape[0])

    def __getitem__(self, i):
        if isinstance(i, slice):
            return States(self.edge[i], self.time[i], self.transform[i])
        i = int(i)
        return State(int(self.edge[i]), float(self.time[i]),
                     tuple(float(v) for v in self.transform[i]))

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    def take(self, idx) -> "States":
        idx = np.asarray(idx, np.int64)
        return States(self.edge[idx], self.time[idx], self.transform[idx])
