"""resample, mirror_name / mirror_map / mirror, retarget: tiny hand-made clips
and the real CMU files."""
from __future__ import annotations

import numpy as np
import pytest

from dodge.motion import quat as Q
from dodge.motion.bvh import load_bvh
from dodge.motion.ops import leg_length, mirror, mirror_map, mirror_name, resample, retarget
from dodge.motion.skeleton import Clip, Skeleton

REFLECT = np.array([-1.0, 1.0, 1.0])


def close(a, b, tol, what=""):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    assert a.shape == b.shape, f"{what}: shape {a.shape} != {b.shape}"
    err = np.abs(a - b)
    assert not (err > tol).any(), (f"{what}: max error {err.max():.3g} at "
                                   f"{tuple(np.unravel_index(err.argmax(), err.shape))}")


def same_rotation(a, b, tol, what=""):
    close(Q.Q2R(a), Q.Q2R(b), tol, what)


def tiny_clip(F=11, fps=10.0, seed=0, translations=False):
    rng = np.random.default_rng(seed)
    sk = Skeleton(["Hips", "LeftLeg", "RightLeg", "Spine"], [-1, 0, 0, 0],
                  [[0, 1, 0], [0.1, -0.5, 0], [-0.1, -0.5, 0], [0, 0.3, 0]],
                  pos_orders=("XYZ", "XYZ" if translations else "", "", ""))
    rot = Q.normalize(rng.normal(size=(F, 4, 4)))
    tr = None
    root = rng.normal(size=(F, 3))
    if translations:
        tr = np.repeat(sk.offsets[None], F, 0).astype(np.float64)
        tr[:, 0] = root
        tr[:, 1] += rng.normal(scale=0.05, size=(F, 3))
    return Clip("tiny", fps, sk, root, rot, tr)


@pytest.fixture(scope="module")
def box1(boxing):
    return load_bvh(boxing / "box-1.bvh", scale=0.01)


# ----------------------------------------------------------------- resample

def test_resample_same_fps_is_identity():
    c = tiny_clip(translations=True)
    r = resample(c, 10.0)
    assert r.n_frames == c.n_frames and r.fps == c.fps
    assert np.array_equal(r.rotations, c.rotations) and np.array_equal(r.root_pos, c.root_pos)
    assert np.array_equal(r.translations, c.translations)


@pytest.mark.parametrize("fps,frames", [(30.0, 31), (7.0, 8), (5.0, 6), (2.5, 3), (10.5, 11)])
def test_resample_frame_count(fps, frames):
    c = tiny_clip()  # 11 frames at 10 fps: 1 s
    r = resample(c, fps)
    assert r.n_frames == frames == int(np.floor(c.duration * fps)) + 1
    assert r.fps == fps


def test_resample_halves_by_taking_every_other_frame():
    c = tiny_clip(F=21, fps=20.0, translations=True)
    r = resample(c, 10.0)
    assert r.n_frames == 11
    close(r.rotations, c.rotations[::2], 0, "rotations")
    close(r.root_pos, c.root_pos[::2], 0, "root")
    close(r.translations, c.translations[::2], 0, "translations")


def test_resample_interpolates_slerp_and_lerp():
    sk = Skeleton(["r"], [-1], [[0, 0, 0]])
    q = np.stack([Q.axis_angle("Z", 0.0), -Q.axis_angle("Z", np.pi / 2)])[:, None]  # far sign
    c = Clip("s", 1.0, sk, [[0, 0, 0], [2, 4, 6]], q)
    r = resample(c, 2.0)
    assert r.n_frames == 3
    same_rotation(r.rotations[1, 0], Q.axis_angle("Z", np.pi / 4), 1e-6, "shortest-arc slerp")
    close(r.root_pos[1], [1, 2, 3], 1e-6, "lerp")
    same_rotation(r.rotations[2, 0], c.rotations[1, 0], 1e-7)


def test_resample_rejects_bad_fps():
    with pytest.raises(ValueError, match="fps"):
        resample(tiny_clip(), 0)
    with pytest.raises(ValueError, match="fps"):
        resample(tiny_clip(), float("nan"))


@pytest.mark.realdata
def test_resample_real_120_to_60(mocap):
    c = load_bvh(mocap / "cmu-77-duck" / "77_09.bvh", scale=0.05644)
    r = resample(c, 60)
    assert r.fps == 60.0 and r.n_frames == 494
    close(r.rotations, c.rotations[::2], 0)
    close(r.positions(), c.positions()[::2], 1e-6)
    back = resample(r, 120)
    assert back.n_frames == 987  # the last odd frame is beyond the 60 fps clip's end
    close(back.positions()[::2], r.positions(), 1e-6)
    # the in-between frames are interpolated, close to the real ones at 120 fps
    err = np.linalg.norm(back.positions()[1::2] - c.positions()[1:987:2], axis=-1)
    assert err.max() < 0.05 and np.median(err) < 0.003, (err.max(), np.median(err))


# ----------------------------------------------------------------- mirror names

@pytest.mark.parametrize("name,expect", [
    ("LeftHand", "RightHand"), ("RightUpLeg", "LeftUpLeg"), ("LeftToeBase", "RightToeBase"),
    ("LHipJoint", "RHipJoint"), ("RThumb", "LThumb"), ("LFingers", "RFingers"),
    ("lfemur", "rfemur"), ("rtibia", "ltibia"), ("lhand", "rhand"), ("rhipjoint", "lhipjoint"),
    ("lowerback", "lowerback"), ("lowerneck", "lowerneck"), ("root", "root"),
    ("Hips", "Hips"), ("Head", "Head"), ("Spine1", "Spine1"), ("Chest2", "Chest2"),
    ("hand_L", "hand_R"), ("arm.R", "arm.L"), ("L_foot", "R_foot"), ("left_foot", "right_foot"),
    ("foot_right", "foot_left"), ("LEFT_ARM", "RIGHT_ARM"), ("Bright", "Bright"),
    ("LowerBack", "LowerBack"), ("RootNode", "RootNode"), ("lamp", "lamp"),
])
def test_mirror_name(name, expect):
    assert mirror_name(name) == expect
    assert mirror_name(expect) == name


def test_mirror_name_acclaim_rule_uses_the_skeleton():
    assert mirror_name("lamp", ["lamp", "ramp"]) == "ramp"
    assert mirror_name("lowerback", ["lowerback", "rowerback"]) == "rowerback"
    assert mirror_name("lowerback", ["lowerback", "lfemur", "rfemur"]) == "lowerback"
    assert mirror_name("lfemur", ["lfemur"]) == "lfemur"


@pytest.mark.realdata
@pytest.mark.parametrize("rel,scale,n_pairs", [("cmu-boxing/box-1.bvh", 0.01, 8),
                                               ("cmu-77-duck/77_09.bvh", 0.05644, 12),
                                               ("cmu-16-walk/16_01.bvh", 1.0, 12)])
def test_mirror_map_real(mocap, rel, scale, n_pairs):
    sk = load_bvh(mocap / rel, scale=scale).skeleton
    m = mirror_map(sk)
    assert m.dtype == np.int32 and m.shape == (sk.n_joints,)
    assert np.array_equal(m[m], np.arange(sk.n_joints))
    assert (m != np.arange(sk.n_joints)).sum() == 2 * n_pairs
    for central in ("Hips", "root", "lowerback", "Head", "head", "Spine", "Neck1"):
        if sk.has(central):
            assert m[sk.index(central)] == sk.index(central)
    for a, b in (("LeftHand", "RightHand"), ("lhand", "rhand"), ("LHipJoint", "RHipJoint"),
                 ("lfemur", "rfemur")):
        if sk.has(a):
            assert m[sk.index(a)] == sk.index(b)


def test_mirror_map_errors():
    sk = Skeleton(["Hips", "LeftLeg"], [-1, 0], np.zeros((2, 3)))
    with pytest.raises(ValueError, match="'LeftLeg'.*'RightLeg'"):
        mirror_map(sk)
    sk = Skeleton(["Hips", "LeftLeg", "Spine", "RightLeg"], [-1, 0, 0, 2], np.zeros((4, 3)))
    with pytest.raises(ValueError, match="mirrored parents"):
        mirror_map(sk)


# ----------------------------------------------------------------- mirror

def test_mirror_tiny_by_hand():
    sk = Skeleton(["Hips", "LeftLeg", "RightLeg"], [-1, 0, 0],
                  [[0, 0, 0], [0.2, -1, 0.1], [-0.3, -1, 0]])
    rot = np.zeros((1, 3, 4))
    rot[..., 0] = 1
    rot[0, 0] = Q.axis_angle("Y", 0.5)
    c = Clip("t", 30, sk, [[1.0, 0.5, 2.0]], rot)
    m = mirror(c)
    assert m.name == "t-mirror" and m.skeleton.names == sk.names
    close(m.root_pos, [[-1, 0.5, 2]], 1e-7)
    close(m.skeleton.offsets, [[0, 0, 0], [0.3, -1, 0], [-0.2, -1, 0.1]], 1e-7, "offsets")
    same_rotation(m.rotations[0, 0], Q.axis_angle("Y", -0.5), 1e-7, "yaw reflected")
    p = c.positions()[0]
    close(m.positions()[0], p[[0, 2, 1]] * REFLECT, 1e-6)


def test_mirror_keeps_translations_and_input():
    c = tiny_clip(translations=True)
    before = c.rotations.copy()
    m = mirror(c)
    mm = mirror_map(c.skeleton)
    close(m.positions(), c.positions()[:, mm] * REFLECT, 1e-5)
    close(m.translations[:, 2], c.translations[:, 1] * REFLECT, 0)
    assert m.skeleton.pos_orders == ("XYZ", "", "XYZ", "")
    assert np.array_equal(c.rotations, before)
    mm2 = mirror(m)
    assert mm2.name == "tiny"
    close(mm2.translations, c.translations, 0)


@pytest.mark.realdata
def test_mirror_real_box1_fk(box1):
    c = box1.slice(0, 300)
    m = mirror(c)
    perm = mirror_map(c.skeleton)
    assert m.name == "box-1-mirror"
    close(m.positions(), c.positions()[:, perm] * REFLECT, 1e-5, "mirrored FK")
    _, sm = m.positions(end_sites=True)
    _, sc = c.positions(end_sites=True)
    close(np.nan_to_num(sm), np.nan_to_num(sc[:, perm] * REFLECT), 1e-5, "end sites")
    twice = mirror(m)
    assert twice.name == "box-1"
    close(twice.rotations, c.rotations, 0)
    close(twice.root_pos, c.root_pos, 0)
    close(twice.skeleton.offsets, c.skeleton.offsets, 0)
    close(twice.positions(), c.positions(), 1e-6)


@pytest.mark.realdata
def test_mirror_real_77_09_fk(mocap):
    c = load_bvh(mocap / "cmu-77-duck" / "77_09.bvh", scale=0.05644)
    m = mirror(c)
    close(m.positions(), c.positions()[:, mirror_map(c.skeleton)] * REFLECT, 1e-5)
    close(mirror(m).positions(), c.positions(), 1e-6)


# ----------------------------------------------------------------- retarget

def test_leg_length():
    sk = Skeleton(["Hips", "LeftFoot", "Spine"], [-1, 0, 0],
                  [[0, 0.9, 0], [0.1, -0.85, 0.05], [0, -2, 0]])
    assert leg_length(sk) == pytest.approx(0.85)
    flat = Skeleton(["a", "b"], [-1, 0], [[0, 0, 0], [0, 1, 0]])
    with pytest.raises(ValueError, match="not below"):
        leg_length(flat)


@pytest.mark.realdata
def test_retarget_topology_errors(box1, mocap):
    other = load_bvh(mocap / "cmu-77-duck" / "77_09.bvh", scale=0.05644).skeleton
    with pytest.raises(ValueError, match="joint 1 differs: clip has 'LeftUpLeg', reference "
                                         "has 'LHipJoint'"):
        retarget(box1, other)
    sk = box1.skeleton
    parents = sk.parents.copy()
    parents[2] = 0  # LeftLeg hangs from the Hips
    moved = Skeleton(sk.names, parents, sk.offsets)
    with pytest.raises(ValueError, match="joint 2 \\('LeftLeg'\\)"):
        retarget(box1, moved)
    short = Skeleton(sk.names[:5], sk.parents[:5], sk.offsets[:5])
    with pytest.raises(ValueError, match="joint 5 differs.*'RightUpLeg'.*None"):
        retarget(box1, short)


def test_retarget_tiny_with_translations():
    c = tiny_clip(translations=True)
    ref = c.skeleton.with_offsets(c.skeleton.offsets * 2)
    r = retarget(c, ref)
    assert leg_length(ref) == pytest.approx(2 * leg_length(c.skeleton))
    close(r.root_pos, c.root_pos * 2, 1e-6)
    close(r.translations[:, 1], ref.offsets[1] + (c.translations[:, 1] - c.skeleton.offsets[1])
          * 2, 1e-6)
    # uniform scaling: the whole motion scales by 2
    close(r.positions(), c.positions() * 2, 1e-5)
    assert np.array_equal(r.rotations, c.rotations)


@pytest.mark.realdata
def test_retarget_box3_onto_box1(boxing, box1):
    b3 = load_bvh(boxing / "box-3.bvh", scale=0.01)
    ref = box1.skeleton
    r = retarget(b3, ref)
    assert r.skeleton.n_joints == ref.n_joints == 21 and r.n_frames == b3.n_frames
    assert r.skeleton.same_topology(ref)
    close(np.linalg.norm(r.skeleton.offsets, axis=1), np.linalg.norm(ref.offsets, axis=1), 1e-7,
          "bone lengths")
    assert np.array_equal(r.rotations, b3.rotations)
    ratio = leg_length(ref) / leg_length(b3.skeleton)
    assert 0.9 < ratio < 1.0  # subject 13 is taller than subject 14
    close(r.root_pos, b3.root_pos * ratio, 1e-6)
    toes = [ref.index("LeftToeBase"), ref.index("RightToeBase")]
    got = r.positions()[:, toes, 1].min()
    want = b3.positions()[:, toes, 1].min() * ratio
    assert abs(got - want) < 0.03, (got, want)
    # and the feet stay near the ground all along: per-frame lowest toe within 5 cm
    lo_r = r.positions()[:, toes, 1].min(axis=1)
    lo_o = b3.positions()[:, toes, 1].min(axis=1) * ratio
    assert np.percentile(np.abs(lo_r - lo_o), 95) < 0.05
