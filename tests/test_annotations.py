"""Tests of dodge.annotations: the dodge-annotations/1 format, its validation
(every error names file, clip and entry), the data model and mirroring."""
from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from dodge.annotations import (
    FORMAT,
    Action,
    Annotations,
    load_annotations,
    mirror_clip_name,
    mirror_note,
    side_from_note,
)
from dodge.errors import AnnotationError
from dodge.motion.skeleton import Clip, Skeleton

JOINTS = ("Hips", "Spine", "Head", "LeftHand", "RightHand")


def tiny_clip(name="c1", frames=61, fps=60.0) -> Clip:
    """A 5-joint clip of ``frames`` frames (duration (frames-1)/fps s)."""
    sk = Skeleton(JOINTS, [-1, 0, 1, 1, 1],
                  [[0, 1, 0], [0, 0.2, 0], [0, 0.5, 0], [0.3, 0.3, 0], [-0.3, 0.3, 0]])
    rot = np.zeros((frames, len(JOINTS), 4), np.float32)
    rot[..., 0] = 1
    return Clip(name, fps, sk, np.zeros((frames, 3), np.float32), rot)


def dodge(start, end, **kw):
    e = {"start": start, "end": end, "kind": "duck", "joints": ["Head", "Spine"]}
    e.update(kw)
    return e


def punch(start, end, **kw):
    e = {"start": start, "end": end, "kind": "punch", "joints": ["RightHand"]}
    e.update(kw)
    return e


def doc(**clips):
    return {"format": FORMAT, "clips": clips}


def good_doc():
    return doc(c1={"dodges": [dodge(0.1, 0.3, grade="strong", note="slip LEFT 10cm"),
                              dodge(0.5, 0.7)],
                   "attacks": [punch(0.2, 0.4), punch(0.35, 0.45)]},
               c2={"dodges": [], "attacks": [punch(0.0, 0.1)]})


def write(tmp_path, text, name="ann.json"):
    p = tmp_path / name
    p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
    return p


# ----------------------------------------------------------------------------- valid input


def test_good_document_loads_with_counts_order_and_arrays():
    ann = load_annotations(good_doc())
    assert len(ann) == 5 and ann.n_dodges == 2 and ann.n_attacks == 3
    assert ann.clip_names == ("c1", "c2")
    assert [(a.clip, a.kind, a.index) for a in ann] == [
        ("c1", "dodge", 0), ("c1", "dodge", 1), ("c1", "attack", 0), ("c1", "attack", 1),
        ("c2", "attack", 0)]
    assert ann.starts.dtype == np.float64 and ann.ends.dtype == np.float64
    np.testing.assert_array_equal(ann.starts, [0.1, 0.5, 0.2, 0.35, 0.0])
    np.testing.assert_array_equal(ann.ends, [0.3, 0.7, 0.4, 0.45, 0.1])
    np.testing.assert_array_equal(ann.is_dodge, [True, True, False, False, False])
    assert ann.clip_ids.dtype == np.int32 and list(ann.clip_ids) == [0, 0, 0, 0, 1]
    assert ann.indices.dtype == np.int32 and list(ann.indices) == [0, 1, 0, 1, 0]
    assert ann.joint_offsets.dtype == np.int32 and list(ann.joint_offsets) == [0, 2, 4, 5, 6, 7]
    assert ann.joint_names[:3] == ("Head", "Spine", "Head")
    with pytest.raises(ValueError):
        ann.starts[0] = 1.0
    first = ann[0]
    assert (first.subtype, first.grade, first.note, first.side) == (
        "duck", "strong", "slip LEFT 10cm", "left")
    assert ann.for_clip("c2").n_attacks == 1 and len(ann.for_clip("nope")) == 0
    assert ann.counts() == {"c1": {"dodges": 2, "attacks": 2}, "c2": {"dodges": 0, "attacks": 1}}
    assert ann.select("attack", "c1") == ann.attacks[:2]
    with pytest.raises(ValueError, match="kind must be"):
        ann.select("kick")


def test_joint_indices_csr_against_skeleton():
    ann = load_annotations(good_doc())
    off, vals = ann.joint_indices(tiny_clip().skeleton)
    assert vals.dtype == np.int32
    assert list(vals[off[0]:off[1]]) == [2, 1]       # Head, Spine
    assert list(vals[off[2]:off[3]]) == [4]          # RightHand
    other = Skeleton(("Hips", "Head"), [-1, 0], np.zeros((2, 3)))
    with pytest.raises(AnnotationError, match="unknown joint 'Spine'"):
        ann.joint_indices(other)


def test_touching_dodges_and_overlapping_attacks_are_fine():
    d = doc(c1={"dodges": [dodge(0.1, 0.3), dodge(0.3, 0.5)],
                "attacks": [punch(0.1, 0.3), punch(0.2, 0.4)]})
    assert len(load_annotations(d)) == 4


def test_unknown_top_level_keys_are_ok_and_about_is_kept():
    d = good_doc()
    d["about"] = "made by hand"
    d["x-tool"] = {"version": 3}
    ann = load_annotations(d)
    assert ann.about == "made by hand"


def test_clips_not_loaded_are_skipped_and_clip_without_entry_is_fine():
    clips = {"c1": tiny_clip("c1"), "c3": tiny_clip("c3")}
    ann = load_annotations(good_doc(), clips)
    assert ann.clip_names == ("c1",)              # c2 skipped, c3 has no entry
    assert {a.clip for a in ann} == {"c1"} and len(ann.for_clip("c3")) == 0
    # entries of a skipped clip are not checked against any clip: a joint
    # unknown to the loaded skeletons is fine there
    d = good_doc()
    d["clips"]["c2"]["attacks"][0]["joints"] = ["Tail"]
    assert len(load_annotations(d, clips)) == 4
    # a list of Clips works like a dict
    assert load_annotations(good_doc(), list(clips.values())).clip_names == ("c1",)


def test_clip_independent_errors_are_reported_even_for_skipped_clips():
    d = good_doc()
    d["clips"]["c2"]["attacks"][0]["end"] = -1.0
    with pytest.raises(AnnotationError, match=r"clip 'c2' attack #0: start 0.0 >= end -1.0"):
        load_annotations(d, {"c1": tiny_clip("c1")})


def test_end_within_half_a_frame_of_the_last_frame_is_accepted():
    clip = tiny_clip("c1", frames=61)                 # duration 1.0 s at 60 fps
    ok = doc(c1={"dodges": [dodge(0.5, 1.0 + 0.4 / 60)]})
    assert len(load_annotations(ok, {"c1": clip})) == 1
    bad = doc(c1={"dodges": [dodge(0.5, 1.0 + 0.6 / 60)]})
    with pytest.raises(AnnotationError, match="beyond the clip's duration"):
        load_annotations(bad, {"c1": clip})


def test_load_from_file_names_the_file_and_dict_default_name(tmp_path):
    p = write(tmp_path, json.dumps(good_doc()))
    ann = load_annotations(p)
    assert ann.source == str(p) and len(ann) == 5
    assert load_annotations(good_doc()).source == "<dict>"
    assert load_annotations(good_doc(), name="mine.json").source == "mine.json"


# ----------------------------------------------------------------------------- errors


def _set(path, value):
    """A good document with one field changed (path into the dict)."""
    def make():
        d = good_doc()
        node = d
        for k in path[:-1]:
            node = node[k]
        if value is _DEL:
            del node[path[-1]]
        else:
            node[path[-1]] = value
        return d
    return make


_DEL = object()
D0 = ("clips", "c1", "dodges", 0)
D1 = ("clips", "c1", "dodges", 1)
A0 = ("clips", "c1", "attacks", 0)

# (id, document factory, clips or None, regex the message must match)
ERROR_CASES = [
    ("missing-format", _set(("format",), _DEL), None, r"missing 'format'"),
    ("wrong-format", _set(("format",), "dodge-annotations/2"), None,
     r"format 'dodge-annotations/2' is not supported"),
    ("clips-not-object", _set(("clips",), [1, 2]), None, r"'clips' must be an object"),
    ("clips-missing", _set(("clips",), _DEL), None, r"'clips' must be an object.*missing"),
    ("clip-entry-not-object", _set(("clips", "c2"), [punch(0, 1)]), None,
     r"clip 'c2': must be an object"),
    ("clip-unknown-field", _set(("clips", "c2", "kicks"), []), None,
     r"clip 'c2': unknown field\(s\) \['kicks'\]"),
    ("list-not-list", _set(("clips", "c1", "dodges"), {"start": 1}), None,
     r"clip 'c1': 'dodges' must be a list"),
    ("entry-not-object", _set(D1, 3), None, r"clip 'c1' dodge #1: must be an object"),
    ("start-string", _set(D0 + ("start",), "0.1"), None,
     r"clip 'c1' dodge #0: start must be a number of seconds, got '0.1'"),
    ("start-bool", _set(A0 + ("start",), True), None,
     r"clip 'c1' attack #0: start must be a number"),
    ("missing-joints", _set(D1 + ("joints",), _DEL), None,
     r"clip 'c1' dodge #1: missing field 'joints'"),
    ("missing-kind", _set(A0 + ("kind",), _DEL), None,
     r"clip 'c1' attack #0: missing field 'kind'"),
    ("kind-empty", _set(A0 + ("kind",), ""), None, r"attack #0: kind must be a non-empty string"),
    ("joints-not-list", _set(D0 + ("joints",), "Head"), None,
     r"dodge #0: joints must be a list of joint names"),
    ("joints-empty", _set(D0 + ("joints",), []), None, r"dodge #0: joints is empty"),
    ("joints-duplicate", _set(D0 + ("joints",), ["Head", "Head"]), None,
     r"dodge #0: joints lists a name twice"),
    ("grade-number", _set(D0 + ("grade",), 3), None, r"dodge #0: grade must be a string or null"),
    ("unknown-entry-field", _set(D0 + ("strat",), 0.1), None,
     r"dodge #0: unknown field\(s\) \['strat'\]"),
    ("side-bad", _set(D0 + ("side",), "up"), None, r"dodge #0: side must be 'left', 'right'"),
    ("nan-start", _set(D1 + ("start",), float("nan")), None,
     r"clip 'c1' dodge #1: start is nan, must be finite"),
    ("inf-end", _set(A0 + ("end",), float("inf")), None,
     r"clip 'c1' attack #0: end is inf, must be finite"),
    ("start-ge-end", _set(D1 + ("end",), 0.45), None,
     r"clip 'c1' dodge #1: start 0.5 >= end 0.45"),
    ("start-eq-end", _set(A0 + ("end",), 0.2), None, r"clip 'c1' attack #0: start 0.2 >= end 0.2"),
    ("negative-start", _set(D0 + ("start",), -0.05), None,
     r"clip 'c1' dodge #0: negative start -0.05"),
    ("overlapping-dodges", _set(D1 + ("start",), 0.25), None,
     r"clip 'c1' dodge #1: range \[0.25, 0.7\] overlaps dodge #0 \[0.1, 0.3\]"),
    ("beyond-duration", _set(D1 + ("end",), 1.5), "clips",
     r"clip 'c1' dodge #1: end 1.5 is beyond the clip's duration 1.0000 s \(61 frames at 60 fps\)"),
    ("unknown-joint", _set(A0 + ("joints",), ["RightFist"]), "clips",
     r"clip 'c1' attack #0: unknown joint\(s\) \['RightFist'\]; the clip's joints are"),
]


@pytest.mark.parametrize("make, clips, pattern", [c[1:] for c in ERROR_CASES],
                         ids=[c[0] for c in ERROR_CASES])
def test_error_names_file_clip_and_entry(tmp_path, make, clips, pattern):
    path = write(tmp_path, json.dumps(make()), "box.json")   # NaN/inf written as JSON literals
    cl = {"c1": tiny_clip("c1"), "c2": tiny_clip("c2")} if clips else None
    with pytest.raises(AnnotationError) as ei:
        load_annotations(path, cl)
    msg = str(ei.value)
    assert msg.startswith(f"{path}: "), msg
    assert ei.value.source == str(path)
    import re
    assert re.search(pattern, msg), msg
    # the same document as a dict gives the same message under '<dict>'
    with pytest.raises(AnnotationError) as ei2:
        load_annotations(make(), cl)
    assert str(ei2.value) == msg.replace(str(path), "<dict>")


def test_every_problem_is_listed_one_per_line():
    d = good_doc()
    d["clips"]["c1"]["dodges"][0]["start"] = "x"
    d["clips"]["c1"]["attacks"][1]["end"] = 0.1
    d["clips"]["c2"]["attacks"][0]["joints"] = []
    with pytest.raises(AnnotationError) as ei:
        load_annotations(d, name="a.json")
    lines = str(ei.value).splitlines()
    assert len(lines) == 3 and ei.value.problems == lines
    assert all(line.startswith("a.json: clip '") for line in lines)
    assert "c1' dodge #0" in lines[0] and "c1' attack #1" in lines[1]
    assert "c2' attack #0" in lines[2]


def test_bad_json_gives_line_and_column(tmp_path):
    p = write(tmp_path, '{\n "format": "dodge-annotations/1",\n "clips": {,}\n}\n')
    with pytest.raises(AnnotationError, match=rf"^{p}: invalid JSON at line 3 column 12: "):
        load_annotations(p)


@pytest.mark.parametrize("content, pattern", [
    (b'{"format": "dodge-annotations/1", "clips": {"a": {}, "a": {}}}', r"duplicate key 'a'"),
    (b'\xff\xfe{}', r"not UTF-8 text"),
    (b'[1, 2]', r"the document must be a JSON object, got list"),
    (b'', r"invalid JSON at line 1 column 1"),
])
def test_malformed_files(tmp_path, content, pattern):
    p = write(tmp_path, content)
    with pytest.raises(AnnotationError, match=pattern) as ei:
        load_annotations(p)
    assert str(ei.value).startswith(str(p))


def test_missing_file_and_wrong_source_type(tmp_path):
    with pytest.raises(AnnotationError, match=r"nope.json: cannot read"):
        load_annotations(tmp_path / "nope.json")
    with pytest.raises(TypeError, match="expected a path, a dict"):
        load_annotations(42)


def test_annotations_constructor_checks_ranges_and_indices():
    a = Action("c1", "dodge", "duck", 0.1, 0.3, ("Head",))
    with pytest.raises(AnnotationError, match=r"clip 'c1' dodge #0: index used twice"):
        Annotations((a, a))
    with pytest.raises(AnnotationError, match=r"clip 'c1' dodge #0: start 0.5 >= end 0.3"):
        Annotations((Action("c1", "dodge", "duck", 0.5, 0.3, ("Head",)),))
    with pytest.raises(AnnotationError, match=r"kind must be 'dodge' or 'attack', got 'kick'"):
        Annotations((Action("c1", "kick", "low", 0.1, 0.3, ("Head",)),))
    ann = Annotations((Action("c2", "attack", "punch", 0.0, 0.1, ("RightHand",)), a))
    assert ann.clip_names == ("c2", "c1") and ann[0].clip == "c2"


def test_check_against_clips_with_a_loaded_annotations_object():
    ann = load_annotations(good_doc())
    short = {"c1": tiny_clip("c1", frames=31)}           # 0.5 s
    with pytest.raises(AnnotationError, match=r"<dict>: clip 'c1' dodge #1: end 0.7 is beyond"):
        load_annotations(ann, short)
    assert load_annotations(ann, {"c2": tiny_clip("c2")}).clip_names == ("c2",)


# ----------------------------------------------------------------------------- frames


@pytest.mark.parametrize("start, end, fps, n, expect", [
    (0.1, 0.3, 30, None, (3, 9)),          # exact multiples stay put despite float error
    (0.11, 0.29, 30, None, (3, 9)),        # floor start, ceil end
    (0.0, 0.01, 60, None, (0, 1)),
    (0.9, 1.2, 10, 11, (9, 10)),           # clipped to the last frame
    (12.75, 13.88, 60, None, (765, 833)),
])
def test_frames(start, end, fps, n, expect):
    first, last = Action("c", "dodge", "duck", start, end, ("Head",)).frames(fps, n)
    assert (first, last) == expect and isinstance(first, int) and isinstance(last, int)
    assert first <= start * fps + 1e-6 and last >= min(end * fps - 1e-6, (n or 1e9) - 1)


# ----------------------------------------------------------------------------- JSON out


def test_to_json_round_trip_and_atomic_replace(tmp_path):
    d = good_doc()
    d["about"] = "x"
    d["clips"]["c1"]["dodges"][1]["side"] = "right"      # explicit side survives
    ann = load_annotations(d)
    p = tmp_path / "out.json"
    p.write_text("old")
    ann.to_json(p)
    back = load_annotations(p)
    assert back.actions == ann.actions and back.clip_names == ann.clip_names
    assert back.about == "x" and json.loads(p.read_text())["format"] == FORMAT
    assert [f.name for f in tmp_path.iterdir()] == ["out.json"]


def test_to_json_failure_leaves_the_old_file(tmp_path, monkeypatch):
    p = tmp_path / "out.json"
    p.write_text("old")
    ann = load_annotations(good_doc())

    def boom(*a, **k):
        raise RuntimeError("disk full")
    monkeypatch.setattr(json, "dump", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        ann.to_json(p)
    assert p.read_text() == "old" and [f.name for f in tmp_path.iterdir()] == ["out.json"]


@pytest.mark.realdata
def test_to_dict_of_the_shared_file_is_the_file(boxing):
    raw = json.loads((boxing / "annotations.json").read_text())
    assert load_annotations(boxing / "annotations.json").to_dict() == raw


# ----------------------------------------------------------------------------- mirroring


SWAP = {"LeftHand": "RightHand", "RightHand": "LeftHand"}


def swap_name(j):
    return SWAP.get(j, j)


def test_note_and_side_helpers():
    assert mirror_note("slip/lean LEFT 16cm, pull BACK") == "slip/lean RIGHT 16cm, pull BACK"
    assert mirror_note("Left then right; leftover") == "Right then left; leftover"
    assert mirror_note(None) is None
    assert side_from_note("duck 31cm, slip/lean RIGHT 17cm") == "right"
    assert side_from_note("LEFT and RIGHT") is None and side_from_note("duck 20cm") is None
    assert mirror_clip_name("box-1") == "box-1-mirror"
    assert mirror_clip_name("box-1-mirror") == "box-1"


def test_mirrored_swaps_clip_joints_note_and_side_and_twice_is_identity():
    d = good_doc()
    d["clips"]["c1"]["attacks"][0]["joints"] = ["RightHand", "Head"]
    d["clips"]["c2"]["attacks"][0]["side"] = "right"
    ann = load_annotations(d)
    m = ann.mirrored(swap_name)
    assert m.clip_names == ("c1-mirror", "c2-mirror")
    assert m[0].note == "slip RIGHT 10cm" and m[0].side == "right" and m[0].subtype == "duck"
    assert m.select("attack", "c1-mirror")[0].joints == ("LeftHand", "Head")
    assert m.select("attack", "c2-mirror")[0].side == "left"
    np.testing.assert_array_equal(m.starts, ann.starts)
    np.testing.assert_array_equal(m.ends, ann.ends)
    assert m.mirrored(swap_name).actions == ann.actions
    assert m.mirrored(swap_name).clip_names == ann.clip_names


def test_merge_rejects_a_clip_in_two_sources():
    a = load_annotations(good_doc(), name="a.json")
    b = load_annotations(doc(c2={"attacks": [punch(0.5, 0.6)]}), name="b.json")
    with pytest.raises(AnnotationError, match=r"clip 'c2' is annotated in both a.json and b.json"):
        Annotations.merge([a, b])
    c = load_annotations(doc(c9={"dodges": [dodge(0.5, 0.6)]}), name="c.json")
    merged = Annotations.merge([a, c])
    assert merged.clip_names == ("c1", "c2", "c9") and merged.source == "a.json + c.json"
    assert len(merged) == len(a) + len(c)


# ----------------------------------------------------------------------------- real data


BOXING_COUNTS = {"box-1": (6, 1), "box-2": (16, 6), "box-3": (18, 12)}   # dodges, strong


@pytest.mark.realdata
def test_shared_boxing_annotations_load_against_their_clips(boxing):
    from dodge.motion.bvh import load_bvh
    clips = {n: load_bvh(boxing / f"{n}.bvh", scale=0.01) for n in BOXING_COUNTS}
    ann = load_annotations(boxing / "annotations.json", clips)
    for n, (nd, strong) in BOXING_COUNTS.items():
        dodges = ann.for_clip(n).dodges
        assert len(dodges) == nd
        assert sum(a.grade == "strong" for a in dodges) == strong
    assert ann.n_attacks == 99 and {a.subtype for a in ann.attacks} == {"punch"}
    assert {a.subtype for a in ann.dodges} == {"duck", "slip-lean", "lean-pull"}
    # dodge ranges map to frames inside the clips
    for a in ann.dodges:
        first, last = a.frames(60, clips[a.clip].n_frames)
        assert 0 <= first < last < clips[a.clip].n_frames
    # loading only box-2 skips the rest of the folder's file
    only = load_annotations(boxing / "annotations.json", {"box-2": clips["box-2"]})
    assert only.clip_names == ("box-2",) and only.n_dodges == 16


@pytest.mark.realdata
@pytest.mark.parametrize("folder, clip, n", [("cmu-77-duck", "77_09", 2),
                                             ("cmu-76-avoid", "76_03", 4)])
def test_shared_cmu_avoidance_annotations_load(mocap, folder, clip, n):
    from dodge.motion.bvh import load_bvh
    c = load_bvh(mocap / folder / f"{clip}.bvh", scale=0.05644)
    ann = load_annotations(mocap / folder / "annotations.json", {clip: c})
    assert ann.n_dodges == n and ann.n_attacks == 0
    assert all(a.joints == ("Head", "Neck", "Chest2", "Chest") for a in ann)


@pytest.mark.realdata
def test_shared_file_with_a_shortened_clip_is_rejected(boxing):
    from dodge.motion.bvh import load_bvh
    clip = load_bvh(boxing / "box-1.bvh", scale=0.01).slice(0, 60 * 20)   # first 20 s
    with pytest.raises(AnnotationError, match=r"clip 'box-1' dodge #1: end 20.23 is beyond"):
        load_annotations(boxing / "annotations.json", {"box-1": clip})
    d = copy.deepcopy(json.loads((boxing / "annotations.json").read_text()))
    d["clips"]["box-1"]["dodges"][3]["start"] = 21.3        # into dodge #2 [21.13, 21.45]
    with pytest.raises(AnnotationError, match=r"dodge #3: range \[21.3, 23.27\] overlaps dodge #2"):
        load_annotations(d)
    assert math.isclose(clip.duration, 1199 / 60)
