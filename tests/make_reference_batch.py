"""Record ``tests/data/reference_batch.npz`` (issue 13): a batch scored before the batch
refactor, which ``tests/test_reference_batch.py`` holds every later version to.

Run from the repository root with the shared mocap data present::

    python -m tests.make_reference_batch [MOCAP]

It builds the real boxing graph exactly as the ``boxing_graph`` test fixture does
(box-1 + box-2 mirrored, retargeted onto box-1, with grids), makes 600 seeded queries
(the character idling, balls of 6 cm at 2.5–8 m and 4–12 m/s aimed at head or chest)
and stores the queries themselves (states and attack spheres, so the test does not
depend on how queries are generated) next to every packed result array.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "data" / "reference_batch.npz"
N, SEED = 600, 23


def graph_sha(g) -> str:
    """SHA-256 of every array of graph ``g`` (names, dtypes, shapes, bytes): equal only for a
    bit-identical build (another CPU's BLAS or SIMD trigonometry may round differently)."""
    import hashlib
    h = hashlib.sha256()
    for k in sorted(g.arrays):
        a = np.ascontiguousarray(g.arrays[k])
        h.update(f"{k}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def main(argv=None) -> int:
    from dodge.attacks import AttackBatch
    from dodge.demo import random_queries
    from dodge.distributed import pack
    from dodge.graph.build import build_graph
    from dodge.motionset import load_motion_set
    from dodge.score import states_arrays
    from dodge.search.engine import Engine
    from dodge.search.grid import build_grids
    argv = sys.argv[1:] if argv is None else argv
    box = Path(argv[0] if argv else Path(__file__).resolve().parents[2] / "shared" / "mocap")
    box = box / "cmu-boxing"
    ms = load_motion_set([box / "box-1.bvh", box / "box-2.bvh"],
                         annotations=box / "annotations.json", scale=0.01, mirror=True,
                         retarget_to="box-1")
    g = build_graph(ms)
    build_grids(g)
    states, balls = random_queries(g, N, seed=SEED, distance=(2.5, 8.0), speed=(4.0, 12.0),
                                   radius=0.06)
    ab = AttackBatch.from_attacks(balls)
    res = Engine(g, backend="numba").dodge_batch(states, ab)
    st = states_arrays(states)
    d = {"res_" + k: v for k, v in pack(res).items()}
    np.savez_compressed(OUT, q_edge=st["edge"], q_time=st["time"], q_transform=st["transform"],
                        q_spheres=ab.spheres, q_counts=ab.counts,
                        graph_sha=np.array(graph_sha(g)), **d)
    print(f"wrote {OUT}: {N} queries, {int(res.found.sum())} safe, "
          f"{int((res.kind == 1).sum())} dodges")
    return 0


if __name__ == "__main__":
    sys.exit(main())
