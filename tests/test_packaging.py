"""The wheel carries kernels/ and an editable install finds them (issue 2)."""
from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_editable_install_finds_the_kernels():
    from dodge._paths import kernel_dir, kernel_source
    d = kernel_dir()
    assert d.resolve() == (ROOT / "kernels").resolve()
    assert "__kernel" in kernel_source("raster.cl")


@pytest.mark.slow
def test_wheel_carries_the_kernels(tmp_path):
    pytest.importorskip("hatchling")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps",
                        "--no-build-isolation", "-q", "-w", str(tmp_path / "dist")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    whl = next((tmp_path / "dist").glob("dodge-*.whl"))
    names = zipfile.ZipFile(whl).namelist()
    cl = sorted(n for n in names if n.startswith("dodge/kernels/") and n.endswith(".cl"))
    assert {"dodge/kernels/raster.cl", "dodge/kernels/overlap.cl",
            "dodge/kernels/distance.cl"} <= set(cl)
    # a fresh venv with only the wheel: the package finds its kernels inside itself
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(whl)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    code = ("from dodge._paths import kernel_dir, kernel_source; import dodge; "
            "d = kernel_dir(); assert d.parent.name == 'dodge' and 'site-packages' in str(d), d; "
            "assert '__kernel' in kernel_source('overlap.cl'); print('ok', d)")
    r = subprocess.run([str(py), "-c", code], capture_output=True, text=True, timeout=120,
                       cwd=str(tmp_path))
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr[-2000:]
