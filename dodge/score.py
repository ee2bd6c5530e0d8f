"""``dodge score``: batched, resumable scoring of thousands of attacks.

DESIGN.md §1 names batch jobs that score thousands to millions of attacks
(tuning weights, training data, coverage of a motion set); §6 counts attacks
scored per second.  This module runs :meth:`Engine.dodge_batch` over a large
query set in chunks.  Each finished chunk is written atomically into a chunk
folder next to the output, together with a manifest that fingerprints the
inputs (graph arrays, states, attacks, search config, back end, chunk size);
a rerun with the same inputs skips the finished chunks, so an interrupted
run loses nothing, and the final merge into ``OUT.npz`` + ``OUT.csv`` is
atomic too.  Chunks run on this machine or, with ``--scheduler``, on a Dask
cluster through :mod:`dodge.distributed`.

The results file (``dodge-results/1``) holds every :class:`BatchResult`
array (chosen paths and their timelines as CSR, so :meth:`Engine.result` and
:meth:`Engine.synthesize` work on a loaded row), the queries' states, which
attack and state each query used, and the sweep parameters when the attacks
are a :class:`~dodge.attacks.Sweep`.

Memory does not grow with the number of queries: ``--random N`` is a recipe
(:class:`RandomQueries`, made block by block, the same for any chunk size),
each chunk's queries are made when it is scored, each chunk file keeps its
states and columns, and ``OUT.npz`` / ``OUT.csv`` are written from the chunk
files one chunk at a time.

Ctrl-C anywhere in ``dodge score`` keeps what is done: the finished chunks
and the queries (``OUT.chunks/queries.npz``: the recipe of ``--random``, the
arrays of a sweep or an attack file, so a resume neither redraws nor reloads
them), prints one line with the command that resumes, and exits 130.  The rate
printed at the end counts only the queries computed in this run.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

import numpy as np

from ._atomic import atomic_open, atomic_write
from .search.results import KINDS, PACKED_KEYS, REASONS, SOURCES, BatchResult, pack, unpack
from .search.state import States

RESULTS_FORMAT = "dodge-results/1"
STATES_FORMAT = "dodge-states/1"


# --------------------------------------------------------------------------- files


def _sha(a) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).view(np.uint8).reshape(-1).data).hexdigest()


def graph_fingerprint(graph_or_path) -> str:
    """SHA-256 over the graph's array checksums (the same for a graph and its file)."""
    if isinstance(graph_or_path, (str, os.PathLike)):
        import zipfile
        with zipfile.ZipFile(graph_or_path) as z:
            arrays = json.loads(z.read("__header__.json"))["arrays"]
        items = [(k, v["dtype"], list(v["shape"]), v["sha256"]) for k, v in arrays.items()]
    else:
        items = [(k, str(v.dtype), list(v.shape), _sha(v)) for k, v in graph_or_path.arrays.items()]
    return hashlib.sha256(json.dumps(sorted(items)).encode()).hexdigest()


# --------------------------------------------------------------------------- states
def states_arrays(states) -> dict:
    """States as arrays: ``edge (n,) int32``, ``time (n,) float64 s``, ``transform (n, 3)``
    float64 world ``(x, z, yaw)`` of each state's edge frame."""
    st = States.of(states)
    return dict(edge=st.edge.astype(np.int32), time=st.time, transform=st.transform)


def states_from_arrays(edge, time, transform) -> list:
    """The inverse of :func:`states_arrays`: a list of :class:`~dodge.search.state.State`."""
    return list(States(edge, time, transform))


def save_states(path, states) -> None:
    """Write states as ``.npz`` (``edge``, ``time``, ``transform``, ``format``) atomically."""
    arr = states_arrays(states)
    atomic_write(path, lambda tmp: np.savez(tmp, format=np.array(STATES_FORMAT), **arr))


def load_states(path, graph=None) -> list:
    """Read a states file; errors name the file, the field and the index."""
    import zipfile
    try:
        with np.load(path, allow_pickle=False) as z:
            if "format" not in z or str(z["format"]) != STATES_FORMAT:
                raise ValueError(f"{path}: not a dodge states file (format {STATES_FORMAT})")
            for k in ("edge", "time", "transform"):
                if k not in z:
                    raise ValueError(f"{path}: missing field {k!r}")
            e, t, tr = z["edge"], z["time"], z["transform"]
    except (OSError, zipfile.BadZipFile, EOFError) as err:
        raise ValueError(f"{path}: cannot read states file ({err})") from None
    n = e.shape[0] if e.ndim == 1 else -1
    if n < 1 or t.shape != (n,) or tr.shape != (n, 3) or not np.issubdtype(e.dtype, np.integer):
        raise ValueError(f"{path}: need edge (n,) integers, time (n,), transform (n, 3); got "
                         f"{e.shape} {e.dtype}, {t.shape}, {tr.shape}")
    states = []
    for i in range(n):
        try:
            s = states_from_arrays(e[i:i + 1], t[i:i + 1], tr[i:i + 1])[0]
            if graph is not None:
                s.check(graph)
        except ValueError as err:
            raise ValueError(f"{path}: state[{i}]: {err}") from None
        states.append(s)
    return states


def idle_states(graph, n: int, seed: int = 0) -> list:
    """``n`` seeded states of the character idling, standing at the origin facing +Z.

    Like :func:`dodge.demo.random_queries`: a random edge without a dodge or
    an attack and a random frame in it; the state's transform is chosen so
    that the root's ground frame at that frame is the world origin facing +Z,
    the frame that :func:`dodge.attacks.sweep` and ``random_balls`` aim in.
    """
    from . import transform2d as T2
    from .graph.edges import ground_frames
    from .search.state import State
    if n < 1:
        raise ValueError(f"idle_states: n must be >= 1, got {n}")
    a = graph.arrays
    calm = np.nonzero((a["edge_dodge"] < 0) & (a["edge_attack"] < 0))[0]
    if not calm.size:
        raise ValueError("idle_states: the graph has no edge without an action")
    rng = np.random.default_rng(seed)
    e = calm[rng.integers(calm.size, size=n)]
    nf = a["frame_offsets"][e + 1] - a["frame_offsets"][e]
    f = np.floor(rng.random(n) * nf).astype(np.int64)
    row = a["frame_offsets"][e] + f
    g = ground_frames(a["frame_root"][row].astype(np.float64), a["frame_rot"][row, 0])
    tr = T2.invert(g)
    return [State(int(e[i]), float(f[i]) / graph.fps, tuple(tr[i])) for i in range(n)]


# --------------------------------------------------------------------------- results
def save_results(path, result: BatchResult, **extra) -> None:
    """Write ``result`` (plus ``extra`` arrays) as a ``dodge-results/1`` ``.npz``, atomically."""
    d = pack(result)
    clash = set(d) & set(extra)
    if clash:
        raise ValueError(f"save_results: extra fields clash with result fields {sorted(clash)}")
    d.update({k: np.asarray(v) for k, v in extra.items()})
    atomic_write(path, lambda tmp: np.savez(tmp, format=np.array(RESULTS_FORMAT), **d))


def load_results(path):
    """``(BatchResult, extra dict)`` from a file of :func:`save_results` (clear errors)."""
    import zipfile
    try:
        with np.load(path, allow_pickle=False) as z:
            if "format" not in z or str(z["format"]) != RESULTS_FORMAT:
                raise ValueError(f"{path}: not a dodge results file (format {RESULTS_FORMAT})")
            d = {k: z[k] for k in z.files if k != "format"}
    except (OSError, zipfile.BadZipFile, EOFError) as err:
        raise ValueError(f"{path}: cannot read results file ({err})") from None
    missing = sorted(PACKED_KEYS - set(d))
    if missing:
        raise ValueError(f"{path}: missing field {missing[0]!r}")
    return unpack(d), {k: v for k, v in d.items() if k not in PACKED_KEYS}


def _csv_header(col_names) -> list:
    return list(col_names) + ["found", "kind", "reason", "source", "p", "Va", "Vd", "Vt", "V",
                              "min_distance", "t_align", "t_dodge", "dodge_edge", "candidates",
                              "grid_candidates", "after_timing", "after_pruning", "evaluated",
                              "safe", "path"]


def _csv_rows(result: BatchResult, columns: dict):
    """The CSV lines of ``result`` (``columns`` first), as lists of values."""
    cols = dict(columns)
    n = result.n
    cols.update(found=result.found.astype(int), kind=[KINDS[k] or "none" for k in result.kind],
                reason=[REASONS[int(c)] for c in result.reason],
                source=[SOURCES[s] for s in result.source])
    for k in ("p", "Va", "Vd", "Vt", "V", "min_distance", "t_align", "t_dodge"):
        v = np.where(result.found | (k == "t_align"), getattr(result, k), np.nan)
        cols[k] = [("" if not np.isfinite(x) else f"{x:.6g}") for x in v]
    for k in ("dodge_edge", "candidates", "grid_candidates", "after_timing", "after_pruning",
              "evaluated", "safe"):
        cols[k] = getattr(result, k)
    po, pe = result.path_offsets, result.path_edges
    cols["path"] = [" ".join(map(str, pe[po[i]:po[i + 1]].tolist())) for i in range(n)]
    for row in zip(*cols.values()):
        yield [v.item() if isinstance(v, np.generic) else v for v in row]


def write_csv(path, result: BatchResult, columns: dict | None = None) -> None:
    """One line per query: ``columns`` (name → (n,) array) first, then the result scalars."""
    import csv
    cols = dict(columns or {})
    with atomic_open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(_csv_header(cols))
        w.writerows(_csv_rows(result, cols))


def _summary(found, kind, source, acc=None) -> dict:
    """:meth:`BatchResult.summary` of the rows given, added to ``acc`` (the rows so far)."""
    acc = dict(queries=0, found=0, dodges=0, evasions=0, grid=0, full=0, reactive=0) \
        if acc is None else acc
    acc["queries"] += len(found)
    acc["found"] += int(np.count_nonzero(found))
    acc["dodges"] += int(np.count_nonzero(kind == 1))
    acc["evasions"] += int(np.count_nonzero(kind == 2))
    for name, code in (("grid", 0), ("full", 1), ("reactive", 3)):
        acc[name] += int(np.count_nonzero(source == code))
    acc["share_found"] = acc["found"] / max(acc["queries"], 1)
    return acc


def _read_npz(path, keys=None) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in (z.files if keys is None else keys) if k != "format"}


def _write_npy(f, shape, dtype) -> None:
    np.lib.format.write_array_header_1_0(f, dict(descr=np.lib.format.dtype_to_descr(dtype),
                                                 fortran_order=False, shape=tuple(shape)))


def _stream_outputs(parts, npz: Path, csv_path: Path, col_names, tmp_dir: Path, extra: dict):
    """Write ``OUT.csv`` and ``OUT.npz`` from ``parts`` (packed chunk dicts with their
    ``state_*`` and ``col_*`` arrays, in query order) holding one chunk at a time: each
    array streams to a raw file in ``tmp_dir``, then into the ``.npz`` (both atomic).
    Returns the summary."""
    import csv
    import shutil
    import zipfile
    raws = {}                                 # key -> [file, dtype, trailing shape, rows]
    acc = None
    bases = dict(rows=0, path=0, seg=0)
    try:
        with atomic_open(csv_path, "w", newline="") as fcsv:
            w = csv.writer(fcsv)
            w.writerow(_csv_header(col_names))
            for j, d in enumerate(parts):
                r = unpack(d)
                w.writerows(_csv_rows(r, {k: d["col_" + k] for k in col_names}))
                acc = _summary(r.found, r.kind, r.source, acc)
                d = dict(d)
                first = 0 if j == 0 else 1
                pn, sn = int(d["path_offsets"][-1]), int(d["seg_offsets"][-1])
                d["path_offsets"] = d["path_offsets"][first:].astype(np.int64) + bases["path"]
                d["seg_offsets"] = d["seg_offsets"][first:].astype(np.int64) + bases["seg"]
                d["seg_rows"] = d["seg_rows"].astype(np.int64) + bases["rows"]
                bases["rows"] += r.n
                bases["path"] += pn
                bases["seg"] += sn
                for k, v in d.items():
                    v = np.asarray(v)
                    if k not in raws:
                        dt = dict(path_offsets=np.int32, seg_rows=np.int32,
                                  seg_offsets=np.int64).get(k, v.dtype)
                        raws[k] = [open(tmp_dir / f"merge-{k}.raw", "wb"), np.dtype(dt),
                                   v.shape[1:], 0]
                    rec = raws[k]
                    v = np.ascontiguousarray(v, rec[1])
                    if v.shape[1:] != rec[2]:
                        raise ValueError(f"score: chunk {j}: field {k!r} has shape {v.shape}, "
                                         f"the earlier chunks {rec[2]} per row")
                    rec[0].write(v.data if v.size else b"")
                    rec[3] += v.shape[0]
            for rec in raws.values():
                rec[0].close()

            def write(tmp):
                with zipfile.ZipFile(tmp, "w", allowZip64=True) as zf:
                    for k, v in dict(format=np.array(RESULTS_FORMAT), **extra).items():
                        with zf.open(k + ".npy", "w", force_zip64=True) as f:
                            np.lib.format.write_array(f, np.asarray(v), allow_pickle=False)
                    for k, (fh, dt, tail, m) in raws.items():
                        with zf.open(k + ".npy", "w", force_zip64=True) as f, \
                                open(fh.name, "rb") as src:
                            _write_npy(f, (m,) + tuple(tail), dt)
                            shutil.copyfileobj(src, f, 1 << 22)
            atomic_write(npz, write)
    finally:
        for rec in raws.values():
            rec[0].close()
            Path(rec[0].name).unlink(missing_ok=True)
    return acc


# --------------------------------------------------------------------------- the run
class ArrayQueries:
    """Queries given whole: state arrays, an :class:`AttackBatch` and ``columns`` (name →
    (n,) array), cut into chunks by :meth:`chunk` (see :class:`RandomQueries`)."""

    def __init__(self, states, attacks, columns=None):
        from .attacks import AttackBatch
        self.attacks = (attacks if isinstance(attacks, AttackBatch)
                        else AttackBatch.from_attacks(attacks))
        self.states = states if isinstance(states, dict) else states_arrays(list(states))
        self.n = len(self.attacks)
        if len(self.states["edge"]) != self.n:
            raise ValueError(f"score: {len(self.states['edge'])} states but {self.n} attacks")
        self.columns = {k: np.asarray(v) for k, v in (columns or {}).items()}
        for k, v in self.columns.items():
            if v.shape != (self.n,):
                raise ValueError(f"score: columns[{k!r}] has shape {v.shape}, "
                                 f"expected ({self.n},)")

    def __len__(self) -> int:
        return self.n

    def column_names(self) -> list:
        return list(self.columns)

    def chunk(self, a: int, b: int):
        """``(state arrays, AttackBatch, columns)`` of queries ``a:b``."""
        sa = {k: v[a:b] for k, v in self.states.items()}
        ab = self.attacks[a:b]                      # CSR view, no copy of the rest
        return sa, ab, {k: v[a:b] for k, v in self.columns.items()}

    def fingerprint(self) -> dict:
        sa = self.states
        return dict(states=_sha(np.concatenate([sa["edge"].astype(np.float64), sa["time"],
                                                sa["transform"].ravel()])),
                    attacks=_sha(self.attacks.spheres) + _sha(self.attacks.counts))


class RandomQueries:
    """``dodge score --random N`` as a recipe: seeded balls at idle states, made block by block.

    Block ``k`` (queries ``k * BLOCK`` to ``(k + 1) * BLOCK``) draws from a generator
    seeded with ``(seed, k)`` alone, so any chunk size gives the same queries and a
    chunk is made only when it is scored (memory does not grow with ``n``).  Each
    query, like :func:`dodge.demo.random_queries` (which this does not change): the
    character idling on a random edge without an action at a random frame, edge frame
    at the world origin, a ball from ``distance`` m at 1–2 m height, ``speed`` m/s,
    aimed at the head or the chest.
    """

    BLOCK = 1000
    FORMAT = "dodge-random-queries/1"

    def __init__(self, graph, n: int, seed: int = 0, distance=(3.0, 5.0), speed=(6.0, 12.0),
                 radius: float = 0.1):
        if int(n) < 1:
            raise ValueError(f"--random must be >= 1, got {n}")
        self.graph = graph
        self.n = int(n)
        self.recipe = dict(format=self.FORMAT, n=self.n, seed=int(seed), block=self.BLOCK,
                           distance=[float(x) for x in distance],
                           speed=[float(x) for x in speed], radius=float(radius))
        self._aim = None
        self._last = (None, None)

    def __len__(self) -> int:
        return self.n

    def column_names(self) -> list:
        return ["query"]

    def _targets(self):
        if self._aim is None:
            g = self.graph
            a = g.arrays
            sk = g.skeleton
            head = next(j for j, nm in enumerate(sk.names) if "head" in nm.lower())
            chest = next((j for j, nm in enumerate(sk.names)
                          if nm.lower() in ("spine1", "chest2", "chest", "upperback", "thorax")),
                         0)
            pos = g.local_positions()
            calm = np.nonzero((a["edge_dodge"] < 0) & (a["edge_attack"] < 0))[0]
            if not calm.size:
                raise ValueError("--random: the graph has no edge without an action")
            self._aim = (calm, np.ascontiguousarray(pos[:, head]),
                         np.ascontiguousarray(pos[:, chest]))
        return self._aim

    def block(self, k: int):
        """``(state arrays, AttackBatch)`` of block ``k``."""
        from .attacks import random_ball_batch
        if self._last[0] == k:
            return self._last[1]
        calm, head, chest = self._targets()
        a = self.graph.arrays
        r = self.recipe
        lo = k * self.BLOCK
        m = min(self.BLOCK, self.n - lo)
        ss = np.random.SeedSequence([r["seed"], k])
        rng = np.random.default_rng(ss)
        e = calm[rng.integers(calm.size, size=m)]
        fo = a["frame_offsets"]
        f = np.floor(rng.random(m) * (fo[e + 1] - fo[e])).astype(np.int64)
        row = fo[e] + f
        targets = np.where((rng.random(m) < 0.5)[:, None], head[row], chest[row])
        # the balls of random_balls (same draws, same spheres), made with array operations
        balls = random_ball_batch(m, seed=int(ss.spawn(1)[0].generate_state(1)[0]),
                                  targets=targets, distance=tuple(r["distance"]),
                                  speed=tuple(r["speed"]), radius=r["radius"])
        sa = dict(edge=e.astype(np.int32), time=f.astype(np.float64) / self.graph.fps,
                  transform=np.zeros((m, 3)))
        out = (sa, balls)
        self._last = (k, out)
        return out

    def chunk(self, a: int, b: int):
        """``(state arrays, AttackBatch, columns)`` of queries ``a:b`` (made now)."""
        from .attacks import AttackBatch
        B = self.BLOCK
        parts = []
        for k in range(a // B, (b - 1) // B + 1):
            sa, ab = self.block(k)
            lo, hi = max(a - k * B, 0), min(b - k * B, len(ab))
            parts.append(({kk: v[lo:hi] for kk, v in sa.items()}, ab[lo:hi]))
        sa = {kk: np.concatenate([p[0][kk] for p in parts]) for kk in ("edge", "time",
                                                                      "transform")}
        return sa, AttackBatch.concat([p[1] for p in parts]), dict(
            query=np.arange(a, b))

    def fingerprint(self) -> dict:
        key = json.dumps(self.recipe, sort_keys=True)
        return dict(states=key, attacks=key)


def as_queries(states, attacks=None, columns=None):
    """``states`` if it is already a query source (:class:`ArrayQueries`,
    :class:`RandomQueries`), else :class:`ArrayQueries` of ``states, attacks, columns``."""
    if hasattr(states, "chunk") and hasattr(states, "fingerprint"):
        if attacks is not None or columns:
            raise ValueError("score: a query source carries its own attacks and columns")
        return states
    return ArrayQueries(states, attacks, columns)


class LocalRunner:
    """Runs chunks with an :class:`~dodge.Engine` in this process (see :class:`ClusterRunner`)."""

    def __init__(self, engine, exhaustive=False):
        self.engine = engine
        self.backend_name = engine.backend.name
        self.config = engine.config
        self.exhaustive = exhaustive

    def run_chunks(self, states, attacks, chunks):
        """Yield ``(i, BatchResult)`` for each ``chunks[i] = (start, stop)``, in order."""
        for i, r, _ in self.run_queries(as_queries(states, attacks), chunks):
            yield i, r

    def run_queries(self, queries, chunks):
        """Yield ``(i, BatchResult, (state arrays, columns))`` for each ``chunks[i]``, in
        order; each chunk's queries are made just before it runs."""
        for i, (a, b) in enumerate(chunks):
            sa, ab, cols = queries.chunk(a, b)
            r = self.engine.dodge_batch(States.of(sa), ab, exhaustive=self.exhaustive)
            yield i, r, (sa, cols)


def output_paths(out) -> tuple:
    """``(OUT.npz, OUT.csv, OUT.chunks/)`` for an output prefix (a trailing ``.npz`` is dropped)."""
    s = os.fspath(out)
    s = s.removesuffix(".npz")
    return Path(s + ".npz"), Path(s + ".csv"), Path(s + ".chunks")


class _Progress:
    def __init__(self, total, initial, enabled):
        self.bar = None
        self.enabled = enabled
        self.done, self.total = initial, total
        if enabled:
            try:
                from tqdm import tqdm
                self.bar = tqdm(total=total, initial=initial, unit="attack", file=sys.stderr,
                                desc="dodge score")
            except ImportError:
                pass

    def update(self, k):
        self.done += k
        if self.bar is not None:
            self.bar.update(k)
        elif self.enabled:
            print(f"dodge score: {self.done}/{self.total} queries", file=sys.stderr, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def score(runner, states, attacks, out, chunk_size: int = 1000, progress: bool = True,
          columns: dict | None = None, restart: bool = False, keep_chunks: bool = False,
          graph=None, stats: dict | None = None) -> BatchResult:
    """Score ``n`` (state, attack) queries in chunks, resumably; write ``OUT.npz`` + ``OUT.csv``.

    Parameters
    ----------
    runner : Engine, :class:`LocalRunner` or :class:`dodge.distributed.ClusterRunner`
    states : sequence of State (n), or a query source (:class:`RandomQueries`,
        :class:`ArrayQueries`; then ``attacks`` is None)
    attacks : AttackBatch or sequence of Attack (n)
    out : path prefix; the chunk folder is ``OUT.chunks/`` (removed after the
        merge unless ``keep_chunks``)
    chunk_size : queries per chunk (each chunk is one ``dodge_batch`` call and one file)
    columns : name → (n,) array, written first in the CSV and as ``col_NAME`` in the npz
    restart : discard finished chunks of an earlier run
    graph : the MotionGraph (for the manifest; default the runner engine's, else
        the runner's graph file)
    stats : dict or None, filled as the run goes: ``n``, ``resumed`` (queries
        found finished), ``computed`` (queries computed by this call), ``summary``

    A rerun with the same inputs skips the chunks already written and
    returns a result equal to an uninterrupted run; a chunk folder made with
    other inputs is an error (``restart`` discards it).  The chunks are made,
    scored and written one at a time, and the outputs are written from the chunk
    files, so memory does not grow with ``n``, except for the result this
    returns (read back from ``OUT.npz``; :func:`run_score` does without it).
    """
    stats = {} if stats is None else stats
    npz = score_to_files(runner, as_queries(states, attacks, columns), out, chunk_size,
                         progress=progress, restart=restart, keep_chunks=keep_chunks,
                         graph=graph, stats=stats)
    return load_results(npz)[0]


def _chunk_ok(path, n) -> bool:
    """Whether ``path`` is a readable chunk of ``n`` results."""
    import zipfile
    try:
        with np.load(path, allow_pickle=False) as z:
            return (str(z["format"]) == RESULTS_FORMAT and PACKED_KEYS <= set(z.files)
                    and z["found"].shape == (n,))
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
        return False


def score_to_files(runner, queries, out, chunk_size: int = 1000, progress: bool = True,
                   restart: bool = False, keep_chunks: bool = False, graph=None,
                   stats: dict | None = None) -> Path:
    """:func:`score` of a query source without holding the results: returns ``OUT.npz``'s
    path and puts the summary (:meth:`BatchResult.summary`) in ``stats["summary"]``."""
    import shutil
    if hasattr(runner, "dodge_batch"):
        runner = LocalRunner(runner)
    if graph is None:
        eng = getattr(runner, "engine", None)
        graph = eng.graph if eng is not None else runner.graph_path
    n = len(queries)
    if int(chunk_size) < 1:
        raise ValueError(f"score: chunk_size must be >= 1, got {chunk_size}")
    cs = int(chunk_size)
    manifest = dict(format="dodge-score/1", n=n, chunk_size=cs, graph=graph_fingerprint(graph),
                    **queries.fingerprint(), config=repr(runner.config),
                    backend=runner.backend_name, exhaustive=bool(runner.exhaustive))
    npz, csv_path, cdir = output_paths(out)
    mtext = json.dumps(manifest, sort_keys=True)
    stats = {} if stats is None else stats
    stats.update(n=n, resumed=0, computed=0)
    if npz.is_file() and not restart:
        try:
            d = _read_npz(npz, ["manifest", "found", "kind", "source"])
            if str(d["manifest"]) == mtext:
                if not csv_path.is_file():
                    res, old_extra = load_results(npz)
                    write_csv(csv_path, res, {k[4:]: v for k, v in old_extra.items()
                                              if k.startswith("col_")})
                stats["resumed"] = n
                stats["summary"] = _summary(d["found"], d["kind"], d["source"])
                return npz
        except (OSError, KeyError, ValueError, EOFError):
            pass
    if restart and cdir.exists():
        for f in list(cdir.glob("chunk-*.npz")) + [cdir / "manifest.json"]:
            f.unlink(missing_ok=True)
    mfile = cdir / "manifest.json"
    if mfile.is_file():
        old = json.loads(mfile.read_text())
        diff = sorted(k for k in set(old) | set(manifest) if old.get(k) != manifest.get(k))
        if diff:
            raise ValueError(f"{cdir}: an earlier run with other inputs ({', '.join(diff)} "
                             "differ); pass --restart (restart=True) to discard it")
    else:
        cdir.mkdir(parents=True, exist_ok=True)
        atomic_write(mfile, lambda tmp: Path(tmp).write_text(mtext))
    chunks = [(a, min(a + cs, n)) for a in range(0, n, cs)]
    files = [cdir / f"chunk-{i:06d}.npz" for i in range(len(chunks))]
    todo = [i for i, (a, b) in enumerate(chunks) if not _chunk_ok(files[i], b - a)]
    stats["resumed"] = n - sum(chunks[i][1] - chunks[i][0] for i in todo)
    bar = _Progress(n, stats["resumed"], progress)
    try:
        for j, r, (sa, cols) in runner.run_queries(queries, [chunks[i] for i in todo]):
            i = todo[j]
            save_results(files[i], r, **{"state_" + k: v for k, v in sa.items()},
                         **{"col_" + k: v for k, v in cols.items()})
            stats["computed"] += r.n
            bar.update(r.n)
    finally:
        bar.close()
    names = queries.column_names()

    def parts():
        for (a, b), f in zip(chunks, files):
            d = _read_npz(f)
            if any("col_" + k not in d for k in names) or "state_edge" not in d:
                sa, _, cols = queries.chunk(a, b)          # a chunk of an older version
                d.update({"state_" + k: v for k, v in sa.items()})
                d.update({"col_" + k: v for k, v in cols.items()})
            yield d
    stats["summary"] = _stream_outputs(parts(), npz, csv_path, names, cdir,
                                       dict(manifest=np.array(mtext)))
    if not keep_chunks:
        shutil.rmtree(cdir, ignore_errors=True)
    return npz


# --------------------------------------------------------------------------- command line
def add_sweep_args(p, azimuths=tuple(range(0, 360, 15)), heights=None, speeds=(4.0, 5.5, 7.0)):
    """The sweep options shared by ``dodge score --sweep`` and ``dodge coverage``.

    Defaults: the paper's experiment (balls 6 m away at 4–7 m/s), every 15°
    of azimuth, every 10 cm of height from 0.3 to 2.0 m.
    """
    heights = heights or tuple(np.round(np.arange(0.3, 2.01, 0.1), 2))
    p.add_argument("--azimuths", type=float, nargs="+", default=list(azimuths), metavar="DEG",
                   help="ball azimuths, degrees (0 = in front, 90 = from the +X side)")
    p.add_argument("--heights", type=float, nargs="+", default=list(heights), metavar="M",
                   help="ball heights above the ground, m")
    p.add_argument("--speeds", type=float, nargs="+", default=list(speeds), metavar="MPS",
                   help="ball speeds, m/s")
    p.add_argument("--sweep-distance", type=float, default=6.0, help="start distance, m (6)")


def sweep_from_args(args):
    from .attacks import sweep
    return sweep(np.radians(args.azimuths), args.heights, args.speeds,
                 distance=args.sweep_distance, radius=args.radius)


def add_common_args(p):
    """Graph, states, back end and run options shared with ``dodge coverage``."""
    p.add_argument("--graph", default=None, help="graph file (default: the cached synthetic "
                   "boxer graph, built on first use)")
    p.add_argument("--states", type=int, default=1, metavar="K",
                   help="score each attack against K seeded idle states (default %(default)s)")
    p.add_argument("--states-file", default=None, help="states .npz (dodge-states/1) instead")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--radius", type=float, default=0.1, help="ball radius, m (default %(default)s)")
    p.add_argument("--backend", default="auto", help="numpy, numba, opencl or auto")
    p.add_argument("--chunk-size", type=int, default=1000, help="queries per chunk (1000)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the chunks on this Dask scheduler (needs --graph on a shared disk)")
    p.add_argument("--restart", action="store_true", help="discard an interrupted run's chunks")
    p.add_argument("--keep-chunks", action="store_true", help="keep OUT.chunks/ after the merge")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def load_graph_arg(args):
    if args.graph:
        from .graph.io import load_graph
        return load_graph(args.graph)
    if args.scheduler:
        raise ValueError("--scheduler needs --graph FILE, a graph file every worker can read")
    from .datasets import synthetic_boxer
    from .demo import graph_for
    return graph_for(lambda: synthetic_boxer(seed=0), dict(synthetic=0))


def make_runner(args, graph):
    if args.scheduler:
        from distributed import Client

        from .distributed import ClusterRunner
        backend = "numba" if args.backend == "auto" else args.backend
        return ClusterRunner(Client(args.scheduler), args.graph, backend=backend,
                             own_client=True)
    from .search.engine import Engine
    return LocalRunner(Engine(graph, backend=args.backend))


def cross_queries(graph, attacks, args):
    """Every attack against every state (attack-major): ``(states, AttackBatch, columns)``."""
    from .attacks import AttackBatch, Sweep
    st = (load_states(args.states_file, graph) if args.states_file
          else idle_states(graph, args.states, seed=args.seed))
    N, K = len(attacks), len(st)
    qa, qs = np.repeat(np.arange(N), K), np.tile(np.arange(K), N)
    cols = dict(query=np.arange(N * K), attack=qa, state=qs)
    if isinstance(attacks, Sweep):
        cols.update(azimuth_deg=np.degrees(attacks.azimuth[qa].astype(np.float64)).round(4),
                    height=attacks.height[qa].astype(np.float64).round(4),
                    speed=attacks.speed[qa].astype(np.float64).round(4))
    return [st[j] for j in qs], AttackBatch(attacks.spheres[qa], attacks.counts[qa]), cols


QUERIES_FORMAT = "dodge-queries/1"


def _query_key(args, graph) -> str:
    """What defines the queries of a ``dodge score`` run (graph, mode, seeds, ranges)."""
    keys = ("attacks", "random", "sweep", "distance", "speed", "radius", "seed", "states",
            "states_file", "azimuths", "heights", "speeds", "sweep_distance")
    d = {k: getattr(args, k, None) for k in keys}
    for k in ("attacks", "states_file"):
        if d[k]:
            d[k] = _sha(np.frombuffer(Path(d[k]).read_bytes(), np.uint8))
    d["graph"] = graph_fingerprint(graph)
    return json.dumps(d, sort_keys=True, default=list)


def _save_queries(path, key, queries) -> None:
    """The queries of a run for its resume: a :class:`RandomQueries` recipe (a few numbers,
    not the balls), or the arrays of :class:`ArrayQueries`."""
    if isinstance(queries, RandomQueries):
        atomic_write(path, lambda tmp: np.savez(
            tmp, format=np.array(QUERIES_FORMAT), key=np.array(key),
            recipe=np.array(json.dumps(queries.recipe, sort_keys=True))))
        return
    atomic_write(path, lambda tmp: np.savez(
        tmp, format=np.array(QUERIES_FORMAT), key=np.array(key),
        spheres=queries.attacks.spheres, counts=queries.attacks.counts,
        **{"state_" + k: v for k, v in queries.states.items()},
        **{"col_" + k: v for k, v in queries.columns.items()}))


def _load_queries(path, key, graph=None):
    """The query source saved by an earlier run with ``key``, else None."""
    from .attacks import AttackBatch
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["format"]) != QUERIES_FORMAT or str(z["key"]) != key:
                return None
            if "recipe" in z.files:
                r = json.loads(str(z["recipe"]))
                if r.get("format") != RandomQueries.FORMAT or r.get("block") != RandomQueries.BLOCK:
                    return None
                return RandomQueries(graph, r["n"], r["seed"], r["distance"], r["speed"],
                                     r["radius"])
            sa = dict(edge=z["state_edge"], time=z["state_time"],
                      transform=z["state_transform"])
            cols = {k[4:]: z[k] for k in z.files if k.startswith("col_")}
            return ArrayQueries(sa, AttackBatch(z["spheres"], z["counts"]), cols)
    except (OSError, KeyError, ValueError, EOFError):
        return None


def _make_queries(args, graph):
    """The query source of a ``dodge score`` run: :class:`RandomQueries` for ``--random``
    (made chunk by chunk as they are scored), else :class:`ArrayQueries`."""
    from .attacks import AttackBatch, Sweep, is_sweep_file
    if args.random is not None:
        return RandomQueries(graph, args.random, args.seed, distance=tuple(args.distance),
                             speed=tuple(args.speed), radius=args.radius)
    if args.sweep:
        att = sweep_from_args(args)
    else:
        att = (Sweep.load(args.attacks) if is_sweep_file(args.attacks)
               else AttackBatch.load(args.attacks))
    return ArrayQueries(*cross_queries(graph, att, args))


def _resume_command(args) -> str:
    import shlex
    argv = [a for a in getattr(args, "argv", None) or ["score", "..."] if a != "--restart"]
    return "dodge " + shlex.join(argv)


def run_score(args) -> int:
    """``dodge score``: see the module docstring (Ctrl-C keeps what is done, exit 130)."""
    import shutil
    import time
    given = [x for x in (args.attacks, args.random, args.sweep or None) if x is not None]
    if len(given) != 1:
        raise ValueError("give exactly one of: an attack file, --random N, --sweep")
    if args.scheduler:
        from .cliargs import require_extra
        require_extra("distributed", "dask", "dodge score --scheduler")
    stats, stage = {}, "loading the graph"
    npz, csv_path, cdir = output_paths(args.out)
    try:
        graph = load_graph_arg(args)
        stage = "making the queries"
        key = _query_key(args, graph)
        if args.restart and cdir.exists():
            shutil.rmtree(cdir)
        qfile = cdir / "queries.npz"
        q = _load_queries(qfile, key, graph) if qfile.is_file() else None
        if q is None:
            q = _make_queries(args, graph)
            cdir.mkdir(parents=True, exist_ok=True)
            _save_queries(qfile, key, q)
        else:
            print(f"reusing the queries of the interrupted run ({qfile})")
        stage = "scoring"
        runner = make_runner(args, graph)
        t0 = time.perf_counter()
        try:
            score_to_files(runner, q, args.out, chunk_size=args.chunk_size,
                           progress=not args.no_progress, restart=args.restart,
                           keep_chunks=args.keep_chunks, graph=graph, stats=stats)
        finally:
            close = getattr(runner, "close", None)
            if close is not None:
                close()
    except (KeyboardInterrupt, SystemError) as exc:
        # Ctrl-C inside a compiled (numba) call surfaces as a SystemError whose cause is
        # the KeyboardInterrupt; any other SystemError is a real error
        if not _is_interrupt(exc):
            raise
        done = stats.get("resumed", 0) + stats.get("computed", 0)
        what = (f"{done} of {stats['n']} queries are saved in {cdir}" if stats
                else f"interrupted while {stage}; nothing was scored yet")
        print(f"dodge score: interrupted: {what}; resume with: {_resume_command(args)}",
              file=sys.stderr)
        args.result = dict(interrupted=True, done=done, resume=_resume_command(args))
        return 130
    dt = time.perf_counter() - t0
    s = stats["summary"]
    comp = stats.get("computed", 0)
    rate = (f"{comp / max(dt, 1e-9):,.0f} queries/s" if comp else "nothing left to compute")
    print(f"{s['queries']} queries: safe {s['found']} ({100 * s['share_found']:.1f}%), dodges "
          f"{s['dodges']}, evasions {s['evasions']}; grid {s['grid']}, full {s['full']}; "
          f"{dt:.1f} s this run, {comp} computed ({rate}), {stats.get('resumed', 0)} resumed")
    print(f"wrote {npz} and {csv_path}")
    args.result = dict(s, computed=comp, resumed=stats.get("resumed", 0), seconds=dt,
                       queries_per_s=comp / max(dt, 1e-9), npz=str(npz), csv=str(csv_path))
    return 0


def add_parser(sub):
    from .cliargs import add_output_args
    p = sub.add_parser("score", help="score many attacks (resumable; .npz + .csv)")
    p.add_argument("attacks", nargs="?", default=None, help="attack file (.npz, dodge-attacks/1)")
    p.add_argument("--random", type=int, default=None, metavar="N",
                   help="N seeded random balls at idle states instead (like dodge demo)")
    p.add_argument("--sweep", action="store_true", help="a sweep of balls instead (see --azimuths)")
    p.add_argument("--out", "-o", default="dodge-score", help="output prefix (OUT.npz, OUT.csv)")
    p.add_argument("--distance", type=float, nargs=2, default=(3.0, 5.0), metavar=("MIN", "MAX"),
                   help="--random ball origin distance range, m (default 3 5)")
    p.add_argument("--speed", type=float, nargs=2, default=(6.0, 12.0), metavar=("MIN", "MAX"),
                   help="--random ball speed range, m/s (default 6 12)")
    add_common_args(p)
    add_sweep_args(p)
    add_output_args(p)
    p.set_defaults(func=run_score)
    return p


def _is_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` is, or was caused by, a KeyboardInterrupt (Ctrl-C).

    Ctrl-C inside a compiled numba call can surface as a long chain of SystemErrors
    (one per nested helper numba unpickles), so the whole chain is walked, once per
    exception (chains can be cyclic)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def main(argv=None) -> int:
    """``python -m dodge.score ARGS`` (the same as ``dodge score ARGS``)."""
    import argparse

    from .errors import DodgeError
    ap = argparse.ArgumentParser(prog="dodge")
    add_parser(ap.add_subparsers(dest="cmd", required=True))
    argv = ["score"] + list(sys.argv[1:] if argv is None else argv)
    args = ap.parse_args(argv)
    args.argv = argv
    try:
        from .cli import _run
        return _run(args)
    except (DodgeError, FileNotFoundError, ValueError, KeyError) as e:
        print(f"dodge score: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
