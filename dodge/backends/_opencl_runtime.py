"""OpenCL plumbing for the OpenCL back end: devices, contexts, programs, queues.

Why this module exists: DESIGN.md §5 and STYLE.md (the pyopencl model) ask
that kernel sources live in ``kernels/*.cl``, are built once per context and
cached, separately from launching, with ``-I kernel_dir()`` so they can
include ``common.h``.  pyopencl is imported lazily: a machine without it (or
without any OpenCL platform) gets :class:`dodge.errors.BackendUnavailable`
when the back end is asked for, never at import time.

Device choice (:func:`pick_device`): an explicit ``device`` argument (an int
index into :func:`list_devices`, or a case-insensitive substring of the
device or platform name), else ``$DODGE_OPENCL_DEVICE`` (same syntax), else
the first GPU, else the first CPU, else the first device of any kind.

Thread safety: :class:`Runtime` keeps one command queue and one set of
kernel objects per thread (``threading.local``); the program cache is
guarded by a lock, so concurrent calls from several threads are safe.
"""
from __future__ import annotations

import os
import threading

from .._paths import kernel_dir, kernel_source
from ..errors import BackendUnavailable

__all__ = ["KernelBuildError", "Runtime", "import_cl", "list_devices", "pick_device"]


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


def pick_device(device=None):
    """Choose a device (see module docstring); raises BackendUnavailable with the choices."""
    cl = import_cl()
    devices = list_devices()
    if device is None:
        device = os.environ.get("DODGE_OPENCL_DEVICE") or None
    if device is None:
        for kind in (cl.device_type.GPU, cl.device_type.CPU):
            for d in devices:
                if d.type & kind:
                    return d
        return devices[0]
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
        if buf.flags & self.cl.mem_flags.USE_HOST_PTR:
            mapped, _ = self.cl.enqueue_map_buffer(queue, buf, self.cl.map_flags.READ, 0,
                                                   host.shape, host.dtype, is_blocking=True)
            if mapped.__array_interface__["data"][0] != host.__array_interface__["data"][0]:
                host[...] = mapped  # the driver kept its own copy after all
            mapped.base.release(queue)
        else:
            self.cl.enqueue_copy(queue, host, buf)
