"""Tests of dodge.motionset: MotionSet invariants and load_motion_set
(folders, annotations sources, resampling, mirroring, retargeting)."""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from dodge.annotations import FORMAT, load_annotations
from dodge.errors import AnnotationError
from dodge.motion.bvh import write_bvh
from dodge.motion.skeleton import Clip, Skeleton
from dodge.motionset import MotionSet, load_motion_set

JOINTS = ("Hips", "Spine", "Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot")
PARENTS = [-1, 0, 1, 1, 1, 0, 0]
OFFSETS = np.array([[0, 1, 0], [0, 0.2, 0], [0, 0.5, 0], [0.3, 0.3, 0], [-0.3, 0.3, 0],
                    [0.1, -0.9, 0], [-0.1, -0.9, 0]])


def tiny_clip(name, frames=61, fps=60.0, offsets=OFFSETS, names=JOINTS, seed=0) -> Clip:
    """A small moving clip (random smooth rotations about Y, root walking +Z)."""
    rng = np.random.default_rng(seed)
    sk = Skeleton(names, [-1] + [0] * (len(names) - 1) if names != JOINTS else PARENTS,
                  offsets if names == JOINTS else np.zeros((len(names), 3)))
    t = np.arange(frames) / fps
    ang = 0.3 * np.sin(2 * np.pi * t[:, None] * rng.uniform(0.5, 1.5, len(names)))
    rot = np.zeros((frames, len(names), 4), np.float32)
    rot[..., 0], rot[..., 2] = np.cos(ang / 2), np.sin(ang / 2)
    root = np.stack([np.zeros(frames), np.full(frames, 1.0), 0.5 * t], -1)
    return Clip(name, fps, sk, root, rot)


def ann_doc(**clips):
    return {"format": FORMAT, "clips": clips}


def entry(start, end, kind="duck", joints=("Head", "Spine"), **kw):
    return {"start": start, "end": end, "kind": kind, "joints": list(joints), **kw}


DOC = ann_doc(a={"dodges": [entry(0.1, 0.3, note="slip LEFT"), entry(0.5, 0.7)],
                 "attacks": [entry(0.2, 0.4, "punch", ["RightHand"])]},
              b={"dodges": [entry(0.2, 0.4, "lean-pull")], "attacks": []},
              z={"dodges": [entry(0.1, 0.2)]})


# ----------------------------------------------------------------------------- MotionSet


def test_from_clips_basic_properties():
    a, b = tiny_clip("a"), tiny_clip("b", frames=31, seed=1)
    ms = MotionSet.from_clips([a, b], DOC)
    assert ms.names == ("a", "b") and ms.fps == 60.0 and ms.skeleton is a.skeleton
    assert ms.annotations.clip_names == ("a", "b")            # 'z' dropped
    assert ms.total_frames == 92 and ms.duration == pytest.approx(1.0 + 0.5)
    assert ms.clip("b") is b and ms.clip_index("b") == 1
    with pytest.raises(KeyError, match=r"no clip named 'c'; clips are \['a', 'b'\]"):
        ms.clip("c")
    assert len(ms.actions()) == 4 and len(ms.actions("dodge")) == 3
    assert [x.subtype for x in ms.actions("attack")] == ["punch"]
    off = ms.clip_offsets
    assert off.dtype == np.int32 and list(off) == [0, 61, 92]
    fr = ms.frame_ranges()
    assert fr.dtype == np.int32 and fr.shape == (4, 2)
    assert fr.tolist() == [[6, 18], [30, 42], [12, 24], [12, 24]]
    masks = ms.action_masks("dodge")
    assert [m.shape for m in masks] == [(61,), (31,)]
    assert masks[0].sum() == 13 + 13 and masks[1][12:25].all() and masks[1].sum() == 13
    s = ms.summary()
    json.dumps(s)
    assert (s["clips"], s["frames"], s["dodges"], s["attacks"], s["common_skeleton"]) == (
        2, 92, 3, 1, True)
    assert s["dodge_subtypes"] == {"duck": 2, "lean-pull": 1}
    assert s["per_clip"][1] == {"name": "b", "frames": 31, "duration_s": 0.5, "dodges": 1,
                                "attacks": 0}
    assert "3 dodges" in repr(ms)


def test_skeleton_is_none_when_bone_lengths_differ():
    a = tiny_clip("a")
    b = tiny_clip("b", offsets=OFFSETS * 1.1)
    ms = MotionSet.from_clips([a, b])
    assert ms.skeleton is None and len(ms.annotations) == 0
    c = tiny_clip("c", offsets=OFFSETS + 1e-8)
    assert MotionSet.from_clips([a, c]).skeleton is a.skeleton


@pytest.mark.parametrize("clips, exc, pattern", [
    (list, ValueError, "no clips"),
    (lambda: [tiny_clip("a"), "b"], TypeError, r"clips\[1\] is a str"),
    (lambda: [tiny_clip("a"), tiny_clip("a")], ValueError, r"unique; repeated: \['a'\]"),
    (lambda: [tiny_clip("a"), tiny_clip("b", fps=120)], ValueError,
     r"different frame rates \(a 60, b 120\)"),
    (lambda: [tiny_clip("a"), tiny_clip("b", names=("Hips", "Chest", "H", "L", "R", "F", "G"))],
     ValueError, r"different skeletons.*b: 7 joints \(joint 1 is 'Chest', not 'Spine'\)"),
])
def test_motionset_invariants(clips, exc, pattern):
    with pytest.raises(exc, match=pattern):
        MotionSet.from_clips(clips())


def test_annotations_must_fit_the_clips():
    a = tiny_clip("a", frames=31)                       # 0.5 s: dodge #1 ends at 0.7
    with pytest.raises(AnnotationError, match=r"<dict>: clip 'a' dodge #1: end 0.7 is beyond"):
        MotionSet.from_clips([a], DOC)
    ann = load_annotations(DOC)
    with pytest.raises(AnnotationError, match=r"for clips not in the set: \['b', 'z'\]"):
        MotionSet((tiny_clip("a"),), ann)
    with pytest.raises(TypeError, match="use MotionSet.from_clips"):
        MotionSet((tiny_clip("a"),), DOC)


# ----------------------------------------------------------------------------- loader


@pytest.fixture
def folder(tmp_path):
    """Three tiny BVH files (centimetres) and an annotations file."""
    d = tmp_path / "set"
    d.mkdir()
    for i, n in enumerate(["b", "a", "c"]):
        write_bvh(tiny_clip(n, seed=i), d / f"{n}.bvh", scale=0.01)
    (d / "notes.txt").write_text("not a bvh")
    (d / "annotations.json").write_text(json.dumps(DOC))
    return d


def test_folder_is_sorted_and_annotations_are_checked(folder):
    ms = load_motion_set(folder, folder / "annotations.json", scale=0.01)
    assert ms.names == ("a", "b", "c") and ms.fps == 60
    assert ms.annotations.clip_names == ("a", "b") and ms.annotations.n_dodges == 3
    np.testing.assert_allclose(ms.clip("a").skeleton.offsets, OFFSETS, atol=1e-6)
    assert ms.skeleton is not None
    assert ms.notes[0].startswith("loaded 3 clips from 3 files")
    one = load_motion_set(folder / "b.bvh", folder / "annotations.json", scale=0.01)
    assert one.names == ("b",) and one.annotations.n_dodges == 1


def test_annotation_sources_list_dict_and_duplicates(folder, tmp_path):
    extra = tmp_path / "c.json"
    extra.write_text(json.dumps(ann_doc(c={"attacks": [entry(0.1, 0.2, "punch")]})))
    ms = load_motion_set(folder, [folder / "annotations.json", extra], scale=0.01)
    assert ms.annotations.clip_names == ("a", "b", "c") and ms.annotations.n_attacks == 2
    assert load_motion_set(folder, DOC, scale=0.01).annotations.n_dodges == 3
    with pytest.raises(AnnotationError, match="clip 'a' is annotated in both"):
        load_motion_set(folder, [DOC, folder / "annotations.json"], scale=0.01)
    with pytest.warns(UserWarning, match="cover none of the loaded clips"):
        ms = load_motion_set(folder / "c.bvh", folder / "annotations.json", scale=0.01)
    assert len(ms.annotations) == 0 and any("cover none" in n for n in ms.notes)
    bad = ann_doc(a={"dodges": [entry(0.1, 5.0)]})
    with pytest.raises(AnnotationError, match=r"clip 'a' dodge #0: end 5.0 is beyond"):
        load_motion_set(folder, bad, scale=0.01)


def test_bad_paths(folder, tmp_path):
    with pytest.raises(FileNotFoundError, match="no such file or folder"):
        load_motion_set(tmp_path / "missing.bvh")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no .bvh files in folder"):
        load_motion_set(tmp_path / "empty")
    with pytest.raises(ValueError, match="no BVH paths"):
        load_motion_set([])
    other = tmp_path / "other"
    other.mkdir()
    write_bvh(tiny_clip("a"), other / "a.bvh")
    with pytest.raises(ValueError, match=r"two files give clip name 'a'"):
        load_motion_set([folder, other])


def test_mixed_frame_rates_resample_to_the_first_with_a_warning(tmp_path):
    write_bvh(tiny_clip("a", fps=60), tmp_path / "a.bvh")
    write_bvh(tiny_clip("b", frames=121, fps=120), tmp_path / "b.bvh")
    with pytest.warns(UserWarning, match=r"resampled to the first clip's 60 fps"):
        ms = load_motion_set(tmp_path, DOC)
    assert ms.fps == 60 and ms.clip("b").n_frames == 61
    assert any("resampled ['b'] to 60 fps" in n for n in ms.notes)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ms30 = load_motion_set(tmp_path, DOC, fps=30)
    assert ms30.fps == 30 and [c.n_frames for c in ms30.clips] == [31, 31]
    # times stay seconds: dodge a#1 [0.5, 0.7] is frames 15..21 at 30 fps
    assert ms30.frame_ranges()[1].tolist() == [15, 21]
    with pytest.raises(ValueError, match="fps must be positive"):
        load_motion_set(tmp_path, fps=-1)


def test_topology_mismatch_names_files_and_suggests_retarget(tmp_path):
    write_bvh(tiny_clip("a"), tmp_path / "a.bvh")
    write_bvh(tiny_clip("w", names=("root", "lfemur", "rfemur")), tmp_path / "w.bvh")
    with pytest.raises(ValueError) as ei:
        load_motion_set(tmp_path)
    msg = str(ei.value)
    assert str(tmp_path / "a.bvh") in msg and str(tmp_path / "w.bvh") in msg
    assert "retarget_to" in msg and "joint 0 is 'root', not 'Hips'" in msg


def test_retarget_to_forms(tmp_path):
    write_bvh(tiny_clip("a"), tmp_path / "a.bvh")
    write_bvh(tiny_clip("b", offsets=OFFSETS * 1.2, seed=1), tmp_path / "b.bvh")
    plain = load_motion_set(tmp_path)
    assert plain.skeleton is None and "different rest skeletons" in plain.notes[-1]
    ref_a = plain.clip("a").skeleton
    for target in ("a", "first", plain.clip("a"), ref_a):
        ms = load_motion_set(tmp_path, retarget_to=target)
        assert ms.skeleton is not None
        np.testing.assert_allclose(ms.skeleton.offsets, ref_a.offsets, atol=1e-6)
        assert any("retargeted ['b']" in n for n in ms.notes)
    to_b = load_motion_set(tmp_path, retarget_to="b")
    np.testing.assert_allclose(to_b.skeleton.offsets, OFFSETS * 1.2, atol=1e-6)
    with pytest.raises(ValueError, match=r"retarget_to='q' is not a loaded clip"):
        load_motion_set(tmp_path, retarget_to="q")
    with pytest.raises(TypeError, match="retarget_to must be"):
        load_motion_set(tmp_path, retarget_to=3)


def test_mirror_appends_mirrored_clips_and_annotations(folder):
    ms = load_motion_set(folder, DOC, scale=0.01, mirror=True)
    assert ms.names == ("a", "b", "c", "a-mirror", "b-mirror", "c-mirror")
    assert ms.annotations.n_dodges == 6 and ms.annotations.n_attacks == 2
    m = ms.annotations.for_clip("a-mirror")
    assert m.attacks[0].joints == ("LeftHand",) and m.dodges[0].note == "slip RIGHT"
    assert m.dodges[0].side == "right"
    np.testing.assert_array_equal(m.starts, ms.annotations.for_clip("a").starts)
    pos, mpos = ms.clip("a").positions(), ms.clip("a-mirror").positions()
    right, left = JOINTS.index("RightHand"), JOINTS.index("LeftHand")
    np.testing.assert_allclose(mpos[:, left, 0], -pos[:, right, 0], atol=1e-5)


# ----------------------------------------------------------------------------- real data


@pytest.mark.realdata
def test_boxing_1_and_2_mirrored(boxing):
    from dodge.motion.ops import mirror_name
    ms = load_motion_set([boxing / "box-1.bvh", boxing / "box-2.bvh"],
                         boxing / "annotations.json", scale=0.01, mirror=True)
    assert ms.names == ("box-1", "box-2", "box-1-mirror", "box-2-mirror")
    assert ms.annotations.n_dodges == 2 * (6 + 16) and ms.annotations.n_attacks == 2 * (39 + 37)
    assert ms.total_frames == 2 * (2795 + 2709)
    orig = ms.annotations.restrict(["box-1", "box-2"])
    mirr = ms.annotations.restrict(["box-1-mirror", "box-2-mirror"])
    for a, m in zip(orig, mirr):
        assert m.clip == a.clip + "-mirror" and (m.start, m.end, m.subtype) == (
            a.start, a.end, a.subtype)
        assert m.joints == tuple(mirror_name(j) for j in a.joints)
    hands = {j for a in mirr.attacks for j in a.joints}
    assert {"LeftHand", "RightHand"} <= hands
    sides = [a.side for a in orig.dodges if a.side]
    assert [m.side for m in mirr.dodges if m.side] == [
        {"left": "right", "right": "left"}[s] for s in sides]
    assert sides.count("left") > 0 and sides.count("right") > 0
    assert orig.mirrored().mirrored().actions == orig.actions
    assert mirr.mirrored().actions == orig.actions          # mirroring twice is the identity


@pytest.mark.realdata
def test_boxing_three_clips_share_one_skeleton_only_when_retargeted(boxing):
    ann = boxing / "annotations.json"
    plain = load_motion_set(boxing, ann, scale=0.01)
    assert plain.names == ("box-1", "box-2", "box-3") and plain.skeleton is None
    ms = load_motion_set(boxing, ann, scale=0.01, retarget_to="box-1")
    assert ms.skeleton is not None
    ref = ms.clip("box-1").skeleton.offsets
    for c in ms.clips:
        np.testing.assert_allclose(c.skeleton.offsets, ref, atol=1e-6)
    assert ms.summary()["dodges"] == 40 and ms.summary()["attacks"] == 99
    both = load_motion_set(boxing, ann, scale=0.01, retarget_to="box-1", mirror=True)
    assert both.skeleton is not None and len(both.clips) == 6
    assert both.annotations.n_dodges == 80


@pytest.mark.realdata
def test_boxing_with_cmu_77_is_a_clear_error(boxing, mocap):
    with pytest.raises(ValueError) as ei:
        load_motion_set([boxing / "box-1.bvh", mocap / "cmu-77-duck" / "77_09.bvh"], scale=0.01)
    assert "box-1.bvh" in str(ei.value) and "77_09.bvh" in str(ei.value)
    assert "retarget_to" in str(ei.value)
