"""OpenCL plumbing for the OpenCL back end: devices, probing, contexts, programs, queues.

Why this module exists: DESIGN.md §5 and STYLE.md (the pyopencl model) ask
that kernel sources live in ``kernels/*.cl``, are built once per context and
cached, separately from launching, with ``-I kernel_dir()`` so they can
include ``common.h``.  pyopencl is imported lazily: a machine without it (or
without any OpenCL platform) gets :class:`dodge.errors.BackendUnavailable`
when the back end is asked for, never at import time.

Device probing (issue 12): a device is only chosen after a tiny probe
program has been built *and run* on it (:func:`probe_device`).  Some
drivers list a device that cannot compile anything: the PoCL wheel
(``pocl-binary-distribution`` 3.0, LLVM 14) on a CPU newer than its LLVM
(e.g. AMD Zen 5) fails every build with ``unknown target CPU 'generic'``.
The probe's verdict is cached per device *and* driver (platform name and
version, device name and version, driver version, pyopencl version) in
memory and in ``$DODGE_CACHE/opencl-probe.json`` (default
``~/.cache/dodge``), so each device is probed once per driver, not once per
process; the file is only a shortcut (a corrupt or unwritable one is
ignored).

Device choice (:func:`pick_device`): an explicit ``device`` argument (an int
index into :func:`list_devices`, or a case-insensitive substring of the
device or platform name), else ``$DODGE_OPENCL_DEVICE`` (same syntax); a
named device that fails the probe raises :class:`BackendUnavailable` with
the probe's reason.  Otherwise the first GPU or accelerator that passes the
probe (platform order), else the first CPU that passes, else any other
device that passes; a failing device is skipped (its reason is logged at
INFO and reported by :func:`probe_all`), and when none passes the error
lists every device with its reason and what to do (:func:`advice`).

Thread safety: :class:`Runtime` keeps one command queue and one set of
kernel objects per thread (``threading.local``); the program cache and the
probe cache are guarded by locks, so concurrent calls from several threads
are safe.
"""
from __future__ import annotations

import json
import logging
import os
import threading
from dataclasses import dataclass
from pathlib import Path

from .._atomic import atomic_open
from .._paths import kernel_dir, kernel_source
from ..errors import BackendUnavailable

__all__ = ["KernelBuildError", "ProbeResult", "Runtime", "advice", "device_key", "import_cl",
           "list_devices", "pick_device", "probe_all", "probe_device"]

log = logging.getLogger("dodge.backends")


class KernelBuildError(RuntimeError):
    """An OpenCL program failed to build; ``log`` holds the compiler's build log."""

    def __init__(self, name, options, log):
        self.name = name
        self.options = list(options)
        self.log = log
        super().__init__(f"dodge: building kernels/{name} with {self.options} failed:\n{log}")


def import_cl():
    """Import pyopencl or raise :class:`BackendUnavailable` with the reason."""
    try:
        import pyopencl as cl
    except Exception as exc:  # ImportError, or a broken ICD loader
        raise BackendUnavailable(f"OpenCL back end unavailable: cannot import pyopencl ({exc}); "
                                 "install dodge[pocl] for a CPU device") from exc
    return cl


def list_devices() -> list:
    """All OpenCL devices, platform by platform; raises BackendUnavailable when none."""
    cl = import_cl()
    try:
        platforms = cl.get_platforms()
    except Exception as exc:
        raise BackendUnavailable(f"OpenCL back end unavailable: no OpenCL platform ({exc})") \
            from exc
    devices = []
    for p in platforms:
        try:
            devices.extend(p.get_devices())
        except cl.Error:  # a platform with no devices raises DEVICE_NOT_FOUND
            continue
    if not devices:
        raise BackendUnavailable("OpenCL back end unavailable: the OpenCL platforms "
                                 f"({[p.name for p in platforms]}) have no device")
    return devices


def _describe(devices) -> str:
    return "; ".join(f"{i}: {d.name.strip()} [{d.platform.name.strip()}]"
                     for i, d in enumerate(devices))


# --------------------------------------------------------------------------- probing
#: The probe: a little float and integer arithmetic (sqrt, a loop, popcount,
#: local memory and a barrier, like the real kernels), built and run on 4 items.
PROBE_SOURCE = """
__kernel void dodge_probe(__global float *x, __global uint *n, __local float *tmp)
{
    const int i = get_global_id(0), l = get_local_id(0);
    tmp[l] = sqrt(x[i]);
    barrier(CLK_LOCAL_MEM_FENCE);
    float s = 0.0f;
    for (int k = 0; k <= l; ++k)
        s += tmp[k];
    x[i] = s;
    n[i] = popcount(n[i]);
}
"""
#: Bump when :data:`PROBE_SOURCE` or the verdict's meaning changes (invalidates the cache).
PROBE_VERSION = 1


@dataclass(frozen=True)
class ProbeResult:
    """The verdict of :func:`probe_device`: ``ok``, and ``reason`` when not ok.

    ``cached`` says whether it came from the cache (memory or file).
    """

    ok: bool
    reason: str = ""
    cached: bool = False


_probe_lock = threading.Lock()
_probe_memo: dict = {}


def device_key(dev) -> str:
    """The cache key of a device: platform, device, driver and pyopencl versions."""
    cl = import_cl()
    p = dev.platform
    return " | ".join(x.strip() for x in (
        f"v{PROBE_VERSION}", p.name, p.version, dev.name, dev.version, dev.driver_version,
        getattr(cl, "VERSION_TEXT", "?")))


def probe_cache_path() -> Path:
    """``$DODGE_CACHE/opencl-probe.json`` (the rule of :func:`dodge.demo.cache_dir`)."""
    d = os.environ.get("DODGE_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "dodge")
    return Path(d) / "opencl-probe.json"


def _read_cache(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _write_cache(path: Path, key: str, res: ProbeResult) -> None:
    try:
        data = _read_cache(path)
        data[key] = {"ok": res.ok, "reason": res.reason}
        with atomic_open(path, "w") as f:
            json.dump(data, f, indent=1, sort_keys=True)
    except OSError as exc:  # a read-only home: the probe is only a shortcut
        log.debug("dodge: cannot write the OpenCL probe cache %s: %s", path, exc)


def _probe_build(dev) -> ProbeResult:
    """Build and run :data:`PROBE_SOURCE` on ``dev`` (uncached); never raises."""
    cl = import_cl()
    import numpy as np
    try:
        ctx = cl.Context([dev])
        prg = cl.Program(ctx, PROBE_SOURCE)
        try:
            prg.build(devices=[dev])
        except cl.Error as exc:
            try:
                blog = prg.get_build_info(dev, cl.program_build_info.LOG)
            except cl.Error:
                blog = ""
            return ProbeResult(False, "building a probe kernel failed: "
                               + ((blog or "").strip() or str(exc)).replace("\n", " / "))
        q = cl.CommandQueue(ctx)
        x = np.array([1.0, 4.0, 9.0, 16.0], np.float32)
        n = np.array([0, 1, 3, 0xFFFFFFFF], np.uint32)
        mf = cl.mem_flags
        bx = cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=x)
        bn = cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=n)
        prg.dodge_probe(q, (4,), (4,), bx, bn, cl.LocalMemory(16))
        cl.enqueue_copy(q, x, bx)
        cl.enqueue_copy(q, n, bn)
        q.finish()
    except Exception as exc:  # noqa: BLE001 - any driver failure is the verdict
        return ProbeResult(False, f"running a probe kernel failed: {type(exc).__name__}: "
                           f"{str(exc).strip()}".replace("\n", " / "))
    if x.tolist() != [1.0, 3.0, 6.0, 10.0] or n.tolist() != [0, 1, 2, 32]:
        return ProbeResult(False, f"the probe kernel computed wrong values ({x.tolist()}, "
                           f"{n.tolist()})")
    return ProbeResult(True)


def probe_device(dev, refresh: bool = False) -> ProbeResult:
    """Whether ``dev`` builds and runs OpenCL C (cached: see the module docstring).

    ``refresh=True`` probes again and replaces the cached verdict.
    """
    key = device_key(dev)
    path = probe_cache_path()
    with _probe_lock:
        if not refresh:
            hit = _probe_memo.get((str(path), key))
            if hit is not None:
                return ProbeResult(hit.ok, hit.reason, True)
            entry = _read_cache(path).get(key)
            if isinstance(entry, dict) and isinstance(entry.get("ok"), bool):
                res = ProbeResult(entry["ok"], str(entry.get("reason", "")))
                _probe_memo[(str(path), key)] = res
                return ProbeResult(res.ok, res.reason, True)
        res = _probe_build(dev)
        _probe_memo[(str(path), key)] = res
        _write_cache(path, key, res)
    if not res.ok:
        log.info("dodge: OpenCL device %s [%s] skipped: %s", dev.name.strip(),
                 dev.platform.name.strip(), res.reason)
    return res


def advice(reason: str) -> str:
    """What to do about a failed probe (``""`` when there is no specific advice)."""
    if "unknown target cpu" in reason.lower():
        return ("this PoCL is older than the CPU (the pocl-binary-distribution wheel's LLVM "
                "does not know it): install the distribution's PoCL (Debian/Ubuntu: "
                "`apt-get install pocl-opencl-icd`), which the pyopencl wheel finds next to "
                "its own, or name a working device with DODGE_OPENCL_DEVICE")
    return ""


def probe_all(refresh: bool = False) -> list:
    """``[(index, device, ProbeResult)]`` for every device of :func:`list_devices`."""
    return [(i, d, probe_device(d, refresh)) for i, d in enumerate(list_devices())]


def _order(cl, devices) -> list:
    """Device indices: GPUs and accelerators (platform order), then CPUs, then the rest."""
    acc = cl.device_type.GPU | cl.device_type.ACCELERATOR
    first = [i for i, d in enumerate(devices) if d.type & acc]
    cpu = [i for i, d in enumerate(devices) if i not in first and d.type & cl.device_type.CPU]
    return first + cpu + [i for i in range(len(devices)) if i not in first and i not in cpu]


def _checked(dev):
    res = probe_device(dev)
    if not res.ok:
        hint = advice(res.reason)
        raise BackendUnavailable(f"OpenCL device {dev.name.strip()!r} "
                                 f"[{dev.platform.name.strip()}] fails the probe: {res.reason}"
                                 + (f"; {hint}" if hint else ""))
    return dev


def _named(cl, devices, device):
    if isinstance(device, cl.Device):
        return device
    if isinstance(device, int) or (isinstance(device, str) and device.strip().isdigit()):
        i = int(device)
        if not 0 <= i < len(devices):
            raise BackendUnavailable(f"OpenCL device index {i} out of range; devices: "
                                     f"{_describe(devices)}")
        return devices[i]
    if isinstance(device, str):
        needle = device.strip().lower()
        for d in devices:
            if needle in d.name.lower() or needle in d.platform.name.lower():
                return d
        raise BackendUnavailable(f"no OpenCL device matches {device!r}; devices: "
                                 f"{_describe(devices)}")
    raise BackendUnavailable(f"OpenCL device must be an index, a name substring or a "
                             f"pyopencl.Device, got {device!r}")


def pick_device(device=None, use_env: bool = True):
    """Choose a device that passes the probe (see module docstring).

    ``use_env=False`` ignores ``$DODGE_OPENCL_DEVICE`` (the automatic choice).
    Raises BackendUnavailable with the choices, or with every device's
    probe failure and :func:`advice` when none passes.
    """
    cl = import_cl()
    devices = list_devices()
    if device is None and use_env:
        device = os.environ.get("DODGE_OPENCL_DEVICE") or None
    if device is not None:
        return _checked(_named(cl, devices, device))
    why = []
    for i in _order(cl, devices):
        res = probe_device(devices[i])
        if res.ok:
            return devices[i]
        why.append(f"{i}: {devices[i].name.strip()} [{devices[i].platform.name.strip()}]: "
                   f"{res.reason}")
    hints = sorted({advice(w) for w in why} - {""})
    raise BackendUnavailable("OpenCL back end unavailable: no device passes the probe ("
                             + "; ".join(why) + ")" + "".join(f"; {h}" for h in hints))


class Runtime:
    """One context on one device, its program cache and per-thread queues.

    Parameters
    ----------
    device : pyopencl.Device
    """

    def __init__(self, device):
        self.cl = import_cl()
        self.device = device
        try:
            self.ctx = self.cl.Context([device])
        except Exception as exc:
            raise BackendUnavailable(f"cannot create an OpenCL context on "
                                     f"{device.name!r}: {exc}") from exc
        self._programs: dict = {}
        self._lock = threading.Lock()
        self._local = threading.local()
        self._kept: dict = {}      # key -> (array, buffer), most recently used last

    @property
    def is_cpu(self) -> bool:
        return bool(self.device.type & self.cl.device_type.CPU)

    def describe(self) -> str:
        d = self.device
        return f"{d.name.strip()} [{d.platform.name.strip()}], {d.max_compute_units} units"

    def build(self, name: str, options=()):
        """Build (once; cached per context and options) and return ``kernels/<name>``.

        Raises :class:`KernelBuildError` with the build log on failure.
        """
        opts = tuple(options) + (f"-I{kernel_dir()}",)
        key = (name, opts)
        with self._lock:
            prg = self._programs.get(key)
            if prg is not None:
                return prg
            src = kernel_source(name)
            prg = self.cl.Program(self.ctx, src)
            try:
                prg.build(options=list(opts), devices=[self.device])
            except self.cl.Error as exc:
                try:
                    log = prg.get_build_info(self.device, self.cl.program_build_info.LOG)
                except self.cl.Error:
                    log = ""
                raise KernelBuildError(name, opts, (log or "").strip() or str(exc)) from exc
            self._programs[key] = prg
            return prg

    def queue(self):
        """This thread's command queue."""
        q = getattr(self._local, "queue", None)
        if q is None:
            q = self.cl.CommandQueue(self.ctx)
            self._local.queue = q
            self._local.kernels = {}
        return q

    def kernel(self, name: str, kernel_name: str, options=()):
        """This thread's kernel object ``kernel_name`` of program ``name`` (built if needed)."""
        self.queue()
        key = (name, tuple(options), kernel_name)
        k = self._local.kernels.get(key)
        if k is None:
            k = self.cl.Kernel(self.build(name, options), kernel_name)
            self._local.kernels[key] = k
        return k

    # -------------------------------------------------------------- buffers
    def to_device(self, arr):
        """Read-only buffer holding ``arr`` (C-contiguous; an empty array gets 4 bytes).

        On a CPU device large arrays are used in place (``USE_HOST_PTR``, no
        copy); the caller keeps ``arr`` alive and unchanged until the launch
        has finished (every call here blocks until then).
        """
        import numpy as np
        mf = self.cl.mem_flags
        a = np.ascontiguousarray(arr)
        if a.nbytes == 0:
            return self.cl.Buffer(self.ctx, mf.READ_ONLY, 4)
        how = mf.USE_HOST_PTR if self.is_cpu and a.nbytes >= (1 << 16) else mf.COPY_HOST_PTR
        return self.cl.Buffer(self.ctx, mf.READ_ONLY | how, hostbuf=a)

    #: arrays at least this large are kept on the device by :meth:`kept`
    KEEP_MIN_BYTES = 1 << 20
    #: how many such arrays are kept (the graph's masks and body spheres)
    KEEP_MAX = 8

    def kept(self, arr, always: bool = False):
        """Read-only buffer of a large array that comes back call after call (the graph's
        masks, body spheres): uploaded once and reused while the same array object
        (same memory, shape and dtype) is passed again; on a CPU device it is used in
        place.  The array must not change while it is kept (dodge never changes a
        graph's arrays while an engine uses them); small arrays go to :meth:`to_device`
        unless ``always``.
        """
        import numpy as np
        a = np.ascontiguousarray(arr)
        if a.nbytes < self.KEEP_MIN_BYTES and not always:
            return self.to_device(a)
        key = (id(a), a.ctypes.data, a.shape, a.dtype.str)
        with self._lock:
            hit = self._kept.pop(key, None)
            if hit is None:
                hit = (a, self.to_device(a))   # holding a keeps its id unique while kept
            self._kept[key] = hit
            while len(self._kept) > self.KEEP_MAX:
                self._kept.pop(next(iter(self._kept)))
            return hit[1]

    def out_buffer(self, host):
        """Write-only buffer for the C-contiguous result array ``host``.

        On a CPU device a large result is written in place (``USE_HOST_PTR``);
        :meth:`read_back` then only maps it, otherwise it copies.
        """
        mf = self.cl.mem_flags
        if self.is_cpu and host.nbytes >= (1 << 16):
            return self.cl.Buffer(self.ctx, mf.WRITE_ONLY | mf.USE_HOST_PTR, hostbuf=host)
        return self.cl.Buffer(self.ctx, mf.WRITE_ONLY, max(int(host.nbytes), 4))

    def read_back(self, queue, host, buf):
        """Make the kernel's result in ``buf`` visible in ``host`` (blocking)."""
        self.read_back_all(queue, [(host, buf)])

    def read_back_all(self, queue, outs):
        """:meth:`read_back` of every ``(host, buf)`` in ``outs`` with one wait: the reads
        are queued without blocking and the queue is finished once."""
        maps = []
        for host, buf in outs:
            if buf.flags & self.cl.mem_flags.USE_HOST_PTR:
                mapped, _ = self.cl.enqueue_map_buffer(queue, buf, self.cl.map_flags.READ, 0,
                                                       host.shape, host.dtype,
                                                       is_blocking=False)
                maps.append((host, mapped))
            else:
                self.cl.enqueue_copy(queue, host, buf, is_blocking=False)
        queue.finish()
        for host, mapped in maps:
            if mapped.__array_interface__["data"][0] != host.__array_interface__["data"][0]:
                host[...] = mapped  # the driver kept its own copy after all
            mapped.base.release(queue)
        if maps:
            queue.finish()
