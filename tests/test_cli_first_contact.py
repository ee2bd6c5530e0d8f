"""The command line as scripts drive it (issue 15): --version, --json, --quiet,
one spelling per option (old spellings still work), grids in `dodge build`,
unannotated data, optional extras checked before any work."""
from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from dodge.cli import main
from dodge.graph.io import load_graph


@pytest.fixture(autouse=True)
def fresh_unit_warnings(monkeypatch):
    """Unit warnings show once per clip and process: start each test afresh."""
    import dodge.motion.units as U
    monkeypatch.setattr(U, "_WARNED", set())


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    from importlib.metadata import version
    assert capsys.readouterr().out.strip() == f"dodge {version('dodge')}"


def test_info_json_and_quiet(capsys):
    assert main(["info", "--synthetic", "--json"]) == 0
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert doc["command"] == "info" and doc["status"] == 0 and doc["dodges"] > 0
    assert all(c["height_ok"] for c in doc["clips"]) and "standing height" in cap.err
    assert main(["info", "--synthetic", "--quiet"]) == 0
    assert capsys.readouterr().out == ""


def test_build_saves_grids_and_json(tmp_path, capsys):
    out = tmp_path / "g.dodge"
    assert main(["build", "--synthetic", "-o", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    g = load_graph(out)
    a = g.arrays
    for k in ("grid_node_offsets", "grid_cells", "grid_cell_offsets", "grid_cell_paths"):
        assert k in a, k
    assert len(a["grid_node_offsets"]) == g.n_nodes + 1
    assert doc["grid_cells"] == len(a["grid_cells"]) > 0
    assert np.all(np.diff(a["grid_node_offsets"]) >= 0)
    assert a["grid_cell_offsets"][-1] == len(a["grid_cell_paths"]) > 0
    # the saved grids are those of build_grids on the same graph
    from dodge.search.grid import build_grids
    g2 = load_graph(out)
    keys = [k for k in g2.arrays if k.startswith(("grid_", "gpath_"))]
    for k in keys:
        del g2.arrays[k]
    build_grids(g2)
    for k in keys:
        np.testing.assert_array_equal(g2.arrays[k], a[k], err_msg=k)


@pytest.mark.realdata
def test_unannotated_build_and_demo_say_how_to_annotate(boxing, tmp_path, capsys):
    f = str(boxing / "box-1.bvh")
    assert main(["demo", f, "--scale", "0.01", "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err
    assert "dodge annotate" in err and "reshape" not in err
    assert not (tmp_path / "d").exists()
    assert main(["build", f, "--scale", "0.01", "--prune", "none"]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "dodge annotate" in err


@pytest.mark.realdata
def test_missing_scale_warns_in_one_line(boxing, capsys):
    assert main(["info", str(boxing / "box-1.bvh")]) == 0
    err = capsys.readouterr().err
    line = [ln for ln in err.splitlines() if "standing height" in ln]
    assert len(line) == 1 and line[0].startswith("dodge info: warning:") and "--scale" in line[0]


def test_deprecated_spellings_still_work(capsys):
    from dodge.cli import build_parser
    p = build_parser()
    a = p.parse_args(["demo", "--bvh", "x.bvh", "y.bvh", "-n", "7"])
    assert a.files_old == ["x.bvh", "y.bvh"] and a.n == 7
    err = capsys.readouterr().err
    assert "--bvh is deprecated" in err and "-n is deprecated, write --random N" in err
    b = p.parse_args(["demo", "x.bvh", "--random", "7"])
    assert b.files == ["x.bvh"] and b.n == 7 and capsys.readouterr().err == ""
    from dodge.cliargs import names_list
    assert names_list(["numba,opencl", "numpy"]) == ["numba", "opencl", "numpy"]


def test_help_texts_name_no_issue_numbers(capsys):
    import re
    from dodge.cli import build_parser
    p = build_parser()
    texts = [p.format_help()]
    sub = next(a for a in p._actions if a.__class__.__name__ == "_SubParsersAction")
    texts += [sp.format_help() for sp in sub.choices.values()]
    for mod in ("batch", "build", "table1", "kernels"):
        m = __import__(f"dodge.bench.{mod}", fromlist=["main"])
        with pytest.raises(SystemExit):
            m.main(["--help"])
        texts.append(capsys.readouterr().out)
    assert not [t for t in texts if re.search(r"issue \d", t, re.IGNORECASE)]


def test_coverage_without_matplotlib_fails_before_scoring(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    rc = main(["coverage", "--out", str(tmp_path / "cov")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "pip install 'dodge[notebooks]'" in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())
