"""Tests of the embedded synthetic boxer (:mod:`dodge.datasets.synthetic`).

Everything is measured on the generated motion by forward kinematics
(``Clip.positions``); the generator's own bookkeeping (foot contacts, the
timeline) is only used to say *where* to measure.
"""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from dodge.annotations import load_annotations
from dodge.datasets import (
    SyntheticConfig,
    synthetic_boxer,
    synthetic_boxer_clips,
    synthetic_skeleton,
    synthetic_takes,
)
from dodge.motion import quat as Q

CMU_NAMES = ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg",
             "RightLeg", "RightFoot", "RightToeBase", "Spine", "Spine1", "Neck1", "Head",
             "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "RightShoulder", "RightArm",
             "RightForeArm", "RightHand")
# Parents as read from the HIERARCHY of cmu-boxing/box-1.bvh.
CMU_PARENTS = {"LeftUpLeg": "Hips", "LeftLeg": "LeftUpLeg", "LeftFoot": "LeftLeg",
               "LeftToeBase": "LeftFoot", "RightUpLeg": "Hips", "RightLeg": "RightUpLeg",
               "RightFoot": "RightLeg", "RightToeBase": "RightFoot", "Spine": "Hips",
               "Spine1": "Spine", "Neck1": "Spine1", "Head": "Neck1", "LeftShoulder": "Spine1",
               "LeftArm": "LeftShoulder", "LeftForeArm": "LeftArm", "LeftHand": "LeftForeArm",
               "RightShoulder": "Spine1", "RightArm": "RightShoulder",
               "RightForeArm": "RightArm", "RightHand": "RightForeArm"}
FEET = ("LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase")


@pytest.fixture(scope="module")
def takes():
    return synthetic_takes(seed=0, fps=60)


@pytest.fixture(scope="module")
def fk(takes):
    """Per take: (joint positions (F, J, 3), end-site positions (F, J, 3))."""
    return [t.clip.positions(end_sites=True) for t in takes]


def _frame(t: float, fps: float) -> int:
    return int(np.rint(t * fps))


def _to_heading(v: np.ndarray, heading: float) -> np.ndarray:
    """World vectors (..., 3) into the heading frame: x left, y up, z forward."""
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([c * v[..., 0] - s * v[..., 2], v[..., 1], s * v[..., 0] + c * v[..., 2]], -1)


def _runs(mask: np.ndarray) -> list:
    """``[(first, stop), ...]`` of the True runs of a 1-D bool array."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]))


# ----------------------------------------------------------------------------- skeleton


def test_skeleton_names_topology_channels():
    sk = synthetic_skeleton()
    assert sk.names == CMU_NAMES
    for j, name in enumerate(sk.names[1:], 1):
        assert sk.names[sk.parents[j]] == CMU_PARENTS[name], name
    assert sk.rot_orders == ("ZYX",) * 21
    assert sk.pos_orders[0] == "XYZ" and set(sk.pos_orders[1:]) == {""}
    assert sk.offsets.dtype == np.float32
    with_site = {n for n, e in zip(sk.names, sk.end_sites) if not np.isnan(e[0])}
    assert with_site == {"LeftToeBase", "RightToeBase", "Head", "LeftHand", "RightHand"}


def test_skeleton_rest_pose_conventions():
    sk = synthetic_skeleton()
    p = sk.rest_positions()
    i = sk.index
    # Y up, left at +X, toes forward (+Z), ~1.75 m adult.
    assert p[i("LeftUpLeg"), 0] > 0 > p[i("RightUpLeg"), 0]
    assert p[i("LeftHand"), 0] > 0.5 and p[i("RightHand"), 0] < -0.5
    assert p[i("LeftToeBase"), 2] > 0.05 and p[i("RightToeBase"), 2] > 0.05
    floor = p[i("LeftToeBase"), 1]
    head_top = p[i("Head"), 1] + sk.end_sites[i("Head"), 1]
    assert sk.end_sites[i("Head"), 1] == pytest.approx(0.10)
    assert 1.60 < head_top - floor < 1.80
    assert p[i("Head"), 1] > p[i("Neck1"), 1] > p[i("LeftArm"), 1] - 0.05
    # Hand end sites run along the forearm.
    fore = p[i("LeftHand")] - p[i("LeftForeArm")]
    site = sk.end_sites[i("LeftHand")]
    assert np.linalg.norm(site) == pytest.approx(0.08)
    assert np.dot(fore / np.linalg.norm(fore), site / np.linalg.norm(site)) > 0.999
    # Mirror symmetry.
    for n in CMU_NAMES:
        if n.startswith("Left"):
            a, b = sk.offsets[i(n)], sk.offsets[i("Right" + n[4:])]
            np.testing.assert_allclose(a * [-1, 1, 1], b)


def test_skeleton_matches_cmu_topology_and_rough_proportions(boxing):
    from dodge.motion.bvh import load_bvh

    ref = load_bvh(boxing / "box-1.bvh", scale=0.01).skeleton
    sk = synthetic_skeleton()
    assert ref.same_topology(sk)

    def length(s, chain):
        return sum(float(np.linalg.norm(s.offsets[s.index(n)])) for n in chain)

    # Limbs alike; our trunk is longer (CMU's Hips joint sits 10 cm above the hip joints).
    for chain in (("LeftLeg", "LeftFoot"), ("LeftForeArm", "LeftHand"),
                  ("RightLeg", "RightFoot"), ("RightForeArm", "RightHand")):
        assert length(sk, chain) == pytest.approx(length(ref, chain), rel=0.2), chain
    # Our own numbers, not the file's.
    assert not np.allclose(sk.offsets, ref.offsets, atol=0.01)


# ----------------------------------------------------------------------------- set and annotations


def test_set_size_counts_and_kinds(takes):
    clips, doc = synthetic_boxer_clips(seed=0)
    assert doc["format"] == "dodge-annotations/1"
    assert len(clips) == 4 and {c.name for c in clips} == set(doc["clips"])
    total = sum(c.duration for c in clips)
    assert 100 < total < 140
    dodges = [d for v in doc["clips"].values() for d in v["dodges"]]
    attacks = [a for v in doc["clips"].values() for a in v["attacks"]]
    assert len(dodges) >= 12 and len(attacks) >= 12
    assert {d["kind"] for d in dodges} == {"duck", "slip-lean", "lean-pull", "side-step"}
    assert {d["side"] for d in dodges if d["kind"] == "slip-lean"} == {"left", "right"}
    for d in dodges:
        assert d["joints"] == ["Head", "Neck1", "Spine1", "Spine"]
        assert d["grade"] in ("strong", "moderate")
    for a in attacks:
        assert a["kind"] == "punch"
        assert a["joints"] in (["RightHand", "RightForeArm"], ["LeftHand", "LeftForeArm"])
    assert {a["joints"][0] for a in attacks} == {"LeftHand", "RightHand"}
    # Every clip gets dodges and punches (a graph over any one clip has some).
    for v in doc["clips"].values():
        assert len(v["dodges"]) >= 3 and len(v["attacks"]) >= 3


def test_annotations_load_and_validate(takes):
    clips, doc = synthetic_boxer_clips(seed=0)
    ann = load_annotations(doc, clips={c.name: c for c in clips})
    assert ann.n_dodges == sum(len(v["dodges"]) for v in doc["clips"].values())
    assert ann.n_attacks == sum(len(v["attacks"]) for v in doc["clips"].values())
    sides = {a.side for a in ann.dodges if a.subtype == "slip-lean"}
    assert sides == {"left", "right"}


def test_synthetic_boxer_motion_set():
    ms = synthetic_boxer(seed=0)
    assert ms.names == ("synth-1", "synth-2", "synth-3", "synth-4")
    assert len(ms.actions("dodge")) >= 12 and len(ms.actions("attack")) >= 12
    assert ms.clips[0].skeleton.names == CMU_NAMES


def test_guard_between_actions(takes):
    """At least ~0.5 s of plain guard between actions, and around the clip."""
    for t in takes:
        ev = t.events
        assert ev[0].t0 >= 0.5 - 1e-9
        assert t.clip.duration - ev[-1].t1 >= 0.5 - 1e-9
        for a, b in itertools.pairwise(ev):
            assert b.t0 - a.t1 >= 0.5 - 1e-9, (a.kind, b.kind)
        ranges = sorted((x["start"], x["end"]) for x in
                        t.annotations["dodges"] + t.annotations["attacks"])
        for (_s0, e0), (s1, _e1) in itertools.pairwise(ranges):
            assert s1 - e0 > 0.5


# ----------------------------------------------------------------------------- determinism


def test_same_seed_bit_identical_other_seed_differs():
    a_clips, a_doc = synthetic_boxer_clips(seed=3)
    b_clips, b_doc = synthetic_boxer_clips(seed=3)
    c_clips, c_doc = synthetic_boxer_clips(seed=4)
    assert a_doc == b_doc and a_doc != c_doc
    for a, b, c in zip(a_clips, b_clips, c_clips):
        assert a.root_pos.tobytes() == b.root_pos.tobytes()
        assert a.rotations.tobytes() == b.rotations.tobytes()
        assert not np.array_equal(a.rotations, c.rotations)


def test_timeline_independent_of_fps():
    _, d60 = synthetic_boxer_clips(seed=1, fps=60)
    clips30, d30 = synthetic_boxer_clips(seed=1, fps=30)
    assert clips30[0].fps == 30
    for name in d60["clips"]:
        for key in ("dodges", "attacks"):
            r60 = [(x["start"], x["end"], x["kind"]) for x in d60["clips"][name][key]]
            r30 = [(x["start"], x["end"], x["kind"]) for x in d30["clips"][name][key]]
            assert r60 == r30


def test_config_is_used_and_checked():
    cfg = SyntheticConfig(n_clips=1, clip_seconds=12.0, dodges=("duck", "slip-left"),
                          jabs=1, crosses=1, steps=1, turns=1)
    clips, doc = synthetic_boxer_clips(seed=0, config=cfg)
    assert len(clips) == 1 and clips[0].duration == pytest.approx(12.0)
    assert [d["kind"] for d in doc["clips"]["synth-1"]["dodges"]] in (
        ["duck", "slip-lean"], ["slip-lean", "duck"])
    with pytest.raises(ValueError, match="clip_seconds"):
        synthetic_boxer_clips(config=SyntheticConfig(clip_seconds=5.0))
    with pytest.raises(ValueError, match=r"dodges\[1\]"):
        SyntheticConfig(dodges=("duck", "cartwheel"))
    with pytest.raises(ValueError, match="fps"):
        synthetic_boxer_clips(fps=0)


# ----------------------------------------------------------------------------- smoothness


def test_rotations_unit_and_smooth(takes, fk):
    for t, (pos, _) in zip(takes, fk):
        q = t.clip.rotations.astype(np.float64)
        np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-5)
        d = np.clip(np.abs(np.sum(q[1:] * q[:-1], -1)), 0.0, 1.0)
        step = np.degrees(2 * np.arccos(d))
        assert step.max() < 15.0, (t.clip.name, step.max())
        # Signs are continuous (no q -> -q jumps between frames).
        assert np.all(np.sum(q[1:] * q[:-1], -1) > 0)
        g = Q.R2Q(t.clip.global_rotations())
        gstep = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(g[1:] * g[:-1], -1)), 0, 1)))
        assert gstep.max() < 15.0
        speed = np.linalg.norm(np.diff(pos, axis=0), axis=-1) * t.clip.fps
        assert speed.max() < 12.0
        hands = [t.clip.skeleton.index(n) for n in ("LeftHand", "RightHand")]
        others = [j for j in range(21) if j not in hands]
        assert speed[:, hands].max() > 3.0  # punches are fast ...
        assert speed[:, others].max() < 6.0  # ... the rest is not


# ----------------------------------------------------------------------------- feet and heights


def _check_planted_feet(t, pos, site):
    """Planted feet: toes within 2 cm of the ground, no slide over 1 cm per plant."""
    sk = t.clip.skeleton
    for k, side in enumerate(("Left", "Right")):
        ankle = pos[:, sk.index(side + "Foot")].astype(np.float64)
        toe = pos[:, sk.index(side + "ToeBase")].astype(np.float64)
        tip = site[:, sk.index(side + "ToeBase")].astype(np.float64)
        planted = t.contacts[:, k]
        assert toe[planted, 1].max() <= 0.02 and tip[planted, 1].max() <= 0.02
        assert toe[planted, 1].min() >= 0.0
        runs = _runs(planted)
        assert len(runs) >= 6
        for a, b in runs:
            for p in (ankle, toe, tip):
                slide = np.linalg.norm(p[a:b] - p[a], axis=-1).max()
                assert slide <= 0.01, (t.clip.name, side, a, b, slide)
        # Between plants the foot lifts a few cm and lands elsewhere.
        for (_, b0), (a1, _) in itertools.pairwise(runs):
            lift = toe[b0:a1, 1].max() - toe[b0 - 1, 1]
            assert 0.02 < lift < 0.08
            assert np.linalg.norm(toe[a1] - toe[b0 - 1]) > 0.05


def test_planted_feet_stay_on_the_ground(takes, fk):
    for t, (pos, site) in zip(takes, fk):
        assert t.contacts.mean() > 0.8
        _check_planted_feet(t, pos, site)


def test_pelvis_lowered_where_steps_are_too_long():
    """Long steps from a tall stance: the pelvis gives way, the feet still do not slide."""
    cfg = SyntheticConfig(n_clips=1, step_length=(0.45, 0.5), hips_height=0.97)
    (t,) = synthetic_takes(seed=0, config=cfg)
    assert t.pelvis_lowered.max() > 0.03
    pos, site = t.clip.positions(end_sites=True)
    _check_planted_feet(t, pos, site)
    assert 0.70 <= pos[:, 0, 1].min()
    q = t.clip.rotations.astype(np.float64)
    step = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(q[1:] * q[:-1], -1)), 0, 1)))
    assert step.max() < 15.0


def test_feet_never_below_ground(fk):
    for pos, site in fk:
        sk = synthetic_skeleton()
        feet = [sk.index(n) for n in FEET]
        assert pos[:, feet, 1].min() >= -0.02
        toes = [sk.index("LeftToeBase"), sk.index("RightToeBase")]
        assert site[:, toes, 1].min() >= -0.02


def test_pelvis_and_head_heights(takes, fk):
    for t, (pos, site) in zip(takes, fk):
        sk = t.clip.skeleton
        hips, head = pos[:, 0, 1], pos[:, sk.index("Head"), 1]
        assert 0.70 <= hips.min() and hips.max() <= 1.05
        assert head.max() <= 1.75
        ducking = np.zeros(t.clip.n_frames, bool)
        for e in t.events:
            if e.kind == "duck":
                ducking[_frame(e.t0, 60):_frame(e.t1, 60) + 1] = True
        assert head[~ducking].min() >= 1.40
        assert site[:, sk.index("Head"), 1].max() <= 1.80
        assert t.pelvis_lowered.max() < 0.05


def test_steps_and_turns_move_the_root(takes):
    for t in takes:
        g = t.ground
        kinds = {e.kind for e in t.events}
        assert {"step", "turn", "side-step"} <= kinds
        assert np.ptp(g[:, 2]) > np.radians(20)
        yaw = Q.yaw_of(t.clip.rotations[:, 0].astype(np.float64))
        assert np.ptp(np.unwrap(yaw)) > np.radians(20)
        assert np.linalg.norm(t.clip.root_pos[:, [0, 2]] - t.clip.root_pos[0, [0, 2]],
                              axis=-1).max() > 0.2


# ----------------------------------------------------------------------------- dodges and punches


def test_dodges_move_the_head_away(takes, fk):
    seen = set()
    for t, (pos, _) in zip(takes, fk):
        sk = t.clip.skeleton
        H = sk.index("Head")
        for d in t.annotations["dodges"]:
            f0, f1 = _frame(d["start"], 60), _frame(d["end"], 60)
            heading = t.ground[f0, 2]
            world = _to_heading(pos[f1, H] - pos[f0, H].astype(np.float64), heading)
            rel = _to_heading((pos[f1, H] - pos[f1, 0]) - (pos[f0, H] - pos[f0, 0]), heading)
            # ``end`` is (within the bounce) the furthest point of the dodge.
            after = _frame(d["end"] + 0.8, 60)
            span = np.linalg.norm(pos[f0:after, H] - pos[f0, H], axis=-1)
            assert span[f1 - f0] >= 0.93 * span.max()
            amount = float(d["note"].split()[-1].rstrip("cm")) / 100
            kind = d["kind"]
            seen.add((kind, d.get("side")))
            if kind == "duck":
                assert 0.10 <= -world[1] <= 0.30
                assert -world[1] == pytest.approx(amount, abs=0.006)
                assert 0.10 <= pos[f0, 0, 1] - pos[f1, 0, 1] + 0.02
            elif kind == "slip-lean":
                sign = 1 if d["side"] == "left" else -1
                assert 0.12 <= sign * world[0] <= 0.25
                assert sign * rel[0] > 0.08
            elif kind == "lean-pull":
                assert -world[2] > 0.10 and -rel[2] > 0.08
            else:
                sign = 1 if d["side"] == "left" else -1
                assert sign * world[0] > 0.25
            if kind != "side-step":
                assert np.linalg.norm(rel) > 0.08
            assert np.linalg.norm(world) > 0.08
    assert {("slip-lean", "left"), ("slip-lean", "right"), ("duck", None),
            ("lean-pull", None)} <= seen


def test_punches_extend_the_hand(takes, fk):
    for t, (pos, _) in zip(takes, fk):
        sk = t.clip.skeleton
        for a in t.annotations["attacks"]:
            f0, f1 = _frame(a["start"], 60), _frame(a["end"], 60)
            assert 0.12 <= a["end"] - a["start"] <= 0.2
            side = a["joints"][0][:-4]
            h, s = sk.index(side + "Hand"), sk.index(side + "Arm")
            heading = t.ground[f0, 2]
            rel = _to_heading((pos[f1, h] - pos[f1, 0]) - (pos[f0, h] - pos[f0, 0]), heading)
            assert rel[2] > 0.30 and np.linalg.norm(rel) > 0.35, (a, rel)
            # Full extension at ``end``; back in guard within 0.3 s.
            reach = np.linalg.norm(pos[:, h] - pos[:, s], axis=-1)
            window = reach[f0:_frame(a["end"] + 0.3, 60)]
            assert reach[f1] >= 0.97 * window.max() and reach[f1] > 0.5
            assert window[-1] < reach[f0] + 0.03


def test_bvh_round_trip(tmp_path, takes):
    from dodge.motion.bvh import load_bvh

    clip = takes[0].clip.slice(0, 240)
    path = tmp_path / "synth.bvh"
    clip.to_bvh(path)
    back = load_bvh(path)
    assert back.skeleton.same_topology(clip.skeleton)
    np.testing.assert_allclose(back.positions(), clip.positions(), atol=2e-3)
