"""Shared fixtures.

Real-data tests take the ``mocap`` fixture: the folder of CMU motion capture
(``$DODGE_MOCAP``, else ``../shared/mocap`` next to the repository).  When it
is missing they skip with the reason, except under CI (``CI`` set), where a
missing data folder is a failure: real-data tests must run there.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _mocap_dir() -> Path | None:
    env = os.environ.get("DODGE_MOCAP")
    cands = [Path(env)] if env else []
    cands.append(ROOT.parent / "shared" / "mocap")
    for c in cands:
        if (c / "cmu-boxing" / "box-1.bvh").is_file():
            return c
    return None


@pytest.fixture(scope="session")
def mocap() -> Path:
    """Path of the shared mocap folder (see module docstring)."""
    d = _mocap_dir()
    if d is None:
        msg = ("real mocap data not found: set DODGE_MOCAP to the shared/mocap folder "
               "(expected cmu-boxing/box-1.bvh inside)")
        if os.environ.get("CI"):
            pytest.fail("in CI the real data must be present: " + msg)
        pytest.skip(msg)
    return d


@pytest.fixture(scope="session")
def boxing(mocap) -> Path:
    return mocap / "cmu-boxing"


@pytest.fixture(scope="session")
def boxing_set(boxing):
    """box-1 + box-2 with mirrored copies, on box-1's skeleton (metres, 60 fps)."""
    from dodge.motionset import load_motion_set
    return load_motion_set([boxing / "box-1.bvh", boxing / "box-2.bvh"],
                           annotations=boxing / "annotations.json", scale=0.01, mirror=True,
                           retarget_to="box-1")


@pytest.fixture(scope="session")
def boxing_graph(boxing_set):
    """The default motion graph of ``boxing_set`` with its grids (built once per session)."""
    from dodge.graph.build import build_graph
    from dodge.search.grid import build_grids
    g = build_graph(boxing_set)
    build_grids(g)
    return g


@pytest.fixture(scope="session")
def synthetic_set():
    from dodge.datasets import synthetic_boxer
    return synthetic_boxer(seed=0)
