"""The ``dodge`` command line: info, build, errors (issue 2, 3)."""
from __future__ import annotations

import pytest

from dodge.cli import main
from dodge.graph.io import load_graph


def test_info_synthetic(capsys):
    assert main(["info", "--synthetic"]) == 0
    out = capsys.readouterr().out
    assert "synth-1" in out and "fps" in out and "dodge" in out and "standing height" in out


def test_info_real_file(boxing, capsys):
    assert main(["info", str(boxing / "box-1.bvh"), "--scale", "0.01",
                 "-a", str(boxing / "annotations.json")]) == 0
    out = capsys.readouterr().out
    assert "2795 frames @ 60 fps" in out and "21 joints" in out
    assert out.count("dodge ") >= 6


def test_build_writes_a_graph(tmp_path, capsys):
    out = tmp_path / "g.dodge"
    assert main(["build", "--synthetic", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for word in ("transitions", "nodes", "edges", "dodges kept", "SCC", "distance + transitions"):
        assert word in text
    g = load_graph(out)
    assert g.summary()["dodges_kept"] >= 8


def test_bad_input_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    assert main(["info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.bvh" in err and "error" in err
    assert main(["info", str(tmp_path / "missing.bvh")]) == 2


def test_usage_error_exits_2():
    with pytest.raises(SystemExit) as e:
        main(["no-such-command"])
    assert e.value.code == 2
