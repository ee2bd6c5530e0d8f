"""The game-loop Player (issue 5): default policy, queued dodges, poses."""
from __future__ import annotations

import numpy as np
import pytest

from dodge.attacks import Attack
from dodge.demo import random_queries
from dodge.player import Player
from dodge.search.engine import Engine


@pytest.fixture(scope="module")
def engine(boxing_graph):
    return Engine(boxing_graph, backend="numba")


def test_default_policy_plays_calm_edges(engine):
    pl = Player(engine, seed=1)
    g = engine.graph
    seen = set()
    for _ in range(600):                       # 10 s at 60 Hz
        st = pl.step(1 / 60)
        seen.add(st.edge)
        assert 0 <= st.time <= g.edge_duration[st.edge] + 1e-9
    assert abs(pl.time - 10.0) < 1e-9
    assert len(seen) > 5
    p = pl.pose()
    assert p.shape == (g.skeleton.n_joints, 3) and np.all(np.isfinite(p))
    assert 1.0 < p[:, 1].max() < 2.2


def test_player_follows_a_queued_dodge(engine, boxing_graph):
    states, balls = random_queries(boxing_graph, 200, seed=11, distance=(5.0, 8.0),
                                   speed=(4.0, 7.0), radius=0.06)
    i, r = next((i, r) for i, r in enumerate(engine.dodge(s, b) for s, b in zip(states, balls))
                if r.found and r.kind == "dodge")
    pl = Player(engine, state=states[i])
    res = pl.attack(balls[i])
    assert res.found and np.array_equal(res.path, r.path)
    clip = engine.synthesize(states[i], res)
    visited = []
    dt = 1 / 120
    for k in range(int(res.segments["end_t"] / dt) - 1):
        st = pl.step(dt)
        if not visited or visited[-1] != st.edge:
            visited.append(st.edge)
        t = (k + 1) * dt
        if abs(t - res.t_align) < dt / 2:
            f = t * clip.fps
            f0 = int(np.floor(f))
            w = f - f0
            pos = clip.positions()
            want = (1 - w) * pos[f0] + w * pos[min(f0 + 1, clip.n_frames - 1)]
            assert np.abs(pl.pose() - want).max() < 0.02
    # the player visits the timeline's edges in order (an entry may go on in the edge it
    # leaves, then that edge is visited once)
    # (a segment that lasts no time, as a continuation left at its first frame, is skipped)
    seg = res.segments
    t_end = np.append(seg["t0"][1:], seg["end_t"])
    want = []
    for k, e in enumerate(seg["edge"]):
        if t_end[k] - seg["t0"][k] > 1e-9 and (not want or want[-1] != int(e)):
            want.append(int(e))
    assert visited[:len(want)] == want
    assert set(want[1:]) <= set(res.path.tolist())


def test_step_rejects_bad_dt(engine):
    pl = Player(engine)
    with pytest.raises(ValueError, match="dt"):
        pl.step(-1)
    with pytest.raises(ValueError, match="dt"):
        pl.step(float("nan"))


def test_punch_from_an_attack_clip(engine, boxing_set):
    """A real punch (an annotated attack of the motion set) thrown at the character."""
    st = engine.initial_state()
    g = engine.graph
    acts = list(boxing_set.actions("attack"))
    # place the attacker 0.75 m in front of the defender's next node, facing it
    w = st.next_transform(g)
    from dodge import transform2d as T2
    att_tr = T2.compose(w, [0.0, 0.75, np.pi])
    a = Attack.from_clip(boxing_set, acts[3], att_tr)
    assert len(a) > 0 and np.all(np.diff(a.times) >= 0)
    r = engine.dodge(st, a)
    assert r.found or r.reason
