"""Query set-up for a batch of queries at once (DESIGN.md §3 "Per query", stage 1).

For every (state, attack): the attack in the frame of the next node, the
time left on the current edge (the lead), the current edge's placement in
the node frame, and the attack's alignment moment — for ``align="arrival"``
the time of its closest approach to the body as it stands at the query
(the current pose's body spheres, interpolated between frames).  Vectorised
over the batch; the closest approach is one numba pass over all spheres.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from .. import transform2d as T2
from .._csr import gather
from ..errors import QueryError
from .state import States


@nb.njit(cache=True, inline="always")
def _sphere_min(att, k, body, q):
    """Distance of attack sphere ``k`` to the nearest body sphere of query ``q``."""
    best = np.inf
    for b in range(body.shape[1]):
        d = math.sqrt((att[k, 0] - body[q, b, 0]) ** 2 + (att[k, 1] - body[q, b, 1]) ** 2
                      + (att[k, 2] - body[q, b, 2]) ** 2) - att[k, 3] - body[q, b, 3]
        if d < best:
            best = d
    return best


@nb.njit(cache=True, nogil=True)
def _closest(att, att_off, body):
    """Per query: index (global row) of the attack sphere nearest the body, and the distance.

    ``att (NA, 5)`` node frame; ``body (n, B, 4)`` node frame.  The first
    nearest sphere in row order on ties.  Spheres whose distance to the body's
    bounding sphere (a lower bound) exceeds the best so far are skipped, the
    most promising one being measured first; the result is the exhaustive one.
    """
    n = att_off.shape[0] - 1
    B = body.shape[1]
    kbest = np.empty(n, np.int64)
    dbest = np.empty(n)
    for q in range(n):
        k0 = att_off[q]
        k1 = att_off[q + 1]
        kbest[q] = k0
        dbest[q] = np.inf
        if k1 == k0 or B == 0:
            continue
        cx = 0.0
        cy = 0.0
        cz = 0.0
        for b in range(B):
            cx += body[q, b, 0]
            cy += body[q, b, 1]
            cz += body[q, b, 2]
        cx /= B
        cy /= B
        cz /= B
        R = 0.0
        for b in range(B):
            R = max(R, math.sqrt((body[q, b, 0] - cx) ** 2 + (body[q, b, 1] - cy) ** 2
                                 + (body[q, b, 2] - cz) ** 2) + body[q, b, 3])
        R = R * (1.0 + 1e-9) + 1e-9
        lbs = np.empty(k1 - k0)
        kstar = k0
        for k in range(k0, k1):
            lbs[k - k0] = math.sqrt((att[k, 0] - cx) ** 2 + (att[k, 1] - cy) ** 2
                                    + (att[k, 2] - cz) ** 2) - att[k, 3] - R
            if lbs[k - k0] < lbs[kstar - k0]:
                kstar = k
        best = _sphere_min(att, kstar, body, q)
        kb = kstar
        for k in range(k0, k1):
            if k == kstar or lbs[k - k0] > best + 1e-9:
                continue
            d = _sphere_min(att, k, body, q)
            if d < best or (d == best and k < kb):
                best = d
                kb = k
        kbest[q] = kb
        dbest[q] = best
    return kbest, dbest


@dataclass(frozen=True)
class Queries:
    """Prepared queries of a batch, struct of arrays (stage 1's output, every later
    stage's input).  ``n`` queries; attacks CSR.

    Attributes
    ----------
    att : (NA, 5) float64 -- attack spheres ``x, y, z, r`` (metres) in the frame of
        each query's next node, ``t`` (seconds, query time)
    att_off : (n+1,) int64 -- CSR: query ``i`` owns ``att[att_off[i]:att_off[i+1]]``
    lead : (n,) float64 s -- time left on the current edge
    node : (n,) int64 -- the next node
    edge : (n,) int64 -- the current edge
    f0 : (n,) float64 frames -- the current frame on it (fractional)
    cur_place : (n, 4) float64 -- the current edge's frame in the node frame (cos, sin,
        tx, tz)
    t_align : (n,) float64 s -- the attack's alignment moment
    w_node : (n, 3) float64 -- the node frame in the world (x, z, yaw)
    d_now : (n,) float64 m -- the attack's closest distance to the body as it stands
    """

    att: np.ndarray
    att_off: np.ndarray
    lead: np.ndarray
    node: np.ndarray
    edge: np.ndarray
    f0: np.ndarray
    cur_place: np.ndarray
    t_align: np.ndarray
    w_node: np.ndarray
    d_now: np.ndarray

    @classmethod
    def empty(cls) -> "Queries":
        z = np.zeros(0)
        zi = np.zeros(0, np.int64)
        return cls(np.zeros((0, 5)), np.zeros(1, np.int64), z, zi, zi, z, np.zeros((0, 4)), z,
                   np.zeros((0, 3)), z)

    @classmethod
    def from_row(cls, q: dict) -> "Queries":
        """A batch of one from a row dict (:meth:`__getitem__`, ``Engine.prepare``)."""
        att = np.asarray(q["att"], np.float64).reshape(-1, 5)
        return cls(att, np.array([0, len(att)], np.int64), np.array([q["lead"]], np.float64),
                   np.array([q["node"]], np.int64), np.array([q["edge"]], np.int64),
                   np.array([q["f0"]], np.float64),
                   np.asarray(q["cur_place"], np.float64).reshape(1, 4),
                   np.array([q["t_align"]], np.float64),
                   np.asarray(q["w_node"], np.float64).reshape(1, 3),
                   np.array([q.get("d_now", np.nan)], np.float64))

    def __len__(self) -> int:
        return len(self.lead)

    def att_of(self, i: int) -> np.ndarray:
        """Query ``i``'s attack spheres ``(K, 5)`` (a view)."""
        return self.att[self.att_off[i]:self.att_off[i + 1]]

    def att_list(self) -> list:
        """Every query's attack spheres, as views (for the per-query grid lookups)."""
        o = self.att_off
        return [self.att[o[i]:o[i + 1]] for i in range(len(self))]

    def __getitem__(self, i: int) -> dict:
        """Query ``i`` as a dict (the single-query API: ``Engine.prepare``, ``enumerate``)."""
        i = int(i)
        return dict(att=self.att_of(i), lead=float(self.lead[i]), node=int(self.node[i]),
                    edge=int(self.edge[i]), f0=float(self.f0[i]), cur_place=self.cur_place[i],
                    t_align=float(self.t_align[i]), w_node=self.w_node[i],
                    d_now=float(self.d_now[i]))

    def take(self, idx) -> "Queries":
        """The queries ``idx`` (in that order) as a new batch."""
        idx = np.asarray(idx, np.int64)
        sel, off = gather(self.att_off, idx)
        return Queries(np.take(self.att, sel, axis=0), off, self.lead[idx], self.node[idx],
                       self.edge[idx], self.f0[idx], self.cur_place[idx], self.t_align[idx],
                       self.w_node[idx], self.d_now[idx])


def as_queries(q) -> Queries:
    """``q`` as :class:`Queries`: itself, or a batch of one from a row dict."""
    return q if isinstance(q, Queries) else Queries.from_row(q)


def prepare_batch(sd, states, atts) -> "Queries":
    """Prepared queries (:class:`Queries`) for ``states`` (States or State objects) and
    their validated attacks (an :class:`~dodge.attacks.AttackBatch`, CSR, or a sequence of
    ``(K, 5)`` arrays), with the search data ``sd`` (:class:`~dodge.search.data.SearchData`).

    Raises :class:`~dodge.errors.QueryError` (a ``ValueError``; ``.query`` is the index)
    for a state that does not fit the graph or an attack that starts beyond the horizon.
    """
    cfg = sd.config
    n = len(states)
    if n == 0:
        return Queries.empty()
    st = States.of(states)
    edge, tim, tr = st.edge, st.time, st.transform
    bad = np.nonzero((edge < 0) | (edge >= sd.n_edges))[0]
    if bad.size:
        i = int(bad[0])
        raise QueryError(i, f"State.edge = {edge[i]} is not an edge of the graph "
                         f"(0..{sd.n_edges - 1})")
    dur = sd.dur[edge]
    bad = np.nonzero(tim > dur + 1e-9)[0]
    if bad.size:
        i = int(bad[0])
        raise QueryError(i, f"State.time = {tim[i]:.4f} s is past the end of edge "
                         f"{edge[i]} ({dur[i]:.4f} s)")
    if hasattr(atts, "offsets"):              # an AttackBatch: CSR as it is
        att_off = np.asarray(atts.offsets, np.int64)
        att = np.array(atts.data, np.float64)        # a copy: moved into node frames below
    else:                                     # a sequence of (K, 5) arrays
        att_off = np.concatenate([[0], np.cumsum([len(x) for x in atts])]).astype(np.int64)
        att = np.concatenate(atts).astype(np.float64)
    counts = np.diff(att_off)
    first = att[att_off[:-1], 4]
    bad = np.nonzero(first > cfg.horizon)[0]
    if bad.size:
        i = int(bad[0])
        raise QueryError(i, f"attack[0].t = {first[i]:.3f} s is beyond the search "
                         f"horizon ({cfg.horizon} s): nothing to dodge yet")
    lead = np.maximum(0.0, dur - tim)
    end = sd.edge_end[edge]
    w_node = T2.compose(tr, end)
    inv = T2.invert(w_node)
    qi = np.repeat(np.arange(n), counts)
    att[:, :3] = T2.apply_points(np.take(inv, qi, axis=0), att[:, :3])
    cur_place = T2.to_placement(T2.invert(end)).astype(np.float64)      # (n, 4)
    # the body as it stands now, in the node frame
    o = sd.frame_off
    nf = (o[edge + 1] - o[edge]).astype(np.float64)
    f = np.clip(tim * sd.fps, 0.0, nf - 1)
    i0 = np.floor(f).astype(np.int64)
    i1 = np.minimum(i0 + 1, nf.astype(np.int64) - 1)
    w = (f - i0)[:, None, None]
    sph = sd.spheres
    body = (1 - w) * sph[o[edge] + i0].astype(np.float64) + w * sph[o[edge] + i1]
    c, s = cur_place[:, 0:1], cur_place[:, 1:2]
    bx = c * body[..., 0] + s * body[..., 2] + cur_place[:, 2:3]
    bz = -s * body[..., 0] + c * body[..., 2] + cur_place[:, 3:4]
    body = np.stack([bx, body[..., 1], bz, body[..., 3]], axis=-1)
    kbest, dnow = _closest(att, att_off, np.ascontiguousarray(body))
    t_align = att[kbest, 4] if cfg.align == "arrival" else first
    node = sd.edge_dst[edge]
    f0 = tim * sd.fps
    return Queries(att=att, att_off=att_off.astype(np.int64), lead=lead, node=node.astype(np.int64),
                   edge=edge, f0=f0, cur_place=cur_place, t_align=np.asarray(t_align, np.float64),
                   w_node=w_node, d_now=np.asarray(dnow, np.float64))
