"""``dodge doctor``: what this machine offers dodge, and whether each back end works.

Why this module exists: issue 8 (reliability) and DESIGN.md §5 ("OpenCL is
used where a device exists"; every accelerated back end reproduces the NumPy
reference).  When a search is slow, picks the wrong device or fails, one
command prints what matters: the OpenCL platforms and devices and the one
dodge would choose, numba's version and threading layer, the cache folders
(``POCL_CACHE_DIR``, ``NUMBA_CACHE_DIR``, ``DODGE_CACHE``), the mocap data
folder (``DODGE_MOCAP``) and a short self-test of every back end against the
NumPy reference on seeded inputs.  Every OpenCL device is listed with its
probe verdict (:func:`dodge.backends._opencl_runtime.probe_device`) and,
for a known failure (a PoCL older than the CPU), what to do.  The exit
status is 1 when a self-test fails (a disagreement, an error, or more than
the time budget), or when a back end asked for with ``--backend`` cannot
run here, else 0; otherwise a back end that cannot run here is reported
with its reason, not as a failure.  ``--opencl-probe`` only probes the
devices afresh and exits 1 when none passes (``.ci/run`` uses it).

The self-test runs each back end's three kernels (``rasterise``,
``pair_overlap``, ``pair_min_distance``) once to warm up (JIT compilation,
OpenCL program build: timed separately, cached afterwards), then on fresh
inputs within :attr:`DoctorConfig.budget_s` seconds for all back ends
together.  Bitsets and counts must be identical, distances within
:data:`DIST_TOL` metres (the promise of :mod:`dodge.backends.opencl_be`).
"""
from __future__ import annotations

import os
import platform
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["DIST_TOL", "DoctorConfig", "SelfTest", "add_parser", "main", "opencl_probe",
           "run_doctor", "self_test", "selftest_inputs"]

#: Largest |distance difference| (metres) accepted between a back end and the reference.
DIST_TOL = 1e-5


@dataclass(frozen=True)
class DoctorConfig:
    """Tunables of ``dodge doctor``.

    Attributes
    ----------
    budget_s : float
        Seconds the self-tests of all back ends may take together (after warm-up).
    warm_up_limit_s : float
        Seconds one back end's warm-up (first JIT compilation / kernel build) may take.
    seed : int
        Seed of the test inputs.
    pairs : int
        Pairs (and sets) per kernel launch; at least 64 so that numba's parallel
        kernels run, not only their serial twins.
    """

    budget_s: float = 5.0
    warm_up_limit_s: float = 120.0
    seed: int = 0
    pairs: int = 80


@dataclass
class SelfTest:
    """The outcome of one back end's self-test.

    ``status`` is ``"ok"``, ``"failed"`` or ``"unavailable"``; ``detail`` says
    what disagreed or why; ``warm_s``/``test_s`` are seconds.
    """

    name: str
    status: str
    detail: str = ""
    warm_s: float = 0.0
    test_s: float = 0.0


# ----------------------------------------------------------------------------- inputs

def _placements(rng, n, spread):
    from .geometry.masks import placement
    return placement(rng.uniform(-spread, spread, n), rng.uniform(-spread, spread, n),
                     rng.uniform(-np.pi, np.pi, n))


def _spheres(rng, n, cfg, cols=4, rmax=0.3):
    hw, top = cfg.half_width, cfg.y0 + cfg.n_slabs * cfg.slab_height
    s = np.empty((n, cols), np.float32)
    s[:, 0] = rng.uniform(-1.2 * hw, 1.2 * hw, n)
    s[:, 1] = rng.uniform(cfg.y0 - 0.3, top + 0.3, n)
    s[:, 2] = rng.uniform(-1.2 * hw, 1.2 * hw, n)
    s[:, 3] = rng.uniform(0.0, rmax, n)
    if cols == 5:
        s[:, 4] = np.sort(rng.uniform(0.0, 1.0, n))
    return s


def _csr(rng, n, sets):
    cuts = np.sort(rng.integers(0, n + 1, sets - 1))
    return np.concatenate([[0], cuts, [n]]).astype(np.int32)


def selftest_inputs(seed: int, P: int = 80):
    """Seeded inputs of the three kernels: ``(cfg, rasterise, pair_overlap, pair_min_distance)``
    argument tuples (every array float32 metres / seconds or int32, see
    :class:`dodge.backends.Backend`)."""
    from .geometry.masks import MaskConfig
    cfg = MaskConfig()
    rng = np.random.default_rng(seed)
    ras = (_spheres(rng, 4 * P, cfg, rmax=0.4), _csr(rng, 4 * P, P), _placements(rng, P, 0.1))
    M, A = 6, 5
    from .backends import get_backend
    ref = get_backend("numpy")
    body = ref.rasterise(_spheres(rng, 60, cfg, rmax=0.4), _csr(rng, 60, M),
                         _placements(rng, M, 0.1), cfg)
    avoid = ref.rasterise(_spheres(rng, 60, cfg, rmax=0.4), _csr(rng, 60, M),
                          _placements(rng, M, 0.1), cfg)
    att = _spheres(rng, 60, cfg, cols=5)
    t0 = rng.uniform(-0.2, 0.8, P)
    ovl = (att, _csr(rng, 60, A), body, avoid, rng.integers(0, A, P).astype(np.int32),
           rng.integers(0, M, P).astype(np.int32), _placements(rng, P, 0.3),
           np.stack([t0, t0 + rng.uniform(0, 0.6, P)], 1).astype(np.float32))
    E, B = 5, 6
    nf = rng.integers(1, 9, E)
    e_off = np.concatenate([[0], np.cumsum(nf)]).astype(np.int32)
    es = np.empty((e_off[-1], B, 4), np.float32)
    es[..., :3] = rng.uniform(-0.5, 0.5, es[..., :3].shape) + [0, 1.0, 0]
    es[..., 3] = rng.uniform(0.03, 0.15, es.shape[:2])
    datt = np.empty((30, 5), np.float32)
    datt[:, :3] = rng.uniform(-1.0, 1.0, (30, 3)) + [0, 1.0, 0]
    datt[:, 3] = rng.uniform(0.0, 0.12, 30)
    datt[:, 4] = rng.uniform(-0.3, 1.5, 30)
    nseg = rng.integers(1, 4, P)
    s_off = np.concatenate([[0], np.cumsum(nseg)]).astype(np.int32)
    NS = int(s_off[-1])
    st0 = np.concatenate([np.sort(rng.uniform(0, 1.0, n)) for n in nseg]).astype(np.float32)
    dist = (datt, _csr(rng, 30, A), es, e_off, s_off, rng.integers(0, E, NS).astype(np.int32),
            st0, rng.uniform(0, 6, NS).astype(np.float32),
            rng.uniform(30, 240, NS).astype(np.float32), _placements(rng, NS, 0.4),
            rng.integers(0, A, P).astype(np.int32))
    return cfg, ras, ovl, dist


def _run_kernels(be, inputs):
    cfg, ras, ovl, dist = inputs
    return (be.rasterise(*ras, cfg), be.pair_overlap(*ovl, cfg), be.pair_min_distance(*dist))


def _compare(got, want) -> str:
    """``""`` when ``got`` reproduces ``want``, else what differs."""
    (r1, o1, d1), (r0, o0, d0) = got, want
    if r1.shape != r0.shape or not np.array_equal(r1, r0):
        return f"rasterise: {int((r1 != r0).sum()) if r1.shape == r0.shape else 'shape'} " \
               "bitset words differ"
    for k in ("body", "avoid", "attack"):
        if not np.array_equal(o1[k], o0[k]):
            return f"pair_overlap: {k} counts differ in {int((o1[k] != o0[k]).sum())} places"
    a, b = np.asarray(d1[0], np.float64), np.asarray(d0[0], np.float64)
    if a.shape != b.shape:
        return f"pair_min_distance: shape {a.shape} != {b.shape}"
    with np.errstate(invalid="ignore"):
        err = np.where(a == b, 0.0, np.abs(a - b))      # equal infinities agree
    bad = ~(err <= DIST_TOL)
    if bad.any():
        return (f"pair_min_distance: {int(bad.sum())} distances differ by more than "
                f"{DIST_TOL:g} m (max {np.nanmax(err):.3g})")
    return ""


def _in_thread(fn, timeout):
    """``(done, value, exception)`` of ``fn()`` run in a daemon thread for ``timeout`` s."""
    box = {}

    def work():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - reported to the caller
            box["exc"] = exc

    t = threading.Thread(target=work, daemon=True, name="dodge-doctor")
    t.start()
    t.join(timeout)
    return not t.is_alive(), box.get("value"), box.get("exc")


def self_test(name: str, want=None, config: DoctorConfig | None = None,
              budget_s: float | None = None) -> SelfTest:
    """Self-test back end ``name`` against the NumPy reference (see module docstring).

    ``want`` is the reference's output on ``selftest_inputs(config.seed)`` (computed
    when omitted); ``budget_s`` the seconds left for the test proper.
    """
    from .backends import get_backend
    from .errors import BackendUnavailable
    cfg = config or DoctorConfig()
    budget = cfg.budget_s if budget_s is None else budget_s
    try:
        be = get_backend(name)
    except BackendUnavailable as exc:
        return SelfTest(name, "unavailable", str(exc))
    inputs = selftest_inputs(cfg.seed, cfg.pairs)
    if want is None:
        want = _run_kernels(get_backend("numpy"), inputs)
    t = time.perf_counter()
    warm_inputs = selftest_inputs(cfg.seed + 1, cfg.pairs)
    done, _, exc = _in_thread(lambda: _run_kernels(be, warm_inputs), cfg.warm_up_limit_s)
    warm = time.perf_counter() - t
    if not done:
        return SelfTest(name, "failed", f"warm-up still running after {cfg.warm_up_limit_s:g} s",
                        warm)
    if exc is not None:
        return SelfTest(name, "failed", f"warm-up raised {type(exc).__name__}: {exc}", warm)
    t = time.perf_counter()
    done, got, exc = _in_thread(lambda: _run_kernels(be, inputs), max(budget, 0.0))
    took = time.perf_counter() - t
    if not done:
        return SelfTest(name, "failed", f"still running after the {budget:.2f} s left of the "
                        "budget", warm, took)
    if exc is not None:
        return SelfTest(name, "failed", f"raised {type(exc).__name__}: {exc}", warm, took)
    why = _compare(got, want)
    return SelfTest(name, "failed" if why else "ok",
                    why or "rasterise, pair_overlap, pair_min_distance agree", warm, took)


# ----------------------------------------------------------------------------- report

def _opencl_lines(refresh: bool = False) -> list:
    """Platforms, every device with its probe verdict (and advice), and the chosen device."""
    from .backends import _opencl_runtime as R
    from .errors import BackendUnavailable
    try:
        cl = R.import_cl()
    except BackendUnavailable as exc:
        return [f"  unavailable: {exc}"]
    out = [f"  pyopencl {getattr(cl, 'VERSION_TEXT', '?')}; probe cache {R.probe_cache_path()}"]
    for var in ("OCL_ICD_VENDORS", "OCL_ICD_FILENAMES"):
        if os.environ.get(var):
            out.append(f"  {var}={os.environ[var]!r} (the ICD loader reads only what it names)")
    try:
        platforms = cl.get_platforms()
    except Exception as exc:  # noqa: BLE001 - any ICD failure is the answer here
        return out + [f"  no OpenCL platform ({exc})"]
    k = 0
    hints = []
    for i, p in enumerate(platforms):
        out.append(f"  platform {i}: {p.name.strip()} ({p.version.strip()})")
        try:
            devs = p.get_devices()
        except Exception as exc:  # noqa: BLE001
            out.append(f"    no device ({exc})")
            continue
        for d in devs:
            kind = cl.device_type.to_string(d.type)
            res = R.probe_device(d, refresh=refresh)
            verdict = "probe ok" if res.ok else f"probe FAILED: {res.reason}"
            out.append(f"    device {k}: {d.name.strip()} [{kind}], {d.max_compute_units} compute "
                       f"units, {d.global_mem_size / 2**30:.1f} GiB, {d.version.strip()}; "
                       f"{verdict}{' (cached)' if res.cached else ''}")
            hint = "" if res.ok else R.advice(res.reason)
            if hint and hint not in hints:
                hints.append(hint)
            k += 1
    for h in hints:
        out.append(f"  what to do: {h}")
    env = os.environ.get("DODGE_OPENCL_DEVICE")
    rule = (f"DODGE_OPENCL_DEVICE={env!r}" if env else
            "first GPU that passes the probe, else first CPU that passes")
    try:
        d = R.pick_device()
        out.append(f"  chosen device: {d.name.strip()} [{d.platform.name.strip()}] ({rule})")
    except BackendUnavailable as exc:
        out.append(f"  chosen device: none ({exc})")
    return out


def opencl_probe(out=None) -> int:
    """``dodge doctor --opencl-probe``: probe every device afresh (the cache is refreshed),
    print one line per device, exit 0 when some device passes, else 1 (used by ``.ci/run``)."""
    from .backends import _opencl_runtime as R
    from .errors import BackendUnavailable
    out = out or sys.stdout
    try:
        rows = R.probe_all(refresh=True)
    except BackendUnavailable as exc:
        print(f"opencl probe: no device: {exc}", file=out, flush=True)
        return 1
    for i, d, res in rows:
        print(f"opencl probe: device {i}: {d.name.strip()} [{d.platform.name.strip()}, "
              f"{d.platform.version.strip()}]: " + ("ok" if res.ok else f"FAILED: {res.reason}"),
              file=out, flush=True)
    ok = [r for r in rows if r[2].ok]
    if not ok:
        hints = sorted({R.advice(r.reason) for _, _, r in rows} - {""})
        print("opencl probe: no device passes" + "".join(f"; {h}" for h in hints), file=out,
              flush=True)
        return 1
    print(f"opencl probe: {len(ok)} of {len(rows)} devices pass", file=out, flush=True)
    return 0


def _numba_lines() -> list:
    import numba
    from numba import config
    try:
        layer = numba.threading_layer()
    except ValueError:
        layer = "not started (no parallel kernel has run)"
    avail = []
    for mod in ("tbbpool", "omppool", "workqueue"):
        try:
            __import__(f"numba.np.ufunc.{mod}")
            avail.append(mod.replace("pool", ""))
        except Exception:  # noqa: BLE001 - ImportError or a missing shared library
            pass
    return [f"  numba {numba.__version__}, threading layer {layer} (requested "
            f"{config.THREADING_LAYER!r}; importable: {', '.join(avail) or 'none'}), "
            f"{numba.get_num_threads()} threads"]


def _folder(name: str, path, how: str) -> str:
    p = Path(path).expanduser()
    state = "missing"
    if p.is_dir():
        state = "exists, writable" if os.access(p, os.W_OK) else "exists, READ-ONLY"
    return f"  {name:<16s}{p}  ({how}; {state})"


def _cache_lines() -> list:
    from .demo import cache_dir
    env = os.environ
    xdg = env.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    pocl = env.get("POCL_CACHE_DIR")
    out = [_folder("POCL_CACHE_DIR", pocl or os.path.join(xdg, "pocl", "kcache"),
                   "set" if pocl else "unset: PoCL's default")]
    nb = env.get("NUMBA_CACHE_DIR")
    if nb:
        out.append(_folder("NUMBA_CACHE_DIR", nb, "set"))
    else:
        out.append(f"  {'NUMBA_CACHE_DIR':<16s}unset: numba caches in __pycache__ next to "
                   "dodge's sources (or a user cache folder when those are read-only)")
    out.append(_folder("DODGE_CACHE", cache_dir(), "set" if env.get("DODGE_CACHE") else
                       "unset: ~/.cache/dodge"))
    return out


def _data_lines() -> list:
    env = os.environ.get("DODGE_MOCAP")
    root = Path(__file__).resolve().parents[1]
    d = Path(env) if env else root.parent / "shared" / "mocap"
    found = (d / "cmu-boxing" / "box-1.bvh").is_file()
    how = "set" if env else "unset: ../shared/mocap next to the repository"
    return [f"  {'DODGE_MOCAP':<16s}{d}  ({how}; "
            + ("cmu-boxing/box-1.bvh found)" if found else "no cmu-boxing/box-1.bvh: "
               "real-data tests skip, or fail under CI)")]


def run_doctor(config: DoctorConfig | None = None, out=None,
               backends=("numpy", "numba", "opencl"), required=()) -> int:
    """Print the report (see module docstring) to ``out``; return the exit status.

    A back end named in ``required`` (``dodge doctor --backend NAME``) that
    cannot run here is a failure (exit 1), not only reported.
    """
    from . import __version__
    from .backends import get_backend
    cfg = config or DoctorConfig()
    out = out or sys.stdout

    def say(line=""):
        print(line, file=out, flush=True)

    say(f"dodge doctor: dodge {__version__}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, {platform.platform()}")
    inputs = selftest_inputs(cfg.seed, cfg.pairs)
    t = time.perf_counter()
    want = _run_kernels(get_backend("numpy"), inputs)
    results = [SelfTest("numpy", "ok", "the reference (specification)", 0.0,
                        time.perf_counter() - t)]
    spent = results[0].test_s
    for name in backends:
        if name == "numpy":
            continue
        r = self_test(name, want, cfg, budget_s=cfg.budget_s - spent)
        spent += r.test_s
        results.append(r)
    results = [r for r in results if r.name in backends]
    for title, lines in (("OpenCL", _opencl_lines), ("numba", _numba_lines),
                         ("cache folders", _cache_lines), ("data folder", _data_lines)):
        say("\n" + title)
        for line in lines():
            say(line)
    say(f"\nself-test against the numpy reference (budget {cfg.budget_s:g} s, "
        f"{cfg.pairs} pairs per kernel, seed {cfg.seed})")
    for r in results:
        times = f"warm-up {r.warm_s:.2f} s, test {r.test_s:.2f} s" if r.status != "unavailable" \
            else ""
        say(f"  {r.name:<7s}{r.status.upper():<12s}{r.detail}" + (f"  ({times})" if times else ""))
    failed = [r.name for r in results
              if r.status == "failed" or (r.status == "unavailable" and r.name in required)]
    say(f"\nresult: {'FAILED: ' + ', '.join(failed) if failed else 'ok'}")
    return 1 if failed else 0


def _cmd(args) -> int:
    if args.opencl_probe:
        return opencl_probe()
    names = tuple(args.backend) if args.backend else ("numpy", "numba", "opencl")
    return run_doctor(DoctorConfig(budget_s=args.budget, seed=args.seed), backends=names,
                      required=tuple(args.backend or ()))


def add_parser(sub):
    """Add the ``doctor`` subcommand to an argparse ``sub`` (like :mod:`dodge.demo`)."""
    p = sub.add_parser("doctor", help="OpenCL devices, numba, cache and data folders, and a "
                                      "self-test of every back end against the reference")
    p.add_argument("--budget", type=float, default=DoctorConfig.budget_s,
                   help="seconds for the self-tests after warm-up (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the self-test inputs")
    p.add_argument("--backend", action="append", choices=("numpy", "numba", "opencl"),
                   help="test only this back end (may repeat); exit 1 if it cannot run here")
    p.add_argument("--opencl-probe", action="store_true",
                   help="only probe every OpenCL device afresh; exit 1 if none passes")
    p.set_defaults(func=_cmd)
    return p


def main(argv=None) -> int:
    """``python -m dodge.doctor``: the same as ``dodge doctor``."""
    import argparse
    ap = argparse.ArgumentParser(prog="dodge doctor")
    sub = ap.add_subparsers(dest="cmd")
    add_parser(sub)
    args = ap.parse_args(["doctor", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
