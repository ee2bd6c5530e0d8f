"""Malformed BVH files: only ``BVHError`` with file and line, never another exception, no hang.

Issue 8 (reliability), DESIGN.md §3 (clips are the offline input).  Users
feed dodge hand-edited BVH files; whatever is wrong with one, the reader must
answer :class:`dodge.errors.BVHError` (``"file:line: reason"``) within a time
limit, or load a clip whose arrays are finite.  ``tests/test_bvh.py`` holds
the golden cases with their exact messages; this module sweeps whole kinds
of damage (every truncation point, every number replaced by NaN, infinities
and huge values, every channel count, nesting depths up to 100 000, duplicate
names, invalid UTF-8 at every kind of byte, empty MOTION sections) plus
hypothesis edits, and counts what it tried.

The helpers :func:`time_limit` and :class:`Tally` are shared by the other
``test_fuzz_*`` modules and ``test_graph_files.py``.  Run with
``DODGE_FUZZ_TALLY=tally.jsonl`` to record the counts, then
``python -m tests.test_fuzz_bvh tally.jsonl`` prints the table that
``docs/reliability.md`` quotes.
"""
from __future__ import annotations

import faulthandler
import json
import os
import signal
import sys
from collections import Counter
from contextlib import contextmanager
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dodge.errors import BVHError
from dodge.motion.bvh import MAX_LENGTH, load_bvh, parse_bvh_text
from tests.test_bvh import BASE  # the valid two-joint file of the golden cases

LIMIT_S = 2.0   # seconds one malformed case may take (they take milliseconds)


# ----------------------------------------------------------------------------- shared helpers

class Hang(BaseException):
    """Raised into a case that outlives its time limit (BaseException: not swallowed)."""


@contextmanager
def time_limit(seconds: float = LIMIT_S, what: str = "case"):
    """Fail a block that runs longer than ``seconds`` instead of hanging the suite.

    SIGALRM interrupts Python code with :class:`Hang`; if native code ignores
    it, faulthandler dumps every thread's stack and ends the process after
    ``5 * seconds + 5`` s, so CI reports where it hung rather than timing out.
    """
    alarm = hasattr(signal, "setitimer")
    if alarm:
        def on_alarm(signum, frame):
            raise Hang(f"{what}: still running after {seconds} s")
        old = signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, seconds)
    faulthandler.dump_traceback_later(5 * seconds + 5, exit=True)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
        if alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)


def splice(data: bytes, edits) -> bytes:
    """``data`` with each ``(pos, cut, ins)`` applied in turn: ``cut`` bytes at ``pos``
    (modulo the length + 1) replaced by ``ins`` (the hypothesis byte-edit strategies)."""
    out = bytearray(data)
    for pos, cut, ins in edits:
        pos %= len(out) + 1
        out[pos:pos + cut] = ins
    return bytes(out)


class Tally:
    """Inputs tried per (kind, outcome); appended as JSON lines to ``$DODGE_FUZZ_TALLY``."""

    def __init__(self, suite: str):
        self.suite = suite
        self.counts = Counter()

    def add(self, kind: str, outcome: str) -> None:
        self.counts[(kind, outcome)] += 1

    def dump(self) -> None:
        path = os.environ.get("DODGE_FUZZ_TALLY")
        if not path or not self.counts:
            return
        with open(path, "a", encoding="utf-8") as fh:
            for (kind, outcome), n in sorted(self.counts.items()):
                fh.write(json.dumps(dict(suite=self.suite, kind=kind, outcome=outcome, n=n)) + "\n")
        self.counts.clear()


def tally_table(path) -> str:
    """The Markdown table of a ``$DODGE_FUZZ_TALLY`` file (suite, kind, tried, outcomes)."""
    rows: dict = {}
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        r = json.loads(line)
        rows.setdefault((r["suite"], r["kind"]), Counter())[r["outcome"]] += r["n"]
    out = ["| input | kind | tried | outcome |", "|---|---|---:|---|"]
    for (suite, kind), c in rows.items():
        what = ", ".join(f"{n} {o}" for o, n in sorted(c.items()))
        out.append(f"| {suite} | {kind} | {sum(c.values())} | {what} |")
    return "\n".join(out)


TALLY = Tally("BVH")


@pytest.fixture(scope="module", autouse=True)
def _dump_tally():
    yield
    TALLY.dump()


# ----------------------------------------------------------------------------- the check



def edit(**repl) -> str:
    """BASE with 1-based lines replaced (None deletes, a list inserts several)."""
    lines = list(BASE)
    for k in sorted((int(k[1:]) for k in repl), reverse=True):
        v = repl[f"L{k}"]
        lines[k - 1:k] = [] if v is None else (v if isinstance(v, list) else [v])
    return "\n".join(lines)


def check(kind: str, data, path="fuzz.bvh", line=None, loads=None):
    """Parse ``data`` (str or bytes) under the time limit; BVHError or a finite clip.

    ``line``: the error, if any, must name this line; ``loads``: True / False
    demands that the input loads / is refused.  Returns the clip or the error.
    """
    with time_limit(LIMIT_S, f"{kind} case"):
        try:
            if isinstance(data, bytes):
                Path(path).write_bytes(data)
                clip = load_bvh(path)
            else:
                clip = parse_bvh_text(data, path=str(path))
        except BVHError as e:
            n_lines = (data.count(b"\n") if isinstance(data, bytes) else data.count("\n")) + 1
            assert e.path == str(path) and e.line is not None, str(e)
            assert 1 <= e.line <= n_lines, f"line {e.line} outside 1..{n_lines}: {e}"
            assert str(e).startswith(f"{path}:{e.line}: "), str(e)
            assert loads is not True, f"{kind}: valid input refused: {e}"
            assert line is None or e.line == line, f"{kind}: line {e.line} != {line}: {e}"
            TALLY.add(kind, "BVHError")
            return e
    assert loads is not False, f"{kind}: malformed input was accepted"
    for name in ("root_pos", "rotations"):
        assert np.isfinite(getattr(clip, name)).all(), f"{kind}: non-finite {name}"
    assert np.isfinite(clip.skeleton.offsets).all() and np.isfinite(clip.positions()).all()
    TALLY.add(kind, "loaded (valid)")
    return clip


# ----------------------------------------------------------------------------- sweeps

def test_every_truncation_point():
    """Each prefix of a valid file loads (only when just the last newline is cut) or fails."""
    text = "\n".join(BASE)
    full = text.rstrip("\n")
    for n in range(len(text) + 1):
        cut = text[:n]
        if cut in (full, full + "\n"):
            check("truncated", cut, loads=True)
        elif cut.endswith("\n") or cut.rstrip(" \t") != cut or not cut[-1:].isdigit():
            check("truncated", cut, loads=False)
        else:   # cut inside a number of the last row: the file is short, or the value changes
            check("truncated", cut)


def test_truncated_real_file(boxing, tmp_path):
    data = (boxing / "box-1.bvh").read_bytes()
    cuts = np.random.default_rng(8).integers(100, len(data) - 1, 12)
    for n in cuts:
        check("truncated", data[:n] + b"\n", tmp_path / "box.bvh", loads=False)


def test_every_channel_count():
    for n in range(0, 13):
        names = " ".join(["Zrotation", "Yrotation", "Xrotation"])
        line = f"\t\tCHANNELS {n} {names}"
        check("channel count", edit(L9=line), line=9, loads=n == 3)
    for words in ("CHANNELS", "CHANNELS -3 Zrotation", "CHANNELS 1.0 Zrotation",
                  "CHANNELS 99999999999999999999 Zrotation", "CHANNELS 2 Zrotation zrotation",
                  "CHANNELS 4 Xposition Yposition Zposition Wposition"):
        check("channel count", edit(L9="\t\t" + words), line=9, loads=False)
    for k in (0, 1, 8, 10, 200):   # a motion row with the wrong number of values
        row = " ".join(["0"] * k)
        check("channel count", edit(L20=row), line=None if k == 0 else 20, loads=False)


#: (line, word) of every number: the OFFSETs (lines 4, 8, 12; word 0 is "OFFSET") and rows.
NUMBER_SPOTS = [(ln, i) for ln in (4, 8, 12) for i in (1, 2, 3)] + \
               [(ln, i) for ln in (19, 20) for i in range(9)]
BAD_NUMBERS = ["nan", "NaN", "-nan", "inf", "-Infinity", "1e999", "-1e400", "0x10", "1_0",
               "\u0661\u0662", "1e", "--1", ".", "+", "1.2.3", "1e5e5", "\u221e"]
HUGE = ["1e300", "-1e39", "3.5e38", "1e10", "1e-320"]


@pytest.mark.parametrize("value", BAD_NUMBERS + HUGE)
def test_every_number_replaced(value):
    """Each number of the file replaced: refused with its line, or loaded finite."""
    for ln, i in NUMBER_SPOTS:
        words = BASE[ln - 1].split()
        words[i] = value
        text = edit(**{f"L{ln}": " ".join(words)})
        kind = "NaN / inf / bad number" if value in BAD_NUMBERS else "huge number"
        r = check(kind, text, line=ln, loads=False if value in BAD_NUMBERS else None)
        if value in ("1e300", "-1e39", "3.5e38") and ln in (4, 8, 12):
            assert isinstance(r, BVHError) and "beyond" in r.reason, r
    for value in BAD_NUMBERS + ["0", "-0.1"]:
        check("NaN / inf / bad number", edit(L18=f"Frame Time: {value}"), line=18, loads=False)
        check("NaN / inf / bad number", edit(L17=f"Frames: {value}"), line=17, loads=False)


def test_lengths_limit_is_after_scale():
    ok = parse_bvh_text(edit(L19="1e8 90 0 0 0 0 0 0 0"), scale=1.0)
    assert ok.root_pos[0, 0] == 1e8
    with pytest.raises(BVHError, match="beyond") as ei:
        parse_bvh_text(edit(L19="1e8 90 0 0 0 0 0 0 0"), scale=100.0, path="s.bvh")
    assert ei.value.line == 19 and "Xposition of 'Hips'" in ei.value.reason
    assert f"{MAX_LENGTH:g} m after scale 100" in ei.value.reason
    TALLY.add("huge number", "BVHError")


def _chain(n: int, unique=True) -> str:
    rot = "CHANNELS 3 Zrotation Yrotation Xrotation"
    lines = ["HIERARCHY", "ROOT J0", "{", "OFFSET 0 0 0", rot]
    for i in range(1, n):
        lines += [f"JOINT J{i if unique else 1}", "{", "OFFSET 0 1 0", rot]
    lines += ["}"] * n + ["MOTION", "Frames: 1", "Frame Time: 0.1", " ".join(["0"] * 3 * n)]
    return "\n".join(lines)


@pytest.mark.parametrize("depth,loads", [(255, True), (256, True), (257, False), (2000, False),
                                         (100_000, False)])
def test_deep_nesting(depth, loads):
    check("deep nesting / cycles", _chain(depth), loads=loads)


def test_wide_hierarchy_loads():
    rot = "CHANNELS 1 Zrotation"
    kids = [f"JOINT K{i}\n{{\nOFFSET 0 1 0\n{rot}\n}}" for i in range(3000)]
    text = "\n".join(["HIERARCHY", "ROOT R", "{", "OFFSET 0 0 0", "CHANNELS 1 Zrotation", *kids,
                      "}", "MOTION", "Frames: 1", "Frame Time: 0.1", " ".join(["0"] * 3001)])
    assert check("deep nesting / cycles", text, loads=True).skeleton.n_joints == 3001


def test_duplicate_and_cyclic_names():
    """A joint named like its ancestor (the only way to write a cycle), sibling or root."""
    check("duplicate names", _chain(5, unique=False), line=10, loads=False)
    check("duplicate names", edit(L6="\tJOINT Hips"), line=6, loads=False)
    sib = edit(L14=["\t}", "\tJOINT Spine", "\t{", "\t\tOFFSET 0 1 0", "\t\tCHANNELS 0", "\t}"])
    check("duplicate names", sib, line=15, loads=False)
    check("duplicate names", edit(L6="\tJOINT  Hips "), line=6, loads=False)   # same after split
    for bad in (edit(L15=["}", "ROOT Hips", "{"]), edit(L7=["\t{", "\t{"]), edit(L3="}")):
        check("deep nesting / cycles", bad, loads=False)


INVALID_UTF8 = [b"\x80", b"\xbf", b"\xc0\x80", b"\xc3", b"\xe2\x82", b"\xed\xa0\x80",
                b"\xf4\x90\x80\x80", b"\xf8\x88\x80\x80\x80", b"\xfe", b"\xff", b"\xe9"]


@pytest.mark.parametrize("line", [2, 6, 9, 17, 19])
def test_invalid_utf8_bytes(tmp_path, line):
    for bad in INVALID_UTF8:
        lines = [ln.encode() for ln in BASE]
        lines[line - 1] = lines[line - 1][:3] + bad + lines[line - 1][3:]
        e = check("non-UTF-8 bytes", b"\n".join(lines), tmp_path / "u.bvh", line=line,
                  loads=False)
        assert "not UTF-8" in e.reason


def test_other_encodings_and_control_bytes(tmp_path):
    text = "\n".join(BASE)
    check("non-UTF-8 bytes", text.encode("utf-16"), tmp_path / "a.bvh", line=1, loads=False)
    check("non-UTF-8 bytes", text.encode("utf-32"), tmp_path / "b.bvh", line=1, loads=False)
    check("non-UTF-8 bytes", b"\xef\xbb\xbf" + text.encode(), tmp_path / "c.bvh", loads=True)
    check("non-UTF-8 bytes", text.replace("Spine", "Sp\u00e9ne").encode("latin-1"),
          tmp_path / "d.bvh", line=6, loads=False)
    check("non-UTF-8 bytes", text.replace("0 90 0", "0 90\x00 0").encode(), tmp_path / "e.bvh",
          loads=False)
    check("non-UTF-8 bytes", bytes(range(256)) * 4, tmp_path / "f.bvh", loads=False)


def test_empty_motion():
    head = BASE[:15]
    cases = [(head + ["MOTION"], False), (head + ["MOTION", "Frames: 0", "Frame Time: 0.1"], False),
             (head + ["MOTION", "Frames: 2", "Frame Time: 0.1"], False),
             (head + ["MOTION", "Frames: 2", "Frame Time: 0.1", "", "   ", "\t"], False),
             (head + ["MOTION", "", "", "Frames: 1", "", "Frame Time: 0.1", "",
                      "0 1 2 3 4 5 6 7 8"], True),
             (head + ["motion", "frames: 1", "frame time: 0.1", "0 1 2 3 4 5 6 7 8"], True),
             (head, False), (["HIERARCHY"], False), ([""], False), (["MOTION"], False)]
    for lines, loads in cases:
        check("empty MOTION", "\n".join(lines), loads=loads)


# ----------------------------------------------------------------------------- hypothesis

FUZZ = settings(max_examples=250, deadline=timedelta(milliseconds=1000), derandomize=True,
                database=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz-bvh")


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 4), st.binary(max_size=4)),
                min_size=1, max_size=5))
def test_random_byte_edits(scratch, edits):
    """Random byte splices of a valid file: BVHError with a line, or a finite clip."""
    check("random byte edits", splice("\n".join(BASE).encode(), edits), scratch / "r.bvh")


TOKENS = ["{", "}", "\n", "ROOT", "JOINT X", "End Site", "OFFSET 0 0 0", "CHANNELS 3",
          "Xrotation", "Yposition", "MOTION", "Frames: 3", "Frame Time: 0.1", "0", "-1.5e3",
          "nan", "HIERARCHY", "  "]


@FUZZ
@given(st.lists(st.sampled_from(TOKENS), max_size=60))
def test_random_token_streams(tokens):
    """Files made of BVH words in random order."""
    check("random token streams", " ".join(tokens))


if __name__ == "__main__":   # python -m tests.test_fuzz_bvh TALLY.jsonl
    print(tally_table(sys.argv[1]))
