"""The embedded default data set: a synthetic shadow-boxer.

The quick start and ``dodge demo`` must run without the CMU files (they
live outside the repository), so the project makes its own motion set,
deterministically and with NumPy only: a boxer on the CMU boxing skeleton
(21 joints, the same names and topology, its own round-number bone lengths
for a 1.75 m adult) who stands in guard with a rhythmic bounce, shuffles
forward, back and sideways, turns, throws jabs and crosses and dodges (ducks,
slips to both sides, lean-backs, side-steps), with the dodge and attack
ranges annotated in the ``dodge-annotations/1`` format of DESIGN.md §4
"Annotations".  It is the input of the whole pipeline of DESIGN.md §3.

How it is made: :mod:`._schedule` draws each clip's timeline from
``numpy.random.default_rng([seed, clip])``; :mod:`._curves` samples smooth
control curves; :mod:`._pose` solves legs and arms with analytic two-bone
IK (planted feet keep their world position exactly).  Units and frames are
those of :mod:`dodge.motion.skeleton`: metres, seconds, radians, Y up, the
character faces +Z in the rest pose with its left side at +X.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..motion.skeleton import Clip, Skeleton
from ._curves import build_curves
from ._pose import pose_clip
from ._schedule import DODGES, draw_schedule

__all__ = [
    "EVADING_JOINTS",
    "JOINT_NAMES",
    "PARENTS",
    "SyntheticConfig",
    "SyntheticTake",
    "synthetic_boxer",
    "synthetic_boxer_clips",
    "synthetic_skeleton",
    "synthetic_takes",
]

#: The CMU boxing joint names, in the files' (topological) order.
JOINT_NAMES = ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
               "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
               "Spine", "Spine1", "Neck1", "Head",
               "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
               "RightShoulder", "RightArm", "RightForeArm", "RightHand")
#: Parent of each joint (``-1`` for the root), as in the CMU boxing files.
PARENTS = (-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 10, 13, 14, 15, 10, 17, 18, 19)
#: The joints annotated as evading in every dodge.
EVADING_JOINTS = ("Head", "Neck1", "Spine1", "Spine")

# Rest offsets (metres, parent frame) of the left side and the spine; the
# right side mirrors x.  Standing straight the hips are at 0.99 m, the base
# of the skull at 1.60 m and the head's end site at 1.70 m.
_LEFT = {"UpLeg": (0.09, -0.06, 0.0), "Leg": (0.0, -0.43, 0.0), "Foot": (0.0, -0.42, 0.0),
         "ToeBase": (0.0, -0.065, 0.12), "Shoulder": (0.03, 0.16, 0.0),
         "Arm": (0.15, 0.02, 0.0), "ForeArm": (0.30, 0.0, 0.0), "Hand": (0.27, 0.0, 0.0)}
_SPINE = {"Hips": (0.0, 0.0, 0.0), "Spine": (0.0, 0.12, 0.0), "Spine1": (0.0, 0.14, 0.0),
          "Neck1": (0.0, 0.20, 0.0), "Head": (0.0, 0.15, 0.0)}
_END_SITES = {"LeftToeBase": (0.0, 0.0, 0.06), "RightToeBase": (0.0, 0.0, 0.06),
              "Head": (0.0, 0.10, 0.0), "LeftHand": (0.08, 0.0, 0.0),
              "RightHand": (-0.08, 0.0, 0.0)}


@dataclass(frozen=True)
class SyntheticConfig:
    """Tunables of the synthetic boxer (lengths metres, times seconds).

    Ranges are ``(low, high)`` and drawn uniformly per action.

    Attributes
    ----------
    n_clips, clip_seconds : how many clips and how long each is.
    min_gap : seconds of plain guard at least between two actions (and
        before the first and after the last).
    dodges : the dodges of each clip: ``duck``, ``slip-left``,
        ``slip-right``, ``lean``, ``side-step-left``, ``side-step-right``.
    jabs, crosses, steps, turns : counts per clip (steps go forward, back,
        left, right, then random; turns left, right, then random).
    hips_height : pelvis height in guard (knees slightly bent), metres.
    bounce_amplitude : metres, and ``bounce_hz`` its frequency range.
    lead_foot, rear_foot : ``(x, z)`` ankle positions in the heading frame.
    guard_hands : left and right ``(x, y, z)`` hand targets in the Spine1
        frame (in front of the chin).
    max_leg_reach : fraction of the leg length a leg may stretch to; the
        pelvis is lowered where a foot target would need more.
    """

    n_clips: int = 4
    clip_seconds: float = 30.0
    min_gap: float = 0.5
    dodges: tuple = ("duck", "duck", "slip-left", "slip-right", "lean",
                     "side-step-left", "side-step-right")
    jabs: int = 4
    crosses: int = 3
    steps: int = 5
    turns: int = 2
    hips_height: float = 0.94
    bounce_amplitude: float = 0.012
    bounce_hz: tuple = (1.6, 2.2)
    ankle_height: float = 0.08
    lead_foot: tuple = (0.10, 0.16)
    rear_foot: tuple = (-0.12, -0.16)
    lead_foot_yaw_degrees: float = -15.0
    rear_foot_yaw_degrees: float = -35.0
    pelvis_yaw_degrees: float = -20.0
    chest_yaw_degrees: float = -10.0
    guard_lean_degrees: float = 6.0
    guard_hands: tuple = ((0.06, 0.30, 0.26), (-0.06, 0.29, 0.23))
    elbow_out: float = 0.25
    max_leg_reach: float = 0.985
    leg_smoothing_seconds: float = 0.15
    step_length: tuple = (0.15, 0.25)
    step_seconds: tuple = (0.40, 0.55)
    foot_lift: tuple = (0.03, 0.05)
    turn_degrees: tuple = (25.0, 50.0)
    turn_seconds: tuple = (0.55, 0.80)
    side_step_length: tuple = (0.30, 0.40)
    side_step_seconds: tuple = (0.30, 0.40)
    punch_extend_seconds: tuple = (0.14, 0.17)
    punch_retract_seconds: tuple = (0.14, 0.18)
    punch_bend_degrees: tuple = (30.0, 36.0)
    duck_hips_drop: tuple = (0.10, 0.16)
    duck_flex_degrees: tuple = (16.0, 28.0)
    slip_bend_degrees: tuple = (14.0, 20.0)
    lean_back_degrees: tuple = (14.0, 20.0)

    def __post_init__(self):
        if int(self.n_clips) < 1:
            raise ValueError(f"SyntheticConfig.n_clips must be >= 1, got {self.n_clips}")
        if not self.clip_seconds > 0:
            raise ValueError(f"SyntheticConfig.clip_seconds must be > 0, got {self.clip_seconds}")
        if self.min_gap < 0:
            raise ValueError(f"SyntheticConfig.min_gap must be >= 0, got {self.min_gap}")
        for name in ("jabs", "crosses", "steps", "turns"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"SyntheticConfig.{name} must be >= 0")
        allowed = {"duck", "slip-left", "slip-right", "lean", "side-step-left",
                   "side-step-right"}
        for i, d in enumerate(self.dodges):
            if d not in allowed:
                raise ValueError(f"SyntheticConfig.dodges[{i}] = {d!r}; allowed: "
                                 f"{sorted(allowed)}")
        if not 0.5 < self.max_leg_reach < 0.99:
            raise ValueError("SyntheticConfig.max_leg_reach must lie in (0.5, 0.99)")


def synthetic_skeleton() -> Skeleton:
    """The synthetic boxer's skeleton: CMU boxing names and topology.

    21 joints, metres, Y up, facing +Z in the rest pose (a T-pose: legs
    straight down, arms along +-X), left side at +X.  Every joint has
    rotation channels ``"ZYX"``; the root also has position channels
    ``"XYZ"``.  End Sites: toes (6 cm forward), head (10 cm up: ``Head`` is
    the base of the skull, as in the CMU files), hands (8 cm along the
    forearm).

    Returns
    -------
    Skeleton
        ``offsets`` ``(21, 3)`` float32 metres, parent frame;
        ``end_sites`` ``(21, 3)`` float32 metres, joint frame (NaN rows
        where there is none).
    """
    offsets = np.zeros((len(JOINT_NAMES), 3), np.float32)
    for j, name in enumerate(JOINT_NAMES):
        if name in _SPINE:
            offsets[j] = _SPINE[name]
        else:
            side, part = ("Left", name[4:]) if name.startswith("Left") else ("Right", name[5:])
            x, y, z = _LEFT[part]
            offsets[j] = (x if side == "Left" else -x, y, z)
    ends = np.full((len(JOINT_NAMES), 3), np.nan, np.float32)
    for name, v in _END_SITES.items():
        ends[JOINT_NAMES.index(name)] = v
    return Skeleton(JOINT_NAMES, np.array(PARENTS, np.int32), offsets, ends,
                    ("ZYX",) * len(JOINT_NAMES), ("XYZ",) + ("",) * (len(JOINT_NAMES) - 1))


def _sway_params(rng: np.random.Generator, cfg: SyntheticConfig) -> np.ndarray:
    """``(6, 3, 3)`` (frequency Hz, phase rad, weight) for the idle channels."""
    p = np.zeros((6, 3, 3))
    fb = rng.uniform(*cfg.bounce_hz)
    p[0] = [[fb, rng.uniform(0, 2 * np.pi), 1.0], [2 * fb, rng.uniform(0, 2 * np.pi), 0.15],
            [0.0, 0.0, 0.0]]
    for k in range(1, 6):
        f = rng.uniform(0.15, 0.7, 3)
        ph = rng.uniform(0, 2 * np.pi, 3)
        w = rng.dirichlet(np.ones(3))
        p[k] = np.stack([f, ph, w], -1)
    return p


def _annotate(clip: Clip, events: list, ground: np.ndarray) -> dict:
    """The clip's ``dodges`` and ``attacks`` lists, with notes measured by FK."""
    fps = clip.fps
    pos = clip.positions()
    sk = clip.skeleton
    head = pos[:, sk.index("Head")]
    dodges, attacks = [], []
    for e in events:
        f0 = int(np.rint(e.t0 * fps))
        f1 = min(int(np.rint(e.t_extreme * fps)), clip.n_frames - 1)
        yaw = ground[f0, 2]
        # World displacement of the head in the heading frame at the start: x left, z forward.
        d = head[f1].astype(np.float64) - head[f0]
        c, s = np.cos(yaw), np.sin(yaw)
        lat, up, fwd = c * d[0] - s * d[2], d[1], s * d[0] + c * d[2]
        entry = {"start": round(e.t0, 4), "end": round(e.t_extreme, 4)}
        if e.kind == "punch":
            hand = "LeftHand" if e.params["side"] > 0 else "RightHand"
            fore = "LeftForeArm" if e.params["side"] > 0 else "RightForeArm"
            entry.update(kind="punch", joints=[hand, fore], note=e.params["name"])
            attacks.append(entry)
            continue
        if e.kind not in DODGES:
            continue
        side = e.params.get("side")
        word = None if side is None else ("LEFT" if side > 0 else "RIGHT")
        if e.kind == "duck":
            amount, note = -up, "duck {:.0f}cm"
        elif e.kind == "slip":
            amount, note = abs(lat), f"slip/lean {word} {{:.0f}}cm"
        elif e.kind == "lean":
            amount, note = -fwd, "lean/pull BACK {:.0f}cm"
        else:
            amount, note = abs(lat), f"side-step {word} {{:.0f}}cm"
        entry.update(kind=DODGES[e.kind], joints=list(EVADING_JOINTS),
                     grade="strong" if amount >= 0.18 else "moderate",
                     note=note.format(100 * amount))
        if word is not None:
            entry["side"] = word.lower()
        dodges.append(entry)
    return {"dodges": dodges, "attacks": attacks}


@dataclass(frozen=True, eq=False)
class SyntheticTake:
    """One generated clip with what the generator knows about it.

    Attributes
    ----------
    clip : Clip
    annotations : dict
        The clip's entry of the ``dodge-annotations/1`` document
        (``{"dodges": [...], "attacks": [...]}``).
    events : tuple of :class:`._schedule.Event`
        The timeline the clip was made from (every action, steps and turns
        included, with its recovery), in time order.
    ground : (F, 3) float64
        The root's ground path, world frame: x metres, z metres, heading
        radians (the way the character faces; the pelvis itself is turned
        ``pelvis_yaw_degrees`` from it in guard).
    contacts : (F, 2) bool
        True where the left / right foot is planted (its ankle and toes keep
        their world position).
    pelvis_lowered : (F,) float64, metres
        How far the pelvis was lowered to keep both feet in reach (0 where
        the curves needed no help).
    """

    clip: Clip
    annotations: dict
    events: tuple
    ground: np.ndarray
    contacts: np.ndarray
    pelvis_lowered: np.ndarray


def synthetic_takes(seed: int = 0, fps: float = 60,
                    config: SyntheticConfig | None = None) -> list:
    """The generated clips as :class:`SyntheticTake` records (clips plus contacts).

    Same parameters as :func:`synthetic_boxer_clips`, which is built on it.
    """
    cfg = config if config is not None else SyntheticConfig()
    if not isinstance(cfg, SyntheticConfig):
        raise TypeError(f"config must be a SyntheticConfig, got {type(cfg).__name__}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"synthetic_boxer_clips: fps must be positive, got {fps}")
    seed = int(seed)
    sk = synthetic_skeleton()
    takes = []
    for k in range(int(cfg.n_clips)):
        rng = np.random.default_rng([abs(seed), int(seed < 0), k])
        events = draw_schedule(cfg, rng)
        sway = _sway_params(rng, cfg)
        curves = build_curves(events, cfg, float(fps), cfg.clip_seconds, sway)
        root_pos, rot, lowered = pose_clip(sk, curves, cfg, float(fps))
        clip = Clip(f"synth-{k + 1}", float(fps), sk, root_pos, rot)
        for a in (curves["ground"], lowered):
            a.setflags(write=False)
        contacts = np.ascontiguousarray(curves["planted"].T)
        contacts.setflags(write=False)
        takes.append(SyntheticTake(clip, _annotate(clip, events, curves["ground"]),
                                   tuple(events), curves["ground"], contacts, lowered))
    return takes


def synthetic_boxer_clips(seed: int = 0, fps: float = 60, config: SyntheticConfig | None = None):
    """Generate the synthetic boxing clips and their annotations.

    Parameters
    ----------
    seed : int
        Seeds every random draw (timings, amplitudes, order of actions);
        the same seed gives bit-identical arrays, and the same timeline at
        any ``fps``.
    fps : float
        Frame rate of the clips.
    config : SyntheticConfig, optional
        Tunables; the default makes 4 clips of 30 s (2 minutes) with 28
        dodges and 28 punches in all.

    Returns
    -------
    clips : list of Clip
        Named ``synth-1`` ... on :func:`synthetic_skeleton`; ``root_pos``
        ``(F, 3)`` float32 metres, world frame; ``rotations`` ``(F, 21, 4)``
        float32 local unit quaternions.
    annotations : dict
        A ``dodge-annotations/1`` document: per clip, ``dodges`` with
        ``start``/``end`` seconds (body starts to move away / is furthest
        away), ``kind`` (``duck``, ``slip-lean``, ``lean-pull``,
        ``side-step``), ``grade`` (``strong`` from 18 cm of head travel),
        ``note`` (the head's measured displacement), ``side`` where it has
        one and the evading joints; ``attacks`` (``kind`` ``punch``, from
        the start of the punch to full extension, ``note`` ``jab`` or
        ``cross``) with the striking hand and forearm.
    """
    takes = synthetic_takes(seed, fps, config)
    about = ("Synthetic shadow-boxing made by dodge.datasets.synthetic_boxer_clips("
             f"seed={int(seed)}, "
             f"fps={fps:g}). Dodge ranges run from the moment the body starts to move away "
             "(start) to the moment it is furthest away (end); notes give the head's measured "
             "displacement. Attack ranges run from the start of a punch to its full extension. "
             "Times are seconds from the first frame.")
    doc = {"format": "dodge-annotations/1", "about": about,
           "clips": {t.clip.name: t.annotations for t in takes}}
    return [t.clip for t in takes], doc


def synthetic_boxer(seed: int = 0, fps: float = 60, config: SyntheticConfig | None = None):
    """The synthetic clips and annotations as a :class:`dodge.motionset.MotionSet`.

    See :func:`synthetic_boxer_clips` for the parameters.
    """
    from ..annotations import load_annotations
    from ..motionset import MotionSet

    clips, doc = synthetic_boxer_clips(seed, fps, config)
    ann = load_annotations(doc, clips={c.name: c for c in clips}, name="synthetic_boxer")
    return MotionSet.from_clips(clips, ann)
