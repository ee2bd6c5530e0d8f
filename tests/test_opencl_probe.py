"""OpenCL device probing (issue 12): skip a device that cannot compile, say what to do.

The first tests run on fake platforms and devices (a stand-in for the
pyopencl module), so they check the choice on every machine: a device whose
probe fails the way the PoCL wheel fails on a CPU newer than its LLVM
(``unknown target CPU 'generic'``) is skipped for the next one, ``dodge
doctor`` shows the failure and the advice, ``backend="auto"`` picks numba
without a warning, and the verdict is cached on disk per device and driver.
The last tests probe the real devices (skipping without one, failing in CI).
"""
from __future__ import annotations

import io
import json

import pytest

import dodge.backends as B
from dodge.backends import _opencl_runtime as R
from dodge.errors import BackendUnavailable

from .backend_util import need_backend

ZEN5 = ("building a probe kernel failed: error: unknown target CPU 'generic' / "
        "Device pthread-AMD EPYC failed to build the program")


class _Err(Exception):
    pass


class _Type:
    CPU, GPU, ACCELERATOR = 2, 4, 8

    @staticmethod
    def to_string(t):
        return {2: "CPU", 4: "GPU", 8: "ACCELERATOR"}[t]


class FakeDevice:
    def __init__(self, name, platform, type_=_Type.CPU):
        self.name, self.platform, self.type = name, platform, type_
        self.version = "OpenCL 3.0 fake"
        self.driver_version = platform.version
        self.max_compute_units, self.global_mem_size = 2, 2**30


class FakePlatform:
    def __init__(self, name, version, devices):
        self.name, self.version = name, version
        self.devices = [FakeDevice(n, self, t) for n, t in devices]

    def get_devices(self):
        return self.devices


class FakeCL:
    """The parts of pyopencl that device choice and the doctor use."""

    Error = _Err
    device_type = _Type
    VERSION_TEXT = "fake"

    class Device:  # never an instance: devices are named by index or name
        pass

    def __init__(self, platforms):
        self.platforms = platforms

    def get_platforms(self):
        return self.platforms


@pytest.fixture
def fake(monkeypatch, tmp_path):
    """Two platforms: the PoCL wheel (fails like on Zen 5), then the distribution's PoCL."""
    wheel = FakePlatform("Portable Computing Language", "PoCL 3.0-rc2 LLVM 14",
                         [("pthread-AMD EPYC", _Type.CPU)])
    distro = FakePlatform("Portable Computing Language", "PoCL 3.1+debian LLVM 15",
                          [("pthread-haswell-AMD EPYC", _Type.CPU)])
    cl = FakeCL([wheel, distro])
    probed = []

    def probe(dev):
        probed.append(dev.name)
        return R.ProbeResult(False, ZEN5) if "LLVM 14" in dev.platform.version \
            else R.ProbeResult(True)

    monkeypatch.setattr(R, "import_cl", lambda: cl)
    monkeypatch.setattr(R, "_probe_build", probe)
    monkeypatch.setattr(R, "_probe_memo", {})
    monkeypatch.setattr(B, "_cache", {})
    monkeypatch.setenv("DODGE_CACHE", str(tmp_path))
    monkeypatch.delenv("DODGE_OPENCL_DEVICE", raising=False)
    return cl, probed


def test_a_failing_device_is_skipped_for_the_next(fake):
    cl, probed = fake
    dev = R.pick_device()
    assert dev.name == "pthread-haswell-AMD EPYC"
    assert probed == ["pthread-AMD EPYC", "pthread-haswell-AMD EPYC"]
    rows = R.probe_all()
    assert [r.ok for _, _, r in rows] == [False, True]
    assert rows[0][2].reason == ZEN5 and rows[0][2].cached
    assert len(probed) == 2                       # once per device: the rest is cached


def test_gpus_come_before_cpus(fake):
    cl, _ = fake
    cl.platforms.append(FakePlatform("Fake GPU", "1.0", [("gpu0", _Type.GPU)]))
    assert R.pick_device().name == "gpu0"


def test_the_verdict_is_cached_on_disk_per_driver(fake, tmp_path):
    cl, probed = fake
    R.pick_device()
    data = json.loads((tmp_path / "opencl-probe.json").read_text())
    assert sorted(v["ok"] for v in data.values()) == [False, True]
    R._probe_memo.clear()                         # a new process: the file answers
    R.pick_device()
    assert len(probed) == 2
    cl.platforms[1].version = "PoCL 3.2"          # a new driver is probed again
    for d in cl.platforms[1].devices:
        d.driver_version = "PoCL 3.2"
    R.pick_device()
    assert probed[-1] == "pthread-haswell-AMD EPYC" and len(probed) == 3
    (tmp_path / "opencl-probe.json").write_text("{not json")   # corrupt: ignored, rewritten
    R._probe_memo.clear()
    assert R.pick_device().name == "pthread-haswell-AMD EPYC"


def test_a_named_failing_device_says_why_and_what_to_do(fake, monkeypatch):
    with pytest.raises(BackendUnavailable, match="unknown target CPU") as info:
        R.pick_device("pthread-AMD EPYC")
    assert "apt-get install pocl-opencl-icd" in str(info.value)
    monkeypatch.setenv("DODGE_OPENCL_DEVICE", "1")
    assert R.pick_device().name == "pthread-haswell-AMD EPYC"


def test_no_device_passes(fake):
    cl, _ = fake
    cl.platforms.pop()
    with pytest.raises(BackendUnavailable, match="no device passes the probe") as info:
        R.pick_device()
    assert "DODGE_OPENCL_DEVICE" in str(info.value)
    with pytest.raises(BackendUnavailable, match="unknown target CPU"):
        B.get_backend("opencl")


def test_doctor_lists_the_probe_and_the_advice(fake):
    from dodge.doctor import _opencl_lines, opencl_probe
    text = "\n".join(_opencl_lines())
    assert "device 0: pthread-AMD EPYC [CPU]" in text and "probe FAILED" in text
    assert "unknown target CPU" in text
    assert "what to do:" in text and "apt-get install pocl-opencl-icd" in text
    assert "chosen device: pthread-haswell-AMD EPYC" in text
    out = io.StringIO()
    assert opencl_probe(out) == 0
    assert "1 of 2 devices pass" in out.getvalue()
    fake[0].platforms.pop()
    out = io.StringIO()
    assert opencl_probe(out) == 1
    assert "no device passes" in out.getvalue() and "pocl-opencl-icd" in out.getvalue()


def test_auto_picks_numba_quietly(fake, caplog):
    with caplog.at_level("INFO", logger="dodge.backends"):
        assert B.get_backend("auto").name == "numba"      # the passing device is a CPU
        fake[0].platforms.pop()
        B._cache.clear()
        R._probe_memo.clear()
        assert B.get_backend("auto").name == "numba"      # no device passes at all
    assert not [r for r in caplog.records if r.levelno >= 30]


def test_doctor_exits_nonzero_when_the_asked_back_end_cannot_run(fake):
    from dodge.doctor import DoctorConfig, run_doctor
    fake[0].platforms.pop()
    out = io.StringIO()
    assert run_doctor(DoctorConfig(budget_s=30), out=out, backends=("opencl",),
                      required=("opencl",)) == 1
    assert "FAILED: opencl" in out.getvalue()
    out = io.StringIO()   # not asked for by name: reported, not a failure
    assert run_doctor(DoctorConfig(budget_s=30), out=out, backends=("numpy", "opencl")) == 0


def test_bench_gpu_says_which_device_and_when_it_is_no_gpu(fake):
    from dodge.bench.gpu import device_line
    line, gpu = device_line()
    assert not gpu and "pthread-haswell-AMD EPYC [CPU]" in line and "NO GPU" in line
    fake[0].platforms.append(FakePlatform("NVIDIA CUDA", "OpenCL 3.0 CUDA", [("H100", _Type.GPU)]))
    line, gpu = device_line()
    assert gpu and "H100 [GPU]" in line and "NO GPU" not in line
    fake[0].platforms[:] = fake[0].platforms[:1]
    line, gpu = device_line()
    assert not gpu and line.startswith("no usable OpenCL device") and "unknown target CPU" in line


# ----------------------------------------------------------------- real devices

def test_real_devices_probe_and_a_broken_probe_is_a_verdict(monkeypatch, tmp_path):
    be = need_backend("opencl")
    dev = be.impl.rt.device
    monkeypatch.setenv("DODGE_CACHE", str(tmp_path))
    monkeypatch.setattr(R, "_probe_memo", {})
    assert R.probe_device(dev).ok
    monkeypatch.setattr(R, "PROBE_SOURCE", "__kernel void dodge_probe() { nope; }")
    res = R.probe_device(dev, refresh=True)
    assert not res.ok and "nope" in res.reason
