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

Ctrl-C anywhere in ``dodge score`` keeps what is done: the finished chunks
and the generated queries (``OUT.chunks/queries.npz``, so a resume neither
regenerates the attacks nor the states), prints one line with the command
that resumes, and exits 130.  The rate printed at the end counts only the
queries computed in this run.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

import numpy as np

from ._atomic import atomic_write
from .distributed import PACKED_KEYS, merge, pack, unpack
from .search.batch import KINDS, REASONS, SOURCES, BatchResult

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
    return dict(edge=np.array([s.edge for s in states], np.int32).reshape(-1),
                time=np.array([s.time for s in states], np.float64).reshape(-1),
                transform=np.array([s.transform for s in states], np.float64).reshape(-1, 3))


def states_from_arrays(edge, time, transform) -> list:
    """The inverse of :func:`states_arrays`: a list of :class:`~dodge.search.state.State`."""
    from .search.state import State
    return [State(int(e), float(t), tuple(float(v) for v in tr))
            for e, t, tr in zip(edge, time, transform)]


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


def write_csv(path, result: BatchResult, columns: dict | None = None) -> None:
    """One line per query: ``columns`` (name → (n,) array) first, then the result scalars."""
    import csv
    cols = dict(columns or {})
    n = result.n
    path_str = [" ".join(map(str, result.path(i).tolist())) for i in range(n)]
    cols.update(found=result.found.astype(int), kind=[KINDS[k] or "none" for k in result.kind],
                reason=[REASONS[int(c)] for c in result.reason],
                source=[SOURCES[s] for s in result.source])
    for k in ("p", "Va", "Vd", "Vt", "V", "min_distance", "t_align", "t_dodge"):
        v = np.where(result.found | (k == "t_align"), getattr(result, k), np.nan)
        cols[k] = [("" if not np.isfinite(x) else f"{x:.6g}") for x in v]
    for k in ("dodge_edge", "candidates", "grid_candidates", "after_timing", "after_pruning",
              "evaluated", "safe"):
        cols[k] = getattr(result, k)
    cols["path"] = path_str

    def write(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(list(cols))
            for row in zip(*cols.values()):
                w.writerow([v.item() if isinstance(v, np.generic) else v for v in row])
    atomic_write(path, write)


# --------------------------------------------------------------------------- the run
class LocalRunner:
    """Runs chunks with an :class:`~dodge.Engine` in this process (see :class:`ClusterRunner`)."""

    def __init__(self, engine, exhaustive=False):
        self.engine = engine
        self.backend_name = engine.backend.name
        self.config = engine.config
        self.exhaustive = exhaustive

    def run_chunks(self, states, attacks, chunks):
        """Yield ``(i, BatchResult)`` for each ``chunks[i] = (start, stop)``, in order."""
        from .attacks import AttackBatch
        for i, (a, b) in enumerate(chunks):
            yield i, self.engine.dodge_batch(states[a:b], AttackBatch(attacks.spheres[a:b],
                                                                      attacks.counts[a:b]),
                                             exhaustive=self.exhaustive)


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
    states : sequence of State (n); attacks : AttackBatch or sequence of Attack (n)
    out : path prefix; the chunk folder is ``OUT.chunks/`` (removed after the
        merge unless ``keep_chunks``)
    chunk_size : queries per chunk (each chunk is one ``dodge_batch`` call and one file)
    columns : name → (n,) array, written first in the CSV and as ``col_NAME`` in the npz
    restart : discard finished chunks of an earlier run
    graph : the MotionGraph (for the manifest; default the runner engine's, else
        the runner's graph file)
    stats : dict or None, filled as the run goes: ``n``, ``resumed`` (queries
        found finished), ``computed`` (queries computed by this call)

    A rerun with the same inputs skips the chunks already written and
    returns a result equal to an uninterrupted run; a chunk folder made with
    other inputs is an error (``restart`` discards it).
    """
    import shutil

    from .attacks import AttackBatch
    if hasattr(runner, "dodge_batch"):
        runner = LocalRunner(runner)
    if graph is None:
        eng = getattr(runner, "engine", None)
        graph = eng.graph if eng is not None else runner.graph_path
    ab = attacks if isinstance(attacks, AttackBatch) else AttackBatch.from_attacks(attacks)
    states = list(states)
    n = len(ab)
    if len(states) != n:
        raise ValueError(f"score: {len(states)} states but {n} attacks")
    if int(chunk_size) < 1:
        raise ValueError(f"score: chunk_size must be >= 1, got {chunk_size}")
    cs = int(chunk_size)
    cols = {k: np.asarray(v) for k, v in (columns or {}).items()}
    for k, v in cols.items():
        if v.shape != (n,):
            raise ValueError(f"score: columns[{k!r}] has shape {v.shape}, expected ({n},)")
    sa = states_arrays(states)
    manifest = dict(format="dodge-score/1", n=n, chunk_size=cs, graph=graph_fingerprint(graph),
                    states=_sha(np.concatenate([sa["edge"].astype(np.float64), sa["time"],
                                                sa["transform"].ravel()])),
                    attacks=_sha(ab.spheres) + _sha(ab.counts), config=repr(runner.config),
                    backend=runner.backend_name, exhaustive=bool(runner.exhaustive))
    npz, csv_path, cdir = output_paths(out)
    mtext = json.dumps(manifest, sort_keys=True)
    stats = {} if stats is None else stats
    stats.update(n=n, resumed=0, computed=0)
    if npz.is_file() and not restart:
        try:
            res, old_extra = load_results(npz)
            if str(old_extra.get("manifest")) == mtext:
                if not csv_path.is_file():
                    write_csv(csv_path, res, cols)
                stats["resumed"] = n
                return res
        except ValueError:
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
    parts = {}
    for i, (a, b) in enumerate(chunks):
        f = cdir / f"chunk-{i:06d}.npz"
        if f.is_file():
            try:
                r, _ = load_results(f)
                if r.n == b - a:
                    parts[i] = r
            except ValueError:
                pass                 # unreadable: computed again
    todo = [i for i in range(len(chunks)) if i not in parts]
    stats["resumed"] = sum(chunks[i][1] - chunks[i][0] for i in parts)
    bar = _Progress(n, stats["resumed"], progress)
    try:
        for j, r in runner.run_chunks(states, ab, [chunks[i] for i in todo]):
            i = todo[j]
            save_results(cdir / f"chunk-{i:06d}.npz", r)
            parts[i] = r
            stats["computed"] += r.n
            bar.update(r.n)
    finally:
        bar.close()
    result = merge([parts[i] for i in range(len(chunks))])
    more = {"col_" + k: v for k, v in cols.items()}
    more.update(state_edge=sa["edge"], state_time=sa["time"], state_transform=sa["transform"],
                manifest=np.array(mtext))
    save_results(npz, result, **more)
    write_csv(csv_path, result, cols)
    if not keep_chunks:
        shutil.rmtree(cdir, ignore_errors=True)
    return result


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


def _save_queries(path, key, states, attacks, cols) -> None:
    sa = states_arrays(states)
    atomic_write(path, lambda tmp: np.savez(
        tmp, format=np.array(QUERIES_FORMAT), key=np.array(key), spheres=attacks.spheres,
        counts=attacks.counts, **{"state_" + k: v for k, v in sa.items()},
        **{"col_" + k: np.asarray(v) for k, v in cols.items()}))


def _load_queries(path, key):
    """``(states, AttackBatch, columns)`` saved by an earlier run with ``key``, else None."""
    from .attacks import AttackBatch
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["format"]) != QUERIES_FORMAT or str(z["key"]) != key:
                return None
            states = states_from_arrays(z["state_edge"], z["state_time"], z["state_transform"])
            cols = {k[4:]: z[k] for k in z.files if k.startswith("col_")}
            return states, AttackBatch(z["spheres"], z["counts"]), cols
    except (OSError, KeyError, ValueError, EOFError):
        return None


def _make_queries(args, graph):
    from .attacks import AttackBatch, Sweep, is_sweep_file
    if args.random is not None:
        from .demo import random_queries
        if args.random < 1:
            raise ValueError(f"--random must be >= 1, got {args.random}")
        states, balls = random_queries(graph, args.random, args.seed, distance=tuple(args.distance),
                                       speed=tuple(args.speed), radius=args.radius)
        return states, AttackBatch.from_attacks(balls), dict(query=np.arange(args.random))
    if args.sweep:
        att = sweep_from_args(args)
    else:
        att = (Sweep.load(args.attacks) if is_sweep_file(args.attacks)
               else AttackBatch.load(args.attacks))
    return cross_queries(graph, att, args)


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
        q = _load_queries(qfile, key) if qfile.is_file() else None
        if q is None:
            q = _make_queries(args, graph)
            cdir.mkdir(parents=True, exist_ok=True)
            _save_queries(qfile, key, *q)
        else:
            print(f"reusing the queries of the interrupted run ({qfile})")
        states, attacks, cols = q
        stage = "scoring"
        runner = make_runner(args, graph)
        t0 = time.perf_counter()
        try:
            res = score(runner, states, attacks, args.out, chunk_size=args.chunk_size,
                        progress=not args.no_progress, columns=cols, restart=args.restart,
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
    s = res.summary()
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
