"""``dodge score`` (issue 6): resumable chunked scoring, result files, clear input errors."""
from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from dodge import transform2d as T2
from dodge.attacks import AttackBatch, Sweep, sweep
from dodge.distributed import results_equal
from dodge.graph.edges import ground_frames
from dodge.score import (
    LocalRunner,
    idle_states,
    load_results,
    load_states,
    main,
    output_paths,
    save_states,
    score,
)
from dodge.search.engine import Engine

SWEEP_ARGS = ["--sweep", "--azimuths", "0", "60", "120", "180", "240", "300", "--heights", "1.2",
              "1.5", "1.7", "--speeds", "5", "8", "--states", "2", "--backend", "numba",
              "--no-progress"]


def _chunks(cdir):
    return sorted(p.name for p in cdir.glob("chunk-*.npz") if ".tmp" not in p.name)


@pytest.fixture(scope="module")
def graph_file(boxing_graph, tmp_path_factory):
    p = tmp_path_factory.mktemp("graph") / "boxing.dodge"
    boxing_graph.save(p)
    return p


@pytest.fixture(scope="module")
def engine(boxing_graph):
    return Engine(boxing_graph, backend="numba")


@pytest.fixture(scope="module")
def queries(boxing_graph):
    sw = sweep(np.radians([0, 90, 180, 270]), [1.2, 1.6], [6.0])
    st = idle_states(boxing_graph, 3, seed=4)
    qa = np.repeat(np.arange(len(sw)), 3)
    states = [st[j] for j in np.tile(np.arange(3), len(sw))]
    return states, AttackBatch(sw.spheres[qa], sw.counts[qa]), dict(attack=qa)


def test_idle_states_stand_at_the_origin_facing_z(boxing_graph):
    a = boxing_graph.arrays
    states = idle_states(boxing_graph, 20, seed=3)
    assert states == idle_states(boxing_graph, 20, seed=3)
    for s in states:
        s.check(boxing_graph)
        assert a["edge_dodge"][s.edge] < 0 and a["edge_attack"][s.edge] < 0
        row = a["frame_offsets"][s.edge] + round(s.time * boxing_graph.fps)
        g = ground_frames(a["frame_root"][row:row + 1].astype(np.float64),
                          a["frame_rot"][row:row + 1, 0])
        world = T2.compose(np.array(s.transform), g[0])
        np.testing.assert_allclose(world, 0.0, atol=1e-9)


def test_resume_after_failure_equals_uninterrupted(engine, queries, tmp_path, monkeypatch):
    states, attacks, cols = queries
    ref = score(engine, states, attacks, tmp_path / "ref", chunk_size=5, progress=False,
                columns=cols)
    assert ref.n == len(states) == 24
    calls = []
    real = Engine.dodge_batch

    def failing(self, st, at, **kw):
        if len(calls) == 2:
            raise RuntimeError("killed mid-way")
        calls.append(len(st))
        return real(self, st, at, **kw)

    monkeypatch.setattr(Engine, "dodge_batch", failing)
    with pytest.raises(RuntimeError, match="mid-way"):
        score(engine, states, attacks, tmp_path / "run", chunk_size=5, progress=False,
              columns=cols)
    npz, csv_path, cdir = output_paths(tmp_path / "run")
    assert _chunks(cdir) == ["chunk-000000.npz", "chunk-000001.npz"]
    assert not npz.exists() and not csv_path.exists()
    assert not list(cdir.glob("*.tmp*"))
    calls.clear()
    monkeypatch.setattr(Engine, "dodge_batch", lambda self, st, at, **kw: (
        calls.append(len(st)), real(self, st, at, **kw))[1])
    res = score(engine, states, attacks, tmp_path / "run", chunk_size=5, progress=False,
                columns=cols)
    assert calls == [5, 5, 4]                      # only the three unfinished chunks
    assert results_equal(res, ref)
    assert csv_path.read_bytes() == output_paths(tmp_path / "ref")[1].read_bytes()
    assert not cdir.exists()                       # removed after the merge
    # a finished run is not computed again
    calls.clear()
    again = score(engine, states, attacks, tmp_path / "run", chunk_size=5, progress=False,
                  columns=cols)
    assert calls == [] and results_equal(again, ref)


def test_chunks_of_other_inputs_are_refused(engine, queries, tmp_path, monkeypatch):
    states, attacks, _ = queries
    real = Engine.dodge_batch
    n = []

    def once(self, st, at, **kw):
        if n:
            raise RuntimeError("stop")
        n.append(1)
        return real(self, st, at, **kw)
    monkeypatch.setattr(Engine, "dodge_batch", once)
    with pytest.raises(RuntimeError):
        score(engine, states, attacks, tmp_path / "r", chunk_size=5, progress=False)
    monkeypatch.setattr(Engine, "dodge_batch", real)
    with pytest.raises(ValueError, match="chunk_size.*restart|restart"):
        score(engine, states, attacks, tmp_path / "r", chunk_size=6, progress=False)
    other = AttackBatch(attacks.spheres[::-1].copy(), attacks.counts[::-1].copy())
    with pytest.raises(ValueError, match="attacks"):
        score(engine, states, other, tmp_path / "r", chunk_size=5, progress=False)
    res = score(engine, states, other, tmp_path / "r", chunk_size=5, progress=False, restart=True)
    assert res.n == len(states)


def _score_until_chunks(args, out, sig, chunks=3):
    """Run ``dodge score ARGS`` in a subprocess and send it ``sig`` once ``chunks`` chunk
    files exist; returns ``(proc, stdout, stderr)`` after it has ended."""
    proc = subprocess.Popen([sys.executable, "-m", "dodge.score"] + args, env=dict(os.environ),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    cdir = output_paths(out)[2]
    t0 = time.time()
    try:
        while time.time() - t0 < 120 and proc.poll() is None:
            if len(_chunks(cdir)) >= chunks:
                os.kill(proc.pid, sig)
                break
            time.sleep(0.001)
        so, se = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc, so, se


def test_killed_subprocess_then_resumed(graph_file, tmp_path):
    out = tmp_path / "killed"
    args = ["--graph", str(graph_file), "--out", str(out), "--chunk-size", "1"] + SWEEP_ARGS
    proc, _, err = _score_until_chunks(args, out, signal.SIGKILL)
    cdir = output_paths(out)[2]
    assert proc.returncode == -signal.SIGKILL, err.decode()[-2000:]
    done = len(_chunks(cdir))
    total = 6 * 3 * 2 * 2
    assert 3 <= done < total
    assert not output_paths(out)[0].exists()
    assert main(args) == 0                         # resumed in this process
    r1, _ = load_results(output_paths(out)[0])
    ref = tmp_path / "ref"                         # uninterrupted, the same chunk size
    assert main(["--graph", str(graph_file), "--out", str(ref), "--chunk-size", "1"]
                + SWEEP_ARGS) == 0
    r2, _ = load_results(output_paths(ref)[0])
    assert r1.n == total and results_equal(r1, r2)
    assert output_paths(out)[1].read_bytes() == output_paths(ref)[1].read_bytes()
    full = tmp_path / "full"                       # another chunk size: the same numbers
    assert main(["--graph", str(graph_file), "--out", str(full), "--chunk-size", "7"]
                + SWEEP_ARGS) == 0
    r3, _ = load_results(output_paths(full)[0])
    assert results_equal(r1, r3)


def test_csv_and_npz_contents(engine, boxing_graph, queries, tmp_path):
    states, attacks, cols = queries
    res = score(engine, states, attacks, tmp_path / "c", chunk_size=10, progress=False,
                columns=cols)
    npz, csv_path, _ = output_paths(tmp_path / "c")
    loaded, extra = load_results(npz)
    assert results_equal(loaded, res)
    np.testing.assert_array_equal(extra["col_attack"], cols["attack"])
    np.testing.assert_array_equal(extra["state_edge"], [s.edge for s in states])
    assert '"chunk_size": 10' in str(extra["manifest"])
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == res.n
    assert list(rows[0])[:2] == ["attack", "found"]
    for i, row in enumerate(rows):
        assert int(row["attack"]) == cols["attack"][i]
        assert int(row["found"]) == int(res.found[i])
        assert row["path"] == " ".join(map(str, res.path(i).tolist()))
        if res.found[i]:
            assert float(row["V"]) == pytest.approx(res.V[i], rel=1e-5)
            assert row["kind"] in ("dodge", "evade")
        else:
            assert row["V"] == "" and row["reason"] == res.reason_text(i)
    # a loaded row is a full result: the same as a single query, and it synthesises
    found = np.nonzero(loaded.found)[0]
    assert found.size
    i = int(found[0])
    r = engine.result(loaded, i)
    single = engine.dodge(states[i], attacks[i])
    assert np.array_equal(r.path, single.path) and r.V == single.V
    clip = engine.synthesize(states[i], r)
    ref_clip = engine.synthesize(states[i], single)
    np.testing.assert_array_equal(clip.root_pos, ref_clip.root_pos)


def test_states_file_round_trip_and_errors(boxing_graph, tmp_path):
    st = idle_states(boxing_graph, 4, seed=1)
    save_states(tmp_path / "s.npz", st)
    assert load_states(tmp_path / "s.npz", boxing_graph) == st
    bad = np.load(tmp_path / "s.npz")
    d = {k: bad[k] for k in bad.files}
    d["edge"] = d["edge"].copy()
    d["edge"][2] = boxing_graph.n_edges + 5
    np.savez(tmp_path / "bad.npz", **d)
    with pytest.raises(ValueError, match=r"bad\.npz: state\[2\]: State\.edge"):
        load_states(tmp_path / "bad.npz", boxing_graph)


def test_bad_attack_files_give_clear_errors(graph_file, tmp_path, capsys):
    base = ["--graph", str(graph_file), "--backend", "numba", "--no-progress",
            "--out", str(tmp_path / "o")]
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    assert main([str(tmp_path / "junk.npz")] + base) == 2
    assert "junk.npz: cannot read attack file" in capsys.readouterr().err
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    assert main([str(tmp_path / "other.npz")] + base) == 2
    assert "other.npz: not a dodge attack file" in capsys.readouterr().err
    good = sweep([0.0], [1.5], [6.0])
    sph = good.spheres.copy()
    sph[0, 3, 3] = -0.1
    np.savez(tmp_path / "neg.npz", spheres=sph, counts=good.counts,
             format=np.array("dodge-attacks/1"))
    assert main([str(tmp_path / "neg.npz")] + base) == 2
    assert "neg.npz[0][3].r must be > 0" in capsys.readouterr().err
    np.savez(tmp_path / "nocount.npz", spheres=sph, format=np.array("dodge-attacks/1"))
    assert main([str(tmp_path / "nocount.npz")] + base) == 2
    assert "missing field 'counts'" in capsys.readouterr().err
    assert main(base) == 2
    assert "exactly one of" in capsys.readouterr().err
    assert main(["--random", "3", "--sweep"] + base) == 2
    capsys.readouterr()
    # a good sweep file works and keeps its parameters in the CSV
    good.save(tmp_path / "sw.npz")
    assert isinstance(Sweep.load(tmp_path / "sw.npz"), Sweep)
    assert main([str(tmp_path / "sw.npz")] + base) == 0
    text = (tmp_path / "o.csv").read_text().splitlines()
    assert text[0].startswith("query,attack,state,azimuth_deg,height,speed,found")
    assert text[1].startswith("0,0,0,0.0,1.5,6.0,")


def test_random_and_progress(graph_file, tmp_path, capsys):
    out = tmp_path / "rnd"
    assert main(["--random", "12", "--graph", str(graph_file), "--backend", "numba",
                 "--chunk-size", "5", "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert "12 queries" in cap.out
    assert "12/12" in cap.err                      # the progress bar (tqdm) or its fallback
    res, extra = load_results(output_paths(out)[0])
    assert res.n == 12 and list(extra["col_query"]) == list(range(12))


def test_local_runner_chunks(engine, queries):
    states, attacks, _ = queries
    chunks = [(0, 7), (7, 24)]
    got = list(LocalRunner(engine).run_chunks(states, attacks, chunks))
    assert [i for i, _ in got] == [0, 1] and [r.n for _, r in got] == [7, 17]


def test_sigint_saves_prints_resume_and_exits_130(graph_file, tmp_path, capsys):
    """Ctrl-C (SIGINT) during scoring: chunks kept, one line with the resume command,
    exit 130, no traceback; the resume reuses the saved queries and counts only
    its own work in the rate."""
    out = tmp_path / "int"
    args = ["--graph", str(graph_file), "--out", str(out), "--chunk-size", "1"] + SWEEP_ARGS
    proc, _, err = _score_until_chunks(args, out, signal.SIGINT)
    cdir = output_paths(out)[2]
    err = err.decode()
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if "resume with:" in ln]
    assert len(lines) == 1 and "dodge score --graph" in lines[0], err[-2000:]
    done = len(_chunks(cdir))
    total = 6 * 3 * 2 * 2
    assert 3 <= done < total and (cdir / "queries.npz").is_file()
    assert not output_paths(out)[0].exists()
    assert main(args + ["--json"]) == 0                       # resumed in this process
    cap = capsys.readouterr()
    import json
    doc = json.loads(cap.out)
    assert "reusing the queries" in cap.err
    assert doc["resumed"] >= done and doc["computed"] == total - doc["resumed"]
    assert doc["queries"] == total


def test_quiet_prints_nothing(graph_file, tmp_path, capsys):
    out = tmp_path / "q"
    assert main(["--random", "4", "--graph", str(graph_file), "--backend", "numba",
                 "--out", str(out), "--quiet"]) == 0
    cap = capsys.readouterr()
    assert cap.out == "" and "4/4" not in cap.err
    assert output_paths(out)[0].is_file()


def test_interrupt_while_making_queries_says_nothing_was_scored(graph_file, tmp_path, capsys,
                                                                monkeypatch):
    import dodge.score as S

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(S, "_make_queries", interrupted)
    rc = main(["--random", "5", "--graph", str(graph_file), "--out", str(tmp_path / "g")])
    assert rc == 130
    err = capsys.readouterr().err
    assert "while making the queries; nothing was scored yet; resume with: dodge score" in err
    assert not output_paths(tmp_path / "g")[0].exists()


def test_interrupt_seen_through_a_long_chain_of_system_errors():
    """Ctrl-C inside numba surfaces as a SystemError whose cause is another SystemError,
    ten or more deep (seen in CI); the interrupt is still recognised, a cycle ends the walk,
    and a SystemError without an interrupt behind it is not taken for one."""
    from dodge.score import _is_interrupt
    exc = KeyboardInterrupt()
    for _ in range(40):
        nxt = SystemError("returned a result with an exception set")
        nxt.__cause__ = exc
        exc = nxt
    assert _is_interrupt(exc)
    a, b = SystemError("a"), SystemError("b")
    a.__cause__, b.__cause__ = b, a
    assert not _is_interrupt(a)
    assert not _is_interrupt(SystemError("plain"))


def test_random_queries_do_not_depend_on_the_chunks(boxing_graph):
    """``--random N`` is a recipe made block by block: any cut into chunks gives the same
    queries, and ``dodge.demo.random_queries`` draws the same kind of query."""
    from dodge.score import RandomQueries
    B = RandomQueries.BLOCK
    q = RandomQueries(boxing_graph, B + 37, seed=5)
    whole = q.chunk(0, B + 37)
    cuts = [(0, 3), (3, B - 1), (B - 1, B + 2), (B + 2, B + 37)]
    parts = [RandomQueries(boxing_graph, B + 37, seed=5).chunk(a, b) for a, b in cuts]
    for k in ("edge", "time", "transform"):
        np.testing.assert_array_equal(np.concatenate([p[0][k] for p in parts]), whole[0][k])
    got = np.concatenate([p[1].counts for p in parts])
    np.testing.assert_array_equal(got, whole[1].counts)
    i = 0
    for p in parts:
        for j in range(len(p[1])):
            np.testing.assert_array_equal(p[1][j].spheres, whole[1][i].spheres)
            i += 1
    np.testing.assert_array_equal(np.concatenate([p[2]["query"] for p in parts]),
                                  np.arange(B + 37))
    a = boxing_graph.arrays
    e = whole[0]["edge"]
    assert ((a["edge_dodge"][e] < 0) & (a["edge_attack"][e] < 0)).all()
    other = RandomQueries(boxing_graph, B + 37, seed=6).chunk(0, 10)
    assert not np.array_equal(other[1].spheres, whole[1].spheres[:10])


def test_random_resume_file_is_a_recipe_and_chunk_size_does_not_matter(graph_file, tmp_path):
    base = ["--random", "12", "--graph", str(graph_file), "--backend", "numba", "--no-progress"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(base + ["--chunk-size", "5", "--out", str(a), "--keep-chunks"]) == 0
    assert main(base + ["--chunk-size", "7", "--out", str(b)]) == 0
    with np.load(output_paths(a)[2] / "queries.npz") as z:
        assert "recipe" in z.files and "spheres" not in z.files
    ra, ea = load_results(output_paths(a)[0])
    rb, eb = load_results(output_paths(b)[0])
    assert results_equal(ra, rb)
    for k in ("state_edge", "state_time", "state_transform", "col_query"):
        np.testing.assert_array_equal(ea[k], eb[k])
    text_a = output_paths(a)[1].read_text()
    assert text_a == output_paths(b)[1].read_text() and len(text_a.splitlines()) == 13
