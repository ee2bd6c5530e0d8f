"""The committed notebooks: valid, without outputs, offline, each ending in its own checks.

Issue 7: the notebooks are executed by the README's test command (nbmake,
``--nbmake`` in ``pyproject.toml``); this module checks what execution cannot:
that what is committed carries no outputs or execution counts (outputs would
go stale and bloat diffs), that no cell fetches anything from the network
(everything must work offline), and that each notebook ends with a checks
section that asserts its results.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
EXPECTED = ["01-quickstart", "02-real-data", "03-paper-experiment", "04-batch-and-coverage",
            "05-inside-the-engine"]


def test_the_five_notebooks_exist():
    assert [p.stem for p in NOTEBOOKS] == EXPECTED


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_committed_without_outputs(path):
    nb = json.loads(path.read_text(encoding="utf-8"))
    assert nb.get("nbformat") == 4
    for i, cell in enumerate(nb["cells"]):
        if cell["cell_type"] != "code":
            continue
        assert not cell.get("outputs"), f"{path.name} cell {i} has outputs: clear them"
        assert cell.get("execution_count") is None, f"{path.name} cell {i} has an execution count"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_offline_and_self_checking(path):
    nb = json.loads(path.read_text(encoding="utf-8"))
    code = ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]
    src = "\n".join(code)
    assert not re.search(r"https?://|urlopen|requests\.|pip install", src), \
        f"{path.name}: a cell reaches the network"
    assert "assert " in code[-1], f"{path.name}: the last cell must check the results"
    assert "plt.show()" not in src or "%matplotlib inline" in src
