"""Body spheres: the body region as a union of spheres (DESIGN.md §4 "Body spheres").

Every bone (joint → child, or joint → End Site) is a capsule whose radius
is chosen by body part from :class:`BodyModel.radii` (data, overridable).
It is covered by spheres from end to end, at most ``spacing * r`` apart,
each of radius ``sqrt(r² + (d/2)²)`` (d the actual spacing), so that the
union of the spheres contains the capsule: a positive sphere distance
means a positive capsule distance.  The CMU ``Head``
joint is the base of the skull with a zero End Site, so the head is one
sphere lifted ``head_lift`` metres above the Head joint along the
neck → head direction.

A :class:`SphereLayout` says, for each sphere, which two points it lies
between (joints or End Sites) and where; :func:`body_spheres` evaluates it
on any batch of frames, giving ``(F, B, 4)`` float32 x, y, z, r (metres, the
frame of the input positions).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from ..motion.skeleton import forward_kinematics, rest_skeleton

DEFAULT_RADII = {
    "head": 0.11, "neck": 0.06, "torso": 0.14, "pelvis": 0.12, "shoulder": 0.06,
    "upper_arm": 0.06, "forearm": 0.05, "hand": 0.05,
    "thigh": 0.08, "shin": 0.06, "foot": 0.05,
}

# (pattern on the lower-cased joint name that starts the bone, part); first match wins.
_PARTS = [
    (r"head", "head"), (r"neck", "neck"),
    (r"hipjoint", "pelvis"),
    (r"forearm|radius|elbow|lowerarm", "forearm"),
    (r"hand|wrist|finger|thumb|index|carpal", "hand"),
    (r"shoulder|clavicle|collar", "shoulder"),
    (r"upperarm|humerus|arm", "upper_arm"),
    (r"upleg|thigh|femur|lefthip|righthip|^l_?hip$|^r_?hip$", "thigh"),
    (r"toe|foot|ankle", "foot"),
    (r"leg|knee|tibia|shin|calf", "shin"),
    (r"hips|root|pelvis|spine|chest|back|thorax|torso|waist|abdomen", "torso"),
]


def body_part(name: str) -> str:
    """The body part of the bone that starts at joint ``name`` (``"torso"`` if unknown)."""
    n = name.lower()
    for pat, part in _PARTS:
        if re.search(pat, n):
            return part
    return "torso"


@dataclass(frozen=True)
class BodyModel:
    """How the body is covered by spheres.

    Attributes
    ----------
    radii : dict part → metres (see ``DEFAULT_RADII``); override any entry.
    head_lift : float, metres: head sphere centre above the Head joint.
    spacing : float, sphere spacing as a fraction of the radius (≤ 1 keeps
        the union closed along the bone).
    min_bone : float, metres: shorter bones get no spheres of their own.
    """

    radii: dict = field(default_factory=lambda: dict(DEFAULT_RADII))
    head_lift: float = 0.10
    spacing: float = 1.0
    min_bone: float = 0.02

    def __post_init__(self):
        r = dict(DEFAULT_RADII)
        r.update(self.radii or {})
        for k, v in r.items():
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"BodyModel.radii[{k!r}] must be a finite radius >= 0, got {v}")
        object.__setattr__(self, "radii", r)
        if not 0 < self.spacing <= 2:
            raise ValueError("BodyModel.spacing must be in (0, 2]")


@dataclass(frozen=True)
class SphereLayout:
    """Spheres as interpolations between two points of the extended point set.

    The extended points are the J joints followed by the J End Sites (rows
    ``J + j``) and one head-top point (row ``2J``).  Sphere ``b`` has centre
    ``(1 - t[b]) * P[a[b]] + t[b] * P[c[b]]`` and radius ``r[b]``.
    """

    a: np.ndarray      # (B,) int32
    c: np.ndarray      # (B,) int32
    t: np.ndarray      # (B,) float32
    r: np.ndarray      # (B,) float32 metres
    part: tuple        # (B,) body part names
    joint: np.ndarray  # (B,) int32: the joint whose bone carries the sphere

    @property
    def n_spheres(self) -> int:
        return int(self.a.shape[0])


def sphere_layout(skeleton, model: BodyModel | None = None, translations=None) -> SphereLayout:
    """Lay spheres along every bone of ``skeleton`` (rest-pose bone lengths).

    With per-joint ``translations (F, J, 3)`` metres (6-channel rigs) the bone
    lengths are their medians (:func:`dodge.motion.skeleton.rest_skeleton`).
    """
    model = model or BodyModel()
    skeleton = rest_skeleton(skeleton, translations)
    J = skeleton.n_joints
    rest = skeleton.rest_positions().astype(np.float64)
    A, C, T, R, P, JO = [], [], [], [], [], []

    def add(a, c, length, part, joint):
        # n+1 spheres from end to end, spacing d <= spacing*r, radius
        # sqrt(r^2 + (d/2)^2): their union contains the capsule of radius r
        r = model.radii[part]
        if r <= 0:
            return
        n = max(1, int(np.ceil(length / (model.spacing * r))))
        rc = float(np.sqrt(r * r + (length / (2 * n)) ** 2))
        for k in range(n + 1):
            A.append(a); C.append(c); T.append(k / n); R.append(rc)
            P.append(part); JO.append(joint)

    head = None
    for j in range(J):
        name = skeleton.names[j]
        part = body_part(name)
        if part == "head" and head is None:
            head = j
            continue
        kids = skeleton.children(j)
        for k in kids:
            L = float(np.linalg.norm(rest[k] - rest[j]))
            if L >= model.min_bone:
                add(j, k, L, part, j)
        es = skeleton.end_sites[j]
        if not kids and np.all(np.isfinite(es)):
            L = float(np.linalg.norm(es))
            if L >= model.min_bone:
                add(j, J + j, L, part, j)
    if head is not None:
        A.append(head); C.append(2 * J); T.append(1.0); R.append(model.radii["head"])
        P.append("head"); JO.append(head)
    return SphereLayout(np.asarray(A, np.int32), np.asarray(C, np.int32),
                        np.asarray(T, np.float32), np.asarray(R, np.float32), tuple(P),
                        np.asarray(JO, np.int32))


def extended_points(skeleton, positions, site_positions, model: BodyModel | None = None):
    """``(F, 2J+1, 3)`` float64: joints, End Sites (joint position if none), head top."""
    model = model or BodyModel()
    pos = np.asarray(positions, np.float64)
    sites = np.where(np.isnan(site_positions), pos, site_positions).astype(np.float64)
    F, J = pos.shape[:2]
    out = np.empty((F, 2 * J + 1, 3))
    out[:, :J] = pos
    out[:, J:2 * J] = sites
    head = next((j for j in range(J) if body_part(skeleton.names[j]) == "head"), None)
    if head is None:
        out[:, 2 * J] = pos[:, 0]
    else:
        p = skeleton.parents[head]
        d = pos[:, head] - pos[:, p]
        n = np.linalg.norm(d, axis=-1, keepdims=True)
        up = np.where(n > 1e-9, d / np.where(n > 1e-9, n, 1), np.array([0.0, 1.0, 0.0]))
        out[:, 2 * J] = pos[:, head] + model.head_lift * up
    return out


def body_spheres(skeleton, root_pos, rotations, layout: SphereLayout | None = None,
                 model: BodyModel | None = None, translations=None,
                 block: int = 8192) -> np.ndarray:
    """Body spheres ``(F, B, 4)`` float32 (x, y, z, r metres) for frames given by FK inputs.

    ``root_pos (F, 3)`` and ``rotations (F, J, 4)`` in any frame (world or an
    edge's local frame); the spheres come out in the same frame.
    ``translations (F, J, 3)`` metres, parent frames, or None: per-joint
    translations replacing the offsets (:class:`dodge.motion.Clip`).
    """
    model = model or BodyModel()
    layout = layout or sphere_layout(skeleton, model, translations)
    rotations = np.asarray(rotations)
    root_pos = np.asarray(root_pos)
    F = rotations.shape[0]
    t = layout.t.astype(np.float64)[None, :, None]
    out = np.empty((F, len(layout.a), 4), np.float32)
    out[..., 3] = layout.r[None]
    # by blocks of frames: the float64 temporaries (FK, extended points, the
    # sphere centres) hold ``block`` frames, not all of a graph's frames
    for a in range(0, F, block):
        b = min(F, a + block)
        tr = None if translations is None else translations[a:b]
        pos, _, sites = forward_kinematics(skeleton, root_pos[a:b], rotations[a:b], tr,
                                           end_sites=True)
        pts = extended_points(skeleton, pos, sites, model)
        out[a:b, :, :3] = (1 - t) * pts[:, layout.a] + t * pts[:, layout.c]
    return out
