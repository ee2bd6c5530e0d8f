"""Readings that Blender's importer and pybvh allow (issue 15).

``End Site`` followed by a name, 3ds Max Biped joint names with spaces
(written back verbatim, see :func:`dodge.motion.bvh.write_bvh`), and a
write into a missing folder refused instead of creating it.
"""
from __future__ import annotations

import numpy as np
import pytest

from dodge.motion.bvh import load_bvh, parse_bvh_text, write_bvh

from .test_bvh import _BASE_TEXT, edit

BIPED = """HIERARCHY
ROOT Bip01
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Bip01 R Thigh
\t{
\t\tOFFSET -10 -5 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tJOINT Bip01  R Calf
\t\t{
\t\t\tOFFSET 0 -40 0
\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\tEnd Site Bip01 R Toe0Nub
\t\t\t{
\t\t\t\tOFFSET 0 -40 5
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.0333333
1 90 2 10 20 30 5 6 7 8 9 10
2 91 3 11 21 31 6 7 8 9 10 11
"""


def test_end_site_with_a_name_is_read_like_blender():
    named = parse_bvh_text(edit(L10="\t\tEnd Site Spine_end"))
    plain = parse_bvh_text(_BASE_TEXT)
    np.testing.assert_array_equal(named.skeleton.end_sites, plain.skeleton.end_sites)
    np.testing.assert_array_equal(named.positions(), plain.positions())


def test_names_with_spaces_round_trip(tmp_path):
    c = parse_bvh_text(BIPED)
    # words are joined by one space, as Blender's importer does
    assert c.skeleton.names == ("Bip01", "Bip01 R Thigh", "Bip01 R Calf")
    write_bvh(c, tmp_path / "biped.bvh")
    assert "JOINT Bip01 R Thigh\n" in (tmp_path / "biped.bvh").read_text()
    back = load_bvh(tmp_path / "biped.bvh")
    assert back.skeleton.names == c.skeleton.names
    np.testing.assert_allclose(back.positions(), c.positions(), atol=1e-4)
    np.testing.assert_allclose(back.positions(end_sites=True)[1],
                               c.positions(end_sites=True)[1], atol=1e-4)


@pytest.mark.parametrize("bad", ["Bip01\tR", "Bip01  R", " Bip01", "Bip01 ", "Bi{p", ""])
def test_names_that_would_not_read_back_are_refused(tmp_path, bad):
    c = parse_bvh_text(BIPED)
    sk = c.skeleton
    from dodge.motion.skeleton import Skeleton
    sk2 = Skeleton((sk.names[0], bad, sk.names[2]), sk.parents, sk.offsets, sk.end_sites,
                   sk.rot_orders, sk.pos_orders)
    with pytest.raises(ValueError, match="cannot be written to BVH"):
        write_bvh(c.replace(skeleton=sk2), tmp_path / "x.bvh")
    assert not list(tmp_path.iterdir())


def test_write_into_missing_folder_is_refused(tmp_path):
    c = parse_bvh_text(_BASE_TEXT)
    target = tmp_path / "nonexistent" / "x.bvh"
    with pytest.raises(FileNotFoundError, match="does not exist"):
        c.to_bvh(target)
    assert not (tmp_path / "nonexistent").exists()
