"""This process's resident memory (Linux ``/proc``), for build stages and benchmarks."""
from __future__ import annotations


def reset_peak() -> bool:
    """Reset this process's peak-RSS counter (Linux ``clear_refs``); False elsewhere."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def rss_gib() -> tuple:
    """``(current RSS, peak RSS since the last reset)`` in GiB; NaN where unknown."""
    cur = peak = float("nan")
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    peak = int(line.split()[1]) / 2 ** 20
                elif line.startswith("VmRSS:"):
                    cur = int(line.split()[1]) / 2 ** 20
    except OSError:
        pass
    return cur, peak
