"""The timeline of one synthetic boxing clip: which action happens when.

:mod:`dodge.datasets.synthetic` builds each clip in three steps: this
module draws a shuffled list of actions (steps, turns, punches, dodges) with
seeded random timings and amplitudes and spaces them with at least
``min_gap`` seconds of plain guard between them, so that a motion graph
(DESIGN.md §4 "Motion graph") can cut in the guard and every annotated
range lies inside one edge; :mod:`._curves` turns the timeline into
per-frame curves and :mod:`._pose` turns those into joint rotations.

All random draws happen here, in a fixed order, from one
``numpy.random.Generator``; nothing downstream is random, so a seed fixes a
clip bit for bit, independently of the frame rate.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["DODGES", "LOCOMOTION", "Event", "draw_schedule"]

#: Event kinds that move the feet and the root on the ground.
LOCOMOTION = ("step", "turn", "side-step")
#: Event kinds annotated as dodges, with the annotation's ``kind``.
DODGES = {"duck": "duck", "slip": "slip-lean", "lean": "lean-pull", "side-step": "side-step"}


def _u(rng: np.random.Generator, lo_hi) -> float:
    lo, hi = lo_hi
    return float(rng.uniform(lo, hi))


@dataclass(frozen=True)
class Event:
    """One action of a clip's timeline.

    Attributes
    ----------
    kind : str
        ``step``, ``turn``, ``side-step``, ``punch``, ``duck``, ``slip`` or ``lean``.
    t0 : float
        Seconds from the clip's first frame at which the body starts to move.
    rise : float
        Seconds from ``t0`` to the action's extreme (a dodge's furthest
        point, a punch's full extension, a step's landing).
    hold : float
        Seconds spent at the extreme.
    back : float
        Seconds to return to guard after the hold (0 for steps and turns,
        which end in a new place).
    params : dict
        Kind-specific amplitudes (metres, radians) and directions.
    """

    kind: str
    t0: float
    rise: float
    hold: float
    back: float
    params: dict = field(default_factory=dict)

    @property
    def t_extreme(self) -> float:
        """Seconds: the end of the rise (a dodge's annotated ``end``)."""
        return self.t0 + self.rise

    @property
    def t1(self) -> float:
        """Seconds: back in guard."""
        return self.t0 + self.rise + self.hold + self.back


def _draw_event(kind: str, rng: np.random.Generator, cfg) -> Event:
    """Durations and amplitudes of one action (``t0`` set later)."""
    if kind.startswith("step-"):
        direction = kind[5:]
        length = _u(rng, cfg.step_length)
        vec = {"forward": (0.0, length), "back": (0.0, -length),
               "left": (length, 0.0), "right": (-length, 0.0)}[direction]
        return Event("step", 0.0, _u(rng, cfg.step_seconds), 0.0, 0.0,
                     {"dx": vec[0], "dz": vec[1], "dyaw": 0.0, "lift": _u(rng, cfg.foot_lift),
                      "direction": direction})
    if kind.startswith("turn-"):
        sign = 1.0 if kind == "turn-left" else -1.0
        return Event("turn", 0.0, _u(rng, cfg.turn_seconds), 0.0, 0.0,
                     {"dx": 0.0, "dz": 0.0, "dyaw": sign * np.radians(_u(rng, cfg.turn_degrees)),
                      "lift": _u(rng, cfg.foot_lift), "direction": kind[5:]})
    if kind.startswith("side-step-"):
        side = 1.0 if kind.endswith("left") else -1.0
        return Event("side-step", 0.0, _u(rng, cfg.side_step_seconds),
                     _u(rng, (0.08, 0.15)), _u(rng, (0.3, 0.45)),
                     {"dx": side * _u(rng, cfg.side_step_length), "dz": 0.0, "dyaw": 0.0,
                      "lift": _u(rng, cfg.foot_lift), "side": side,
                      "roll": np.radians(_u(rng, (4.0, 8.0))), "drop": _u(rng, (0.02, 0.04))})
    if kind in ("jab", "cross"):
        side = 1.0 if kind == "jab" else -1.0
        return Event("punch", 0.0, _u(rng, cfg.punch_extend_seconds), _u(rng, (0.0, 0.03)),
                     _u(rng, cfg.punch_retract_seconds),
                     {"side": side, "name": kind,
                      "aim_x": _u(rng, (0.06, 0.14)), "aim_y": _u(rng, (-0.02, 0.10)),
                      "bend": np.radians(_u(rng, cfg.punch_bend_degrees)),
                      "twist": np.radians(_u(rng, (10.0, 15.0) if kind == "jab" else (26.0, 34.0))),
                      "lean": np.radians(_u(rng, (5.0, 8.0))),
                      "clavicle": np.radians(_u(rng, (10.0, 15.0)))})
    if kind == "duck":
        return Event("duck", 0.0, _u(rng, (0.25, 0.40)), _u(rng, (0.05, 0.15)),
                     _u(rng, (0.35, 0.50)),
                     {"drop": _u(rng, cfg.duck_hips_drop),
                      "flex": np.radians(_u(rng, cfg.duck_flex_degrees)),
                      "back": _u(rng, (0.03, 0.05))})
    if kind.startswith("slip-"):
        side = 1.0 if kind.endswith("left") else -1.0
        return Event("slip", 0.0, _u(rng, (0.20, 0.35)), _u(rng, (0.05, 0.15)),
                     _u(rng, (0.30, 0.45)),
                     {"side": side, "shift": _u(rng, (0.035, 0.05)),
                      "roll": np.radians(_u(rng, cfg.slip_bend_degrees)),
                      "pitch": np.radians(_u(rng, (3.0, 6.0))), "drop": _u(rng, (0.02, 0.04))})
    if kind == "lean":
        return Event("lean", 0.0, _u(rng, (0.20, 0.35)), _u(rng, (0.05, 0.15)),
                     _u(rng, (0.30, 0.45)),
                     {"ext": np.radians(_u(rng, cfg.lean_back_degrees)),
                      "back": _u(rng, (0.02, 0.04)), "drop": _u(rng, (0.0, 0.02))})
    raise ValueError(f"unknown synthetic action {kind!r}")


def _action_list(cfg, rng: np.random.Generator) -> list:
    """The kinds of one clip's actions, shuffled."""
    kinds = list(cfg.dodges)
    kinds += ["jab"] * cfg.jabs + ["cross"] * cfg.crosses
    steps = ["step-forward", "step-back", "step-left", "step-right"]
    kinds += steps + [steps[int(rng.integers(4))] for _ in range(max(cfg.steps - 4, 0))]
    kinds += ["turn-left", "turn-right"][: cfg.turns]
    kinds += [("turn-left", "turn-right")[int(rng.integers(2))]
              for _ in range(max(cfg.turns - 2, 0))]
    order = rng.permutation(len(kinds))
    return [kinds[i] for i in order]


def draw_schedule(cfg, rng: np.random.Generator) -> list:
    """A clip's events in time order, separated by at least ``cfg.min_gap`` s.

    ``cfg`` is a :class:`dodge.datasets.synthetic.SyntheticConfig`.  The
    slack between ``cfg.clip_seconds`` and the sum of the action durations
    is spread over the gaps (the lead-in and lead-out included) with random
    shares.  Raises ``ValueError`` when the actions do not fit.
    """
    events = [_draw_event(k, rng, cfg) for k in _action_list(cfg, rng)]
    busy = sum(e.t1 for e in events)
    n_gaps = len(events) + 1
    slack = cfg.clip_seconds - busy - n_gaps * cfg.min_gap
    if slack < 0:
        raise ValueError(f"SyntheticConfig: {len(events)} actions need {busy:.2f} s plus "
                         f"{n_gaps} gaps of min_gap={cfg.min_gap} s, more than "
                         f"clip_seconds={cfg.clip_seconds}")
    shares = rng.dirichlet(np.ones(n_gaps)) * slack
    gaps = cfg.min_gap + shares
    out, t = [], 0.0
    for e, g in zip(events, gaps[:-1]):
        t += float(g)
        out.append(Event(e.kind, round(t, 4), e.rise, e.hold, e.back, e.params))
        t = out[-1].t1
    return out
