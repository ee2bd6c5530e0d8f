"""Malformed annotation files: only ``AnnotationError`` naming file, clip and entry; no hang.

Issue 8 (reliability), DESIGN.md §4 "Annotations" ("a JSON file; validated
with clear errors").  Annotations are typed by hand, so every kind of damage
is swept: each truncation point of a valid file, every field of an entry set
to every JSON type and to the awkward numbers (NaN, infinities, 400-digit
integers, -0), invalid bytes, byte-order marks and other encodings, deep
nesting, duplicate keys, top-level documents of the wrong type, and
hypothesis documents (random JSON grafted anywhere into a valid document,
random byte edits).  Each case runs under the time limit of
:func:`tests.test_fuzz_bvh.time_limit` and is counted (``$DODGE_FUZZ_TALLY``).
``tests/test_annotations.py`` holds the exact messages of the single cases.
"""
from __future__ import annotations

import copy
import json
import re
from datetime import timedelta

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dodge.annotations import FORMAT, load_annotations
from dodge.errors import AnnotationError
from dodge.motion.skeleton import Clip, Skeleton
from tests.test_fuzz_bvh import LIMIT_S, Tally, splice, time_limit

TALLY = Tally("annotations")
JOINTS = ("Hips", "Spine", "Head", "LeftHand", "RightHand")


@pytest.fixture(scope="module", autouse=True)
def _dump_tally():
    yield
    TALLY.dump()


def tiny_clip(name: str, frames: int = 61, fps: float = 60.0) -> Clip:
    sk = Skeleton(JOINTS, [-1, 0, 1, 1, 1],
                  [[0, 1, 0], [0, 0.2, 0], [0, 0.5, 0], [0.3, 0.3, 0], [-0.3, 0.3, 0]])
    rot = np.zeros((frames, len(JOINTS), 4), np.float32)
    rot[..., 0] = 1
    return Clip(name, fps, sk, np.zeros((frames, 3), np.float32), rot)


CLIPS = {"c1": tiny_clip("c1"), "c2": tiny_clip("c2")}


def good_doc() -> dict:
    return {"format": FORMAT, "about": "test",
            "clips": {"c1": {"dodges": [{"start": 0.1, "end": 0.3, "kind": "duck",
                                         "joints": ["Head", "Spine"], "grade": "strong",
                                         "note": "slip LEFT", "side": "left"},
                                        {"start": 0.5, "end": 0.7, "kind": "lean",
                                         "joints": ["Head"]}],
                             "attacks": [{"start": 0.2, "end": 0.4, "kind": "punch",
                                          "joints": ["RightHand"]}]},
                      "c2": {"dodges": [], "attacks": [{"start": 0.0, "end": 0.1,
                                                         "kind": "punch",
                                                         "joints": ["LeftHand"]}]}}}


def check(kind: str, source, path=None, clips=None, loads=None, names=None):
    """Load ``source`` (dict, or bytes written to ``path``) under the time limit.

    Either it loads (then ``loads`` must not be False) or it raises
    AnnotationError whose every line starts with the source name (and, with
    ``names``, a regex, that some line matches it, e.g. the "clip 'x' dodge #i"
    label of the damaged entry).
    """
    src = str(path) if path is not None else "<dict>"
    with time_limit(LIMIT_S, f"{kind} case"):
        try:
            if isinstance(source, bytes):
                path.write_bytes(source)
                ann = load_annotations(path, clips)
            else:
                ann = load_annotations(source, clips)
        except AnnotationError as e:
            msg = str(e)
            assert msg and all(line.startswith(f"{src}: ") for line in msg.splitlines()), msg
            assert loads is not True, f"{kind}: valid input refused: {msg}"
            assert names is None or re.search(names, msg), f"{kind}: {names!r} not in {msg!r}"
            TALLY.add(kind, "AnnotationError")
            return e
    assert loads is not False, f"{kind}: malformed input was accepted"
    for a in ann:
        assert np.isfinite([a.start, a.end]).all() and 0 <= a.start < a.end
    TALLY.add(kind, "loaded (valid)")
    return ann


def test_good_document_loads(tmp_path):
    assert len(check("valid", good_doc(), clips=CLIPS, loads=True)) == 4
    raw = json.dumps(good_doc()).encode()
    check("valid", raw, tmp_path / "a.json", loads=True)


def test_every_truncation_point(tmp_path):
    raw = json.dumps(good_doc(), indent=1).encode()
    path = tmp_path / "t.json"
    for n in range(len(raw)):
        check("truncated JSON", raw[:n], path, loads=False if raw[:n].strip() != raw.strip()
              else None)


#: Values that each field is set to: every JSON type and the awkward numbers.
ODD_VALUES = [None, True, False, 0, -1, 0.5, -0.0, 1e308, float("nan"), float("inf"),
              float("-inf"), 10 ** 400, -(10 ** 400), "", " ", "0.2", "Head", "left",
              [], [0.1], ["Head", "Head"], [["Head"]], {}, {"start": 0.1}, "\ud800"]
ENTRY_FIELDS = ["start", "end", "kind", "joints", "grade", "note", "side", "extra"]
ENTRIES = [("dodges", 0, "dodge #0"), ("dodges", 1, "dodge #1"), ("attacks", 0, "attack #0")]


def _doc_with(lst, i, field, value):
    d = good_doc()
    d["clips"]["c1"][lst][i][field] = value
    return d


@pytest.mark.parametrize("field", ENTRY_FIELDS)
def test_every_field_every_type(field, tmp_path):
    """Each entry field set to each odd value: loads, or the error names clip and entry."""
    for lst, i, label in ENTRIES:
        for value in ODD_VALUES:
            d = _doc_with(lst, i, field, value)
            # a range problem may be reported on the entry it overlaps
            names = f"clip 'c1' {label}" if field not in ("start", "end") else \
                r"clip 'c1' (dodge|attack) #\d"
            r = check("wrong field types / values", d, clips=CLIPS, names=names)
            if isinstance(value, float) and not np.isfinite(value) and field in ("start", "end"):
                assert isinstance(r, AnnotationError), (field, value)
            # the same document through a JSON file (NaN/Infinity literals, big ints)
            try:
                raw = json.dumps(d).encode("utf-8")
            except UnicodeEncodeError:      # a lone surrogate: write it escaped
                raw = json.dumps(d, ensure_ascii=True).encode()
            check("wrong field types / values", raw, tmp_path / "f.json", clips=CLIPS,
                  names=names)


def test_every_field_missing():
    for lst, i, label in ENTRIES:
        for field in ("start", "end", "kind", "joints"):
            d = good_doc()
            del d["clips"]["c1"][lst][i][field]
            check("missing fields", d, names=f"clip 'c1' {label}: missing field '{field}'",
                  loads=False)


@pytest.mark.parametrize("where", ["format", "about", "clips", "clip", "dodges", "entry"])
def test_every_container_every_type(where, tmp_path):
    for value in ODD_VALUES:
        d = good_doc()
        if where in ("format", "about", "clips"):
            d[where] = value
        elif where == "clip":
            d["clips"]["c1"] = value
        elif where == "dodges":
            d["clips"]["c1"]["dodges"] = value
        else:
            d["clips"]["c1"]["dodges"][0] = value
        empty_ok = (where == "dodges" and value == []) or (where in ("clips", "clip")
                                                             and value == {})
        loads = None if where == "about" or empty_ok else False
        check("wrong container types", d, loads=loads)
    for top in (None, 1, "x", [], [good_doc()], True):
        check("wrong container types", json.dumps(top).encode(), tmp_path / "s.json",
              loads=False)


def test_ranges_against_clips():
    cases = [((0.3, 0.1), False), ((0.2, 0.2), False), ((-0.1, 0.2), False),
             ((0.25, 0.6), False),           # overlaps dodge #0
             ((0.5, 1.0 + 0.4 / 60), None),  # within half a frame of the end
             ((0.5, 1.5), False), ((0.5, 1e300), False), ((1e-300, 0.45), None)]
    for (s, e), loads in cases:
        d = _doc_with("dodges", 1, "start", s)
        d["clips"]["c1"]["dodges"][1]["end"] = e
        check("ranges", d, clips=CLIPS, loads=loads)
    d = _doc_with("attacks", 0, "joints", ["RightFist"])
    check("ranges", d, clips=CLIPS, names=r"attack #0: unknown joint\(s\) \['RightFist'\]",
          loads=False)


def test_bytes_and_encodings(tmp_path):
    raw = json.dumps(good_doc()).encode()
    p = tmp_path / "b.json"
    check("bytes / encodings", b"\xef\xbb\xbf" + raw, p, loads=True)   # a BOM is allowed
    for enc in ("utf-16", "utf-16-le", "utf-32"):
        check("bytes / encodings", json.dumps(good_doc()).encode(enc), p, loads=False)
    for bad in (b"\x80", b"\xc3", b"\xed\xa0\x80", b"\xff", b"\x00"):
        for at in (0, 5, len(raw) // 2, len(raw) - 1):
            check("bytes / encodings", raw[:at] + bad + raw[at:], p, loads=False)
    check("bytes / encodings", raw.replace(b"duck", "d\u00fcck".encode("latin-1")), p,
          loads=False)


@pytest.mark.parametrize("depth", [100, 10_000, 100_000, 1_000_000])
def test_deep_nesting(tmp_path, depth):
    p = tmp_path / "d.json"
    for open_, close in ((b"[", b"]"), (b'{"a":', b"}")):
        body = open_ * depth + close * depth
        doc = b'{"format": "dodge-annotations/1", "clips": {"c1": ' + body + b"}}"
        check("deep nesting", doc, p, loads=False)
        doc = b'{"format": "dodge-annotations/1", "about": ' + body + b', "clips": {}}'
        check("deep nesting", doc, p, loads=False)


def test_duplicate_keys_and_huge_numbers(tmp_path):
    p = tmp_path / "k.json"
    for raw in (b'{"format": "dodge-annotations/1", "format": "x", "clips": {}}',
                b'{"format": "dodge-annotations/1", "clips": {"c": {"dodges": [{"start": 0, '
                b'"start": 1, "end": 2, "kind": "duck", "joints": ["Head"]}]}}}'):
        check("duplicate keys", raw, p, loads=False)
    for num in (b"1" + b"0" * 400, b"1" + b"0" * 5000, b"1e999", b"-1e999", b"NaN",
                b"Infinity", b"-Infinity", b"1e-400", b"0.1e1", b"-0"):
        raw = (b'{"format": "dodge-annotations/1", "clips": {"c": {"dodges": [{"start": 0.1, '
               b'"end": ' + num + b', "kind": "duck", "joints": ["Head"]}]}}}')
        check("huge numbers / NaN", raw, p, loads=None if num in (b"0.1e1",) else False)


# ----------------------------------------------------------------------------- hypothesis

FUZZ = settings(max_examples=200, deadline=timedelta(milliseconds=1000), derandomize=True,
                database=None, suppress_health_check=[HealthCheck.too_slow])

JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-10**30, 10**30)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=6), kids,
                                                              max_size=4),
    max_leaves=12)


def _graft(doc, path_choices, value):
    """Replace the node reached by ``path_choices`` (indices into each container's keys;
    never the document itself: a non-dict source is a TypeError by contract)."""
    node, parent, key = doc, None, None
    for c in path_choices or [0]:
        if isinstance(node, dict) and node:
            k = sorted(node)[c % len(node)]
        elif isinstance(node, list) and node:
            k = c % len(node)
        else:
            break
        parent, key, node = node, k, node[k]
    parent[key] = value
    return doc


@FUZZ
@given(st.lists(st.integers(0, 50), max_size=6), JSON, st.booleans())
def test_random_json_grafted_anywhere(path_choices, value, with_clips):
    d = _graft(copy.deepcopy(good_doc()), path_choices, value)
    check("random JSON grafts", d, clips=CLIPS if with_clips else None)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz-ann")


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 4), st.binary(max_size=3)),
                min_size=1, max_size=4))
def test_random_byte_edits(scratch, edits):
    check("random byte edits", splice(json.dumps(good_doc()).encode(), edits),
          scratch / "r.json", clips=CLIPS)
