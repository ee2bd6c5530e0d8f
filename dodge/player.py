"""``Player``: the character in a game loop (issue 5; the paper's §7 future work).

The game calls ``step(dt)`` every frame and ``pose()`` to draw; when an
attack is announced, ``attack(attack)`` searches at the next node and
queues the chosen path with its retimed playback rates.  Without a queued
path the player follows a default policy: a seeded random walk over edges
that hold no action.  ``player.state`` is always the current
:class:`~dodge.search.state.State` (edge, seconds into it at the edge's own
speed, world placement of the edge).
"""
from __future__ import annotations

import numpy as np

from . import transform2d as T2
from .motion import quat as Q
from .motion.skeleton import forward_kinematics
from .search.state import State


class Player:
    """Plays a motion graph in real time and dodges on request.

    Parameters
    ----------
    engine : dodge.Engine (its graph is played)
    seed : int, seed of the default random walk
    state : State or None (default ``engine.initial_state()``)
    """

    def __init__(self, engine, seed: int = 0, state: State | None = None):
        self.engine = engine
        self.graph = engine.graph
        self.rng = np.random.default_rng(seed)
        self.state = state or engine.initial_state()
        self.rate = 1.0          # edge seconds per real second on the current edge
        self.queue = []          # [(edge, rate)] to play next
        self.time = 0.0          # real seconds played
        a = self.graph.arrays
        self._calm = (a["edge_dodge"] < 0) & (a["edge_attack"] < 0)
        self._dur = self.graph.edge_duration
        self.last_result = None
        self.plan = None         # a found result being played: its timeline and the time into it

    def _next_edge(self):
        if self.queue:
            return self.queue.pop(0)
        node = self.graph.arrays["edge_dst"][self.state.edge]
        out = self.graph.out_edges_of(int(node))
        calm = out[self._calm[out]]
        pool = calm if calm.size else out
        if pool.size == 0:
            raise RuntimeError(f"Player: node {node} is a dead end (build the graph with prune)")
        return int(pool[self.rng.integers(pool.size)]), 1.0

    def step(self, dt: float) -> State:
        """Advance ``dt`` real seconds; returns the new state."""
        if not (np.isfinite(dt) and dt >= 0):
            raise ValueError(f"Player.step: dt must be a finite number of seconds >= 0, got {dt}")
        self.time += dt
        left = dt
        if self.plan is not None:
            seg = self.plan["seg"]
            self.plan["t"] += dt
            tp = self.plan["t"]
            if tp < seg["end_t"]:
                self.state = self._plan_state(tp)
                return self.state
            # the plan is over: continue from the end of its last edge
            left = tp - seg["end_t"]
            st = self._plan_state(seg["end_t"])
            self.plan = None
            self.rate = 1.0
            e, tr = st.edge, np.asarray(st.transform)
            t = float(self._dur[e])
        else:
            e, t, tr = self.state.edge, self.state.time, np.asarray(self.state.transform)
        while True:
            remain = (self._dur[e] - t) / self.rate      # real seconds to the edge's end
            if left < remain:
                t += left * self.rate
                break
            left -= remain
            tr = T2.compose(tr, self.graph.arrays["edge_end"][e])
            e, self.rate = self._next_edge()
            t = 0.0
        self.state = State(int(e), float(min(t, self._dur[e])), tuple(tr))
        return self.state

    def attack(self, attack):
        """Search for a dodge of ``attack`` (times from now) and play it if found.

        The found result's timeline (retimed edges, a reactive entry and its
        blend) is played exactly as :meth:`dodge.Engine.synthesize` renders
        it; afterwards the default policy goes on from the end of its last edge.
        """
        if self.plan is not None:          # searching mid-plan: from where the plan is now
            self.state = self._plan_state(self.plan["t"])
            self.plan = None
        res = self.engine.dodge(self.state, attack)
        self.last_result = res
        if res.found:
            self.plan = dict(seg=res.segments, t=0.0)
            self.queue = []
        return res

    def _plan_state(self, t: float) -> State:
        """The :class:`State` at time ``t`` (s) of the plan's timeline."""
        seg = self.plan["seg"]
        fps = self.graph.fps
        k = int(np.clip(np.searchsorted(seg["t0"], t, side="right") - 1, 0, len(seg["t0"]) - 1))
        e = int(seg["edge"][k])
        f = seg["f0"][k] + (t - seg["t0"][k]) * seg["rate"][k]
        et = float(np.clip(f / fps, 0.0, self._dur[e]))
        c, s_, tx, tz = (float(v) for v in seg["place"][k])
        tr = T2.compose(np.asarray(seg["w_node"]), [tx, tz, np.arctan2(s_, c)])
        return State(e, et, tuple(tr))

    def pose(self) -> np.ndarray:
        """Current joint positions ``(J, 3)`` float32, metres, world frame."""
        g = self.graph
        if self.plan is not None:
            from .search.synth import sample_segments
            seg = self.plan["seg"]
            root, rot, trans = sample_segments(g, seg, np.array([self.plan["t"]]),
                                               with_translations=True)
            w = np.asarray(seg["w_node"], np.float64)
            root_w = T2.apply_points(w, root)
            rot = np.array(rot)
            rot[:, 0] = Q.multiply(T2.yaw_quat(w[2]), rot[:, 0])
            return forward_kinematics(g.skeleton, root_w, Q.normalize(rot), trans)[0][0]
        a = g.arrays
        o = a["frame_offsets"]
        e = self.state.edge
        n = o[e + 1] - o[e]
        f = min(self.state.time * g.fps, n - 1)
        i0 = int(np.floor(f))
        i1 = min(i0 + 1, n - 1)
        w = f - i0
        root = (1 - w) * a["frame_root"][o[e] + i0] + w * a["frame_root"][o[e] + i1]
        rot = Q.slerp(a["frame_rot"][o[e] + i0], a["frame_rot"][o[e] + i1], w)
        tr = np.asarray(self.state.transform)
        root_w = T2.apply_points(tr, root)
        rot = np.array(rot)
        rot[0] = Q.multiply(T2.yaw_quat(tr[2]), rot[0])
        trans = g.frame_translations(o[e] + i0, o[e] + i1, w)
        return forward_kinematics(g.skeleton, root_w[None], rot[None],
                                  None if trans is None else trans[None])[0][0]
