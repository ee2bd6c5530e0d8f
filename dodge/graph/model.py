"""The :class:`MotionGraph`: nodes, edges and per-edge motion as CSR arrays.

DESIGN.md §3 (the offline product) and §4 "Motion graph".  Everything is a
NumPy array in ``graph.arrays`` (struct-of-arrays, saved as-is by
:mod:`dodge.graph.io`); the attributes below are views of it.

Arrays (E edges, N nodes, TF edge frames in all, J joints)
-----------------------------------------------------------
``node_clip, node_frame`` (N,) int32
    The clip and frame each node sits at.
``edge_src, edge_dst`` (E,) int32
    Node ids.  ``out_offsets (N+1,)`` / ``out_edges (E,)`` int32: CSR of the
    out-edges of each node.
``edge_kind`` (E,) int8
    0 clip edge, 1 transition.
``edge_clip, edge_frame0`` (E,) int32
    Source clip and first source frame; ``edge_clip_to, edge_frame_to`` the
    clip and frame where the edge lands (a clip edge: same clip, end frame).
``edge_cost`` (E,) float32
    Transition distance (RMS metres); 0 for clip edges.
``frame_offsets`` (E+1,) int32
    CSR of each edge's frames in ``frame_root``/``frame_rot``.
``frame_root`` (TF, 3) float32, metres, edge-local frame
    Root position of each frame (DESIGN §2: origin at the root's ground
    projection at the edge's first frame, facing +Z).
``frame_rot`` (TF, J, 4) float32
    Local joint rotations (w, x, y, z); row 0 (root) is edge-local.
``frame_trans`` (TF, J, 3) float32, metres, parent frames — optional
    Per-joint local translations, only when a clip has position channels on
    non-root joints (:attr:`dodge.motion.Clip.translations`); they replace the
    skeleton offsets in forward kinematics.  Row 0 equals ``frame_root``.
``edge_end`` (E, 3) float32
    End transform ``(dx, dz, dyaw)`` (metres, radians) of the destination
    node in the edge's local frame.
``edge_flags`` (E,) uint8
    Speed flag bits, see :mod:`dodge.graph.speed`.
``edge_dodge, edge_attack`` (E,) int32
    Index into ``actions`` of the dodge / attack the edge contains, or -1.
``edge_dodge_t, edge_attack_t`` (E, 2) float32 seconds from the edge start
    ``[start, end]`` of that dodge / attack (NaN when none).
``sphere_frames`` (TF, B, 4) float32, metres, edge-local frame
    Body spheres x, y, z, r of each frame (see :mod:`dodge.geometry.body`),
    when the build computed them.
"""
from __future__ import annotations

import numpy as np

from .. import transform2d as T2
from ..geometry.body import BodyModel
from ..geometry.masks import MaskConfig
from ..motion.skeleton import Clip, Skeleton, fk_positions
from . import edges as EG

__all__ = ["MotionGraph"]


class MotionGraph:
    """A motion graph built by :func:`dodge.build_graph` or loaded by :func:`dodge.load_graph`.

    Attributes
    ----------
    arrays : dict of str → ndarray (see module docstring)
    fps : float
    skeleton : Skeleton (the skeleton all frames use)
    clip_names : list of str
    actions : list of dict (every annotated action, with ``kept`` and ``reason``)
    meta : dict (config, build statistics, summary)
    """

    def __init__(self, arrays: dict, fps: float, skeleton: Skeleton, clip_names, actions, meta):
        self.arrays = arrays
        self.fps = float(fps)
        self.skeleton = skeleton
        self.clip_names = list(clip_names)
        self.actions = list(actions)
        self.meta = dict(meta)
        self._pos_cache = None

    # -- basic views --------------------------------------------------------
    def __getattr__(self, name):
        arrays = self.__dict__.get("arrays")
        if arrays is not None and name in arrays:
            return arrays[name]
        raise AttributeError(name)

    @property
    def n_nodes(self) -> int:
        return int(self.arrays["node_clip"].shape[0])

    @property
    def n_edges(self) -> int:
        return int(self.arrays["edge_src"].shape[0])

    @property
    def edge_nframes(self) -> np.ndarray:
        return np.diff(self.arrays["frame_offsets"])

    @property
    def edge_duration(self) -> np.ndarray:
        """(E,) float64 seconds each edge plays at normal speed."""
        return self.edge_nframes / self.fps

    def out_edges_of(self, node: int) -> np.ndarray:
        o = self.arrays["out_offsets"]
        return self.arrays["out_edges"][o[node]:o[node + 1]]

    def mask_config(self):
        """The :class:`~dodge.geometry.masks.MaskConfig` the saved masks use."""
        mc = self.meta.get("regions", {}).get("mask_config")
        return MaskConfig(**mc) if mc else MaskConfig()

    def body_model(self):
        """The :class:`~dodge.geometry.body.BodyModel` of the saved body spheres."""
        bm = self.meta.get("regions", {}).get("body_model")
        return BodyModel(**bm) if bm else BodyModel()

    def dodge_edges(self) -> np.ndarray:
        return np.nonzero(self.arrays["edge_dodge"] >= 0)[0].astype(np.int32)

    # -- motion -------------------------------------------------------------
    def edge_frames(self, e: int):
        """``(root (n, 3), rot (n, J, 4))`` float32 of edge ``e``, edge-local frame."""
        o = self.arrays["frame_offsets"]
        return self.arrays["frame_root"][o[e]:o[e + 1]], self.arrays["frame_rot"][o[e]:o[e + 1]]

    def frame_translations(self, g0, g1=None, w=None):
        """Per-joint translations ``(..., J, 3)`` float64 metres of global frames ``g0``
        (linearly interpolated towards ``g1`` by weights ``w`` when given), or
        ``None`` when the graph has no ``frame_trans`` (offsets only)."""
        ft = self.arrays.get("frame_trans")
        if ft is None:
            return None
        t0 = ft[g0].astype(np.float64)
        if g1 is None:
            return t0
        w = np.asarray(w, np.float64)[..., None, None]
        return (1 - w) * t0 + w * ft[g1]

    def local_positions(self) -> np.ndarray:
        """``(TF, J, 3)`` float32 joint positions of every edge frame in its edge's frame."""
        if self._pos_cache is None:
            self._pos_cache = fk_positions(self.skeleton, self.arrays["frame_root"],
                                           self.arrays["frame_rot"],
                                           self.arrays.get("frame_trans"))
        return self._pos_cache

    def path_transforms(self, edge_ids, start_transform=(0.0, 0.0, 0.0)) -> np.ndarray:
        """``(n+1, 3)`` float64 world transforms at the start of each edge and after the last."""
        edge_ids = np.asarray(edge_ids, np.int64)
        out = np.empty((len(edge_ids) + 1, 3))
        out[0] = np.asarray(start_transform, np.float64)
        ends = self.arrays["edge_end"].astype(np.float64)
        for k, e in enumerate(edge_ids):
            out[k + 1] = T2.compose(out[k], ends[e])
        return out

    def check_path(self, edge_ids) -> np.ndarray:
        """Validate that ``edge_ids`` is a connected path; return it as int32."""
        ids = np.asarray(edge_ids)
        if ids.ndim != 1 or ids.size == 0:
            raise ValueError("edge_ids must be a non-empty 1-D sequence of edge ids")
        if not np.issubdtype(ids.dtype, np.integer):
            raise ValueError(f"edge_ids must be integers, got {ids.dtype}")
        bad = np.nonzero((ids < 0) | (ids >= self.n_edges))[0]
        if bad.size:
            raise ValueError(f"edge_ids[{bad[0]}] = {ids[bad[0]]} is not an edge "
                             f"(0..{self.n_edges - 1})")
        src, dst = self.arrays["edge_src"], self.arrays["edge_dst"]
        brk = np.nonzero(dst[ids[:-1]] != src[ids[1:]])[0]
        if brk.size:
            k = brk[0]
            raise ValueError(f"edge_ids[{k}] = {ids[k]} ends at node {dst[ids[k]]} but "
                             f"edge_ids[{k + 1}] = {ids[k + 1]} starts at node {src[ids[k + 1]]}")
        return ids.astype(np.int32)

    def walk(self, edge_ids, start_transform=(0.0, 0.0, 0.0), name: str = "walk") -> Clip:
        """The motion of a path of edges as a :class:`Clip` in the world frame.

        Each edge's frames are placed by the composition of ``start_transform``
        ``(x, z, yaw)`` and the end transforms of the edges before it.
        """
        ids = self.check_path(edge_ids)
        tr = self.path_transforms(ids, start_transform)
        o = self.arrays["frame_offsets"]
        idx = np.concatenate([np.arange(o[e], o[e + 1]) for e in ids])
        per_frame = np.repeat(tr[:-1], np.diff(o)[ids], axis=0)
        root = self.arrays["frame_root"][idx]
        rot = self.arrays["frame_rot"][idx]
        rp, rr = EG.place_batch(root, rot, per_frame)
        trans = self.frame_translations(idx)
        if trans is not None:
            trans[:, 0] = rp
        return Clip(name, self.fps, self.skeleton, rp.astype(np.float32), rr.astype(np.float32),
                    trans)

    def random_edges(self, seconds: float, seed=0, start_node: int | None = None,
                     avoid_actions: bool = False) -> np.ndarray:
        """Edge ids of a seeded random walk lasting at least ``seconds`` (where possible)."""
        rng = np.random.default_rng(seed)
        node = int(rng.integers(self.n_nodes)) if start_node is None else int(start_node)
        dur = self.edge_duration
        acts = (self.arrays["edge_dodge"] >= 0) | (self.arrays["edge_attack"] >= 0)
        out, t = [], 0.0
        while t < seconds:
            cand = self.out_edges_of(node)
            if avoid_actions and cand.size:
                calm = cand[~acts[cand]]
                cand = calm if calm.size else cand
            if cand.size == 0:
                break  # dead end (only with prune="none")
            e = int(cand[rng.integers(cand.size)])
            out.append(e)
            t += dur[e]
            node = int(self.arrays["edge_dst"][e])
        return np.asarray(out, np.int32)

    def random_walk(self, seconds: float, seed=0, start_transform=(0.0, 0.0, 0.0),
                    start_node: int | None = None) -> Clip:
        """A seeded random walk of about ``seconds`` as a world-frame :class:`Clip`."""
        ids = self.random_edges(seconds, seed, start_node)
        return self.walk(ids, start_transform, name=f"random-walk-{seed}")

    # -- reporting ----------------------------------------------------------
    def summary(self) -> dict:
        """Counts: frames, transitions, nodes, edges, dodges/attacks kept and lost, ..."""
        s = dict(self.meta.get("summary", {}))
        kind = self.arrays["edge_kind"]
        s.update(nodes=self.n_nodes, edges=self.n_edges,
                 transitions=int(np.sum(kind == 1)), clip_edges=int(np.sum(kind == 0)),
                 graph_frames=int(self.arrays["frame_offsets"][-1]),
                 graph_seconds=float(self.arrays["frame_offsets"][-1] / self.fps))
        for k in ("dodge", "attack"):
            acts = [a for a in self.actions if a["kind"] == k]
            s[f"{k}s_kept"] = sum(1 for a in acts if a["kept"])
            s[f"{k}s_lost"] = sum(1 for a in acts if not a["kept"])
        return s

    def lost_actions(self) -> list:
        """The annotated actions the build lost, each with the reason."""
        return [a for a in self.actions if not a["kept"]]

    def save(self, path) -> None:
        """Write the graph to one file, atomically (see :mod:`dodge.graph.io`)."""
        from .io import save_graph
        save_graph(self, path)

    def __repr__(self) -> str:
        s = self.summary()
        return (f"MotionGraph({s['nodes']} nodes, {s['edges']} edges, {s['transitions']} "
                f"transitions, {s['dodges_kept']} dodges, {self.fps:g} fps)")
