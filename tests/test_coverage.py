"""Attack sets (sweep, punches) and ``dodge coverage`` (issue 6)."""
from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from dodge.attacks import Attack
from dodge.attacks import AttackBatch, Sweep, punches, sweep
from dodge.coverage import (OUTCOMES, add_parser, coverage_from_results, coverage_table, outcomes,
                            standing_distance)
from dodge.score import load_results, output_paths
from dodge.search.batch import BatchResult


def test_sweep_rows_are_the_balls_of_attack_ball():
    az = np.radians([0.0, 90.0, 200.0])
    hs = [0.5, 1.6]
    vs = [5.0, 11.0]
    sw = sweep(az, hs, vs, distance=3.5, radius=0.08, fps=60, centre=(0.2, -0.1))
    assert len(sw) == 12 and sw.shape == (3, 2, 2)
    for i in range(len(sw)):
        ia, ih, iv = sw.index[i]
        assert i == (ia * 2 + ih) * 2 + iv
        o = [0.2 + 3.5 * np.sin(az[ia]), hs[ih], -0.1 + 3.5 * np.cos(az[ia])]
        ball = Attack.ball(o, [0.2, hs[ih], -0.1], vs[iv], radius=0.08, fps=60)
        assert np.array_equal(sw[i].spheres, ball.spheres), i
        assert sw.azimuth[i] == np.float32(az[ia]) and sw.height[i] == np.float32(hs[ih])
        assert sw.speed[i] == np.float32(vs[iv])
    # the faster ball has fewer samples; its padding is zero
    assert sw.counts[1] < sw.counts[0]
    assert not sw.spheres[1, sw.counts[1]:].any()


def test_sweep_file_round_trip_and_errors(tmp_path):
    sw = sweep(np.radians([0, 45]), [1.0], [6.0, 9.0])
    sw.save(tmp_path / "s.npz")
    back = Sweep.load(tmp_path / "s.npz")
    assert np.array_equal(back.spheres, sw.spheres) and np.array_equal(back.counts, sw.counts)
    assert np.array_equal(back.azimuth, sw.azimuth) and back.shape == sw.shape
    plain = AttackBatch.load(tmp_path / "s.npz")          # readable as a plain batch
    assert np.array_equal(plain.spheres, sw.spheres)
    AttackBatch(sw.spheres, sw.counts).save(tmp_path / "plain.npz")
    with pytest.raises(ValueError, match="not a sweep"):
        Sweep.load(tmp_path / "plain.npz")
    with pytest.raises(ValueError, match=r"speeds\[1\] = -2.0 must be > 0"):
        sweep([0.0], [1.0], [3.0, -2.0])
    with pytest.raises(ValueError, match="heights is empty"):
        sweep([0.0], [], [3.0])
    with pytest.raises(ValueError, match=r"azimuths\[0\] is not finite"):
        sweep([np.nan], [1.0], [3.0])
    with pytest.raises(ValueError, match="distance must be > 0"):
        sweep([0.0], [1.0], [3.0], distance=0)


def test_punches_come_at_the_defender(boxing_set):
    ps = punches(boxing_set, reach=0.1, t0=0.3, centre=(1.0, 2.0))
    acts = boxing_set.actions("attack")
    assert len(ps) == len(acts) > 100
    for p, a in zip(ps, acts):
        s = p.spheres
        k = len(a.joints)
        assert len(s) % k == 0
        assert s[0, 4] == pytest.approx(0.3) and np.all(np.diff(s[:, 4]) >= 0)
        fist = s[0::k, :3]                                   # the first striking joint, per frame
        # its furthest point from the start lies 10 cm in front of the defender's axis ...
        far = int(np.argmax(np.hypot(*(fist[:, [0, 2]] - fist[0, [0, 2]]).T)))
        np.testing.assert_allclose(fist[far, [0, 2]], [1.0, 2.1], atol=1e-5)
        # ... reached straight along -Z from the attacker's side
        assert fist[0, 2] > fist[far, 2] and abs(fist[0, 0] - 1.0) < 1e-5
        # heights as captured
        clip = boxing_set.clip(a.clip)
        f0 = int(np.floor(a.start * clip.fps))
        joint = clip.skeleton.index(a.joints[0])
        assert fist[0, 1] == pytest.approx(clip.positions()[f0, joint, 1], abs=1e-5)
    only = punches(boxing_set, subtypes={acts[0].subtype})
    assert 0 < len(only) <= len(ps)
    with pytest.raises(ValueError, match="no attack annotations"):
        punches(boxing_set, subtypes={"no-such-kind"})
    with pytest.raises(ValueError, match="reach"):
        punches(boxing_set, reach=-1)


def test_coverage_table_counts_by_cell():
    az = np.radians([0, 0, 90, 90, 90, 270, 0, 90])
    h = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.5, 1.5])
    r = BatchResult.empty(8)
    r.found[:] = [1, 0, 1, 1, 0, 1, 0, 1]
    r.kind[:] = [1, 0, 2, 1, 0, 1, 0, 2]
    r.Vd[:] = [0.05, np.nan, 0.1, 0.2, np.nan, 0.3, np.nan, 0.4]
    t = coverage_table(r, az, h)
    assert t["azimuth_deg"].tolist() == [-90.0, 0.0, 90.0] and t["height_m"].tolist() == [1.0, 1.5]
    assert t["n"].tolist() == [[1, 2, 3], [0, 1, 1]]
    assert t["dodged"].tolist() == [[1, 1, 2], [0, 0, 1]]
    np.testing.assert_allclose(t["share"], [[1.0, 0.5, 2 / 3], [np.nan, 0.0, 1.0]])
    np.testing.assert_allclose(t["share_dodge"], [[1.0, 0.5, 1 / 3], [np.nan, 0.0, 0.0]])
    np.testing.assert_allclose(t["mean_vd"], [[0.3, 0.05, 0.15], [np.nan, np.nan, 0.4]])
    np.testing.assert_allclose(np.degrees(t["az_edges"]), [-135, -45, 45, 135])
    np.testing.assert_allclose(t["height_edges"], [0.75, 1.25, 1.75])
    with pytest.raises(ValueError, match="must be"):
        coverage_table(r, az[:3], h)
    # without d_now no ball is never-threatening: the outcomes are the result's kinds
    assert t["threat_known"] is False
    assert t["outcome_n"][0].sum() == 0
    assert outcomes(r).tolist() == [1, 3, 2, 1, 3, 1, 3, 2]
    # with d_now: balls that miss the standing body (d_now > 0) are never threatening,
    # whatever the search returned; the rest are dodged / evaded / hit by kind
    d_now = np.array([0.3, -0.1, -0.2, 0.0, 0.5, -0.1, -0.1, 0.2])
    code = outcomes(r, d_now)
    assert [OUTCOMES[c] for c in code] == ["never threatening", "hit", "evaded", "dodged",
                                           "never threatening", "dodged", "hit",
                                           "never threatening"]
    t = coverage_table(r, az, h, d_now=d_now)
    assert t["threat_known"] is True
    # cells: (1.0: -90, 0, 90), (1.5: -90, 0, 90)
    assert t["outcome_n"][0].tolist() == [[0, 1, 1], [0, 0, 1]]      # never threatening
    assert t["outcome_n"][1].tolist() == [[1, 0, 1], [0, 0, 0]]      # dodged
    assert t["outcome_n"][2].tolist() == [[0, 0, 1], [0, 0, 0]]      # evaded
    assert t["outcome_n"][3].tolist() == [[0, 1, 0], [0, 1, 0]]      # hit
    assert np.array_equal(t["outcome_n"].sum(axis=0), t["n"])
    tot = t["share_never"] + t["share_dodge"] + t["share_evade"] + t["share_hit"]
    np.testing.assert_allclose(tot[t["n"] > 0], 1.0)
    np.testing.assert_allclose(t["share_dodge"], [[1.0, 0.0, 1 / 3], [np.nan, 0.0, 0.0]])
    # mean Vd over the dodged and evaded balls only (not the never-threatening ones)
    np.testing.assert_allclose(t["mean_vd"], [[0.3, np.nan, 0.15], [np.nan, np.nan, np.nan]])
    assert t["dodged"].tolist() == [[1, 1, 2], [0, 0, 1]]            # safe counts unchanged
    with pytest.raises(ValueError, match="d_now"):
        outcomes(r, d_now[:3])


def test_standing_distance_is_the_prepared_d_now():
    """standing_distance equals Engine.prepare(...)["d_now"]; a ball through the body is
    negative, one far to the side positive."""
    from dodge import transform2d as T2
    from dodge.datasets import synthetic_boxer
    from dodge.datasets.synthetic import SyntheticConfig
    from dodge.demo import random_queries
    from dodge.graph.build import build_graph
    from dodge.search.engine import Engine
    ms = synthetic_boxer(seed=0, fps=30, config=SyntheticConfig(n_clips=2, clip_seconds=25))
    g = build_graph(ms)
    eng = Engine(g, backend="numpy", warm_up=False)
    states, balls = random_queries(g, 40, seed=5, distance=(4, 7), speed=(4, 7), radius=0.06)
    want = np.array([eng.prepare(s, b)["d_now"] for s, b in zip(states, balls)])
    got = standing_distance(eng, states, balls, block=7)
    assert np.array_equal(got, want)
    assert np.array_equal(standing_distance(g, states, balls), want)   # from the graph alone
    st = eng.initial_state()
    head = T2.apply_points(T2.compose(np.asarray(st.transform), np.zeros(3)),
                           np.array([[0.0, 1.0, 0.0]]))[0]
    through = Attack.ball(origin=head + [0, 0, 5], target=head, speed=5.0, radius=0.06)
    aside = Attack.ball(origin=head + [3, 0, 5], target=head + [3, 0, 0], speed=5.0, radius=0.06)
    d = standing_distance(eng, [st, st], [through, aside])
    assert d[0] < 0 < 2.0 < d[1]
    with pytest.raises(ValueError, match="2 states but 1 attacks"):
        standing_distance(eng, [st, st], [through])


def test_coverage_picture_has_a_legend_and_no_count_stamps():
    pytest.importorskip("matplotlib")
    from dodge.viz.coverage import coverage_heatmap
    az = np.radians([0, 0, 90, 90])
    h = np.array([1.0, 1.5, 1.0, 1.5])
    r = BatchResult.empty(4)
    r.found[:] = [1, 1, 1, 0]
    r.kind[:] = [1, 2, 1, 0]
    r.Vd[:] = [0.05, 0.1, 0.2, np.nan]
    t = coverage_table(r, az, h, d_now=[-0.1, -0.1, 0.2, -0.1])
    names = dict(zip(OUTCOMES, ("share_never", "share_dodge", "share_evade", "share_hit")))
    fig = coverage_heatmap(**t, shares={k: t[v] for k, v in names.items()})
    ax0 = fig.axes[0]
    assert not ax0.texts and not any(ax.texts for ax in fig.axes)       # no numbers stamped
    assert [x.get_text() for x in ax0.get_legend().get_texts()] == list(OUTCOMES)
    # the bars of each cell stack to its height: shares add to 1
    tot = sum(p.get_height() for p in ax0.patches)
    assert tot == pytest.approx(float(np.diff(t["height_edges"]).sum() * 2))
    with pytest.raises(ValueError, match="unknown outcome"):
        coverage_heatmap(**t, shares={"ducked": t["share"]})


def _run(argv):
    ap = argparse.ArgumentParser()
    add_parser(ap.add_subparsers(dest="cmd"))
    a = ap.parse_args(["coverage"] + argv)
    return a.func(a)


def test_coverage_command_png_and_json(boxing_graph, tmp_path):
    gf = tmp_path / "g.dodge"
    boxing_graph.save(gf)
    out = tmp_path / "cov"
    argv = ["--graph", str(gf), "--azimuths", "0", "90", "180", "270", "--heights", "1.2", "1.6",
            "--speeds", "6", "--states", "3", "--backend", "numba", "--no-progress",
            "--out", str(out)]
    assert _run(argv) == 0
    png = (tmp_path / "cov.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    doc = json.loads((tmp_path / "cov.json").read_text())
    assert doc["format"] == "dodge-coverage/1"
    assert doc["azimuth_deg"] == [-180.0, -90.0, 0.0, 90.0]        # wrapped to [-180, 180)
    assert doc["height_m"] == [1.2, 1.6] and doc["info"]["states"] == 3
    assert np.array(doc["n"]).tolist() == [[3] * 4, [3] * 4]
    # the JSON holds the numbers of the scores it was made from
    res, _ = load_results(output_paths(str(out) + "-scores")[0])
    assert res.n == 24
    t = coverage_from_results(output_paths(str(out) + "-scores")[0])
    assert doc["safe"] == t["dodged"].tolist() and int(res.found.sum()) == doc["overall"]["safe"]
    share = np.array([[np.nan if v is None else v for v in row] for row in doc["share_safe"]])
    np.testing.assert_allclose(share, t["share"], atol=1e-6)
    # aggregate an existing results file without scoring again
    assert _run(["--results", str(output_paths(str(out) + "-scores")[0]),
                 "--out", str(tmp_path / "again")]) == 0
    again = json.loads((tmp_path / "again.json").read_text())
    assert again["share_safe"] == doc["share_safe"] and again["mean_vd_m"] == doc["mean_vd_m"]
    # outcomes (issue 15): every ball has one; the scores file keeps each ball's distance to
    # the standing body, so aggregating it again tells the never-threatening ones apart
    assert doc["threat_known"] is True and again["threat_known"] is True
    cnt = sum(np.array(doc[k.replace(" ", "_")]) for k in OUTCOMES)
    assert cnt.tolist() == doc["n"]
    _, extra = load_results(output_paths(str(out) + "-scores")[0])
    code = outcomes(res, extra["col_d_now"])
    for c, name in enumerate(OUTCOMES):
        key = name.replace(" ", "_")
        assert doc["overall"][key] == int((code == c).sum()) == int(np.sum(doc[key]))
        assert again[key] == doc[key]
    assert doc["overall"]["dodged"] == int(((res.kind == 1) & (extra["col_d_now"] <= 0)).sum())
