"""A new user's own data (issue 15): unit sanity, mirrored sets without
``retarget_to``, unannotated clips."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from dodge.annotations import NO_DODGES
from dodge.motion.bvh import load_bvh
from dodge.motion.units import UnitWarning, check_units, standing_height
from dodge.motionset import load_motion_set


@pytest.fixture(autouse=True)
def fresh_unit_warnings(monkeypatch):
    """Unit warnings show once per clip and process: start each test afresh."""
    import dodge.motion.units as U
    monkeypatch.setattr(U, "_WARNED", set())


@pytest.mark.realdata
def test_wrong_scale_warns_naming_scale(boxing):
    with pytest.warns(UnitWarning, match=r"standing height 131 m .*--scale 0.01"):
        load_bvh(boxing / "box-1.bvh")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c = load_bvh(boxing / "box-1.bvh", scale=0.01)
    assert 0.5 < standing_height(c) < 2.5
    tiny = c.replace(name="tiny", root_pos=c.root_pos * 0.01,
                     skeleton=c.skeleton.with_offsets(c.skeleton.offsets * 0.01))
    with pytest.warns(UnitWarning, match=r"tiny: standing height 0.0131 m.*--scale"):
        check_units(tiny)


@pytest.mark.realdata
def test_cmu_asf_units_are_suggested(mocap):
    with pytest.warns(UnitWarning, match=r"--scale 0.05644"):
        load_bvh(mocap / "cmu-77-duck" / "77_09.bvh")


@pytest.mark.realdata
def test_mirror_without_retarget_keeps_one_skeleton(boxing):
    from dodge.graph.build import build_graph
    plain = load_motion_set([boxing / "box-1.bvh"], boxing / "annotations.json", scale=0.01)
    ms = load_motion_set([boxing / "box-1.bvh"], boxing / "annotations.json", scale=0.01,
                         mirror=True)
    assert ms.names == ("box-1", "box-1-mirror") and ms.skeleton is not None
    np.testing.assert_array_equal(ms.clip("box-1-mirror").skeleton.offsets,
                                  plain.skeleton.offsets)
    # the mirrored motion is still the mirror: the hands swap sides
    from dodge.motion.ops import mirror_map
    mm = mirror_map(plain.skeleton)
    pos, mpos = plain.clips[0].positions(), ms.clip("box-1-mirror").positions()
    err = np.abs(mpos[:, :, 0] + pos[:, mm, 0])
    assert np.median(err) < 0.03
    g = build_graph(ms.__class__(ms.clips, ms.annotations.restrict(ms.names)))
    assert g.summary()["dodges_kept"] > 0


def test_no_dodges_warns_how_to_annotate(synthetic_set):
    from dodge.graph.build import build_graph
    from dodge.motionset import MotionSet
    bare = MotionSet(synthetic_set.clips[:1])
    with pytest.warns(UserWarning, match="dodge annotate"):
        g = build_graph(bare)
    assert g.summary()["dodges_kept"] == 0
    assert "-a FILE" in NO_DODGES
