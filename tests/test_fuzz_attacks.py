"""Bad attack arrays: a ``ValueError`` naming the field and the index, never a crash or hang.

Issue 8 (reliability), DESIGN.md §2 (an attack is ``(K, 5)`` = x, y, z, r, t).
Game code builds attacks at run time, so the single-attack API
(:func:`dodge.attacks.validate_attack_array`, :class:`dodge.Attack`,
:meth:`dodge.Engine.dodge`) is swept with every kind of bad value at every
index and column (NaN, infinities, values that overflow float32, zero and
negative radii, times out of order, negative times, times beyond the search
horizon), empty arrays, wrong shapes and dtypes, and hypothesis arrays.  The
named element must really be bad, and be the first bad one of its kind; a
valid array must come back unchanged as C-contiguous float32, and
``Engine.dodge`` must answer it.  The batched API (``AttackBatch``) has its
own tests.  Counts go to ``$DODGE_FUZZ_TALLY`` (see ``tests/test_fuzz_bvh.py``).
"""
from __future__ import annotations

import re
from datetime import timedelta

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from dodge.attacks import Attack, validate_attack_array
from tests.test_fuzz_bvh import LIMIT_S, Tally, time_limit
from tests.test_threads import small_graph

TALLY = Tally("attacks")
COLS = "xyzrt"
NAMED = re.compile(r"\[(\d+)\]\.([xyzrt])\b")


@pytest.fixture(scope="module", autouse=True)
def _dump_tally():
    yield
    TALLY.dump()


@pytest.fixture(scope="module")
def engine():
    from dodge.search.engine import Engine
    return Engine(small_graph(), backend="numba")


def base(K: int = 6) -> np.ndarray:
    """A valid ball: K spheres flying at the character, 0.1 s apart."""
    a = np.zeros((K, 5))
    a[:, 0] = 0.05
    a[:, 1] = 1.5
    a[:, 2] = np.linspace(4.0, 0.0, K)
    a[:, 3] = 0.08
    a[:, 4] = 0.2 + 0.1 * np.arange(K)
    return a


def really_bad(arr: np.ndarray, k: int, c: str) -> str:
    """Why element ``(k, c)`` of ``arr`` (as float32) is bad, or ``""``; and it must be the
    first element bad in that way."""
    with np.errstate(over="ignore"):
        a = np.asarray(arr).astype(np.float32)
    col = COLS.index(c)
    fin = np.isfinite(a)
    if not fin[k, col]:
        first = tuple(np.argwhere(~fin)[0])
        return "not finite" if first == (k, col) else ""
    if c == "r" and a[k, 3] <= 0:
        return "radius" if k == int(np.argmax(a[:, 3] <= 0)) else ""
    if c == "t" and k > 0 and a[k, 4] < a[k - 1, 4]:
        return "order" if k == int(np.nonzero(np.diff(a[:, 4]) < 0)[0][0]) + 1 else ""
    if c == "t" and a[k, 4] < 0:
        return "negative" if k == int(np.argmax(a[:, 4] < 0)) else ""
    return ""


def check(kind: str, arr, call=validate_attack_array, expect=None):
    """``call(arr)`` under the time limit: a valid array or a ValueError that names a bad element.

    ``expect``: a regex the message must match (or ``"valid"``).
    """
    with time_limit(LIMIT_S, f"{kind} case"):
        try:
            out = call(arr)
        except ValueError as e:
            msg = str(e)
            assert expect != "valid", f"{kind}: valid attack refused: {msg}"
            assert expect is None or re.search(expect, msg), f"{kind}: {msg!r} !~ {expect!r}"
            m = NAMED.search(msg)
            if m and "horizon" in msg:     # attack[0].t beyond the horizon: checked by expect
                assert m.group(0) == "[0].t", msg
            elif m:
                why = really_bad(arr, int(m.group(1)), m.group(2))
                assert why, f"{kind}: {msg!r} names an element that is not the first bad one"
            else:
                assert re.search(r"shape|dtype|K = 0|cannot be read|horizon", msg), msg
            TALLY.add(kind, "ValueError")
            return e
    assert expect is None or expect == "valid", f"{kind}: bad attack accepted ({expect})"
    TALLY.add(kind, "accepted (valid)")
    return out


def test_valid_attack_round_trips():
    a = base()
    out = check("valid", a, expect="valid")
    assert out.dtype == np.float32 and out.flags.c_contiguous and out.shape == (6, 5)
    assert np.array_equal(out, a.astype(np.float32))
    assert np.array_equal(Attack(a).spheres, out) and not Attack(a).spheres.flags.writeable
    check("valid", np.asfortranarray(a), expect="valid")
    ints = check("valid", np.array([[0, 1, 3, 1, 0], [0, 1, 2, 1, 1]], np.int64), expect="valid")
    assert ints.dtype == np.float32 and ints[1, 2] == 2.0


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf, 1e39, -3.5e38])
def test_non_finite_at_every_index_and_field(value):
    for k in range(6):
        for c, name in enumerate(COLS):
            a = base()
            a[k, c] = value
            why = "is not finite" if not np.isfinite(value) else "= .* is too large for float32"
            check("NaN / inf", a, expect=rf"attack\[{k}\]\.{name} {why}")
            check("NaN / inf", a, Attack, expect=rf"attack\[{k}\]\.{name} {why}")


@pytest.mark.parametrize("r", [0.0, -0.0, -1e-9, -0.08, -np.finfo(np.float32).max])
def test_zero_or_negative_radius_at_every_index(r):
    for k in range(6):
        a = base()
        a[k, 3] = r
        check("zero / negative radius", a, expect=rf"attack\[{k}\]\.r must be > 0")


def test_unsorted_and_negative_times():
    for k in range(1, 6):
        a = base()
        a[k, 4] = a[k - 1, 4] - 0.01
        check("unsorted times", a, expect=rf"attack\[{k}\]\.t = .* is before attack\[{k - 1}\]\.t")
    a = base()
    a[:, 4] = a[::-1, 4]
    check("unsorted times", a, expect=r"attack\[1\]\.t")
    for t0 in (-1e-6, -0.5, -1e30):
        a = base()
        a[0, 4] = t0
        check("negative times", a, expect=r"attack\[0\]\.t = .* is negative")
    a = base()
    a[:, 4] = 0.5                                          # all at once: allowed
    check("unsorted times", a, expect="valid")


@pytest.mark.parametrize("bad, pattern", [
    (np.zeros((0, 5)), r"K = 0"), ([], r"shape"), (np.zeros(0), r"shape"),
    (np.zeros(5), r"shape"), (np.zeros((6, 4)), r"shape"), (np.zeros((6, 6)), r"shape"),
    (np.zeros((1, 6, 5)), r"shape"), (np.float64(1.0), r"shape"), (np.zeros((5, 1)), r"shape"),
    (np.zeros((6, 5), np.complex64), r"dtype"), (np.zeros((6, 5), bool), r"dtype"),
    (np.full((6, 5), "1"), r"dtype"), (np.zeros((6, 5), "datetime64[s]"), r"dtype"),
    (np.zeros((6, 5), object), r"dtype"), (np.zeros((6, 5), "V8"), r"dtype"),
    ([[0, 0, 0, 0.1, 0], [0, 0, 0.1]], r"cannot be read|dtype"), (None, r"dtype|shape"),
    ("attack", r"dtype"), ({"x": 1}, r"dtype|shape"), ([[0, 0, 0, 0.1, 2 ** 70]], r"dtype"),
])
def test_empty_wrong_shape_wrong_dtype(bad, pattern):
    check("empty / shape / dtype", bad, expect=pattern)
    check("empty / shape / dtype", bad, Attack, expect=pattern)


def test_engine_names_the_field_and_index(engine):
    st0 = engine.initial_state()
    for k, c, v in ((0, 0, np.nan), (3, 3, -0.1), (5, 4, 0.0), (2, 1, np.inf)):
        a = base()
        a[k, c] = v
        check("via Engine.dodge", a, lambda x: engine.dodge(st0, x), expect=rf"\[{k}\]\.{COLS[c]}")
    h = engine.config.horizon
    late = base()
    late[:, 4] += h - late[0, 4] + 0.01
    check("beyond the horizon", late, lambda x: engine.dodge(st0, x),
          expect=r"attack\[0\]\.t = .* beyond the search horizon")
    check("beyond the horizon", late, lambda x: engine.dodge(st0, Attack(x)), expect="horizon")
    edge = base()
    edge[:, 4] += h - edge[0, 4]                          # first sphere exactly at the horizon
    check("beyond the horizon", edge, lambda x: engine.dodge(st0, x), expect="valid")
    far = base()
    far[-1, 4] = 1e30                                     # later spheres may be far in time
    check("beyond the horizon", far, lambda x: engine.dodge(st0, x), expect="valid")


@pytest.mark.parametrize("kw, pattern", [
    (dict(speed=0.0), "speed"), (dict(speed=-1.0), "speed"), (dict(speed=np.nan), "speed"),
    (dict(radius=0.0), "radius"), (dict(radius=np.inf), "radius"), (dict(fps=0), "fps"),
    (dict(target=[0, 1.5, 4]), "coincide"), (dict(origin=[0, np.nan, 4]), "finite"),
    (dict(origin=[0, 1.5]), "reshape|size|3"),
])
def test_ball_constructor_rejects_bad_parameters(kw, pattern):
    args = dict(origin=[0, 1.5, 4], target=[0, 1.5, 0], speed=6.0)
    args.update(kw)
    with time_limit(LIMIT_S, "ball"):
        with pytest.raises(ValueError, match=pattern):
            Attack.ball(**args)
    TALLY.add("Attack.ball parameters", "ValueError")


# ----------------------------------------------------------------------------- hypothesis

FUZZ = settings(max_examples=300, deadline=timedelta(milliseconds=1000), derandomize=True,
                database=None, suppress_health_check=[HealthCheck.too_slow])
BAD = [np.nan, np.inf, -np.inf, 0.0, -0.0, -1.0, 1e39, -1e39, 1e-45, 2.0, 1e6]


@st.composite
def damaged(draw):
    """A valid attack with up to 3 elements replaced by odd values."""
    K = draw(st.integers(1, 12))
    a = base(K)
    for _ in range(draw(st.integers(0, 3))):
        a[draw(st.integers(0, K - 1)), draw(st.integers(0, 4))] = draw(st.sampled_from(BAD))
    dt = draw(st.sampled_from([np.float64, np.float32, np.float16]))
    with np.errstate(over="ignore"):
        return a.astype(dt)


@FUZZ
@given(damaged())
def test_damaged_attacks(a):
    out = check("hypothesis: damaged", a)
    if isinstance(out, np.ndarray):
        f = a.astype(np.float32)
        assert np.isfinite(f).all() and (f[:, 3] > 0).all() and (f[:, 4] >= 0).all()
        assert (np.diff(f[:, 4]) >= 0).all() and np.array_equal(out, f)


@FUZZ
@given(hnp.arrays(st.sampled_from([np.float64, np.float32, np.int32, np.int64, np.uint8]),
                  hnp.array_shapes(min_dims=0, max_dims=3, max_side=7)))
def test_random_arrays(a):
    check("hypothesis: random arrays", a)


@settings(max_examples=40, deadline=timedelta(milliseconds=3000), derandomize=True,
          database=None, suppress_health_check=[HealthCheck.too_slow])
@given(damaged())
def test_engine_answers_or_refuses(engine, a):
    st0 = engine.initial_state()
    r = check("hypothesis: Engine.dodge", a, lambda x: engine.dodge(st0, x))
    if not isinstance(r, ValueError):
        assert isinstance(r.found, bool)
        assert not r.found or r.min_distance >= engine.config.clearance


def test_random_ball_batch_equals_random_balls():
    """The array-built balls are random_balls' balls: same draws, same sphere counts and
    (here, bit for bit) the same spheres; bad parameters are refused by name."""
    import numpy as np
    import pytest
    from dodge.attacks import AttackBatch, random_ball_batch, random_balls
    tg = np.random.default_rng(0).normal(size=(300, 3)) + [0.0, 1.4, 0.0]
    for kw in (dict(), dict(distance=(5.0, 8.0), speed=(4.0, 7.0), radius=0.06)):
        a = AttackBatch.from_attacks(random_balls(300, seed=3, targets=tg, **kw))
        b = random_ball_batch(300, seed=3, targets=tg, **kw)
        assert np.array_equal(a.offsets, b.offsets)
        np.testing.assert_allclose(b.data, a.data, rtol=0, atol=1e-6)
    a = AttackBatch.from_attacks(random_balls(50, seed=5))
    assert np.array_equal(a.offsets, random_ball_batch(50, seed=5).offsets)
    with pytest.raises(ValueError, match="radius"):
        random_ball_batch(5, radius=0.0)
    with pytest.raises(ValueError, match="n must be"):
        random_ball_batch(0)
