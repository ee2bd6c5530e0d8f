"""The README's Python example runs as written (on the CMU boxing files) and gives a real dodge.

Issue 15: the example's ball used to be aimed above the head of the default
pose and came back as an evasion.  The block under "## Using it" is taken
from README.md, its file names pointed at ``$DODGE_MOCAP/cmu-boxing``, and
run in a temporary folder.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).resolve().parent.parent / "README.md"


def _example() -> str:
    text = README.read_text(encoding="utf-8")
    part = text.split("## Using it", 1)[1]
    m = re.search(r"```python\n(.*?)```", part, re.S)
    assert m, "README.md has no ```python block under '## Using it'"
    return m.group(1)


@pytest.mark.realdata
def test_readme_example_gives_a_dodge(boxing, tmp_path, monkeypatch, capsys):
    code = _example()
    for name in ("box-1.bvh", "box-2.bvh", "annotations.json"):
        assert f'"{name}"' in code, name
        code = code.replace(f'"{name}"', repr(str(boxing / name)))
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(code, str(README) + ":Using it", "exec"), ns)
    r = ns["result"]
    assert r.found and r.kind == "dodge", r
    assert r.Va < 1 and np.isfinite(r.dodge_window[0])
    # the ball is aimed at the head of the pose the character stands in, so it would hit
    eng, st = ns["engine"], ns["state"]
    assert np.min(np.linalg.norm(ns["ball"].spheres[:, :3] - ns["head"], axis=1)) < 0.1
    assert eng.prepare(st, ns["ball"])["d_now"] < 0
    assert (tmp_path / "boxing.dodge").is_file() and (tmp_path / "dodge.bvh").is_file()
    assert (tmp_path / "dodge.html").is_file()
    assert "DodgeResult(dodge" in capsys.readouterr().out
