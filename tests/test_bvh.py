"""BVH reader and writer: hand-computed goldens, real CMU files, pybvh as oracle,
round trips and a corpus of malformed files (each with its line number)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dodge.errors import BVHError
from dodge.motion import quat as Q
from dodge.motion.bvh import load_bvh, parse_bvh_text, write_bvh
from dodge.motion.skeleton import Clip, Skeleton

DATA = Path(__file__).parent / "data"
BOXING_NAMES = ["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg",
                "RightLeg", "RightFoot", "RightToeBase", "Spine", "Spine1", "Neck1", "Head",
                "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "RightShoulder", "RightArm",
                "RightForeArm", "RightHand"]
BOXING = {"box-1.bvh": 2795, "box-2.bvh": 2709, "box-3.bvh": 2418}


def close(a, b, tol, what=""):
    """One tolerance helper: prints where the arrays differ."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    assert a.shape == b.shape, f"{what}: shape {a.shape} != {b.shape}"
    err = np.abs(a - b)
    bad = np.argwhere(err > tol)
    at = tuple(int(i) for i in np.unravel_index(err.argmax(), err.shape))
    assert bad.size == 0, (f"{what}: {len(bad)} entries differ by more than {tol}; "
                           f"max {err.max():.3g} at {at}")


# ----------------------------------------------------------------- goldens

def test_golden_xyz_order():
    c = load_bvh(DATA / "xyz_order.bvh")
    assert c.name == "xyz_order" and c.fps == 2.0 and c.n_frames == 3
    assert c.skeleton.rot_orders == ("XYZ", "XYZ") and c.skeleton.pos_orders == ("XYZ", "")
    pos, site = c.positions(end_sites=True)
    close(pos, [[[0, 0, 0], [0, 1, 0]], [[1, 2, 3], [1, 2, 4]], [[0, 0, 0], [0, 0, 1]]], 1e-6,
          "joints")
    close(site[:, 1], [[0, 1, 1], [1, 1, 4], [1, 0, 1]], 1e-6, "end site")
    assert np.isnan(site[:, 0]).all()


def test_golden_yxz_order_and_zero_channels():
    c = load_bvh(DATA / "yxz_order.bvh")
    sk = c.skeleton
    assert c.fps == 25.0 and sk.names == ("Root", "B", "C")
    assert sk.rot_orders == ("YXZ", "YXZ", "") and sk.pos_orders == ("ZXY", "", "")
    pos, site = c.positions(end_sites=True)
    close(pos, [[[0, 0, 0], [0, -1, 0], [1, -1, 0]], [[0, 0, 5], [0, 0, 6], [1, 0, 6]]], 1e-6)
    close(site[:, 2], [[1, -1, 1], [1, 1, 6]], 1e-6, "end site")
    close(c.rotations[:, 2], [[1, 0, 0, 0]] * 2, 0, "joint without channels")


def test_golden_child_position_channels_and_partial_rotations():
    c = load_bvh(DATA / "child_pos.bvh")
    sk = c.skeleton
    assert c.fps == 30.0
    assert sk.rot_orders == ("ZYX", "Z", "X", "ZX") and sk.pos_orders == ("", "XYZ", "", "")
    close(c.root_pos, [[0, 1, 0]] * 2, 0, "root without position channels = its OFFSET")
    assert c.translations is not None
    close(c.translations[:, 1], [[0, 0.5, 0], [2, 0, 0]], 1e-7, "channels replace the OFFSET")
    close(c.translations[:, 2:], np.broadcast_to(sk.offsets[2:], (2, 2, 3)), 0)
    pos, site = c.positions(end_sites=True)
    close(pos, [[[0, 1, 0], [0, 1.5, 0], [1, 1.5, 0], [1, 2.5, 0]],
                [[0, 1, 0], [0, 1, -2], [0, 2, -2], [1, 2, -2]]], 1e-6)
    close(site[:, 3], [[2, 2.5, 0], [2, 2, -2]], 1e-6, "end site")


def test_golden_crlf_tabs_short_frame_time():
    raw = (DATA / "crlf_tabs.bvh").read_bytes()
    assert b"\r\n" in raw and b"\t" in raw and b"Frame Time:\t.0083333" in raw
    c = load_bvh(DATA / "crlf_tabs.bvh", scale=0.5)
    assert c.fps == 120.0 and c.skeleton.names == ("Hips", "Head")
    pos, site = c.positions(end_sites=True)
    close(pos[:, 1], np.array([[3, 0, 0], [1, -2, 0], [1, 2, 0]]) * 0.5, 1e-6)
    close(c.root_pos, [[0.5, 0, 0]] * 3, 1e-7)
    close(site[:, 1], np.array([[3.5, 0, 0], [1, -2.5, 0], [1, 2.5, 0]]) * 0.5, 1e-6)


def test_bom_and_old_mac_line_ends(tmp_path):
    text = (DATA / "xyz_order.bvh").read_text()
    path = tmp_path / "mac.bvh"
    path.write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r").encode())
    close(load_bvh(path).positions(), load_bvh(DATA / "xyz_order.bvh").positions(), 0)


def test_fps_rounding_only_when_close():
    base = (DATA / "xyz_order.bvh").read_text()
    assert parse_bvh_text(base.replace("0.5", "0.016667")).fps == 60.0
    assert parse_bvh_text(base.replace("0.5", "0.0083333")).fps == 120.0
    assert parse_bvh_text(base.replace("0.5", "0.03")).fps == pytest.approx(100 / 3)


def test_bad_scale():
    with pytest.raises(ValueError, match="scale"):
        load_bvh(DATA / "xyz_order.bvh", scale=0)


# ----------------------------------------------------------------- real files

@pytest.mark.realdata
@pytest.mark.parametrize("fname", sorted(BOXING))
def test_boxing_files_parse_and_match_pybvh(boxing, fname):
    pybvh = pytest.importorskip("pybvh")
    c = load_bvh(boxing / fname, scale=0.01)
    assert c.n_frames == BOXING[fname] and c.fps == 60.0
    assert list(c.skeleton.names) == BOXING_NAMES
    assert c.translations is None
    ref = pybvh.read_bvh_file(str(boxing / fname))
    assert ref.joint_names == BOXING_NAMES
    close(c.positions(), ref.joint_positions(centered="world") * 0.01, 1e-5, f"{fname} FK")


@pytest.mark.realdata
@pytest.mark.parametrize("sub,fname,frames,scale", [
    ("cmu-77-duck", "77_09.bvh", 988, 0.05644),
    ("cmu-76-avoid", "76_03.bvh", 1082, 0.05644),
    ("cmu-16-walk", "16_01.bvh", 322, 1.0),
    ("cmu-16-walk", "16_35.bvh", None, 1.0),
])
def test_cmu_files_parse_and_match_pybvh(mocap, sub, fname, frames, scale):
    pybvh = pytest.importorskip("pybvh")
    c = load_bvh(mocap / sub / fname, scale=scale)
    ref = pybvh.read_bvh_file(str(mocap / sub / fname))
    assert c.fps == 120.0 and c.skeleton.n_joints == 31
    assert c.n_frames == (frames or ref.frame_count)
    assert list(c.skeleton.names) == ref.joint_names
    if sub == "cmu-77-duck":  # mixed CRLF/LF and Z X Y arms
        assert "ZXY" in c.skeleton.rot_orders
    close(c.positions(), ref.joint_positions(centered="world") * scale, 1e-5, f"{fname} FK")


def _assert_same_motion(a: Clip, b: Clip, tol=1e-4):
    assert a.skeleton.names == b.skeleton.names and a.n_frames == b.n_frames
    assert a.skeleton.rot_orders == b.skeleton.rot_orders
    assert a.skeleton.pos_orders == b.skeleton.pos_orders
    assert a.fps == pytest.approx(b.fps, rel=1e-6)
    close(a.skeleton.offsets, b.skeleton.offsets, tol, "offsets")
    close(np.nan_to_num(a.skeleton.end_sites, nan=7), np.nan_to_num(b.skeleton.end_sites, nan=7),
          tol, "end sites")
    close(a.root_pos, b.root_pos, tol, "root_pos")
    close(Q.Q2R(a.rotations), Q.Q2R(b.rotations), tol, "rotation matrices")
    assert (a.translations is None) == (b.translations is None)
    if a.translations is not None:
        close(a.translations, b.translations, tol, "translations")
    close(a.positions(), b.positions(), tol, "FK")


@pytest.mark.realdata
@pytest.mark.parametrize("rel,scale", [("cmu-boxing/box-1.bvh", 0.01),
                                       ("cmu-boxing/box-3.bvh", 0.01),
                                       ("cmu-77-duck/77_09.bvh", 0.05644),
                                       ("cmu-16-walk/16_02.bvh", 1.0)])
def test_round_trip_real(mocap, tmp_path, rel, scale):
    a = load_bvh(mocap / rel, scale=scale)
    out = tmp_path / "rt.bvh"
    write_bvh(a, out, scale=scale)
    _assert_same_motion(a, load_bvh(out, scale=scale))
    # read at scale 1 both: the written file is in the original file units
    close(load_bvh(out).skeleton.offsets, load_bvh(mocap / rel).skeleton.offsets, 1e-5,
          "file units")


@pytest.mark.parametrize("fname", ["xyz_order.bvh", "yxz_order.bvh", "child_pos.bvh",
                                   "crlf_tabs.bvh"])
def test_round_trip_goldens(tmp_path, fname):
    a = load_bvh(DATA / fname, scale=0.01)
    out = tmp_path / fname
    a.to_bvh(out, scale=0.01, precision=8)
    b = load_bvh(out, scale=0.01)
    _assert_same_motion(a, b, 1e-6)


_ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "Z", "X", "ZX", "YZ", "XY", ""]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.sampled_from(_ORDERS), min_size=1, max_size=5), st.integers(0, 2**31 - 1),
       st.sampled_from(["", "XYZ", "ZXY"]))
def test_round_trip_random_orders(tmp_path_factory, orders, seed, child_pos):
    rng = np.random.default_rng(seed)
    J, F = len(orders), 4
    parents, chain = [-1], [0]  # depth-first order, as a BVH file stores joints
    for j in range(1, J):
        k = int(rng.integers(0, len(chain)))
        parents.append(chain[k])
        chain = chain[:k + 1] + [j]
    rot = np.zeros((F, J, 4))
    for j, o in enumerate(orders):
        q = np.tile([1.0, 0, 0, 0], (F, 1))
        for a in o:
            q = Q.multiply(q, Q.axis_angle(a, rng.uniform(-3, 3, F)))
        rot[:, j] = q
    pos_orders = ("XYZ",) + tuple(child_pos if j == J - 1 else "" for j in range(1, J))
    sk = Skeleton([f"j{j}" for j in range(J)], parents, rng.normal(size=(J, 3)),
                  rot_orders=tuple(orders), pos_orders=pos_orders)
    tr = None
    if J > 1 and child_pos:
        tr = np.repeat(sk.offsets[None], F, 0) + 0
        tr[:, J - 1] = rng.normal(size=(F, 3))
    root = rng.normal(size=(F, 3))
    if tr is not None:
        tr[:, 0] = root  # the data model: the root row holds the root's channels
    a = Clip("r", 30, sk, root, rot, tr)
    out = tmp_path_factory.mktemp("rt") / "r.bvh"
    write_bvh(a, out, precision=9)
    _assert_same_motion(a, load_bvh(out), 1e-5)


def test_write_non_depth_first_order_reads_back_by_name(tmp_path):
    sk = Skeleton(["r", "a", "b", "a1"], [-1, 0, 0, 1], [[0, 0, 0], [1, 0, 0], [0, 1, 0],
                                                         [0, 0, 1]])
    rng = np.random.default_rng(3)
    rot = Q.normalize(rng.normal(size=(5, 4, 4)))
    a = Clip("o", 10, sk, rng.normal(size=(5, 3)), rot)
    write_bvh(a, tmp_path / "o.bvh")
    b = load_bvh(tmp_path / "o.bvh")
    assert b.skeleton.names == ("r", "a", "a1", "b")
    perm = [sk.index(n) for n in b.skeleton.names]
    close(b.positions(), a.positions()[:, perm], 1e-5)


def test_write_scale_divides(tmp_path):
    a = load_bvh(DATA / "xyz_order.bvh")
    write_bvh(a, tmp_path / "cm.bvh", scale=0.01)
    b = load_bvh(tmp_path / "cm.bvh")
    close(b.skeleton.offsets, a.skeleton.offsets * 100, 1e-4)
    close(b.root_pos, a.root_pos * 100, 1e-4)


def test_write_is_atomic(tmp_path, monkeypatch):
    a = load_bvh(DATA / "xyz_order.bvh")
    out = tmp_path / "keep.bvh"
    out.write_text("old contents")

    def boom(*args):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        write_bvh(a, out)
    assert out.read_text() == "old contents"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.bvh"]


def test_write_refuses_unrepresentable(tmp_path):
    a = load_bvh(DATA / "child_pos.bvh")
    rot = a.rotations.copy()
    rot[:, 2] = Q.axis_angle("Y", np.full(2, 0.5))  # Hinge has only an X channel
    with pytest.raises(ValueError, match="Hinge"):
        write_bvh(a.replace(rotations=rot), tmp_path / "x.bvh")
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------- malformed corpus

_BASE_TEXT = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
\tJOINT Spine
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Zrotation Yrotation Xrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 5 0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.033333
0 90 0 0 0 0 0 0 0
1 90 0 0 0 0 0 0 0
"""
BASE = _BASE_TEXT.split("\n")


def edit(**repl):
    """BASE with 1-based lines replaced (value None deletes, a list inserts several)."""
    lines = list(BASE)
    for k in sorted((int(k[1:]) for k in repl), reverse=True):
        v = repl[f"L{k}"]
        lines[k - 1:k] = [] if v is None else (v if isinstance(v, list) else [v])
    return "\n".join(lines)


def _deep(n):
    rot = "CHANNELS 3 Zrotation Yrotation Xrotation"
    lines = ["HIERARCHY", "ROOT J0", "{", "OFFSET 0 0 0", rot]
    for i in range(1, n):
        lines += [f"JOINT J{i}", "{", "OFFSET 0 1 0", rot]
    lines += ["}"] * n + ["MOTION", "Frames: 1", "Frame Time: 0.1", " ".join(["0"] * 3 * n)]
    return "\n".join(lines)


CASES = [  # id, text (str or bytes), line, reason fragment
    ("missing-hierarchy", edit(L1="HIERARCH"), 1, "missing HIERARCHY"),
    ("missing-root", edit(L2="JOINT Hips"), 2, "missing ROOT"),
    ("unclosed-brace", edit(L14=None), 15, "unbalanced braces"),
    ("extra-brace", edit(L15=["}", "}"]), 16, "unbalanced braces"),
    ("offset-text", edit(L8="\t\tOFFSET 0 ten 0"), 8, "'ten' is not a number"),
    ("offset-count", edit(L8="\t\tOFFSET 0 10"), 8, "needs 3 numbers, got 2"),
    ("offset-nan", edit(L8="\t\tOFFSET 0 nan 0"), 8, "not finite"),
    ("missing-offset", edit(L8=None), 9, "no OFFSET"),
    ("unknown-channel", edit(L9="\t\tCHANNELS 3 Zrotation Yrotation Wrotation"), 9,
     "unknown channel 'Wrotation'"),
    ("channel-count", edit(L9="\t\tCHANNELS 2 Zrotation Yrotation Xrotation"), 9,
     "channel count mismatch"),
    ("channel-count-text", edit(L9="\t\tCHANNELS three Zrotation"), 9, "not a non-negative"),
    ("channel-twice", edit(L9="\t\tCHANNELS 2 Zrotation Zrotation"), 9, "appears twice"),
    ("duplicate-joint", edit(L6="\tJOINT Hips"), 6, "duplicate joint name 'Hips'"),
    ("second-root", edit(L15=["}", "ROOT B", "{"]), 16, "second ROOT"),
    ("unknown-token", edit(L7=["\t{", "\tSCALE 2"]), 8, "unexpected 'SCALE'"),
    ("end-site-no-offset", edit(L12=None), 12, "End Site of 'Spine' has no OFFSET"),
    ("missing-motion", "\n".join(BASE[:15]), 15, "missing MOTION"),
    ("missing-frames", edit(L17="Frame: 2"), 17, "expected 'Frames: <count>'"),
    ("frames-text", edit(L17="Frames: two"), 17, "not a non-negative integer"),
    ("frames-negative", edit(L17="Frames: -3"), 17, "not a non-negative integer"),
    ("frames-zero", edit(L17="Frames: 0"), 17, "empty MOTION"),
    ("frames-eof", "\n".join(BASE[:16]), 16, "missing 'Frames: <count>'"),
    ("frame-time-zero", edit(L18="Frame Time: 0"), 18, "positive"),
    ("frame-time-negative", edit(L18="Frame Time: -0.1"), 18, "positive"),
    ("frame-time-text", edit(L18="Frame Time: fast"), 18, "not a number"),
    ("frame-time-inf", edit(L18="Frame Time: inf"), 18, "not finite"),
    ("frame-time-missing", edit(L18="0 90 0 0 0 0 0 0 0"), 18, "expected 'Frame Time"),
    ("row-short", edit(L20="1 90 0 0 0 0 0 0"), 20, "frame 1 has 8 values, expected 9"),
    ("row-long", edit(L19="0 90 0 0 0 0 0 0 0 0"), 19, "frame 0 has 10 values"),
    ("fewer-rows", edit(L17="Frames: 3"), 20, "Frames says 3 but the file has 2"),
    ("more-rows", edit(L17="Frames: 1"), 20, "more motion rows than Frames: 1"),
    ("value-text", edit(L19="0 90 0 0 x 0 0 0 0"), 19, "value 'x' is not a number"),
    ("value-nan", edit(L20="1 90 0 0 NaN 0 0 0 0"), 20, "'NaN' is not finite"),
    ("value-inf", edit(L19="0 90 0 -inf 0 0 0 0 0"), 19, "not finite"),
    ("value-overflow", edit(L20="1 90 0 0 1e999 0 0 0 0"), 20, "not finite"),
    ("value-hex", edit(L19="0 90 0 0x10 0 0 0 0 0"), 19, "'0x10' is not a number"),
    ("non-utf8", edit(L6="\tJOINT Sp\udcffine").encode("utf-8", "surrogateescape"), 6,
     "not UTF-8"),
    ("truncated-hierarchy", "\n".join(BASE[:10]), 10, "ends early"),
    ("truncated-row", "\n".join(BASE[:19] + ["1 90 0 0"]), 20, "frame 1 has 4 values"),
    ("empty", "", 1, "empty file"),
    ("blank", "\n  \n\t\n", 1, "empty file"),
    ("too-deep", _deep(300), 6 + 4 * 255, "nested deeper than 256"),
    ("huge-frames", edit(L17="Frames: 100000000000000000000000000000"), 20, "truncated MOTION"),
    ("no-channels", edit(L5="\tCHANNELS 0", L9="\t\tCHANNELS 0"), 16, "no channels"),
]


@pytest.mark.parametrize("text,line,reason", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_malformed(tmp_path, text, line, reason):
    path = tmp_path / "bad.bvh"
    if isinstance(text, str):
        path.write_text(text, encoding="utf-8")
    else:
        path.write_bytes(text)
    with pytest.raises(BVHError) as ei:
        load_bvh(path)
    e = ei.value
    assert e.line == line, f"line {e.line} != {line}: {e}"
    assert reason in e.reason, e.reason
    assert str(e).startswith(f"{path}:{line}: ")
    assert e.path == str(path)


def test_malformed_crlf_keeps_line_numbers(tmp_path):
    path = tmp_path / "bad.bvh"
    path.write_bytes(edit(L19="0 90 0 0 x 0 0 0 0").replace("\n", "\r\n").encode())
    with pytest.raises(BVHError) as ei:
        load_bvh(path)
    assert ei.value.line == 19


def test_base_of_corpus_is_valid():
    c = parse_bvh_text("\n".join(BASE))
    assert c.n_frames == 2 and c.fps == 30.0 and c.skeleton.names == ("Hips", "Spine")
    assert parse_bvh_text(_deep(256)).skeleton.n_joints == 256


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 3),
                          st.sampled_from(["", "{", "}", "\n", " ", "\t", "\r", "x", "-", ".",
                                           "0", "9", "e", "nan", "\x00", "JOINT", "End Site",
                                           "OFFSET", "CHANNELS 3", "Frames:", "é"])),
                min_size=1, max_size=4))
def test_fuzzed_files_raise_only_bvherror(edits):
    """Random edits of a valid file: it loads, or raises BVHError with a line."""
    text = "\n".join(BASE)
    for pos, cut, ins in edits:
        pos %= len(text) + 1
        text = text[:pos] + ins + text[pos + cut:]
    try:
        c = parse_bvh_text(text, path="fuzz.bvh")
    except BVHError as e:
        assert e.line is not None and 1 <= e.line <= text.count("\n") + 2, str(e)
        assert str(e).startswith(f"fuzz.bvh:{e.line}: ")
    else:
        assert np.isfinite(c.rotations).all() and np.isfinite(c.root_pos).all()
